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
light spreads; `spread_ratio` applies it to the exact lobe at mu (and `spread_lobe` stands in
where that lobe is 0). The measured effect is in the README ("Hit lighting").

No shadow or AO ray is traced at the hit: visibility is what E_l holds. Textures stay baked
into D (prefiltered by the cache's own filter radius).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from bake.render.kajiya_kay import HairPoints
from bake.render.kernels import (
    area_light_normal,
    blinn_phong,
    blinn_phong_norm,
    half_cos,
    kajiya_kay_specular,
    lattice_point,
)
from bake.scene.noise import splitmix64, unit_float
from bake.scene.types import HIT_LIGHTING

RUNGS = HIT_LIGHTING  # cached hit-lighting rungs, cheapest first (defined with the scene)
_LOG_TINY = math.log(5e-324)  # the smallest double's log: below it, pow gives 0
AREA_SAMPLES = 4  # points per area light a read's specular is averaged over (`at_hit`)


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


@njit(cache=True, inline="always")
def _kappa(rho):
    """vMF concentration of mean resultant length rho (Banerjee et al. 2005)."""
    rho = min(max(rho, 1e-6), 1.0 - 1e-7)
    return rho * (3.0 - rho * rho) / (1.0 - rho * rho)


@njit(cache=True, inline="always")
def cone_kappa(tan_alpha):
    """vMF concentration of directions uniform in a cone of half-angle alpha (mean resultant
    length (1 + cos alpha) / 2); inf for a single direction."""
    if not tan_alpha > 0:
        return np.inf
    return _kappa(0.5 * (1.0 + 1.0 / math.sqrt(1.0 + tan_alpha * tan_alpha)))


@njit(cache=True, inline="always")
def combined_kappa(rho, kappa_v):
    """The light's spread (mean resultant length rho) widened by the ray's own (kappa_v):
    the concentration of the convolution of two vMFs, kl kv / (kl + kv)."""
    kl = _kappa(rho)
    return kl if kappa_v == np.inf else kl * kappa_v / (kl + kappa_v)


@njit(cache=True, inline="always")
def spread_ratio(kl, kappa_s, rmu):
    """<f>_vMF / f_vMF(mu): the spread light's lobe value over the lobe at the mean direction,
    for a lobe of concentration kappa_s and light directions of concentration kl
    (rmu = r.mu). Above 1 off the lobe's peak (a spread light reaches further), below on it."""
    K = math.sqrt(kl * kl + kappa_s * kappa_s + 2.0 * kl * kappa_s * rmu)
    return kl / K * math.exp(min(K - kl - kappa_s * rmu, 700.0))


@njit(cache=True, inline="always")
def spread_lobe_at(kl, kappa_s, rmu, log_f):
    """The exact lobe at mu (its log, log_f) times `spread_ratio`, in one exp: the at-hit
    read's hottest line (a pow and an exp per light point otherwise)."""
    K = math.sqrt(kl * kl + kappa_s * kappa_s + 2.0 * kl * kappa_s * rmu)
    return kl / K * math.exp(log_f + min(K - kl - kappa_s * rmu, 700.0))


@njit(cache=True, inline="always")
def spread_lobe(kl, kappa_s, rmu):
    """<f>_vMF itself, for where the exact lobe at mu is 0 (mu behind the surface's h)."""
    K = math.sqrt(kl * kl + kappa_s * kappa_s + 2.0 * kl * kappa_s * rmu)
    return kl / K * math.exp(K - kl - kappa_s)


@njit(cache=True, inline="always")
def _strand_lobe(T, i, wo, lx, ly, lz, spec, n):
    """Kajiya-Kay's specular on strand i (tangent T[i]) towards unit l, seen from wo[i]."""
    tv = T[i, 0] * wo[i, 0] + T[i, 1] * wo[i, 1] + T[i, 2] * wo[i, 2]
    tl = T[i, 0] * lx + T[i, 1] * ly + T[i, 2] * lz
    return kajiya_kay_specular(spec, n, math.sqrt(max(0.0, 1 - tl * tl)),
                               math.sqrt(max(0.0, 1 - tv * tv)), tl, tv)


@njit(cache=True, inline="always")
def _surface_lobe(nx, ny, nz, wo, i, lx, ly, lz, spec, n, spread, kl):
    """Blinn-Phong's specular at point i (unit normal n*) towards unit l, seen from wo[i];
    with `spread`, widened by light directions of concentration kl around l
    (`spread_ratio`, or `spread_lobe` where the exact lobe is 0)."""
    if not spread:
        return blinn_phong(spec, n, nx, ny, nz, wo[i, 0], wo[i, 1], wo[i, 2], lx, ly, lz)
    nh = half_cos(nx, ny, nz, wo[i, 0], wo[i, 1], wo[i, 2], lx, ly, lz)
    # mirror direction of wo about N, and the light's spread around l
    dn = nx * wo[i, 0] + ny * wo[i, 1] + nz * wo[i, 2]
    rmu = (2 * dn * nx - wo[i, 0]) * lx + (2 * dn * ny - wo[i, 1]) * ly \
        + (2 * dn * nz - wo[i, 2]) * lz
    log_f = n * math.log(nh) if nh > 0 else -np.inf
    # where (N.h)^n is 0 (or below the smallest double, as its pow would give) the spread
    # lobe stands in
    if log_f > _LOG_TINY:
        return blinn_phong_norm(spec, n) * spread_lobe_at(kl, 0.25 * n, rmu, log_f)
    return blinn_phong_norm(spec, n) * spread_lobe(kl, 0.25 * n, rmu)


@njit(cache=True, inline="always")
def _area_lobe(i, j, hair, spec, n, nx, ny, nz, T, wo, P, pos, eu, ev, nl, count, seed,
               spread, kv):
    """The specular lobe of hit i averaged over `count` points of area light j (corner
    pos[j], edges eu[j], ev[j], unit emitting normal nl[j]), each weighted by its unshadowed
    irradiance (cosines and 1/d^2; no receiver cosine on a strand, as the bake's moments
    have none there); see `specular_from_moments`."""
    nlx, nly, nlz = nl[j, 0], nl[j, 1], nl[j, 2]
    h = splitmix64(np.uint64(i) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(seed)
                   + np.uint64(j))
    sx, sy = unit_float(h), unit_float(splitmix64(h))
    widen = spread and kv < np.inf  # the ray's own footprint and the filtered relief
    num = den = 0.0
    for k in range(count):
        x0, x1 = lattice_point(k, count, sx, sy)
        lx = pos[j, 0] + x0 * eu[j, 0] + x1 * ev[j, 0] - P[i, 0]
        ly = pos[j, 1] + x0 * eu[j, 1] + x1 * ev[j, 1] - P[i, 1]
        lz = pos[j, 2] + x0 * eu[j, 2] + x1 * ev[j, 2] - P[i, 2]
        # one division for the unit direction and the 1/d^2 falloff both
        inv = 1.0 / math.sqrt(max(lx * lx + ly * ly + lz * lz, 1e-300))
        lx, ly, lz = lx * inv, ly * inv, lz * inv
        w = max(-(lx * nlx + ly * nly + lz * nlz), 0.0) * (inv * inv)
        if not hair:
            w *= max(nx * lx + ny * ly + nz * lz, 0.0)
        if not w > 0:
            continue  # the light's back, or under the surface: no lobe to evaluate
        if hair:
            f = _strand_lobe(T, i, wo, lx, ly, lz, spec, n)
        else:
            f = _surface_lobe(nx, ny, nz, wo, i, lx, ly, lz, spec, n, widen, kv)
        num += w * f
        den += w
    return num / den if den > 0 else 0.0


@njit(parallel=True, cache=True, error_model="numpy")
def specular_from_moments(out, rows, hair, spec, shin, N, Ng, T, wo, V, light_rgb, spread,
                          tan_view, slope_var, P, area, area_pos, area_u, area_v, area_n,
                          area_samples, seed):
    """out[i] += sum_l f_spec(wo, mu_l) * spread * E_l * c_l for the points `rows`, with
    the shading normal N[i] on the side the ray sees (the geometric normal Ng[i]'s side
    facing wo[i], as the traced shading faces it), with
    light l's moments read from the cache values V (k, C), as `LightMoments.channels` lays
    them out after D: E_l = V[i, 3 + 4 l], M_l = V[i, 4 + 4 l : 7 + 4 l] (the read's float32,
    not copied), with
    Blinn-Phong on surfaces and Kajiya-Kay on strands (hair[i]: tangent T[i]). tan_view[i]:
    tan of the half-angle of the cone of view directions the point's ray stands for (0: one
    direction); it widens the lobe as the light's own spread does. slope_var[i]: the per-axis
    variance of the normal's slopes filtered out at the point (`bake.scene.detail`); a tilt
    of the normal by d turns the mirror direction by 2 d, a vMF of variance 4 slope_var per
    axis (concentration 1 / variance), convolved with the view's.

    Area lights (area[l]; corner area_pos[l], edges area_u[l], area_v[l], unit normal
    area_n[l] along area_u x area_v) with
    area_samples > 0: the lobe is averaged over `area_samples` points of the light's
    rectangle seen from the hit P[i] (a rank-1 lattice rotated per hit and `seed`), weighted
    by each point's unshadowed irradiance, times the cache's shadowed E_l (a ratio estimator:
    exact where the light is all visible or all hidden). The vMF of the moments' spread is a
    Gaussian bump where the light is a rectangle: it put a highlight's energy at its centre
    and too little towards its edges (the kitchen's tiles, n = 80, seen in the counter: 23%
    under the traced specular)."""
    for q in prange(rows.shape[0]):
        i = rows[q]
        facing = Ng[i, 0] * wo[i, 0] + Ng[i, 1] * wo[i, 1] + Ng[i, 2] * wo[i, 2] < 0
        side = -1.0 if facing else 1.0
        nx, ny, nz = N[i, 0] * side, N[i, 1] * side, N[i, 2] * side
        kv = cone_kappa(tan_view[i]) if spread else np.inf
        if spread and slope_var[i] > 0:
            kv = 1.0 / (1.0 / kv + 4.0 * slope_var[i])
        for j in range(light_rgb.shape[0]):
            e = np.float64(V[i, 3 + 4 * j])
            if not e > 0:
                continue
            if area[j] and area_samples > 0:
                f = _area_lobe(i, j, hair[i], spec[i], shin[i], nx, ny, nz, T, wo, P, area_pos,
                               area_u, area_v, area_n, area_samples, seed, spread, kv)
                for c in range(3):
                    out[i, c] += f * e * light_rgb[j, c]
                continue
            mx = np.float64(V[i, 4 + 4 * j])
            my = np.float64(V[i, 5 + 4 * j])
            mz = np.float64(V[i, 6 + 4 * j])
            ml = math.sqrt(mx * mx + my * my + mz * mz)
            if not ml > 0:
                continue
            lx, ly, lz = mx / ml, my / ml, mz / ml
            if hair[i]:
                f = _strand_lobe(T, i, wo, lx, ly, lz, spec[i], shin[i])
            else:
                f = _surface_lobe(nx, ny, nz, wo, i, lx, ly, lz, spec[i], shin[i], spread,
                                  combined_kappa(ml / e, kv) if spread else kv)
            for c in range(3):
                out[i, c] += f * e * light_rgb[j, c]


def cache_rung(bm) -> str:
    """The rung a brickmap was baked for (its metadata; maps from before rungs: radiance)."""
    return (bm.meta or {}).get("hit_lighting", "radiance")


def light_colors(scene) -> np.ndarray:
    """(L, 3) each light's colour times intensity: what E_l multiplies."""
    if not scene.lights:
        return np.zeros((0, 3))
    return np.array([np.asarray(li.intensity * li.color, np.float64) for li in scene.lights])


def at_hit(scene, surf, wo, values, *, tan_view=None, slope_var=None, spread=True,
           area_samples=None, seed=0) -> np.ndarray:
    """Radiance (k,3) leaving hit points `surf` (a `Surface` with its dents and scratches
    applied) towards `wo` (k,3), from a cache read `values` (k, C) of a ``material`` map:
    D plus the hit material's specular for the ray's own direction (see the module).
    `tan_view` (k,): the angular footprint of each ray (the cone its sample stands for, the
    same share of the lobe the cache's filter radius is made from); None: exact directions.
    `slope_var` (k,): the relief filtered out of `surf`'s normals (`shade.filtered_detail`).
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
                          np.ascontiguousarray(values), light_colors(scene), bool(spread),
                          _per_point(tan_view, k), _per_point(slope_var, k),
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


def _per_point(x, k):
    """A kernel's per-point array: x broadcast to (k,) float64, zeros for None."""
    return np.zeros(k) if x is None else np.ascontiguousarray(np.broadcast_to(x, (k,)),
                                                               np.float64)
