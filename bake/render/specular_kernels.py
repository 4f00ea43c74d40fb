"""The at-hit read's specular kernel (`bake.render.hit_lighting.at_hit`): the hit material's
lobe towards each light, from the cache's light moments.

The model and its formulas are `bake.render.hit_lighting`'s (module docstring); this module
is their compiled form. `specular_from_moments` runs over blocks of `BLOCK` hits. A surface
hit's specular goes through the *lanes*: each block's hits are copied into planes, one
float32 row of `BLOCK` per field (position, faced normal, view and mirror directions,
exponent, normalisation, the widening's concentration), and every light point, area
lights' lattice points and other lights' moment directions alike, is one loop over the
block's hits. The loop has no branches (selects instead), and `bake.render.vector_math`'s
log and exp replace libm's, so LLVM runs eight hits in the lanes of one AVX2 register.
On the kitchen's reads an area point took about 48 ns in the per-hit scalar loop with
libm's calls, 24 ns in float64 lanes (four to a register) and 10 ns in float32 ones.

Float32 is enough for a highlight: its inputs (unit vectors, metres) keep 7 digits, and the
one place digits would go, the vMF widening's exponent K - kl - kappa_s r.mu (each term up
to 10^4, the difference of order 1), is written as a quotient that does not cancel
(`_lobe_lane`). The kitchen's 1.09 M reads of a render agree with the float64 lanes to
2.7e-5 relative at worst (median 1.4e-6); `tests/test_specular_lanes.py` holds the lanes
to the model in float64 within float32's rounding, growing with the exponent n (log(N.h)
is known to 6e-8, and n multiplies it). Strands (Kajiya-Kay) keep the scalar float64
path: a groom's hits are few, and their lobe is another.

On a curved hit surface each light point's lobe takes the normal of a point of the ray's
footprint (`bake.render.curvature`), so the points average the highlight over the
footprint as well as over the light.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bake.render.curvature import footprint_normals, turns
from bake.render.kernels import (
    blinn_phong_norm,
    kajiya_kay_specular,
    lattice_point,
)
from bake.render.vector_math import vexpf, vlogf
from bake.scene.noise import splitmix64, unit_float

_LOG_TINY = math.log(5e-324)  # the smallest double's log: below it, pow gives 0
# the lanes' float32 constants (a Python float would promote their arithmetic to float64)
_F = np.float32
_ZERO_F, _HALF_F, _ONE_F, _TWO_F, _QUARTER_F = _F(0.0), _F(0.5), _F(1.0), _F(2.0), _F(0.25)
_TINY_F, _MIN_NORMAL_F = _F(1e-12), _F(1.2e-38)
_LOG_TINY_F, _BIG_F = _F(_LOG_TINY), _F(700.0)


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
def _spread_terms(kl, ks, rmu):
    """K = |kl mu + ks r| and K - kl - ks r.mu for concentrations kl, ks (rmu = r.mu). The
    difference is written as the quotient it cancels to, K^2 - (kl + ks r.mu)^2 =
    ks^2 (1 - r.mu^2) over K + kl + ks r.mu: both terms reach 10^4 where the difference is of
    order 1, which float32 would lose. The constants are float32 (exact ones), so the lanes'
    float32 arguments stay float32 and float64 ones float64."""
    a = kl + ks * rmu
    off = max((_ONE_F - rmu) * (_ONE_F + rmu), _ZERO_F)  # 1 - r.mu^2
    K = np.sqrt(a * a + ks * ks * off)
    return K, (ks * ks * off / (K + a) if a > _ZERO_F else K - a)


@njit(cache=True, inline="always")
def spread_ratio(kl, kappa_s, rmu):
    """<f>_vMF / f_vMF(mu): the spread light's lobe value over the lobe at the mean direction,
    for a lobe of concentration kappa_s and light directions of concentration kl
    (rmu = r.mu). Above 1 off the lobe's peak (a spread light reaches further), below on it.
    The lanes (`_lobe_lane`) apply it through the same `_spread_terms`."""
    K, near = _spread_terms(kl, kappa_s, rmu)
    return kl / K * math.exp(min(near, 700.0))


@njit(cache=True, inline="always")
def _strand_lobe(T, i, wo, lx, ly, lz, spec, n):
    """Kajiya-Kay's specular on strand i (tangent T[i]) towards unit l, seen from wo[i]."""
    tv = T[i, 0] * wo[i, 0] + T[i, 1] * wo[i, 1] + T[i, 2] * wo[i, 2]
    tl = T[i, 0] * lx + T[i, 1] * ly + T[i, 2] * lz
    return kajiya_kay_specular(spec, n, math.sqrt(max(0.0, 1 - tl * tl)),
                               math.sqrt(max(0.0, 1 - tv * tv)), tl, tv)


@njit(cache=True, inline="always")
def _area_rotation(i, seed, j):
    """The rotation (sx, sy) of area light j's lattice at hit i (a hash of both and seed)."""
    h = splitmix64(np.uint64(i) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(seed)
                   + np.uint64(j))
    return unit_float(h), unit_float(splitmix64(h))


@njit(cache=True, inline="always")
def _strand_area_lobe(i, j, spec, n, T, wo, P, pos, eu, ev, nl, count, seed):
    """Kajiya-Kay's specular on strand i averaged over `count` points of area light j
    (corner pos[j], edges eu[j], ev[j], unit emitting normal nl[j]), each weighted by its
    unshadowed irradiance (cosines and 1/d^2, no receiver cosine: the bake's moments have
    none on a strand); a surface's is `_area_lanes`."""
    nlx, nly, nlz = nl[j, 0], nl[j, 1], nl[j, 2]
    sx, sy = _area_rotation(i, seed, j)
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
        if not w > 0:
            continue  # the light's back: no lobe to evaluate
        num += w * _strand_lobe(T, i, wo, lx, ly, lz, spec, n)
        den += w
    return num / den if den > 0 else 0.0


# The lanes' planes: per hit of a block, one row of g (FIELDS, BLOCK) per field. The lane
# loops are inlined into the kernel: compiled as functions of their own (11 s to compile
# instead of 19) they ran at half the speed (a 48k-read batch at 4 points, one thread: 18
# against 10 ms), the planes reaching them as arrays LLVM could not vectorize over.
# (position: from an area light's corner, made in float64, so that a light's direction is
# the difference of two small numbers wherever the scene lies; a float32 position 10 km from
# the origin is known to 1 mm)
_PX, _NX, _WX, _RX, _LX = 0, 3, 6, 9, 12  # position, faced normal, view, mirror, light dir
_SHIN, _NORM, _KL, _WIDEN, _SX, _SY, _NUM, _DEN, _USE = 15, 16, 17, 18, 19, 20, 21, 22, 23
# the normal's turns across the footprint (`curvature.footprint_normals`), and the rotation
# of the pattern of footprint points the lobe is averaged over (`_footprint_normal`)
_C1, _C2, _SA, _SB = 24, 27, 30, 31
FIELDS = 32
BLOCK = 128  # hits a block holds: 32 planes of 512 B stay in L1
# the footprint points' pattern: the R2 sequence (Roberts 2018), from another family than
# the area light's lattice so that a light point and a footprint point do not pair up
_R2A, _R2B = 0.7548776662466927, 0.5698402909980532
_FOOTPRINT_STREAM = 0x5851F42D  # `_area_rotation`'s light index for the footprint pattern


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _lobe_lane(g, t, lx, ly, lz, nx, ny, nz, rx, ry, rz):
    """Blinn-Phong's specular spec (n + 8) / (8 pi) (N.h)^n of hit t of a block's planes
    towards unit l for the unit normal N = n and its mirror direction r (float32); where
    g[_WIDEN, t], widened by light directions of concentration kl = g[_KL, t] around l:
    times `spread_ratio`, in the same exp as the pow, and where (N.h)^n is 0 or under the
    smallest double, the spread lobe <f>_vMF = kl / K exp(K - kl - kappa_s) itself stands
    in (mu behind the surface's h). No branches, one exp for every case. In float32,
    K - kl - kappa_s r.mu (K ~ kl + kappa_s, both up to 10^4) would lose its digits to
    cancellation, so both differences are written as quotients of what they cancel to
    (`_spread_terms`; K^2 - (kl + kappa_s)^2 = -2 kl kappa_s (1 - r.mu)) (module
    docstring)."""
    hx, hy, hz = lx + g[_WX, t], ly + g[_WX + 1, t], lz + g[_WX + 2, t]
    hl = max(np.sqrt(hx * hx + hy * hy + hz * hz), _TINY_F)
    nh = max((nx * hx + ny * hy + nz * hz) / hl, _ZERO_F)
    rmu = rx * lx + ry * ly + rz * lz
    n = g[_SHIN, t]
    log_f = n * vlogf(max(nh, _MIN_NORMAL_F))
    kl, ks = g[_KL, t], _QUARTER_F * n
    K, near = _spread_terms(kl, ks, rmu)  # near: K - kl - ks r.mu
    far = -_TWO_F * kl * ks * (_ONE_F - rmu) / (K + kl + ks)  # K - kl - ks, as near is
    exact = (nh > _ZERO_F) & (log_f > _LOG_TINY_F)
    widen = g[_WIDEN, t] > _HALF_F
    arg = (log_f + min(near, _BIG_F) if exact else far) if widen else log_f
    scale = kl / K if widen else (_ONE_F if nh > _ZERO_F else _ZERO_F)
    return g[_NORM, t] * scale * vexpf(arg)


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _footprint_normal(g, t, k):
    """Point k of hit t's footprint (`curvature.footprint_normals`): its unit normal
    n + a c1 + b c2 normalised and that normal's mirror direction, (a, b) on [-1, 1]^2 the
    k-th point of the R2 sequence rotated by (g[_SA, t], g[_SB, t]). Where the surface is
    flat (c1 = c2 = 0) it is the hit's own normal."""
    kf = np.float32(k) + _HALF_F
    a = kf * _F(_R2A) + g[_SA, t]
    b = kf * _F(_R2B) + g[_SB, t]
    a = _TWO_F * (a - np.floor(a)) - _ONE_F
    b = _TWO_F * (b - np.floor(b)) - _ONE_F
    nx = g[_NX, t] + a * g[_C1, t] + b * g[_C2, t]
    ny = g[_NX + 1, t] + a * g[_C1 + 1, t] + b * g[_C2 + 1, t]
    nz = g[_NX + 2, t] + a * g[_C1 + 2, t] + b * g[_C2 + 2, t]
    inv = _ONE_F / np.sqrt(max(nx * nx + ny * ny + nz * nz, _MIN_NORMAL_F))
    nx, ny, nz = nx * inv, ny * inv, nz * inv
    wx, wy, wz = g[_WX, t], g[_WX + 1, t], g[_WX + 2, t]
    dn = _TWO_F * (nx * wx + ny * wy + nz * wz)
    return nx, ny, nz, dn * nx - wx, dn * ny - wy, dn * nz - wz


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _area_lanes(g, m, j, count, eu, ev, nl, turns):
    """The specular of hits 0..m of a block averaged over `count` points of area light j
    (edges eu[j], ev[j] from its corner, which the planes' positions are taken from; unit
    emitting normal nl[j]), each weighted by its unshadowed irradiance (cosines and 1/d^2,
    the receiver's with the hit's own normal), into g[_NUM]: per lattice point one loop
    over the hits, summing weight x lobe into g[_NUM] and the weights into g[_DEN]. Light
    point k is paired with footprint point k (`_footprint_normal`), whose normal the lobe
    takes where the block's surfaces turn (`turns`; else each hit's own normal)."""
    F = np.float32
    nlx, nly, nlz = F(nl[j, 0]), F(nl[j, 1]), F(nl[j, 2])
    ux, uy, uz = F(eu[j, 0]), F(eu[j, 1]), F(eu[j, 2])
    vx, vy, vz = F(ev[j, 0]), F(ev[j, 1]), F(ev[j, 2])
    for t in range(m):
        g[_NUM, t] = g[_DEN, t] = _ZERO_F
    for k in range(count):
        for t in range(m):
            x0, x1 = lattice_point(k, count, g[_SX, t], g[_SY, t])
            x0, x1 = F(x0), F(x1)
            lx = x0 * ux + x1 * vx - g[_PX, t]
            ly = x0 * uy + x1 * vy - g[_PX + 1, t]
            lz = x0 * uz + x1 * vz - g[_PX + 2, t]
            inv = _ONE_F / np.sqrt(max(lx * lx + ly * ly + lz * lz, _MIN_NORMAL_F))
            lx, ly, lz = lx * inv, ly * inv, lz * inv
            w = max(-(lx * nlx + ly * nly + lz * nlz), _ZERO_F) * (inv * inv) \
                * max(g[_NX, t] * lx + g[_NX + 1, t] * ly + g[_NX + 2, t] * lz, _ZERO_F)
            if turns:
                nx, ny, nz, rx, ry, rz = _footprint_normal(g, t, k)
            else:
                nx, ny, nz = g[_NX, t], g[_NX + 1, t], g[_NX + 2, t]
                rx, ry, rz = g[_RX, t], g[_RX + 1, t], g[_RX + 2, t]
            f = _lobe_lane(g, t, lx, ly, lz, nx, ny, nz, rx, ry, rz)
            lit = w > _ZERO_F
            g[_NUM, t] += w * f if lit else _ZERO_F
            g[_DEN, t] += w if lit else _ZERO_F
    for t in range(m):
        g[_NUM, t] = g[_NUM, t] / g[_DEN, t] if g[_DEN, t] > _ZERO_F else _ZERO_F


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def _moment_lanes(g, m, count, turns):
    """The lobe towards each hit's moment direction g[_LX] (a light that is not an area
    light, or one as the moments' vMF) for hits 0..m of a block, into g[_NUM]: where the
    block's surfaces turn (`turns`), averaged over `count` points of each hit's footprint
    (`_footprint_normal`)."""
    if not turns:
        for t in range(m):
            g[_NUM, t] = _lobe_lane(g, t, g[_LX, t], g[_LX + 1, t], g[_LX + 2, t], g[_NX, t],
                                    g[_NX + 1, t], g[_NX + 2, t], g[_RX, t], g[_RX + 1, t],
                                    g[_RX + 2, t])
        return
    for t in range(m):
        g[_NUM, t] = _ZERO_F
    for k in range(count):
        for t in range(m):
            nx, ny, nz, rx, ry, rz = _footprint_normal(g, t, k)
            g[_NUM, t] += _lobe_lane(g, t, g[_LX, t], g[_LX + 1, t], g[_LX + 2, t], nx, ny,
                                     nz, rx, ry, rz)
    share = _ONE_F / np.float32(count)
    for t in range(m):
        g[_NUM, t] *= share


@njit(cache=True, inline="always")
def _fill_hit(g, t, i, spec, shin, nx, ny, nz, wo):
    """Hit i's own fields into lane t: faced normal, view and mirror directions, exponent
    and normalisation (the light's own, and the position from it, are `_fill_light`'s)."""
    dn = nx * wo[i, 0] + ny * wo[i, 1] + nz * wo[i, 2]
    for c in range(3):
        g[_WX + c, t] = wo[i, c]
    g[_NX, t], g[_NX + 1, t], g[_NX + 2, t] = nx, ny, nz
    g[_RX, t] = 2 * dn * nx - wo[i, 0]
    g[_RX + 1, t] = 2 * dn * ny - wo[i, 1]
    g[_RX + 2, t] = 2 * dn * nz - wo[i, 2]
    g[_SHIN, t], g[_NORM, t] = shin[i], blinn_phong_norm(spec[i], shin[i])


@njit(cache=True, inline="always")
def _fill_light(g, t, i, j, V, spread, kv, as_area, seed, P, pos):
    """Light j's fields of hit i into lane t, and whether it lights the hit (g[_USE]): an
    area light's lattice rotation and the hit's position from its corner pos[j], widened by
    the hit's kv alone; another light's moment direction, widened by the moments' spread
    and kv (as `specular_from_moments` has it)."""
    e = np.float64(V[i, 3 + 4 * j])
    use = e > 0
    if as_area:
        widen = spread and kv < np.inf
        g[_KL, t], g[_WIDEN, t] = (kv, 1.0) if widen else (1.0, 0.0)
        g[_SX, t], g[_SY, t] = _area_rotation(i, seed, j)
        for c in range(3):
            g[_PX + c, t] = P[i, c] - pos[j, c]
    else:
        mx = np.float64(V[i, 4 + 4 * j])
        my = np.float64(V[i, 5 + 4 * j])
        mz = np.float64(V[i, 6 + 4 * j])
        ml = math.sqrt(mx * mx + my * my + mz * mz)
        use = use and ml > 0
        inv = 1.0 / ml if use else 0.0
        g[_LX, t], g[_LX + 1, t], g[_LX + 2, t] = mx * inv, my * inv, mz * inv
        g[_KL, t] = combined_kappa(ml / e, kv) if use and spread else 1.0
        g[_WIDEN, t] = 1.0 if spread else 0.0
    g[_USE, t] = 1.0 if use else 0.0


@njit(cache=True, inline="always")
def _strand(out, i, T, wo, V, light_rgb, spec, shin, P, area, area_pos, area_u, area_v,
            area_n, area_samples, seed):
    """Strand hit i's specular from every light (Kajiya-Kay, the scalar path)."""
    for j in range(light_rgb.shape[0]):
        e = np.float64(V[i, 3 + 4 * j])
        if not e > 0:
            continue
        if area[j] and area_samples > 0:
            f = _strand_area_lobe(i, j, spec, shin, T, wo, P, area_pos, area_u, area_v, area_n,
                                  area_samples, seed)
        else:
            mx = np.float64(V[i, 4 + 4 * j])
            my = np.float64(V[i, 5 + 4 * j])
            mz = np.float64(V[i, 6 + 4 * j])
            ml = math.sqrt(mx * mx + my * my + mz * mz)
            if not ml > 0:
                continue
            f = _strand_lobe(T, i, wo, mx / ml, my / ml, mz / ml, spec, shin)
        for c in range(3):
            out[i, c] += f * e * light_rgb[j, c]


@njit(cache=True)
def _curved_first(rows, shape, prim, radius):
    """`rows` with the hits whose surface turns across their footprint first, in their
    order, then the others: blocks of flat hits then average other lights' lobes at one
    point, not `area_samples` (each hit's result is its own whatever its block)."""
    out = np.empty_like(rows)
    curved = np.empty(rows.shape[0], np.bool_)
    n = 0
    for t in range(rows.shape[0]):
        i = rows[t]
        curved[t] = turns(shape[prim[i]], radius[i])
        if curved[t]:
            out[n] = i
            n += 1
    for t in range(rows.shape[0]):
        if not curved[t]:
            out[n] = rows[t]
            n += 1
    return out


@njit(parallel=True, cache=True, error_model="numpy")
def specular_from_moments(out, rows, hair, spec, shin, N, Ng, T, wo, V, light_rgb, spread,
                          tan_view, slope_var, shape, prim, radius, P, area, area_pos,
                          area_u, area_v, area_n, area_samples, seed):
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
    axis (concentration 1 / variance), convolved with the view's. shape (F, 6): the hit
    surfaces' triangles' shape operators (`Geometry.shape_operators`), hit i on
    triangle prim[i] with a footprint of radius radius[i]: where spread, the lobe is
    averaged over points of the footprint, each with the normal the surface turns to there
    (`curvature.footprint_normals`): an area light's k-th point is paired with the
    footprint's k-th, another light's lobe is averaged over max(area_samples, 1) footprint
    points (in a block of flat hits, one: their own normal). An empty shape: flat
    surfaces.

    Area lights (area[l]; corner area_pos[l], edges area_u[l], area_v[l], unit normal
    area_n[l] along area_u x area_v) with
    area_samples > 0: the lobe is averaged over `area_samples` points of the light's
    rectangle seen from the hit P[i] (a rank-1 lattice rotated per hit and `seed`), weighted
    by each point's unshadowed irradiance, times the cache's shadowed E_l (a ratio estimator:
    exact where the light is all visible or all hidden). The vMF of the moments' spread is a
    Gaussian bump where the light is a rectangle: it put a highlight's energy at its centre
    and too little towards its edges (the kitchen's tiles, n = 80, seen in the counter: 23%
    under the traced specular).

    Surface hits run in the lanes, strands on the scalar path (module docstring)."""
    blocks = (rows.shape[0] + BLOCK - 1) // BLOCK
    curved = spread and shape.shape[0] > 0
    if curved:
        rows = _curved_first(rows, shape, prim, radius)
    for b in prange(blocks):
        lo, hi = b * BLOCK, min((b + 1) * BLOCK, rows.shape[0])
        m = hi - lo
        g = np.empty((FIELDS, BLOCK), np.float32)
        kvs = np.empty(BLOCK)
        any_curved = False
        for t in range(m):
            i = rows[lo + t]
            facing = Ng[i, 0] * wo[i, 0] + Ng[i, 1] * wo[i, 1] + Ng[i, 2] * wo[i, 2] < 0
            side = -1.0 if facing else 1.0
            nx, ny, nz = N[i, 0] * side, N[i, 1] * side, N[i, 2] * side
            kv = cone_kappa(tan_view[i]) if spread else np.inf
            if spread and slope_var[i] > 0:
                kv = 1.0 / (1.0 / kv + 4.0 * slope_var[i])
            kvs[t] = kv
            _fill_hit(g, t, i, spec, shin, nx, ny, nz, wo)
            turn = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            g[_SA, t] = g[_SB, t] = 0.0  # (read in a block of curved hits: not NaN)
            if curved and not hair[i] and turns(shape[prim[i]], radius[i]):
                turn = footprint_normals(shape[prim[i]], nx, ny, nz, wo[i, 0], wo[i, 1],
                                         wo[i, 2], radius[i])
                any_curved = True
                g[_SA, t], g[_SB, t] = _area_rotation(i, seed, _FOOTPRINT_STREAM)
            for c in range(3):
                g[_C1 + c, t], g[_C2 + c, t] = turn[c], turn[3 + c]
            if hair[i]:
                _strand(out, i, T, wo, V, light_rgb, spec[i], shin[i], P, area, area_pos,
                        area_u, area_v, area_n, area_samples, seed)
        for j in range(light_rgb.shape[0]):
            as_area = area[j] and area_samples > 0
            for t in range(m):
                _fill_light(g, t, rows[lo + t], j, V, spread, kvs[t], as_area, seed, P,
                            area_pos)
            if as_area:
                _area_lanes(g, m, j, area_samples, area_u, area_v, area_n, any_curved)
            else:
                _moment_lanes(g, m, max(area_samples, 1), any_curved)
            for t in range(m):
                i = rows[lo + t]
                if g[_USE, t] > 0.5 and not hair[i]:
                    f = g[_NUM, t] * np.float64(V[i, 3 + 4 * j])
                    for c in range(3):
                        out[i, c] += f * light_rgb[j, c]
