"""Hit lighting: what a cached read returns at a reflection hit, as a ladder of rungs.

The seed's rung, ``radiance``: the cache holds each micropolygon's final radiance, its
view-dependent term (the specular lobe) shaded for one direction (the radiance camera). A
reflection ray arriving from elsewhere sees the highlight in the wrong place: on glossy
reflected objects this is most of the cache's error floor.

``material`` (after Lumen's hit-lighting mode 1, "evaluate the material at the hit, interpolate
the lighting from the cache"): the cache holds what the specular term needs instead of the
term itself, and the read evaluates the hit's material for the ray's own direction. The model
(`bake.render.shade`) is
    L(wo) = D + sum_lights f_spec(N, wo, l) * E_l * c_l
with D everything view-independent (emission, diffuse from every light, diffuse from the
environment), E_l the shadowed irradiance from light l (c_l its colour times intensity) and
f_spec Blinn-Phong's ``spec (n+8)/(8 pi) (N.h)^n`` (Kajiya-Kay's specular on strands). Per
voxel the cache stores D (3 channels) and per light two moments of its shadowed samples
(`LightMoments`): E_l = <g> and the vector M_l = <g l> (g: a sample's irradiance weight,
cosine included; l: its unit direction). Both are plain averages, so they splat, MIP-map and
interpolate like radiance, and the read divides by the weight as it always does.

At the hit the specular is evaluated towards the mean light direction mu = M_l / |M_l| with
the hit's own shading normal (dents and scratches), material and the ray's direction, so a
highlight moves with the view. One direction is exact for a point, spot or directional light
seen by one point; an area light, or a filter footprint over points that see the light from
different sides, spreads the directions, and the moments say by how much: the mean resultant
length rho = |M_l| / E_l (1 for one direction, smaller as they spread). Treating the light's
directions as a von Mises-Fisher distribution of concentration kappa_L (from rho, after
Banerjee et al. 2005) and the Blinn-Phong lobe over l as one of concentration kappa_s = n / 4
(N.h = cos(theta/2) for l at theta from the mirror direction r: (N.h)^n ~ exp(-n theta^2/8)),
their convolution is analytic (the product of two vMFs is a vMF):
    <f(l)>_vMF / f(mu) = kappa_L / K * exp(K - kappa_L - kappa_s (r.mu)),
    K = |kappa_L mu + kappa_s r|,
which is 1 for a single direction (kappa_L -> inf) and widens and lowers the highlight as the
light spreads; `bake.render.specular_kernels.spread_ratio` is it, and the kernel there applies
it to the exact lobe at mu (the spread lobe itself stands in where that lobe is 0). The
measured effect is in the README ("Hit lighting").

A reflection ray stands for a cone, whose hits cover a footprint; on a curved surface the
normal turns across it, more around a cylinder's axis than along it. The lobe is averaged
over points of the footprint, each with the normal the surface turns to there
(`bake.render.curvature`), so a bottle's highlight is the footprint's average rather than a
point one sample finds and the next misses.

No shadow or AO ray is traced at the hit: visibility is what E_l holds. Textures stay baked
into D (prefiltered by the cache's own filter radius).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from bake.kernel_cache import kernel_array
from bake.render.curvature import SHAPE_FIELDS, Footprints
from bake.render.kajiya_kay import HairPoints
from bake.render.kernels import area_light_normal
from bake.render.specular_kernels import specular_from_moments
from bake.scene.types import HIT_LIGHTING

RUNGS = HIT_LIGHTING  # cached hit-lighting rungs, cheapest first (defined with the scene)
# Points per area light a read's specular is averaged over (`at_hit`). 8 since the lanes
# (`specular_kernels`) made a point 27-30 ns instead of 48: they cost what 4 did, and the
# issue's kitchen report (640x360, cache@16 against traced@1024) went RMSE 0.007887 ->
# 0.007549, FLIP 0.01509 -> 0.01486, speedup at equal RMSE 7.08x -> 7.5x bake reused.
AREA_SAMPLES = 8


def channels(rung: str, n_lights: int) -> int:
    """Cache channels a rung stores: rgb, or D plus (E, M) per light."""
    return 3 if rung == "radiance" else 3 + 4 * n_lights


@dataclass
class LightMoments:
    """Per-point, per-light moments of shadowed light samples (filled by `shade`)."""

    E: np.ndarray  # (k, L) <g>
    M: np.ndarray  # (k, L, 3) <g l>

    @classmethod
    def zeros(cls, k, n_lights):
        return cls(np.zeros((k, n_lights)), np.zeros((k, n_lights, 3)))

    def channels(self) -> np.ndarray:
        """(k, 4 L) cache channels: per light E then M."""
        return np.concatenate([self.E[:, :, None], self.M], axis=2).reshape(len(self.E), -1)


@njit(parallel=True, cache=True, error_model="numpy")
def accumulate_moments(E, M, j, l, g, blocked, count):
    """E[i, j] += mean over the point's samples of g, M[i, j] += of g l (unblocked only)."""
    for i in prange(E.shape[0]):
        for s in range(count):
            r = i * count + s
            if blocked[r] or g[r] <= 0:
                continue
            w = g[r] / count
            E[i, j] += w
            for c in range(3):
                M[i, j, c] += w * l[r, c]


def cache_rung(bm) -> str:
    """The rung a brickmap was baked for (its metadata; maps from before rungs: radiance)."""
    return (bm.meta or {}).get("hit_lighting", "radiance")


def light_colors(scene) -> np.ndarray:
    """(L, 3) each light's colour times intensity: what E_l multiplies."""
    if not scene.lights:
        return np.zeros((0, 3))
    return np.array([np.asarray(li.intensity * li.color, np.float64) for li in scene.lights])


def at_hit(scene, surf, wo, values, *, tan_view=None, slope_var=None,
           footprints: Footprints | None = None, spread=True, area_samples=None,
           seed=0) -> np.ndarray:
    """Radiance (k,3) leaving hit points `surf` (a `Surface` with its dents and scratches
    applied) towards `wo` (k,3), from a cache read `values` (k, C) of a ``material`` map:
    D plus the hit material's specular for the ray's own direction (see the module).
    `tan_view` (k,): the angular footprint of each ray (the cone its sample stands for, the
    same share of the lobe the cache's filter radius is made from); None: exact directions.
    `slope_var` (k,): the relief filtered out of `surf`'s normals (`shade.filtered_detail`).
    `footprints`: the hits' triangles and footprints, over which a curved surface's normal
    turns (`bake.render.curvature`); None: flat.
    `area_samples`: points per area light the lobe is averaged over (0: the moments' vMF
    spread instead; None: AREA_SAMPLES, read at the call, so a benchmark can set it);
    `seed` rotates their pattern (`specular_from_moments`)."""
    if area_samples is None:
        area_samples = AREA_SAMPLES
    k = len(surf)
    out = values[:, :3].astype(np.float64)
    n_lights = len(scene.lights)
    if k == 0 or n_lights == 0:
        return out
    spec_obj = np.array([o.material.specular for o in scene.objects], np.float64)
    shin_obj = np.array([o.material.shininess for o in scene.objects], np.float64)
    spec, shin = spec_obj[surf.obj], shin_obj[surf.obj]
    rows = np.flatnonzero(spec > 0)
    if not len(rows):
        return out
    wo = np.ascontiguousarray(wo, np.float64)
    N, Ng = (np.ascontiguousarray(x, np.float64) for x in (surf.N, surf.Ng))
    hair = np.zeros(k, np.bool_)
    T = np.zeros((k, 3))
    fur = HairPoints.of(scene, surf)
    if fur is not None:
        hair[fur.rows] = True
        T = np.ascontiguousarray(fur.T, np.float64)
    area, pos, eu, ev, nl = _area_lights(scene)
    specular_from_moments(out, rows.astype(np.int64), hair, spec, shin, N, Ng, T, wo,
                          kernel_array(values, dtype=np.float32), light_colors(scene),
                          bool(spread),
                          _per_point(tan_view, k), _per_point(slope_var, k), *_shape(footprints),
                          np.ascontiguousarray(surf.P, np.float64), area, pos, eu, ev, nl,
                          int(area_samples), int(seed) & 0xFFFFFFFF)
    return out


def pattern_seed(seed, batch) -> int:
    """The seed of one batch's at-hit light patterns (`at_hit`): the render's seed and the
    batch's number, as the batch's random numbers are."""
    return (int(seed) * 0x9E3779B1 + int(batch)) & 0xFFFFFFFF


def _area_lights(scene):
    """Per light: whether it is an area light, its corner, edges and unit emitting normal
    (u x v, as `kernels.light_samples` takes it; zeros for other lights), made once per read
    rather than per hit."""
    n = len(scene.lights)
    area = np.array([li.type == "area" for li in scene.lights], np.bool_)
    pos, eu, ev, nl = (np.zeros((n, 3)) for _ in range(4))
    for j, li in enumerate(scene.lights):
        if area[j]:
            pos[j], eu[j], ev[j] = li.position, li.u, li.v
            nl[j] = area_light_normal(eu[j], ev[j])[:3]
    return area, pos, eu, ev, nl


def _shape(footprints):
    """`specular_from_moments`' shape, prim, radius: empty for flat surfaces."""
    if footprints is None:
        return np.zeros((0, SHAPE_FIELDS)), np.zeros(0, np.int64), np.zeros(0)
    return (np.ascontiguousarray(footprints.shape, np.float64),
            np.ascontiguousarray(footprints.prim, np.int64),
            np.ascontiguousarray(footprints.radius, np.float64))


def _per_point(x, k):
    """A kernel's per-point array: x broadcast to (k,) float64 (`kernel_array`), zeros for
    None."""
    return np.zeros(k) if x is None else kernel_array(x, (k,))
