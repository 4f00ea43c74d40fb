"""Voxel cone tracing through the brickmap (Crassin, Neyret, Sainz, Green, Eisemann 2011:
"Interactive Indirect Illumination Using Voxel Cone Tracing"): reflections marched through
the cache's MIP levels instead of rays traced against triangles.

A cone of half-angle theta from O along D is marched as a sequence of filtered reads: at
distance t its cross-section has radius r = t tan(theta), and the brickmap read with filter
radius r (`bake.cache.brickmap.lookup`, whose level has voxels of size r) is the cone's
contents averaged over that cross-section. Each read's coverage is the fraction of the
cross-section something was baked in, so it is composited front to back as an opacity:
    rgb += (1 - alpha) * cov * value,   alpha += (1 - alpha) * cov.
Front to back is what lets a near surface hide a far one (a read alone, as the cached
method's at the hit, would need the ray's hit to know which surface answers).

Why a cone and not s rays: one march stands for the whole lobe (or a sub-cone of it), with no
triangle intersection at all; the cost grows with the log of the distance over the finest
voxel (the step grows with the cone) and not with the scene's triangles. What it gives up:
a read is an average over a voxelized sphere, so the surface a cone meets is blended with
what lies right behind it (the seed's close-together-surfaces error, in every step), and
coverage of a thin surface read at a coarse level is below 1, so a distant wall partially
lets the environment through (the "leaking" every voxel cone tracer has).

Choices, and why:
- Width. The cone's diameter at t is ``max(2 t tan(theta), v)``, v the finest voxel: below a
  voxel the map holds no finer detail, so the cone is read as at least one voxel wide.
- Step. ``step * diameter`` (`step`, default 0.5): with the read's voxel equal to the radius,
  half a diameter is one voxel of the level read, so a surface (splatted onto the two voxel
  layers around it, a slab two voxels thick at every level) cannot be stepped over.
- Start. The march starts at ``t0 = start * v`` (`start`, default 2 finest voxels). A surface
  spreads into the voxel centres within one voxel of it (tent splat), and a read interpolates
  centres within one voxel of P, so the reflector's own voxels answer reads up to two voxels
  away; starting there keeps the reflector from occluding its own reflection. For a cone
  leaving at angle phi to the surface the own voxels reach as the cone widens while
  ``2 r > t sin(phi)``: cones wider than about 25 degrees, or near grazing, still see some of
  their own surface (self-occlusion, the known cost of a start offset alone; the reflector's
  voxels are not told apart from others).
- Own plane. The start offset alone left the reflector's own voxels in most grazing cones
  (potato, 320x180: RMSE 0.029). With the reflector's geometric normal `Ng`, a read's
  coverage is faded by ``clip(t (D.Ng) / (2 max(r, v)) - 1, 0, 1)``: zero while the read's
  sphere (reach about twice its voxel) still touches the reflector's tangent plane, full past
  twice that (RMSE 0.021; fades of 1 and 3 reaches measured 0.028 and 0.023). It hides real
  contact too (an object standing on the reflector, seen at grazing angles).
  Reading the normal bins with N = -D instead (voxels facing the cone, as Crassin's
  anisotropic voxels) was worse (0.041; kitchen 0.166 against 0.149), and so with the fade
  as well (0.031; kitchen 0.154): a thin slab's underside answers at coarse levels.
- End. A cone stops when alpha > `opacity` (0.99): the remainder is what it met (rgb /= alpha,
  so a closed room reads its walls, not the sky); when it leaves the root cube or passes
  `max_distance` (default: the cube's diagonal), the remaining 1 - alpha sees the environment
  along D (`bake.render.shade.environment_radiance`).
- Values. A `radiance` map: its rgb. A `material` map (the default rung): its first three
  channels, the view-independent radiance D. The rung's specular (`bake.render.hit_lighting
  .at_hit`) needs the hit's material (object, shading normal), which a cone does not have: a
  read mixes every object in its cross-section, and the moments carry light, not material.
  Evaluating it with one reflector-side guess would put highlights on the wrong objects, so
  the specular of reflected objects is left out (the error that costs is measured in the
  README). The GLSL mode reads the same three channels (the atlas holds them).
- No normals. Reads are of the plain map (`N=None`): a cone's cross-section has no one normal,
  and the bins exist for reads at a hit.

`render_vct` renders the camera view as `preview.reflect.render` does (the same camera pass,
reflector test and lobes) with the reflection term cone traced (see its docstring for lobes
and sub-cones).
"""

from __future__ import annotations

import math
import time

import numpy as np

from bake.cache.brickmap import lookup
from bake.render.hit_lighting import cache_rung
from bake.render.lobes import face_forward, reflection_lobe
from bake.render.sampling import reflect
from bake.render.shade import environment_radiance
from preview.reflect import Render, compose

STEP = 0.5  # step length in cone diameters
START = 2.0  # start offset in finest voxels
PLANE_REACH = 2.0
OPACITY = 0.99  # a cone stops when its opacity exceeds this
GGX_MAX_THETA = math.radians(45.0)  # the widest cone a GGX lobe is given
CONES_PER_BATCH = 1 << 18  # cones marched together (memory: a few arrays of this length)
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def cone_trace(bm, scene, O, D, tan_half, *, step=STEP, start=START, opacity=OPACITY,
               max_distance=None, Ng=None, stats=None):
    """Radiance (n,3) float64 arriving at O (n,3) along unit D (n,3) through cones of
    half-angle atan(tan_half) (scalar or (n,)), marched through `bm` (module docstring).
    Every step reads all still-active cones in one `lookup`. `stats` (a dict, optional) gets
    `steps` (marching iterations) and `reads` (points read)."""
    O = np.ascontiguousarray(O, np.float64).reshape(-1, 3)
    D = np.ascontiguousarray(D, np.float64).reshape(-1, 3)
    n = len(O)
    tan_half = np.broadcast_to(np.nan_to_num(np.asarray(tan_half, np.float64), nan=0.0),
                               (n,)).clip(0.0, None)
    v = bm.voxel_size(bm.depth)
    t_max = math.sqrt(3.0) * bm.size if max_distance is None else float(max_distance)
    lo, hi = bm.origin, bm.origin + bm.size
    rgb, alpha = np.zeros((n, 3)), np.zeros(n)
    t = np.full(n, start * v)
    active = np.flatnonzero(np.all(np.isfinite(O) & np.isfinite(D), axis=1))
    if cache_rung(bm) not in ("radiance", "material"):
        raise ValueError(f"unknown hit-lighting rung {cache_rung(bm)!r}")
    if Ng is not None:
        # The own-plane fade (module docstring) never opens for a cone with D.Ng <= PLANE_REACH
        # tan_half: such a cone sees the environment alone, with no read (`fade_opens`).
        DNg = _dot(D, Ng)
        active = active[fade_opens(DNg[active], tan_half[active])]
    steps = reads = 0
    while len(active):
        P = O[active] + t[active, None] * D[active]
        inside = np.all((P >= lo) & (P <= hi), axis=1) & (t[active] <= t_max)
        active, P = active[inside], P[inside]
        if not len(active):
            break
        r = t[active] * tan_half[active]
        if Ng is not None:  # the reflector's own plane: faded out within a read's reach
            fade = np.clip(t[active] * DNg[active] / (PLANE_REACH * np.maximum(r, v)) - 1.0,
                           0.0, 1.0)
            # (a read the fade zeroes is skipped: it adds nothing. The fade never falls
            # again as t grows, so these are the march's first steps.)
            read = np.flatnonzero(fade > 0.0)
        else:
            fade, read = None, slice(None)
        values, cov = lookup(bm, P[read], np.maximum(r[read], 0.5 * v))
        value = values[:, :3].astype(np.float64)  # rgb, or a material map's D
        cov = np.clip(cov.astype(np.float64), 0.0, 1.0)
        if fade is not None:
            cov *= fade[read]
        hit = active[read]
        w = (1.0 - alpha[hit]) * cov
        rgb[hit] += w[:, None] * value
        alpha[hit] += w
        steps, reads = steps + 1, reads + len(hit)
        t[active] += step * np.maximum(2.0 * r, v)
        active = active[alpha[active] <= opacity]
    # opaque cones: what they met fills their last percent; the others see the environment
    full = alpha > opacity
    rgb[full] /= alpha[full, None]
    rest = ~full
    ok = rest & np.all(np.isfinite(D), axis=1)
    rgb[ok] += (1.0 - alpha[ok, None]) * environment_radiance(scene.environment, D[ok])
    if stats is not None:
        stats["steps"] = stats.get("steps", 0) + steps
        stats["reads"] = stats.get("reads", 0) + reads
    return rgb


def fade_opens(DNg, tan_half):
    """Whether the own-plane fade ever lets a cone's reads through (bool, shaped like DNg):
    ``t (D.Ng) / (PLANE_REACH max(t tan, v)) - 1`` grows with t while the cone is narrower
    than a finest voxel and then stays at ``D.Ng / (PLANE_REACH tan) - 1``, so it opens iff
    ``D.Ng > PLANE_REACH tan`` (for tan = 0, iff the cone leaves the plane)."""
    return np.asarray(DNg) > PLANE_REACH * np.asarray(tan_half)


def lobe_tan_half(is_ggx, theta, alpha):
    """tan of the half-angle of the cone standing for each lobe (n,): a cone lobe's own; a
    GGX lobe's equivalent cone. GGX half vectors have P(tan^2 theta_h < x) = x / (a^2 + x),
    so half of them lie within theta_h = atan(a) of the normal, and the reflected directions
    (twice the angle) within 2 atan(a) of the mirror direction; a uniform cone holds half of
    its directions within theta / sqrt(2) (small angles), so the cone with the same median is
    theta = 2 sqrt(2) atan(a), capped at 45 degrees (GGX's long tail is not a cone's)."""
    ggx = np.minimum(2.0 * math.sqrt(2.0) * np.arctan(np.asarray(alpha, np.float64)),
                     GGX_MAX_THETA)
    return np.tan(np.where(is_ggx, ggx, np.asarray(theta, np.float64)))


def sub_cones(R, Ng, tan_half, samples):
    """`samples` sub-cones splitting each lobe's cone (R (n,3), tan_half (n,)): directions
    (n*s, 3) and tan half-angles (n*s,), sub-cone j of point i in row i*s + j. The directions
    are a Fibonacci spiral over the cone's solid angle (area-uniform rings, golden-angle
    turns), the same for every pixel, each sub-cone taking 1/s of the solid angle
    (tan / sqrt(s), as the footprint kernel shares a lobe among s samples); s = 1 is the lobe's
    own cone. Directions under the geometric surface are mirrored through it, as the lobe
    sampler does (`bake.render.lobes`)."""
    n, s = len(R), int(samples)
    if s == 1:
        return R.copy(), tan_half.copy()
    j = np.arange(s) + 0.5
    cos_t = np.cos(np.arctan(tan_half))
    c = 1.0 - j[None, :] / s * (1.0 - cos_t[:, None])  # (n, s)
    sin = np.sqrt(np.clip(1.0 - c * c, 0.0, None))
    phi = GOLDEN_ANGLE * np.arange(s)
    # an orthonormal frame around R (Duff et al. 2017)
    sign = np.where(R[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + R[:, 2])
    b = R[:, 0] * R[:, 1] * a
    T = np.stack([1.0 + sign * R[:, 0] ** 2 * a, sign * b, -sign * R[:, 0]], axis=1)
    B = np.stack([b, sign + R[:, 1] ** 2 * a, -R[:, 1]], axis=1)
    d = (sin * np.cos(phi))[..., None] * T[:, None] + (sin * np.sin(phi))[..., None] * B[:, None]
    d = (d + c[..., None] * R[:, None]).reshape(n * s, 3)
    ng = np.repeat(Ng, s, axis=0)
    below = _dot(d, ng) < 0
    d[below] = reflect(d[below], ng[below])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d, np.repeat(tan_half / math.sqrt(s), s)


def render_vct(ctx, samples=1, *, brickmap, cone_deg=None, size=None, step=STEP, start=START,
               progress=None) -> Render:
    """The scene's camera view with reflections cone traced through `brickmap`: a
    `preview.reflect.Render` like `preview.reflect.render`'s (same camera pass from
    `ctx.camera_pass`, same reflector pixels, L = L_own + reflectivity * L_cone).

    Lobes (`bake.render.lobes.reflection_lobe`, `cone_deg` overriding cone half-angles): a
    cone lobe is one cone along its axis with its half-angle; a GGX lobe the equivalent cone
    of its roughness (`lobe_tan_half`). `samples` splits each lobe into that many sub-cones
    (`sub_cones`), averaged: 1 (the default) is the cone itself; more cones narrow each read
    (finer levels), trading speed for less blending across the lobe. No `trace_below`: sharp
    lobes are marched too (narrow cones read the finest level over many steps)."""
    if samples < 1:
        raise ValueError(f"samples must be positive, got {samples}")
    if brickmap is None:
        raise ValueError("cone tracing needs a brickmap")
    scene = ctx.scene
    w, h = size or (scene.camera.width, scene.camera.height)
    if w < 1 or h < 1:
        raise ValueError(f"image size must be positive, got {w}x{h}")
    cp, reused = ctx.camera_pass(w, h)
    start_clock = time.perf_counter()
    is_refl = scene.reflector_mask()[cp.surf.obj]
    rpix, rwo = cp.pix[is_refl], cp.wo[is_refl]
    rs = face_forward(cp.surf.subset(is_refl), rwo)
    lobe = reflection_lobe(scene, rs, rwo, cone_deg)
    tan_half = lobe_tan_half(lobe.is_ggx, lobe.theta, lobe.alpha)
    d, tan_sub = sub_cones(lobe.R, rs.Ng, tan_half, samples)
    O = np.repeat(rs.P, samples, axis=0)
    Ng = np.repeat(rs.Ng, samples, axis=0)
    stats = {}
    L = np.zeros((len(d), 3))
    per_batch = CONES_PER_BATCH
    batches = list(range(0, len(d), per_batch))
    for b, first in enumerate(batches):
        sl = slice(first, min(first + per_batch, len(d)))
        L[sl] = cone_trace(brickmap, scene, O[sl], d[sl], tan_sub[sl], step=step, start=start,
                           Ng=Ng[sl], stats=stats)
        if progress:
            progress(b + 1, len(batches))
    reflected = L.reshape(len(rpix), samples, 3).mean(axis=1)
    seconds = time.perf_counter() - start_clock
    return compose(cp, w, h, rpix, lobe.reflectivity, reflected, seconds=seconds, rays=0,
                   stats={"method": "vct", "samples": samples, "step": step, "start": start,
                          "hit_lighting": cache_rung(brickmap),
                          "reflector_pixels": int(len(rpix)), "cones": int(len(d)),
                          "steps": stats.get("steps", 0), "reads": stats.get("reads", 0),
                          "seconds_primary": cp.seconds, "camera_pass_reused": reused,
                          "seconds_reflect": seconds})
