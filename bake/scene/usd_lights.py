"""UsdLux lights as the project's lights and environment (the lights of `bake.scene.usd`).

Every UsdLux light's radiance is `intensity x 2^exposure x color` (the schema's own
definition: the light's surface looks that bright), and every light emits along its -Z.
`m` is the prim's world matrix in the project's metres and axes, so sizes read here are
scaled by the prim's transform and the stage's metersPerUnit.

- RectLight: an area light (width along its X, height along Y), the same radiance.
- DiskLight: the area light of the **square of the disc's area**, side `r sqrt(pi)`, centred
  on the disc, its edges along the disc's X and Y, the same radiance. The project's area
  lights are parallelograms; a square of equal area emits the same power (`pi L A`) and
  has the same far field (`L A cos cos' / d^2`). On the axis at distance d the disc gives
  `E = pi L r^2 / (r^2 + d^2)` and the square `E = 4 L a / sqrt(1 + a^2) atan(a / sqrt(1 +
  a^2))`, `a = s / 2d`: at most 1.1% dimmer than the disc, at d near r.
- SphereLight: a point light of radiant intensity `L pi r^2` (its disc seen from afar).
- DistantLight: a directional light of irradiance L, travelling along -Z.
- DomeLight: the environment. Its radiance is the constant colour; `inputs:texture:file` is
  a lat-long image (format `latlong` or `automatic`) multiplied by it. The dome's image
  follows OpenEXR's lat-long map in the dome's own frame (top row +Y, longitude 0 at +Z at
  the image's centre, +X a quarter in from the left); the project's `Environment.image` has
  -Z at its centre, so the image is resampled (nearest texel) through the dome's rotation
  into the project's frame: for an unrotated dome in a Y-up stage that is exactly half a
  turn of the columns. Domes add; a texture of another format is not read (a log line) and
  its dome is the constant colour.

Not read: CylinderLight (its side emits all around its axis: no parallelogram or point
light matches its intensity in every direction; listed as unsupported), `normalize`,
`treatAsPoint`, shaping (cone, IES), DomeLight_1 and its `poleAxis`.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from bake.errors import SceneError
from bake.scene.textures import load_image
from bake.scene.types import Light

log = logging.getLogger(__name__)
LATLONG_FORMATS = ("latlong", "automatic")


def radiance(prim, UsdLux) -> np.ndarray:
    """(3,) intensity x 2^exposure x color."""
    light = UsdLux.LightAPI(prim)
    return (light.GetIntensityAttr().Get() * 2.0 ** light.GetExposureAttr().Get()
            * np.asarray(light.GetColorAttr().Get(), np.float64))


def light(prim, UsdLux, m) -> Light | None:
    """The project's light for a RectLight, DiskLight, SphereLight or DistantLight."""
    rad = radiance(prim, UsdLux)
    scale = float(rad.max())
    color = rad / max(scale, 1e-300)
    name = str(prim.GetPath())
    down = m[:3, :3] @ np.array([0.0, 0.0, -1.0])
    if prim.IsA(UsdLux.RectLight) or prim.IsA(UsdLux.DiskLight):
        if prim.IsA(UsdLux.RectLight):
            r = UsdLux.RectLight(prim)
            w, h = r.GetWidthAttr().Get(), r.GetHeightAttr().Get()
        else:  # the square of the disc's area
            w = h = UsdLux.DiskLight(prim).GetRadiusAttr().Get() * math.sqrt(math.pi)
        u, v = m[:3, 0] * w, m[:3, 1] * h
        corner = m[:3, 3] - 0.5 * (u + v)
        if np.dot(np.cross(u, v), down) < 0:  # emit along -Z: order the edges so u x v is
            u, v = v, u
        return Light(type="area", color=color, intensity=scale, position=corner, u=u, v=v,
                     name=name)
    if prim.IsA(UsdLux.SphereLight):
        r = UsdLux.SphereLight(prim).GetRadiusAttr().Get() * np.linalg.norm(m[:3, 0])
        return Light(type="point", color=color, intensity=scale * math.pi * r * r,
                     position=m[:3, 3].copy(), name=name)
    if prim.IsA(UsdLux.DistantLight):
        return Light(type="directional", color=color, intensity=scale,
                     direction=down / np.linalg.norm(down), name=name)
    return None


def dome_image(prim, UsdLux, m, path, shape=None) -> np.ndarray | None:
    """A DomeLight's texture in the project's lat-long frame (h, w, 3) float32, not yet
    multiplied by its radiance; None without a (lat-long) texture. `shape`: the (h, w) to
    resample to (a second textured dome joins the first one's grid)."""
    dome = UsdLux.DomeLight(prim)
    asset = dome.GetTextureFileAttr().Get()
    if asset is None or not asset.path:
        return None
    fmt = dome.GetTextureFormatAttr().Get() or "automatic"
    where = f"{prim.GetPath()}.inputs:texture:file"
    if fmt not in LATLONG_FORMATS:
        log.warning("%s: [%s]: texture format %s is not read (latlong only): the dome is its "
                    "constant colour", path, where, fmt)
        return None
    if asset.resolvedPath.endswith("]"):  # package[member]: no file to read
        log.warning("%s: [%s]: a texture inside a .usdz package is not read", path, where)
        return None
    if not asset.resolvedPath or not Path(asset.resolvedPath).is_file():
        raise SceneError(f"dome texture {asset.path} does not exist", path, where)
    try:
        image = load_image(asset.resolvedPath)
    except SceneError as e:
        raise SceneError(f"cannot read dome texture: {e.problem}", path, where) from None
    return resample(image, m[:3, :3], shape or image.shape[:2])


def resample(image, rotation, shape) -> np.ndarray:
    """The OpenEXR lat-long `image` of a dome whose frame is `rotation` (3x3, dome to
    project), seen in the project's lat-long convention (`bake.render.shade
    .environment_radiance`: u = 0.5 + atan2(x, -z) / 2pi, v = acos(y) / pi) on an `shape`
    grid, nearest texel at each output texel's centre."""
    h, w = shape
    H, W = image.shape[:2]
    phi = 2 * np.pi * ((np.arange(w) + 0.5) / w - 0.5)  # atan2(x, -z)
    theta = np.pi * (np.arange(h) + 0.5) / h  # from +Y
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    d = np.stack(np.broadcast_arrays(st * np.sin(phi), ct, -st * np.cos(phi)), -1)
    local = d @ np.linalg.inv(rotation).T  # dome frame (scale drops out below)
    local /= np.linalg.norm(local, axis=-1, keepdims=True)
    # OpenEXR: longitude atan2(x, z) from +pi at the left edge to -pi at the right
    u = 0.5 - np.arctan2(local[..., 0], local[..., 2]) / (2 * np.pi)
    v = np.arccos(np.clip(local[..., 1], -1.0, 1.0)) / np.pi
    x = np.floor(u * W).astype(np.int64) % W
    y = np.clip(np.floor(v * H).astype(np.int64), 0, H - 1)
    return np.ascontiguousarray(image[y, x, :3], np.float32)
