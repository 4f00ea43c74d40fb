"""Procedural base-colour textures: kind -> function(uv (n,2), P (n,3), **params) -> rgb.

Output is linear RGB float32, shape (n, 3), finite and >= 0 (colours up to the largest
parameter colour times ~1.5). `uv` is in the mesh's UV units (bake.scene.generators maps each
surface onto [0, 1]^2, v up, OpenGL convention); `P` is whatever space the caller picks
(object space keeps the pattern stuck to a moving object). 3D kinds (`wood`, `spots`)
use P in metres, so their feature sizes are physical.

The textures carry deliberate high-frequency detail (glaze speckle, grain, skin
lenticels): averaging that detail inside a soft reflection cone is what makes the
ray-traced reference expensive and what the radiance cache's filtered reads save.
"""

import copy
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from bake.errors import SceneError
from bake.scene import noise

_DEFAULTS: dict[str, dict] = {
    "constant": dict(color=[0.8, 0.8, 0.8]),
    "checker": dict(scale=8.0, color_a=[0.9, 0.9, 0.9], color_b=[0.1, 0.1, 0.1]),
    "tiles": dict(tile_size=0.1, grout_width=0.006, color=[0.72, 0.78, 0.74],
                  color_variation=0.12, grout_color=[0.32, 0.30, 0.27], seed=0),
    "wood": dict(ring_scale=0.006, color_a=[0.52, 0.33, 0.17], color_b=[0.26, 0.14, 0.06],
                 axis=[1.0, 0.0, 0.0], seed=0),
    "spots": dict(scale=0.012, color=[0.50, 0.36, 0.20], spot_color=[0.16, 0.10, 0.05],
                  density=0.3, seed=0),
    "image": dict(file="", scale=[1.0, 1.0], srgb=True),
}


def _rgb(c) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64).reshape(-1)
    if c.shape != (3,):
        raise SceneError(f"a colour needs 3 components, got {c.size}")
    return c


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _mix(a, b, t):
    t = np.asarray(t)[..., None]
    return a * (1.0 - t) + b * t


def constant(uv, P, color=(0.8, 0.8, 0.8)):
    return np.broadcast_to(_rgb(color), (len(uv), 3))


def checker(uv, P, scale=8.0, color_a=(0.9, 0.9, 0.9), color_b=(0.1, 0.1, 0.1)):
    """Squares of side 1/scale in uv; square (0, 0) is color_a."""
    cells = np.floor(np.asarray(uv, dtype=np.float64) * float(scale)).astype(np.int64)
    odd = (cells[:, 0] + cells[:, 1]) % 2 == 1
    return np.where(odd[:, None], _rgb(color_b), _rgb(color_a))


def tiles(uv, P, tile_size=0.1, grout_width=0.006, color=(0.72, 0.78, 0.74),
          color_variation=0.12, grout_color=(0.32, 0.30, 0.27), seed=0):
    """Glazed square tiles: per-tile colour jitter, glaze speckle, darker bevel, grout."""
    uv = np.asarray(uv, dtype=np.float64)
    ts = float(tile_size)
    q = uv / ts
    cell = np.floor(q).astype(np.int64)
    f = q - cell  # position inside the tile, [0, 1)
    edge = np.minimum(f, 1.0 - f).min(axis=1) * ts  # uv distance to the nearest border
    half = 0.5 * float(grout_width)
    # per tile: brightness and a smaller hue shift (hand-made glaze never matches exactly)
    r = np.stack([noise.cell_random(cell, seed, k) for k in range(4)], -1) * 2.0 - 1.0
    cv = float(color_variation)
    tint = (1.0 + cv * r[:, :1]) * (1.0 + 0.35 * cv * r[:, 1:4])
    # glaze: speckle at ~1/40 tile plus a softer cloud at ~1/4 tile, in tile units so the
    # look holds at any tile size
    speck = noise.fbm2(q * 40.0, octaves=3, seed=noise.sub_seed(seed, 10))
    cloud = noise.fbm2(q * 4.0, octaves=3, seed=noise.sub_seed(seed, 11))
    tile_rgb = _rgb(color) * tint * (1.0 + 0.45 * speck + 0.25 * cloud)[:, None]
    # rounded tile edge reads darker: a narrow bevel just inside the grout
    bevel = _smoothstep(half, half + 0.06 * ts, edge)
    tile_rgb *= (0.75 + 0.25 * bevel)[:, None]
    grit = noise.fbm2(uv / max(half, 1e-9), octaves=2, seed=noise.sub_seed(seed, 12))
    grout_rgb = _rgb(grout_color) * (1.0 + 0.4 * grit)[:, None]
    in_tile = _smoothstep(half * 0.85, half * 1.15, edge)  # anti-aliased-ish border
    return np.clip(_mix(grout_rgb, tile_rgb, in_tile), 0.0, None)


def wood(uv, P, ring_scale=0.006, color_a=(0.52, 0.33, 0.17), color_b=(0.26, 0.14, 0.06),
         axis=(1.0, 0.0, 0.0), seed=0):
    """Growth rings around a trunk along `axis` (through the origin), warped, with grain.

    ring_scale is the ring spacing in metres; color_a is early (light) wood, color_b the
    dark late wood at each ring's edge.
    """
    P = np.asarray(P, dtype=np.float64)
    a = np.asarray(axis, dtype=np.float64)
    a = a / max(np.linalg.norm(a), 1e-300)
    rs = float(ring_scale)
    radial = P - np.einsum("ij,j->i", P, a)[:, None] * a
    r = np.linalg.norm(radial, axis=1)
    # trunks are not round: a slow warp shifts rings by up to ~1.5 ring spacings
    warp = noise.fbm3(noise.stretch(P / (rs * 12.0), a, 4.0), octaves=3, seed=seed)
    ring = np.mod(r / rs + 1.5 * warp, 1.0)
    late = _smoothstep(0.55, 0.95, ring) * (1.0 - _smoothstep(0.95, 1.0, ring))
    # grain: pores and fibres, fine across the axis and streaked 20x along it
    grain = noise.fbm3(noise.stretch(P / (rs * 0.08), a, 20.0), octaves=3,
                       seed=noise.sub_seed(seed, 1))
    rgb = _mix(_rgb(color_a), _rgb(color_b), late) * (1.0 + 0.5 * grain)[:, None]
    return np.clip(rgb, 0.0, None)


def spots(uv, P, scale=0.012, color=(0.50, 0.36, 0.20), spot_color=(0.16, 0.10, 0.05),
          density=0.3, seed=0):
    """Potato skin: fBm mottling, fine lenticel speckle, and dark eyes.

    scale: eye spacing in metres (Worley cell size); density: fraction of cells with an eye.
    """
    q = np.asarray(P, dtype=np.float64) / float(scale)
    mottle = noise.fbm3(q * 0.4, octaves=4, seed=seed)
    fine = noise.fbm3(q * 8.0, octaves=2, seed=noise.sub_seed(seed, 1))
    f1, _, rnd = noise.worley3(q, seed=noise.sub_seed(seed, 2))
    eye = (rnd < float(density)) * (1.0 - _smoothstep(0.08, 0.22, f1))
    # lenticels: small dark dots where fine noise peaks (its tail above ~2 sigma); cheaper
    # than a second Worley layer, which matters at one evaluation per reflection-ray hit
    dot = _smoothstep(0.4, 0.55, noise.noise3(q * 5.0, seed=noise.sub_seed(seed, 3)))
    base = _rgb(color) * (1.0 + 1.0 * mottle + 0.8 * fine - 0.35 * dot)[:, None]
    return np.clip(_mix(base, _rgb(spot_color), eye), 0.0, None)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


@lru_cache(maxsize=16)
def _load_image(path: str, mtime_ns: int, srgb: bool) -> np.ndarray:
    """(H, W, 3) float32 linear; cached per file version so batched calls decode once."""
    if path.lower().endswith(".exr"):
        try:
            import OpenEXR

            with OpenEXR.File(path) as f:
                ch = f.channels()
                if "RGB" in ch:
                    img = np.asarray(ch["RGB"].pixels, dtype=np.float32)
                elif "RGBA" in ch:
                    img = np.asarray(ch["RGBA"].pixels, dtype=np.float32)[..., :3]
                else:
                    img = np.stack([np.asarray(ch[c].pixels) for c in "RGB"], -1)
        except Exception as e:  # missing module, bad file, missing channels: all user input
            raise SceneError(f"cannot read EXR image: {e}", file=path) from e
        return np.ascontiguousarray(img[..., :3], dtype=np.float32)  # EXR is linear already
    from PIL import Image

    try:
        with Image.open(path) as im:
            img = np.asarray(im.convert("RGB"), dtype=np.float64) / 255.0
    except Exception as e:
        raise SceneError(f"cannot read image: {e}", file=path) from e
    return (_srgb_to_linear(img) if srgb else img).astype(np.float32)


def load_image(path, srgb=True) -> np.ndarray:
    """An image file as (H, W, 3) float32 linear RGB (PNG/JPEG sRGB-decoded, EXR as is)."""
    path = str(path)
    try:
        mtime = os.stat(path).st_mtime_ns
    except OSError as e:
        raise SceneError(f"cannot read image: {e}", file=path) from None
    return _load_image(path, mtime, srgb)


def image(uv, P, file="", scale=(1.0, 1.0), srgb=True, base_dir=None):
    """Bilinear, wrapping lookup; v = 0 is the image's bottom row (OpenGL/trimesh UVs).

    `file` is relative to base_dir (the scene file's folder). PNG/JPEG are sRGB-decoded
    to linear unless srgb=False; EXR is read as linear.
    """
    if not file:
        raise SceneError("image texture needs a 'file'")
    path = Path(file) if base_dir is None else Path(base_dir) / file
    if not path.is_file():
        raise SceneError("image file not found", file=path)
    img = _load_image(str(path.resolve()), path.stat().st_mtime_ns, bool(srgb))
    h, w = img.shape[:2]
    uv = np.asarray(uv, dtype=np.float64) * np.asarray(scale, dtype=np.float64)
    x = uv[:, 0] * w - 0.5  # pixel centres sit at (i + 0.5) / w
    y = (1.0 - uv[:, 1]) * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0 = x0.astype(np.int64) % w
    y0 = y0.astype(np.int64) % h
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    top = img[y0, x0] * (1 - fx) + img[y0, x1] * fx
    bot = img[y1, x0] * (1 - fx) + img[y1, x1] * fx
    return top * (1 - fy) + bot * fy


TEXTURES = {"constant": constant, "checker": checker, "tiles": tiles, "wood": wood,
            "spots": spots, "image": image}


def texture_defaults(kind: str) -> dict:
    """Every parameter of `kind` with its default (a fresh copy: safe to mutate)."""
    if kind not in _DEFAULTS:
        raise SceneError(f"unknown texture kind {kind!r}; known: {sorted(_DEFAULTS)}")
    return copy.deepcopy(_DEFAULTS[kind])


def evaluate_texture(kind: str, params: dict, uv, P, base_dir=None) -> np.ndarray:
    """Evaluate a texture at n points; missing params take their defaults."""
    full = texture_defaults(kind)
    unknown = set(params) - set(full)
    if unknown:
        raise SceneError(f"unknown parameter(s) for texture {kind!r}: {sorted(unknown)}")
    full.update(params)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    if len(uv) != len(P):
        raise ValueError(f"uv and P differ in length: {len(uv)} != {len(P)}")
    if kind == "image":
        full["base_dir"] = base_dir
    rgb = TEXTURES[kind](uv, P, **full)
    return np.ascontiguousarray(rgb, dtype=np.float32)
