"""Procedural base-colour textures: kind -> function(uv (n,2), P (n,3), **params) -> rgb.

Output is linear RGB float32, shape (n, 3), finite and >= 0 (colours up to the largest
parameter colour times ~1.5). `uv` is in the mesh's UV units (bake.scene.generators maps each
surface onto [0, 1]^2, v up, OpenGL convention); `P` is whatever space the caller picks
(object space keeps the pattern stuck to a moving object). 3D kinds (`wood`, `spots`)
use P in metres, so their feature sizes are physical.

The textures carry deliberate high-frequency detail (glaze speckle, grain, skin
lenticels): averaging that detail inside a soft reflection cone is what makes the
ray-traced reference expensive and what the radiance cache's filtered reads save.

`tiles`, `wood` and `spots` are each one numba pass over the points, built from noise's
one-point functions (`noise.fbm2_at`, `fbm3_at`, `worley3_at`), since the bake, the camera
pass and every shaded reflection hit evaluate them (numpy temporaries per octave and per
layer made the kitchen's tiles cost 5x more; the kernels kept their arithmetic and its order,
so they gave the same bits).
"""

import copy
import math
import os
from functools import lru_cache
from pathlib import Path

import numpy as np
from numba import njit, prange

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


def constant(uv, P, color=(0.8, 0.8, 0.8)):
    return np.broadcast_to(_rgb(color), (len(uv), 3))


def checker(uv, P, scale=8.0, color_a=(0.9, 0.9, 0.9), color_b=(0.1, 0.1, 0.1)):
    """Squares of side 1/scale in uv; square (0, 0) is color_a."""
    cells = np.floor(np.asarray(uv, dtype=np.float64) * float(scale)).astype(np.int64)
    odd = (cells[:, 0] + cells[:, 1]) % 2 == 1
    return np.where(odd[:, None], _rgb(color_b), _rgb(color_a))


def tiles(uv, P, tile_size=0.1, grout_width=0.006, color=(0.72, 0.78, 0.74),
          color_variation=0.12, grout_color=(0.32, 0.30, 0.27), seed=0):
    """Glazed square tiles: per-tile colour jitter, glaze speckle, darker bevel, grout
    (`_tiles_kernel`, one pass over the points)."""
    uv = np.ascontiguousarray(uv, dtype=np.float64)
    out = np.empty((len(uv), 3))
    _tiles_kernel(uv, float(tile_size), 0.5 * float(grout_width), _rgb(color),
                  float(color_variation), _rgb(grout_color), np.uint64(noise.mixed_seed(seed)),
                  np.array([noise.mixed_seed(k) for k in range(1, 4)], np.uint64),
                  noise.octave_seeds(noise.sub_seed(seed, 10), 3),
                  noise.octave_seeds(noise.sub_seed(seed, 11), 3),
                  noise.octave_seeds(noise.sub_seed(seed, 12), 2), out)
    return out


@njit(cache=True, inline="always")
def _smoothstep(e0, e1, x):
    """Hermite step of x from e0 to e1: 0 below, 1 above, C1 between."""
    t = min(max((x - e0) / (e1 - e0), 0.0), 1.0)
    return t * t * (3.0 - 2.0 * t)


@njit(parallel=True, cache=True, error_model="numpy")
def _tiles_kernel(uv, ts, half, color, cv, grout, cell_seed, channels, speck_seeds,
                  cloud_seeds, grit_seeds, out):
    for i in prange(uv.shape[0]):
        qx, qy = uv[i, 0] / ts, uv[i, 1] / ts
        bx, by = math.floor(qx), math.floor(qy)
        fx, fy = qx - bx, qy - by  # position inside the tile, [0, 1)
        edge = min(min(fx, 1.0 - fx), min(fy, 1.0 - fy)) * ts  # uv distance to the border
        # per tile: brightness and a smaller hue shift (hand-made glaze never matches exactly)
        h = noise.cell_hash2(np.int64(bx), np.int64(by), cell_seed)
        r0 = noise.unit_float(h) * 2.0 - 1.0
        # glaze: speckle at ~1/40 tile plus a softer cloud at ~1/4 tile, in tile units so
        # the look holds at any tile size
        speck = noise.fbm2_at(qx * 40.0, qy * 40.0, speck_seeds, 2.0, 0.5)
        cloud = noise.fbm2_at(qx * 4.0, qy * 4.0, cloud_seeds, 2.0, 0.5)
        glaze = 1.0 + 0.45 * speck + 0.25 * cloud
        # rounded tile edge reads darker: a narrow bevel just inside the grout
        bevel = 0.75 + 0.25 * _smoothstep(half, half + 0.06 * ts, edge)
        g = max(half, 1e-9)
        grit = 1.0 + 0.4 * noise.fbm2_at(uv[i, 0] / g, uv[i, 1] / g, grit_seeds, 2.0, 0.5)
        t = _smoothstep(half * 0.85, half * 1.15, edge)  # anti-aliased-ish border
        for c in range(3):
            rc = noise.unit_float(noise.splitmix64(h ^ channels[c])) * 2.0 - 1.0
            tile = color[c] * ((1.0 + cv * r0) * (1.0 + 0.35 * cv * rc)) * glaze * bevel
            out[i, c] = max(grout[c] * grit * (1.0 - t) + tile * t, 0.0)


def wood(uv, P, ring_scale=0.006, color_a=(0.52, 0.33, 0.17), color_b=(0.26, 0.14, 0.06),
         axis=(1.0, 0.0, 0.0), seed=0):
    """Growth rings around a trunk along `axis` (through the origin), warped, with grain
    (`_wood_kernel`).

    ring_scale is the ring spacing in metres; color_a is early (light) wood, color_b the
    dark late wood at each ring's edge.
    """
    P = np.ascontiguousarray(P, dtype=np.float64)
    a = np.asarray(axis, dtype=np.float64)
    a = a / max(np.linalg.norm(a), 1e-300)
    out = np.empty((len(P), 3))
    _wood_kernel(P, a, float(ring_scale), _rgb(color_a), _rgb(color_b),
                 noise.octave_seeds(seed, 3), noise.octave_seeds(noise.sub_seed(seed, 1), 3),
                 out)
    return out


@njit(cache=True, inline="always")
def _stretched_fbm3(x, y, z, a, factor, seeds):
    """fbm3 of the point scaled by 1/factor along unit a (`noise.stretch`): streaks."""
    k = (1.0 / factor - 1.0) * (x * a[0] + y * a[1] + z * a[2])
    return noise.fbm3_at(x + k * a[0], y + k * a[1], z + k * a[2], seeds, 2.0, 0.5)


@njit(parallel=True, cache=True, error_model="numpy")
def _wood_kernel(P, a, rs, color_a, color_b, warp_seeds, grain_seeds, out):
    for i in prange(P.shape[0]):
        x, y, z = P[i, 0], P[i, 1], P[i, 2]
        along = x * a[0] + y * a[1] + z * a[2]
        rx, ry, rz = x - along * a[0], y - along * a[1], z - along * a[2]
        r = math.sqrt(rx * rx + ry * ry + rz * rz)
        # trunks are not round: a slow warp shifts rings by up to ~1.5 ring spacings
        w = rs * 12.0
        warp = _stretched_fbm3(x / w, y / w, z / w, a, 4.0, warp_seeds)
        ring = (r / rs + 1.5 * warp) % 1.0
        late = _smoothstep(0.55, 0.95, ring) * (1.0 - _smoothstep(0.95, 1.0, ring))
        # grain: pores and fibres, fine across the axis and streaked 20x along it
        g = rs * 0.08
        grain = 1.0 + 0.5 * _stretched_fbm3(x / g, y / g, z / g, a, 20.0, grain_seeds)
        for c in range(3):
            out[i, c] = max((color_a[c] * (1.0 - late) + color_b[c] * late) * grain, 0.0)


def spots(uv, P, scale=0.012, color=(0.50, 0.36, 0.20), spot_color=(0.16, 0.10, 0.05),
          density=0.3, seed=0):
    """Potato skin: fBm mottling, fine lenticel speckle, and dark eyes (`_spots_kernel`).

    scale: eye spacing in metres (Worley cell size); density: fraction of cells with an eye.
    """
    P = np.ascontiguousarray(P, dtype=np.float64)
    out = np.empty((len(P), 3))
    _spots_kernel(P, float(scale), _rgb(color), _rgb(spot_color), float(density),
                  noise.octave_seeds(seed, 4), noise.octave_seeds(noise.sub_seed(seed, 1), 2),
                  np.uint64(noise.mixed_seed(noise.sub_seed(seed, 2))),
                  np.uint64(noise.mixed_seed(noise.sub_seed(seed, 3))), out)
    return out


@njit(parallel=True, cache=True, error_model="numpy")
def _spots_kernel(P, scale, color, spot, density, mottle_seeds, fine_seeds, eye_seed,
                  dot_seed, out):
    for i in prange(P.shape[0]):
        x, y, z = P[i, 0] / scale, P[i, 1] / scale, P[i, 2] / scale
        mottle = noise.fbm3_at(x * 0.4, y * 0.4, z * 0.4, mottle_seeds, 2.0, 0.5)
        fine = noise.fbm3_at(x * 8.0, y * 8.0, z * 8.0, fine_seeds, 2.0, 0.5)
        f1, _, rnd = noise.worley3_at(x, y, z, eye_seed, 1.0)
        eye = (rnd < density) * (1.0 - _smoothstep(0.08, 0.22, f1))
        # lenticels: small dark dots where fine noise peaks (its tail above ~2 sigma);
        # cheaper than a second Worley layer, at one evaluation per reflection-ray hit
        n = noise.noise3_at(x * 5.0, y * 5.0, z * 5.0, dot_seed, noise.GRADIENTS_3D,
                            noise.PRIMES, False)[0]
        dot = _smoothstep(0.4, 0.55, n * noise.SCALE3)
        base = 1.0 + 1.0 * mottle + 0.8 * fine - 0.35 * dot
        for c in range(3):
            out[i, c] = max(color[c] * base * (1.0 - eye) + spot[c] * eye, 0.0)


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
