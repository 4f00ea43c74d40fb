"""numba kernels for the per-ray plumbing that numpy cannot fuse: ray spawning, direction
sampling, surface interpolation and light accumulation. Each is a loop over rays or points
with no temporaries, parallel over the machine's cores; `bake.render.sampling`,
`bake.render.geometry` and `bake.render.shade` keep the numpy definitions they implement (and
the tests hold them equal).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bake.render.vector_math import float32_bits

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@njit(nogil=True, cache=True, inline="always")
def _offset_bits(x, center, scale, nc, use_normals):
    """The bits of world coordinate x in the local frame, moved off the surface by normal
    component nc (float32, on the side the ray leaves by): int(256 nc) float32 ULPs (an
    integer add on the float's bits, as in the paper), or nc/65536 within 1/32 of zero."""
    p = np.float32((x - center) / scale)
    if not use_normals:
        return float32_bits(p)
    of_i = np.int32(np.float32(256.0) * nc)
    moved = np.int32(float32_bits(p) + (-of_i if p < 0 else of_i))
    near = float32_bits(np.float32(p + nc * np.float32(1.0 / 65536.0)))
    return near if abs(p) < 1.0 / 32.0 else moved


@njit(nogil=True, cache=True, inline="always")
def _spawn_ray(p0, p1, p2, n0, n1, n2, dn, c0, c1, c2, scale, use_normals):
    side = -1.0 if use_normals and dn < 0 else 1.0
    return (_offset_bits(p0, c0, scale, np.float32(side * n0), use_normals),
            _offset_bits(p1, c1, scale, np.float32(side * n1), use_normals),
            _offset_bits(p2, c2, scale, np.float32(side * n2), use_normals))


@njit(nogil=True, cache=True, inline="always", error_model="numpy")
def _spawn_rows(Pf, nf, df, index, start, c0, c1, c2, scale, use_normals, bits, d32):
    """spawn_local's loops on flat arrays (df, bits, d32 from ray `start` on). Inlined with
    use_normals a constant, so that each copy compiles without the other's branches: the
    loads of n under a branch were gathers."""
    m = bits.shape[0] // 3
    if index.shape[0] > 0:
        for i in range(m):
            j, r = 3 * index[start + i], 3 * i
            dn = nf[j] * df[r] + nf[j + 1] * df[r + 1] + nf[j + 2] * df[r + 2]
            d32[r], d32[r + 1], d32[r + 2] = df[r], df[r + 1], df[r + 2]
            bits[r], bits[r + 1], bits[r + 2] = _spawn_ray(
                Pf[j], Pf[j + 1], Pf[j + 2], nf[j], nf[j + 1], nf[j + 2], dn, c0, c1, c2,
                scale, use_normals)
    else:
        # The same rays with j = r, sliced so that every access is at a constant stride.
        Pf, nf = Pf[3 * start:3 * (start + m)], nf[3 * start:3 * (start + m)]
        for i in range(m):
            r = 3 * i
            dn = nf[r] * df[r] + nf[r + 1] * df[r + 1] + nf[r + 2] * df[r + 2]
            d32[r], d32[r + 1], d32[r + 2] = df[r], df[r + 1], df[r + 2]
            bits[r], bits[r + 1], bits[r + 2] = _spawn_ray(
                Pf[r], Pf[r + 1], Pf[r + 2], nf[r], nf[r + 1], nf[r + 2], dn, c0, c1, c2,
                scale, use_normals)


# error_model="numpy": no zero-division check on `/ scale` (scale > 0), which would keep the
# loop from vectorizing.
@njit(nogil=True, cache=True, error_model="numpy")
def spawn_local(P, n, d, index, start, center, scale, use_normals, out, out_bits, out_d):
    """out[i] = float32 local-frame origin of ray start + i, from P[index[start + i]] (an
    empty `index`: from P[start + i]), pushed off the surface along +-n[same row] (the side
    its direction d[start + i] leaves by) by int(256 n) float32 ULPs (Wächter and Binder);
    coordinates near zero move by n/65536 instead. The origins are written as bits through
    `out_bits`, `out` viewed as int32. `out_d` gets the rays' float32 directions: d is read
    here anyway, and a second pass over it costs the tracer about 1% of a trace. (Always
    an array, never None or left out: each would be another type to compile, 5-6 s each.)
    P, n, d: C-contiguous (k, 3) float64.
    Serial and GIL-free: the tracer runs it per chunk on its threads, next to the embree
    calls. The arrays are read flat and the per-ray work is on scalars (no array arguments
    to helpers inside the loop, no bit views through memory) so that, without an index, the
    loop vectorizes: about 3x faster than reading (k, 3) rows."""
    m = out.shape[0]
    bits = out_bits.reshape(-1)
    d32 = out_d.reshape(-1)
    Pf, nf, df = P.reshape(-1), n.reshape(-1), d.reshape(-1)[3 * start:3 * (start + m)]
    if use_normals:
        _spawn_rows(Pf, nf, df, index, start, center[0], center[1], center[2], scale, True,
                    bits, d32)
    else:
        _spawn_rows(Pf, nf, df, index, start, center[0], center[1], center[2], scale, False,
                    bits, d32)


@njit(nogil=True, cache=True, error_model="numpy")
def local_distances(values, start, scale, stop_short, cap, short, out):
    """out[i] = float32 local-frame distance of ray start + i's world tmax values[start + i]
    (divided by the tracer's scale, rounded to float32); with `stop_short` (occlusion),
    capped at `cap` (float32's largest) and times `short` (float32, a step short of the
    target), in float32 as numpy's minimum and multiply were. One pass per chunk on the
    tracer's threads, where three numpy passes and a float64 temporary were."""
    for i in range(out.shape[0]):
        v = np.float32(values[start + i] / scale)
        if stop_short:
            if v > cap:  # NaN stays NaN, as under np.minimum
                v = cap
            v = v * short
        out[i] = v


@njit(parallel=True, cache=True, error_model="numpy")
def keep_above(d, Ng, index):
    """Mirror directions under the geometric surface Ng[index[i]] through its plane, tilt
    exactly tangent ones off it, and normalize (reflection samples near grazing)."""
    for i in prange(d.shape[0]):
        j = index[i]
        dg = d[i, 0] * Ng[j, 0] + d[i, 1] * Ng[j, 1] + d[i, 2] * Ng[j, 2]
        if dg < 0:
            for c in range(3):
                d[i, c] -= 2.0 * dg * Ng[j, c]
            dg = -dg
        if dg <= 1e-9:
            for c in range(3):
                d[i, c] += 1e-6 * Ng[j, c]
        length = math.sqrt(d[i, 0] ** 2 + d[i, 1] ** 2 + d[i, 2] ** 2)
        for c in range(3):
            d[i, c] /= length


@njit(cache=True, inline="always")
def _frame_dir(nx, ny, nz, cos_t, phi):
    sign = 1.0 if nz >= 0 else -1.0
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    tx, ty, tz = 1.0 + sign * nx * nx * a, sign * b, -sign * nx
    bx, by, bz = b, sign + ny * ny * a, -ny
    sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
    cp, sp = math.cos(phi) * sin_t, math.sin(phi) * sin_t
    return (cp * tx + sp * bx + cos_t * nx, cp * ty + sp * by + cos_t * ny,
            cp * tz + sp * bz + cos_t * nz)


@njit(cache=True, inline="always")
def lattice_point(index, count, sx, sy):
    """Point `index` of a `count`-point rank-1 lattice rotated by (sx, sy)
    (`bake.render.sampling.lattice`): the one definition the kernels share."""
    x0 = (index + 0.5) / count + sx
    x1 = index * _GOLDEN + sy
    return x0 - math.floor(x0), x1 - math.floor(x1)


@njit(parallel=True, cache=True, error_model="numpy")
def lattice_points(index, count, shift, out):
    """Rank-1 lattice point index[i] of count[i] points, rotated by shift[i] (see sampling)."""
    for i in prange(out.shape[0]):
        out[i, 0], out[i, 1] = lattice_point(index[i], count[i], shift[i, 0], shift[i, 1])


@njit(parallel=True, cache=True, error_model="numpy")
def permuted_lattice_points(keys, shift, pixel, index, out):
    """Point i: stratum index[i] of pixel p = pixel[i]'s lattice of `of` = keys.shape[1]
    points, after permuting the strata by argsort(keys[p]) and rotating by shift[p]
    (`shade._Draws`' padding). Only the pixels with a point are sorted (the near field
    shades few of a batch's pixels), each once, by counting ranks (keys are distinct
    uniform draws, so that is numpy's argsort; `of` is a sample count)."""
    pixels, of = keys.shape
    used = np.zeros(pixels, np.bool_)
    for i in range(pixel.shape[0]):
        used[pixel[i]] = True
    perm = np.empty((pixels, of), np.int64)
    for p in prange(pixels):
        if not used[p]:
            continue
        for a in range(of):
            ka, rank = keys[p, a], 0
            for b in range(of):
                rank += keys[p, b] < ka
            perm[p, rank] = a
    for i in prange(out.shape[0]):
        p = pixel[i]
        out[i, 0], out[i, 1] = lattice_point(np.float64(perm[p, index[i]]), np.float64(of),
                                             shift[p, 0], shift[p, 1])


@njit(parallel=True, cache=True, error_model="numpy")
def repeated_lattice_points(count, shift, out):
    """`lattice_points` for `count` points per row of shift (k, 2): row i of out is point
    i % count rotated by shift[i // count], without the repeated index, count and shift
    arrays (the same arithmetic, so the same bits)."""
    for i in prange(out.shape[0]):
        j = i // count
        out[i, 0], out[i, 1] = lattice_point(np.float64(i - j * count), np.float64(count),
                                             shift[j, 0], shift[j, 1])


@njit(parallel=True, cache=True, error_model="numpy")
def cosine_directions_above(N, Ng, index, xi, out):
    """Cosine-weighted directions around N[index[i]]; those under Ng are mirrored above it."""
    for i in prange(out.shape[0]):
        j = index[i]
        cos_t = math.sqrt(max(0.0, 1.0 - xi[i, 0]))
        x, y, z = _frame_dir(N[j, 0], N[j, 1], N[j, 2], cos_t, 2.0 * math.pi * xi[i, 1])
        dg = x * Ng[j, 0] + y * Ng[j, 1] + z * Ng[j, 2]
        if dg < 0:
            x, y, z = x - 2 * dg * Ng[j, 0], y - 2 * dg * Ng[j, 1], z - 2 * dg * Ng[j, 2]
        out[i, 0], out[i, 1], out[i, 2] = x, y, z


@njit(parallel=True, cache=True, error_model="numpy")
def cone_directions(axis, cos_max, index, xi, out):
    """Directions uniform over the cones of half-angle acos(cos_max[index]) around axis[index]."""
    for i in prange(out.shape[0]):
        j = index[i]
        cos_t = 1.0 - xi[i, 0] * (1.0 - cos_max[j])
        x, y, z = _frame_dir(axis[j, 0], axis[j, 1], axis[j, 2], cos_t, 2.0 * math.pi * xi[i, 1])
        out[i, 0], out[i, 1], out[i, 2] = x, y, z


@njit(parallel=True, cache=True, error_model="numpy")
def interpolate_surface(V, F, VN, UV, FN, prim, u, v, smooth_cos, P, Ng, N, uv):
    """Barycentric interpolation of positions, normals and uvs at (prim, u, v); shading
    normals that are missing or further than acos(smooth_cos) from the face normal take it."""
    for i in prange(prim.shape[0]):
        f = prim[i]
        a, b, c = F[f, 0], F[f, 1], F[f, 2]
        wu, wv = float(u[i]), float(v[i])
        w = 1.0 - wu - wv
        for x in range(3):
            P[i, x] = w * V[a, x] + wu * V[b, x] + wv * V[c, x]
            Ng[i, x] = FN[f, x]
            N[i, x] = w * VN[a, x] + wu * VN[b, x] + wv * VN[c, x]
        for x in range(2):
            uv[i, x] = w * UV[a, x] + wu * UV[b, x] + wv * UV[c, x]
        length = math.sqrt(N[i, 0] ** 2 + N[i, 1] ** 2 + N[i, 2] ** 2)
        cos = 0.0
        if length > 0:
            for x in range(3):
                N[i, x] /= length
            cos = N[i, 0] * Ng[i, 0] + N[i, 1] * Ng[i, 1] + N[i, 2] * Ng[i, 2]
        if cos < smooth_cos:
            for x in range(3):
                N[i, x] = Ng[i, x]


@njit(parallel=True, cache=True, error_model="numpy")
def light_samples(P, N, index, xi, kind, pos, eu, ev, direction, cos_outer, cos_inner,
                  out_l, out_dist, out_g):
    """One sample of a light per ray: unit direction to it, distance, and the geometric
    factor g (irradiance = intensity * color * g). kind: 0 point, 1 spot, 2 directional,
    3 area (pos = corner, eu/ev = edges; one-sided along eu x ev)."""
    nlx, nly, nlz, area = area_light_normal(eu, ev)
    for i in prange(out_l.shape[0]):
        j = index[i]
        if kind == 2:
            lx, ly, lz = -direction[0], -direction[1], -direction[2]
            cos_r = max(N[j, 0] * lx + N[j, 1] * ly + N[j, 2] * lz, 0.0)
            out_l[i, 0], out_l[i, 1], out_l[i, 2] = lx, ly, lz
            out_dist[i] = np.inf
            out_g[i] = cos_r
            continue
        yx, yy, yz = pos[0], pos[1], pos[2]
        if kind == 3:
            yx += xi[i, 0] * eu[0] + xi[i, 1] * ev[0]
            yy += xi[i, 0] * eu[1] + xi[i, 1] * ev[1]
            yz += xi[i, 0] * eu[2] + xi[i, 1] * ev[2]
        lx, ly, lz = yx - P[j, 0], yy - P[j, 1], yz - P[j, 2]
        dist = max(math.sqrt(lx * lx + ly * ly + lz * lz), 1e-300)
        lx, ly, lz = lx / dist, ly / dist, lz / dist
        cos_r = max(N[j, 0] * lx + N[j, 1] * ly + N[j, 2] * lz, 0.0)
        if kind == 3:
            g = cos_r * max(-(lx * nlx + ly * nly + lz * nlz), 0.0) * area / (dist * dist)
        else:
            g = cos_r / (dist * dist)
            if kind == 1:
                c = -(lx * direction[0] + ly * direction[1] + lz * direction[2])
                t = min(max((c - cos_outer) / max(cos_inner - cos_outer, 1e-9), 0.0), 1.0)
                g *= t * t * (3.0 - 2.0 * t)
        out_l[i, 0], out_l[i, 1], out_l[i, 2] = lx, ly, lz
        out_dist[i] = dist
        out_g[i] = g


@njit(cache=True, inline="always")
def blinn_phong_norm(spec, n):
    """Blinn-Phong's normalisation spec (n + 8) / (8 pi)."""
    return spec * (n + 8.0) / (8.0 * math.pi)


@njit(cache=True, inline="always")
def half_cos(nx, ny, nz, wx, wy, wz, lx, ly, lz):
    """N.h, clamped at 0, for the half vector h of unit w and unit l: Blinn-Phong's cosine."""
    hx, hy, hz = lx + wx, ly + wy, lz + wz
    hl = max(math.sqrt(hx * hx + hy * hy + hz * hz), 1e-12)
    return max((nx * hx + ny * hy + nz * hz) / hl, 0.0)


@njit(cache=True, inline="always")
def blinn_phong(spec, n, nx, ny, nz, wx, wy, wz, lx, ly, lz):
    """Blinn-Phong's specular spec (n+8)/(8 pi) (N.h)^n at unit normal N towards unit l,
    seen from unit w: the one definition the bake's shading and the at-hit read share."""
    return blinn_phong_norm(spec, n) * half_cos(nx, ny, nz, wx, wy, wz, lx, ly, lz) ** n


@njit(cache=True, inline="always")
def kajiya_kay_specular(spec, n, sl, sv, tl, tv):
    """Kajiya-Kay's specular spec (p+2)/(2 pi) max(0, sin(T,L) sin(T,V) - (T.L)(T.V))^p from
    the sines sl, sv and cosines tl, tv of the strand tangent with l and v: the one
    definition the bake's strand shading and the at-hit read share."""
    c = max(sl * sv - tl * tv, 0.0)
    return spec * (n + 2.0) / (2.0 * math.pi) * c ** n


@njit(cache=True)
def area_light_normal(eu, ev):
    """An area light's unit emitting normal eu x ev / |eu x ev| and its area |eu x ev|
    (a zero normal for a degenerate rectangle)."""
    nx = eu[1] * ev[2] - eu[2] * ev[1]
    ny = eu[2] * ev[0] - eu[0] * ev[2]
    nz = eu[0] * ev[1] - eu[1] * ev[0]
    area = math.sqrt(nx * nx + ny * ny + nz * nz)
    if area > 0:
        nx, ny, nz = nx / area, ny / area, nz / area
    return nx, ny, nz, area


@njit(parallel=True, cache=True, error_model="numpy")
def accumulate_light(out, albedo, spec, shin, N, wo, l, g, blocked, count, radiance):
    """out[i] += mean over the point's `count` consecutive samples of
    (albedo/pi + spec (n+8)/(8pi) (N.h)^n) * radiance * g  for unblocked samples."""
    for i in prange(out.shape[0]):
        for s in range(count):
            r = i * count + s
            if blocked[r] or g[r] <= 0:
                continue
            sp = 0.0  # exactly what the lobe gives at spec = 0 (the bake's material rung)
            if spec[i] != 0.0:
                sp = blinn_phong(spec[i], shin[i], N[i, 0], N[i, 1], N[i, 2], wo[i, 0],
                                 wo[i, 1], wo[i, 2], l[r, 0], l[r, 1], l[r, 2])
            for c in range(3):
                out[i, c] += (albedo[i, c] / math.pi + sp) * radiance[c] * g[r] / count


@njit(parallel=True, cache=True, error_model="numpy")
def lobe_directions(R, cos_max, tan_cone, N, wo, alpha, is_ggx, index, xi, d, tan_theta):
    """Sample i of point j = index[i]: uniform in the cone (R[j], acos(cos_max[j])), or for a
    GGX point a half vector h ~ D(h)(n.h) around N[j] reflected: d = 2 (wo.h) h - wo, with
    tan_theta = min(sqrt(1 / (pi pdf)), 4 alpha), pdf = D(h) (n.h) / (4 |wo.h|) of the
    sampled h itself (a microfacet facing away from wo reflects under the surface; it is
    mirrored back later and keeps its own pdf instead of the 0 that normalize(wo + d) would
    give it). The cap keeps tail samples from reading the whole scene's average. The numpy
    definitions are `sampling.cone`, `ggx_half_vector` and `ggx_sample_tan`."""
    for i in prange(d.shape[0]):
        j = index[i]
        if not is_ggx[j]:
            cos_t = 1.0 - xi[i, 0] * (1.0 - cos_max[j])
            x, y, z = _frame_dir(R[j, 0], R[j, 1], R[j, 2], cos_t, 2.0 * math.pi * xi[i, 1])
            d[i, 0], d[i, 1], d[i, 2] = x, y, z
            tan_theta[i] = tan_cone[j]
            continue
        a = max(alpha[j], 1e-4)
        tan2 = a * a * xi[i, 0] / max(1.0 - xi[i, 0], 1e-12)
        cos_t = 1.0 / math.sqrt(1.0 + tan2)
        hx, hy, hz = _frame_dir(N[j, 0], N[j, 1], N[j, 2], cos_t, 2.0 * math.pi * xi[i, 1])
        ox, oy, oz = wo[j, 0], wo[j, 1], wo[j, 2]
        woh = ox * hx + oy * hy + oz * hz
        d[i, 0], d[i, 1], d[i, 2] = 2.0 * woh * hx - ox, 2.0 * woh * hy - oy, 2.0 * woh * hz - oz
        a2 = a * a
        den = cos_t * cos_t * (a2 - 1.0) + 1.0
        pdf = a2 / (math.pi * den * den) * cos_t / (4.0 * max(abs(woh), 1e-12))
        tan_theta[i] = min(math.sqrt(1.0 / (math.pi * max(pdf, 1e-12))), 4.0 * a)


@njit(cache=True, inline="always")
def _find_sorted(keys, k):
    """Index of k in sorted keys, or -1."""
    lo, hi = 0, keys.shape[0]
    while lo < hi:
        mid = (lo + hi) >> 1
        if keys[mid] < k:
            lo = mid + 1
        else:
            hi = mid
    return lo if lo < keys.shape[0] and keys[lo] == k else -1


@njit(parallel=True, cache=True, error_model="numpy")
def arrival_blend(P, group, lo, cell, grid, keys, sums, scale, acc):
    """acc[i] += scale * sum over the 8 grid cells whose centres surround P[i] of the
    trilinear weight times sums[cell of (group[i], that cell)] (cells absent from the sorted
    `keys`, or outside the grid, add nothing): `bake.pipeline.radiance_camera.Arrivals._blend`."""
    g3 = grid * grid * grid
    for i in prange(P.shape[0]):
        c0 = np.empty(3, np.int64)
        f = np.empty(3)
        for a in range(3):
            u = (P[i, a] - lo[a]) / cell - 0.5
            fl = math.floor(u)
            c0[a] = np.int64(fl)
            f[a] = u - fl
        for dz in range(2):
            for dy in range(2):
                for dx in range(2):
                    cx, cy, cz = c0[0] + dx, c0[1] + dy, c0[2] + dz
                    if cx < 0 or cy < 0 or cz < 0 or cx >= grid or cy >= grid or cz >= grid:
                        continue
                    w = ((f[0] if dx else 1.0 - f[0]) * (f[1] if dy else 1.0 - f[1])
                         * (f[2] if dz else 1.0 - f[2]))
                    j = _find_sorted(keys, group[i] * g3 + (cx * grid + cy) * grid + cz)
                    if j >= 0 and w > 0:
                        for a in range(3):
                            acc[i, a] += scale * w * sums[j, a]
