"""numba kernels of the fused reflection pass: every per-sample step between the camera pass
and the radiance of a reflection ray, as loops that write into arrays the caller allocated.

Why a module of its own: numpy glue between the stages cost more than the stages (on the
kitchen at 16 samples, `ndarray.repeat`, lattice points built from repeated index arrays,
`ascontiguousarray` copies and `Surface.subset` copies together outweighed the cache read).
A chunk of k reflector pixels with s samples each is one flat run of k*s rays, sample q of
pixel j at row j*s + q, so no kernel here needs the `repeat(arange(k), s)` owner array, the
lattice indices or the repeated shifts that numpy had to materialize: each recomputes them
from its row. Three kernels, in pipeline order (`preview.reflect` calls them):

- `lobe_samples`: lattice point, lobe direction and keep-above for every sample (what
  `bake.render.kernels.lattice_points`, `lobe_directions` and `keep_above` do over
  materialized arrays; `tests/test_reflect_fused.py` holds them bit-equal). Its per-sample
  steps are inline functions (`bake.render.kernels.lattice_point`, `lobe_direction`,
  `kept_above`) that those three kernels can be written over.
- `split_hits`: after the trace, each ray goes to one of three buckets, compacted in ray
  order: misses (the environment), reads (the cache, with the filter radius `radius` and the
  view footprint `r / h` computed on the way), shaded (traced, as the reference shades them).
- `pixel_means`: each pixel's mean over its samples, summed from the three buckets.

`radius` is the one definition of the cache read's filter radius; `bake.render.lobes.
filter_radius` applies it to arrays.
"""

from __future__ import annotations

import math

from numba import njit, prange

from bake.render.kernels import _frame_dir, lattice_point

# Filter kernels (`bake.scene.types.KERNELS`) as the kernels take them.
KERNEL_CODES = {"footprint": 0, "paper": 1}

# The footprint kernel's filter radius scale c in r = c h tan(theta) / sqrt(s). Swept over
# 0.5..1.41 on kitchen, potato and shiny (cache@16, 320x180, against traced@256; README
# "Filter radius"): below 1 the FLIP of all three falls (a read's blur lowers bright, sharp
# features such as a spot's pool on a wall; with spatial reuse a pixel averages more than
# its own s samples, so it can afford less blur), 0.71 has the lowest kitchen and potato
# RMSE, and shiny's RMSE rises 1%.
FILTER_SCALE = 0.71

# Per-pixel sharpness (`split_hits`): which of a pixel's hits are shaded rather than read.
NEVER, ALWAYS, BY_SAMPLE = 0, 1, 2


@njit(parallel=True, cache=True, error_model="numpy")
def facing_normals(Ng, N, wo, Ng_out, N_out):
    """Both normals of each point flipped to the side wo leaves from (`lobes.face_forward`)."""
    for i in prange(Ng.shape[0]):
        f = -1.0 if Ng[i, 0] * wo[i, 0] + Ng[i, 1] * wo[i, 1] + Ng[i, 2] * wo[i, 2] < 0 else 1.0
        for c in range(3):
            Ng_out[i, c] = Ng[i, c] * f
            N_out[i, c] = N[i, c] * f


@njit(cache=True, inline="always")
def _mirror(dx, dy, dz, nx, ny, nz):
    """d mirrored about the plane of unit normal n: d - 2 (d.n) n (`sampling.reflect`)."""
    t = 2.0 * (dx * nx + dy * ny + dz * nz)
    return dx - t * nx, dy - t * ny, dz - t * nz


@njit(parallel=True, cache=True, error_model="numpy")
def mirror_axes(wo, N, Ng, R):
    """Each point's unit lobe axis (`lobes.reflection_lobe`): -wo mirrored about the shading
    normal N, and about the geometric normal Ng too where that left it under the surface."""
    for i in prange(wo.shape[0]):
        rx, ry, rz = _mirror(-wo[i, 0], -wo[i, 1], -wo[i, 2], N[i, 0], N[i, 1], N[i, 2])
        if rx * Ng[i, 0] + ry * Ng[i, 1] + rz * Ng[i, 2] <= 0:
            rx, ry, rz = _mirror(rx, ry, rz, Ng[i, 0], Ng[i, 1], Ng[i, 2])
        length = math.sqrt(rx * rx + ry * ry + rz * rz)
        R[i, 0], R[i, 1], R[i, 2] = rx / length, ry / length, rz / length


@njit(cache=True, inline="always")
def radius(code, h, tan_theta, s):
    """The cache read's filter radius for hit distance h projected on the lobe axis (negative
    h, a hit behind the axis's plane, reads as 0): footprint (code 0) c h tan / sqrt(s), a
    length (c = FILTER_SCALE); paper (code 1) sqrt(h tan / s), the seed's formula (see
    `bake.render.lobes`)."""
    if h < 0.0:  # (NaN stays NaN, as np.maximum keeps it)
        h = 0.0
    if code == 0:
        return FILTER_SCALE * h * tan_theta / math.sqrt(s)
    return math.sqrt(h * tan_theta / s)


@njit(parallel=True, cache=True, error_model="numpy")
def filter_radii(code, h, tan_theta, s, out):
    """out[i] = radius(code, h[i], tan_theta[i], s)."""
    for i in prange(out.shape[0]):
        out[i] = radius(code, h[i], tan_theta[i], s)


@njit(cache=True, inline="always")
def lobe_direction(R, cos_max, tan_cone, N, wo, alpha, is_ggx, j, x0, x1):
    """The direction (x, y, z) that lattice point (x0, x1) maps to on point j's lobe, and the
    tan of its equivalent cone: uniform in the cone (R[j], acos(cos_max[j])), tan_cone[j]; or
    for a GGX point a half vector h ~ D(h)(n.h) around N[j] reflected, d = 2 (wo.h) h - wo,
    with min(sqrt(1 / (pi pdf)), 4 alpha), pdf = D(h) (n.h) / (4 |wo.h|) of the sampled h
    itself (see `bake.render.kernels.lobe_directions`, which documents why)."""
    if not is_ggx[j]:
        cos_t = 1.0 - x0 * (1.0 - cos_max[j])
        x, y, z = _frame_dir(R[j, 0], R[j, 1], R[j, 2], cos_t, 2.0 * math.pi * x1)
        return x, y, z, tan_cone[j]
    a = max(alpha[j], 1e-4)
    tan2 = a * a * x0 / max(1.0 - x0, 1e-12)
    cos_t = 1.0 / math.sqrt(1.0 + tan2)
    hx, hy, hz = _frame_dir(N[j, 0], N[j, 1], N[j, 2], cos_t, 2.0 * math.pi * x1)
    ox, oy, oz = wo[j, 0], wo[j, 1], wo[j, 2]
    woh = ox * hx + oy * hy + oz * hz
    a2 = a * a
    den = cos_t * cos_t * (a2 - 1.0) + 1.0
    pdf = a2 / (math.pi * den * den) * cos_t / (4.0 * max(abs(woh), 1e-12))
    return (2.0 * woh * hx - ox, 2.0 * woh * hy - oy, 2.0 * woh * hz - oz,
            min(math.sqrt(1.0 / (math.pi * max(pdf, 1e-12))), 4.0 * a))


@njit(cache=True, inline="always")
def kept_above(x, y, z, Ng, j):
    """(x, y, z) mirrored through the plane of the geometric normal Ng[j] when under it,
    tilted off it when exactly tangent, and normalized (`bake.render.lobes`' module
    docstring says why mirrored)."""
    gx, gy, gz = Ng[j, 0], Ng[j, 1], Ng[j, 2]
    dg = x * gx + y * gy + z * gz
    if dg < 0:
        x, y, z = x - 2.0 * dg * gx, y - 2.0 * dg * gy, z - 2.0 * dg * gz
        dg = -dg
    if dg <= 1e-9:
        x, y, z = x + 1e-6 * gx, y + 1e-6 * gy, z + 1e-6 * gz
    length = math.sqrt(x ** 2 + y ** 2 + z ** 2)
    return x / length, y / length, z / length


@njit(parallel=True, cache=True, error_model="numpy")
def lobe_samples(s, shifts, R, cos_max, tan_cone, N, Ng, wo, alpha, is_ggx, d, tan_theta):
    """Sample q of point j (row j*s + q): `lattice_point` q of s rotated by shifts[j], its
    `lobe_direction` on j's lobe, `kept_above` j's geometric surface; tan_theta its
    equivalent cone. The arithmetic is that of `kernels.lattice_points`, `lobe_directions`
    and `keep_above`, in their order, so the directions are theirs to the bit (the tests
    hold them so) and so is the image."""
    fs = float(s)
    for j in prange(shifts.shape[0]):
        for q in range(s):
            i = j * s + q
            x0, x1 = lattice_point(float(q), fs, shifts[j, 0], shifts[j, 1])
            x, y, z, tan_theta[i] = lobe_direction(R, cos_max, tan_cone, N, wo, alpha, is_ggx,
                                                   j, x0, x1)
            d[i, 0], d[i, 1], d[i, 2] = kept_above(x, y, z, Ng, j)


@njit(cache=True, inline="always")
def _axial_distance(t, d, R, i, j):
    """h = t (d . R[j]): ray i's (of pixel j) hit distance projected on the lobe's axis."""
    return t[i] * (d[i, 0] * R[j, 0] + d[i, 1] * R[j, 1] + d[i, 2] * R[j, 2])


@njit(parallel=True, cache=True, error_model="numpy")
def split_hits(s, prim, u, v, t, d, R, tan_theta, sharp, below_deg, code, near, stand_in,
               bucket, moff, roff, soff, miss_d, read_prim, read_u, read_v, read_r,
               read_tan_view, read_wo, shade_rows):
    """Sort the k*s traced rays (prim < 0: a miss) of k pixels into three buckets, each
    compacted in ray order, pixel j's entries at [off[j], off[j+1]):
    - misses: their directions, into miss_d;
    - reads: the hit (prim, u, v), the filter radius r = radius(code, h, tan_theta, s) with
      h = t (d . R[j]) the hit distance projected on the lobe axis, the footprint of the ray
      r / h (`bake.render.hit_lighting.at_hit`'s tan_view), and wo = -d;
    - shaded: the ray's row. sharp[j] says which of j's hits: NEVER, ALWAYS (the traced
      method; a cone narrower than trace_below, decided by the caller per pixel), or
      BY_SAMPLE: those whose equivalent cone is narrower than below_deg[j] degrees (GGX);
      and, of the others, those where the lobe's footprint h tan(theta) (the radius of its
      cross-section at the hit, which the s samples share) is under `near`
      (the near field: the reflection there is sharper than the cache holds, whatever s
      shares the footprint; 0: none). A hit on a triangle of a coarse stand-in
      (stand_in[prim], `SceneObject.stand_in`) is always read: its look is the cache's.
    `bucket` (k*s,) is scratch: pass one sorts and counts, pass two fills."""
    k = R.shape[0]
    to_deg = 180.0 / math.pi
    for j in prange(k):
        nm = nr = ns = 0
        for q in range(s):
            i = j * s + q
            if prim[i] < 0:
                bucket[i] = 0
                nm += 1
            elif stand_in[prim[i]]:
                bucket[i] = 1
                nr += 1
            elif sharp[j] == ALWAYS or (sharp[j] == BY_SAMPLE
                                         and math.atan(tan_theta[i]) * to_deg < below_deg[j]) \
                    or (near > 0.0 and _axial_distance(t, d, R, i, j) * tan_theta[i] < near):
                bucket[i] = 2
                ns += 1
            else:
                bucket[i] = 1
                nr += 1
        moff[j + 1], roff[j + 1], soff[j + 1] = nm, nr, ns
    moff[0] = roff[0] = soff[0] = 0
    for j in range(k):
        moff[j + 1] += moff[j]
        roff[j + 1] += roff[j]
        soff[j + 1] += soff[j]
    for j in prange(k):
        m, r, c = moff[j], roff[j], soff[j]
        for q in range(s):
            i = j * s + q
            b = bucket[i]
            if b == 0:
                miss_d[m, 0], miss_d[m, 1], miss_d[m, 2] = d[i, 0], d[i, 1], d[i, 2]
                m += 1
            elif b == 2:
                shade_rows[c] = i
                c += 1
            else:
                read_prim[r], read_u[r], read_v[r] = prim[i], u[i], v[i]
                h = _axial_distance(t, d, R, i, j)
                rr = radius(code, h, tan_theta[i], s)
                read_r[r] = rr
                read_tan_view[r] = rr / max(h, 1e-300)
                read_wo[r, 0], read_wo[r, 1], read_wo[r, 2] = -d[i, 0], -d[i, 1], -d[i, 2]
                r += 1


@njit(parallel=True, cache=True, error_model="numpy")
def pixel_means(s, moff, miss_L, roff, read_L, soff, shade_L, out):
    """out[j] = (1/s) x the sum of pixel j's radiance over its three buckets (`split_hits`)."""
    for j in prange(out.shape[0]):
        for c in range(3):
            acc = 0.0
            for m in range(moff[j], moff[j + 1]):
                acc += miss_L[m, c]
            for m in range(roff[j], roff[j + 1]):
                acc += read_L[m, c]
            for m in range(soff[j], soff[j + 1]):
                acc += shade_L[m, c]
            out[j, c] = acc / s


@njit(cache=True, inline="always")
def kept_slot(q, s, m):
    """Which of m kept slots sample q of s fills, or -1: slot o keeps sample floor(o s / m)
    (every (s/m)-th when m divides s; any s keeps m, where a whole stride kept fewer: 12 of
    24), so m = min(s, SHARED) is what `SharedSamples` counts for a pixel of s."""
    o = (q * m + s - 1) // s  # ceil(q m / s): the only slot that can hold q (s >= m)
    return o if o * s < (q + 1) * m else -1


@njit(parallel=True, cache=True, error_model="numpy")
def keep_samples(s, m, bucket, moff, miss_L, roff, read_L, soff, shade_L, P, d, t, X, miss,
                 L, first):
    """m (<= s) of each pixel's s samples, spread evenly over them (`kept_slot`), for
    spatial reuse (`preview.reuse`): their radiance L (k*m, 3) gathered back from the
    three buckets (`split_hits`), whether each missed, and X: the hit point P[j] + t d, or a
    miss's direction d. Pixel j's rows: first + [j*m, (j + 1) * m) of the whole pass's
    arrays (handed whole, not sliced: a slice of their column planes is another array
    type to compile). Spread, not the first m: the
    first m points of an s-point lattice cover only m/s of its first axis (a band of the
    lobe)."""
    for j in prange(moff.shape[0] - 1):
        a, b, c = moff[j], roff[j], soff[j]
        for q in range(s):
            i = j * s + q
            kind = bucket[i]
            if kind == 0:
                v0, v1, v2 = miss_L[a, 0], miss_L[a, 1], miss_L[a, 2]
                a += 1
            elif kind == 2:
                v0, v1, v2 = shade_L[c, 0], shade_L[c, 1], shade_L[c, 2]
                c += 1
            else:
                v0, v1, v2 = read_L[b, 0], read_L[b, 1], read_L[b, 2]
                b += 1
            slot = kept_slot(q, s, m)
            if slot < 0:
                continue
            o = first + j * m + slot
            L[o, 0], L[o, 1], L[o, 2] = v0, v1, v2
            miss[o] = kind == 0
            if kind == 0:
                X[o, 0], X[o, 1], X[o, 2] = d[i, 0], d[i, 1], d[i, 2]
            else:
                X[o, 0] = P[j, 0] + t[i] * d[i, 0]
                X[o, 1] = P[j, 1] + t[i] * d[i, 1]
                X[o, 2] = P[j, 2] + t[i] * d[i, 2]
