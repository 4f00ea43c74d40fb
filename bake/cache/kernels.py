"""Numba kernels of the brickmap: brick hashing, tent splatting and trilinear reads.

Kept apart from `bake.cache.brickmap` (the dataclasses and the Python API) so each module stays
short. Every kernel works on the *flat* form of a map that `Brickmap` assembles once:

- ``data``: ``(total_bricks * 512, C + 1)`` float32, all levels' bricks back to back; row
  ``brick * 512 + iz * 64 + iy * 8 + ix`` holds one voxel's C weighted sums then its weight.
- ``tk`` / ``ti``: all levels' open-addressing tables back to back (``toff[l]`` is where level
  ``l``'s table starts, ``tbits[l]`` its log2 size); ``tk`` holds packed brick keys (-1 =
  empty slot) and ``ti`` the *global* brick index of that key.

The binned read (`lookup_bins_kernel`) takes the six normal bins in the same form, as one
map of all their levels: bin ``m``'s level ``l`` is table ``tl[m] + l``, and the per-level
read, level blend and parent fallback (`_filtered_read`) are the plain read's own.

Voxel centres of level ``l`` (``n = 8 * 2**l`` voxels per axis) sit at
``origin + (i + 0.5) * size / n``. Splat and read share `_axis`, which clamps the two
corner indices into ``[0, n - 1]``: near the outer faces the missing outer centre folds onto
the border voxel, on both sides alike, so weight is conserved and constants still read back.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from bake.cache.grid import pack_keys, read_level
from bake.cache.normal_bins import read_weights
from bake.scene.noise import splitmix64, unit_float

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)  # Fibonacci hashing multiplier
_CHUNK = 1024  # points per parallel work item: amortizes the per-item scratch arrays




@njit(cache=True, inline="always")
def _slot(key, bits):
    # Multiply-shift: the top `bits` bits of key * golden, so neighbouring keys scatter.
    return np.int64((np.uint64(key) * _GOLDEN) >> np.uint64(64 - bits))


@njit(cache=True, error_model="numpy")
def build_table(keys, bits):
    """Open-addressing (linear probing) table of `keys` -> local brick index."""
    size = 1 << bits
    tk = np.full(size, -1, np.int64)
    ti = np.full(size, -1, np.int32)
    mask = size - 1
    for b in range(keys.shape[0]):
        s = _slot(keys[b], bits)
        while tk[s] != -1:
            s = (s + 1) & mask
        tk[s] = keys[b]
        ti[s] = b
    return tk, ti


@njit(cache=True, inline="always")
def _find(tk, ti, off, bits, key):
    mask = (1 << bits) - 1
    s = _slot(key, bits)
    while True:
        k = tk[off + s]
        if k == key:
            return np.int64(ti[off + s])
        if k == -1:
            return np.int64(-1)
        s = (s + 1) & mask


@njit(cache=True, inline="always")
def _axis(p, o, scale, n):
    """Lower/upper voxel-centre indices around p along one axis and the tent fraction."""
    u = (p - o) * scale - 0.5
    fl = np.floor(u)
    f = u - fl
    i0 = np.int64(fl)
    i1 = i0 + 1
    i0 = min(max(i0, 0), n - 1)
    i1 = min(max(i1, 0), n - 1)
    return i0, i1, f


@njit(cache=True, inline="always")
def _brick_range(i0, i1, f):
    """Bricks along one axis that receive weight: [lo, hi], hi - lo <= 1."""
    lo = i0 >> 3 if f < 1.0 else i1 >> 3
    hi = i1 >> 3 if f > 0.0 else i0 >> 3
    return lo, hi


@njit(cache=True, error_model="numpy")
def _point_bricks(px, py, pz, a, ox, oy, oz, size, n):
    """Brick ranges (xl, xh, yl, yh, zl, zh) a point gives weight to; xl > xh if none.

    Scalars only: arrays passed to a non-inlined function are reference counted
    atomically, which serializes parallel callers.
    """
    if not a > 0.0:
        return 1, 0, 0, 0, 0, 0
    scale = n / size
    x0, x1, fx = _axis(px, ox, scale, n)
    y0, y1, fy = _axis(py, oy, scale, n)
    z0, z1, fz = _axis(pz, oz, scale, n)
    xl, xh = _brick_range(x0, x1, fx)
    yl, yh = _brick_range(y0, y1, fy)
    zl, zh = _brick_range(z0, z1, fz)
    return xl, xh, yl, yh, zl, zh


@njit(parallel=True, cache=True, error_model="numpy")
def level_candidates(P, area, o, size, n):
    """Brick keys (with duplicates) that receive weight at the level with n voxels/axis."""
    m = P.shape[0]
    ox, oy, oz = o[0], o[1], o[2]
    counts = np.zeros(m, np.int64)
    for p in prange(m):
        xl, xh, yl, yh, zl, zh = _point_bricks(P[p, 0], P[p, 1], P[p, 2], area[p], ox, oy, oz,
                                               size, n)
        if xl <= xh:
            counts[p] = (xh - xl + 1) * (yh - yl + 1) * (zh - zl + 1)
    starts = np.empty(m + 1, np.int64)
    starts[0] = 0
    for p in range(m):
        starts[p + 1] = starts[p] + counts[p]
    out = np.empty(starts[m], np.int64)
    for p in prange(m):
        xl, xh, yl, yh, zl, zh = _point_bricks(P[p, 0], P[p, 1], P[p, 2], area[p], ox, oy, oz,
                                               size, n)
        k = starts[p]
        for bz in range(zl, zh + 1):
            for by in range(yl, yh + 1):
                for bx in range(xl, xh + 1):
                    out[k] = pack_keys(bx, by, bz)
                    k += 1
    return out


@njit(parallel=True, cache=True, error_model="numpy")
def mark_bricks(P, area, o, size, n, grid):
    """Dense occupancy (z-major, (n/8)**3 bytes) of the bricks that receive weight.

    For coarse levels this beats sorting candidates. Threads may store the same 1 to the
    same byte, which is harmless.
    """
    nb = n >> 3
    ox, oy, oz = o[0], o[1], o[2]
    for p in prange(P.shape[0]):
        xl, xh, yl, yh, zl, zh = _point_bricks(P[p, 0], P[p, 1], P[p, 2], area[p], ox, oy, oz,
                                               size, n)
        for bz in range(zl, zh + 1):
            for by in range(yl, yh + 1):
                for bx in range(xl, xh + 1):
                    grid[(bz * nb + by) * nb + bx] = 1


@njit(cache=True, inline="always")
def _corner_bricks(tk, ti, off, bits, bx, by, bz, dx, dy, dz, base, bk):
    """bk[sz*4 + sy*2 + sx] = index (minus `base`) of each distinct brick among a point's 8
    trilinear corners: one hash probe per brick (usually one), -1 where it does not exist.
    Inlined: a called helper taking arrays would serialize the threads on reference counts."""
    for sz in range(dz + 1):
        for sy in range(dy + 1):
            for sx in range(dx + 1):
                k = _find(tk, ti, off, bits, pack_keys(bx + sx, by + sy, bz + sz))
                bk[sz * 4 + sy * 2 + sx] = k - base if k >= 0 else -1


@njit(cache=True, error_model="numpy")
def _splat_level(P, area, plevel, rad, o, size, lvl, tk, ti, toff, bits, base, target, bk):
    """Tent-splat every point whose finest level plevel[p] >= lvl into level lvl; target rows
    are relative to brick `base`."""
    n = np.int64(8) << lvl
    scale = n / size
    C = rad.shape[1]
    for p in range(P.shape[0]):
        a = area[p]
        # Negative areas take a point back out (brickmap.replace_points); 0 and NaN add nothing.
        if not (a > 0.0 or a < 0.0) or plevel[p] < lvl:
            continue
        x0, x1, fx = _axis(P[p, 0], o[0], scale, n)
        y0, y1, fy = _axis(P[p, 1], o[1], scale, n)
        z0, z1, fz = _axis(P[p, 2], o[2], scale, n)
        bx, by, bz = x0 >> 3, y0 >> 3, z0 >> 3
        dx, dy, dz = (x1 >> 3) - bx, (y1 >> 3) - by, (z1 >> 3) - bz
        # A corner brick of zero weight may not exist (-1); its taps are skipped below.
        _corner_bricks(tk, ti, toff, bits, bx, by, bz, dx, dy, dz, base, bk)
        for cz in range(2):
            iz = z0 if cz == 0 else z1
            wz = 1.0 - fz if cz == 0 else fz
            for cy in range(2):
                iy = y0 if cy == 0 else y1
                wy = 1.0 - fy if cy == 0 else fy
                for cx in range(2):
                    ix = x0 if cx == 0 else x1
                    wx = 1.0 - fx if cx == 0 else fx
                    w = a * wz * wy * wx
                    b = bk[(cz & dz) * 4 + (cy & dy) * 2 + (cx & dx)]
                    if wz == 0.0 or wy == 0.0 or wx == 0.0 or b < 0:
                        continue
                    row = b * 512 + (iz & 7) * 64 + (iy & 7) * 8 + (ix & 7)
                    for c in range(C):
                        target[row, c] += w * rad[p, c]
                    target[row, C] += w


@njit(parallel=True, cache=True, error_model="numpy")
def splat_all(P, area, plevel, rad, o, size, order, data, acc64, row64, tk, ti, toff, tbits,
              boff):
    """Splat into every level, one level per parallel task (levels never share rows).

    Levels with row64[l] >= 0 accumulate in float64 (acc64, from row row64[l]): those are the
    coarse levels where many points land in each voxel and float32 sums would drift.
    """
    for k in prange(order.shape[0]):
        bk = np.empty(8, np.int64)
        lvl = order[k]
        b0 = boff[lvl]
        if row64[lvl] >= 0:
            nrows = (boff[lvl + 1] - b0) * 512
            tgt = acc64[row64[lvl] : row64[lvl] + nrows]
            _splat_level(P, area, plevel, rad, o, size, lvl, tk, ti, toff[lvl], tbits[lvl], b0,
                         tgt, bk)
        else:
            tgt32 = data[b0 * 512 : boff[lvl + 1] * 512]
            _splat_level(P, area, plevel, rad, o, size, lvl, tk, ti, toff[lvl], tbits[lvl], b0,
                         tgt32, bk)


@njit(cache=True)
def _corner_row(b, t, ix, iy, iz):
    """The data row of a trilinear corner in brick b (-1: no brick) at voxel (ix, iy, iz),
    or -1 where its weight t is 0. Scalars only: a helper taking arrays would be passed them
    with atomic reference counts, which serializes parallel callers."""
    if b < 0 or t == 0.0:
        return np.int64(-1)
    return b * 512 + (iz & 7) * 64 + (iy & 7) * 8 + (ix & 7)


@njit(cache=True)
def _weighed(row, w):
    """row, or -1 where its voxel holds no weight w."""
    return row if row >= 0 and w > 0.0 else np.int64(-1)


@njit(cache=True)
def _in(row, t):
    """A corner's weight t, or 0 where it was left out (row -1)."""
    return t if row >= 0 else 0.0


@njit(cache=True)
def _or(row, other):
    """A corner's row, or another's where it was left out (read with weight 0)."""
    return row if row >= 0 else other


@njit(cache=True, inline="always")
def _read_level(px, py, pz, lvl, o, size, data, tk, ti, off, bits, bk, acc):
    """Trilinear read of one level (its table at `off`, `bits`): fills acc (C + 1) with
    sum t*S and, last, sum t*W over the corners that hold weight; returns (sum t*W,
    coverage). The eight corners are found first, then every column is one branch-free sum
    over them (a corner left out reads an included one's row with weight 0), written once:
    summed column by column into acc corner after corner, it stored 8x as often (the
    kitchen's captured reads, one level each, interleaved in one process: 0.128 -> 0.116 us
    on one thread, 0.098 -> 0.077 us on two). The corners' helpers take scalars and are not
    inlined by numba: inlined, the two lookup kernels took twice as long to compile."""
    n = np.int64(8) << lvl
    scale = n / size
    C = data.shape[1] - 1
    x0, x1, fx = _axis(px, o[0], scale, n)
    y0, y1, fy = _axis(py, o[1], scale, n)
    z0, z1, fz = _axis(pz, o[2], scale, n)
    bx, by, bz = x0 >> 3, y0 >> 3, z0 >> 3
    dx, dy, dz = (x1 >> 3) - bx, (y1 >> 3) - by, (z1 >> 3) - bz
    # One hash probe per distinct brick among the 8 corners (usually just one).
    _corner_bricks(tk, ti, off, bits, bx, by, bz, dx, dy, dz, 0, bk)
    gx, gy, gz = 1.0 - fx, 1.0 - fy, 1.0 - fz
    t0, t1, t2, t3 = gz * gy * gx, gz * gy * fx, gz * fy * gx, gz * fy * fx
    t4, t5, t6, t7 = fz * gy * gx, fz * gy * fx, fz * fy * gx, fz * fy * fx
    # corner (cx, cy, cz)'s brick is bk[(cz & dz) * 4 + (cy & dy) * 2 + (cx & dx)]
    r0 = _corner_row(bk[0], t0, x0, y0, z0)
    r1 = _corner_row(bk[dx], t1, x1, y0, z0)
    r2 = _corner_row(bk[2 * dy], t2, x0, y1, z0)
    r3 = _corner_row(bk[2 * dy + dx], t3, x1, y1, z0)
    r4 = _corner_row(bk[4 * dz], t4, x0, y0, z1)
    r5 = _corner_row(bk[4 * dz + dx], t5, x1, y0, z1)
    r6 = _corner_row(bk[4 * dz + 2 * dy], t6, x0, y1, z1)
    r7 = _corner_row(bk[4 * dz + 2 * dy + dx], t7, x1, y1, z1)
    # (a weight is read only where its corner exists: a map may hold no brick at all)
    r0 = _weighed(r0, data[r0, C] if r0 >= 0 else 0.0)
    r1 = _weighed(r1, data[r1, C] if r1 >= 0 else 0.0)
    r2 = _weighed(r2, data[r2, C] if r2 >= 0 else 0.0)
    r3 = _weighed(r3, data[r3, C] if r3 >= 0 else 0.0)
    r4 = _weighed(r4, data[r4, C] if r4 >= 0 else 0.0)
    r5 = _weighed(r5, data[r5, C] if r5 >= 0 else 0.0)
    r6 = _weighed(r6, data[r6, C] if r6 >= 0 else 0.0)
    r7 = _weighed(r7, data[r7, C] if r7 >= 0 else 0.0)
    some = max(r0, r1, r2, r3, r4, r5, r6, r7)
    if some < 0:
        for c in range(C + 1):
            acc[c] = 0.0
        return 0.0, 0.0
    t0, t1, t2, t3 = _in(r0, t0), _in(r1, t1), _in(r2, t2), _in(r3, t3)
    t4, t5, t6, t7 = _in(r4, t4), _in(r5, t5), _in(r6, t6), _in(r7, t7)
    r0, r1, r2, r3 = _or(r0, some), _or(r1, some), _or(r2, some), _or(r3, some)
    r4, r5, r6, r7 = _or(r4, some), _or(r5, some), _or(r6, some), _or(r7, some)
    for c in range(C + 1):
        acc[c] = (t0 * data[r0, c] + t1 * data[r1, c] + t2 * data[r2, c] + t3 * data[r3, c]
                  + t4 * data[r4, c] + t5 * data[r5, c] + t6 * data[r6, c] + t7 * data[r7, c])
    return acc[C], t0 + t1 + t2 + t3 + t4 + t5 + t6 + t7


@njit(cache=True, inline="always")
def _level_pair(size, depth, r, fixed, u):
    """(l0, fr): a read blends level l0 (weight 1 - fr) and l0 + 1 (weight fr); fixed >= 0
    reads only that level. u in [0, 1): the read picks one of the two instead, l0 + 1 with
    probability fr (stochastic level selection; u < 0: the blend)."""
    if fixed >= 0:
        return np.int64(fixed), 0.0
    L = read_level(size, depth, r)
    l0 = np.int64(np.floor(L))
    fr = L - l0
    if l0 >= depth:
        return np.int64(depth), 0.0
    if u >= 0.0 and fr > 0.0:
        return (l0 + 1, 0.0) if u < fr else (l0, 0.0)
    return l0, fr


@njit(cache=True, inline="always")
def _read_uniform(i, seed):
    """Read i's uniform number for stochastic level selection (-1.0: none, seed < 0): a hash
    of its index and the seed, so the reads do not depend on the thread count."""
    if seed < 0:
        return -1.0
    return unit_float(splitmix64(np.uint64(i) * _GOLDEN + np.uint64(seed)))


@njit(cache=True, inline="always")
def _filtered_read(px, py, pz, l0, fr, depth, o, size, data, tk, ti, toff, tbits, tl, bk, acc,
                   rgb, cover, i):
    """Add one map's filtered read at P (inside its cube) to rgb[i, :] and cover[i]: levels
    l0 and l0 + 1 blended by fr, each level read trilinearly, an empty one deferring to its
    nearest non-empty ancestor. Level l's table is toff[tl + l], tbits[tl + l] (tl: where
    this map's levels start among several maps' tables, 0 for a map of its own).

    Both lookup kernels inline it at a single call site: numba passes arrays to a
    non-inlined function with atomic reference counting, which serializes the threads.
    """
    C = data.shape[1] - 1
    for step in range(2):
        blend = 1.0 - fr if step == 0 else fr
        if blend <= 0.0:
            continue
        lvl = min(l0 + step, depth)  # fr > 0 implies l0 < depth; memory safety
        while lvl >= 0:
            wsum, cov = _read_level(px, py, pz, lvl, o, size, data, tk, ti, toff[tl + lvl],
                                    tbits[tl + lvl], bk, acc)
            if wsum > 0.0:
                inv = blend / wsum
                for c in range(C):
                    v = acc[c] * inv
                    rgb[i, c] += v if np.isfinite(v) else 0.0
                cover[i] += blend * cov
                break
            lvl -= 1


# nogil: the viewer reads in a worker thread
@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def lookup_kernel(P, r, fixed, o, size, depth, data, tk, ti, toff, tbits, rgb, cover, seed):
    """Filtered reads; r has length 1 (shared) or len(P). fixed >= 0 reads only that level;
    seed >= 0: each read picks one of its two levels (`_level_pair`, `_read_uniform`)."""
    n = P.shape[0]
    C = data.shape[1] - 1
    hi_x, hi_y, hi_z = o[0] + size, o[1] + size, o[2] + size
    for chunk in prange((n + _CHUNK - 1) // _CHUNK):
        bk = np.empty(8, np.int64)
        acc = np.empty(C + 1, np.float64)
        for i in range(chunk * _CHUNK, min(n, (chunk + 1) * _CHUNK)):
            for c in range(C):
                rgb[i, c] = 0.0
            cover[i] = 0.0
            px, py, pz = np.float64(P[i, 0]), np.float64(P[i, 1]), np.float64(P[i, 2])
            # Written so NaN fails every comparison and counts as outside.
            if not (o[0] <= px <= hi_x and o[1] <= py <= hi_y and o[2] <= pz <= hi_z):
                continue
            l0, fr = _level_pair(size, depth, r[i] if r.shape[0] > 1 else r[0], fixed,
                                 _read_uniform(i, seed))
            _filtered_read(px, py, pz, l0, fr, depth, o, size, data, tk, ti, toff, tbits, 0,
                           bk, acc, rgb, cover, i)


# nogil: the viewer reads in a worker thread
@njit(parallel=True, nogil=True, cache=True, error_model="numpy")
def lookup_bins_kernel(P, r, N, o, size, depths, tl, data, tk, ti, toff, tbits, rgb, cover,
                       seed):
    """Normal-weighted filtered reads of the normal bins, all six in one pass.

    The bins are packed like one map of several maps' levels (`Brickmap` does it once): bin
    m's level l has table toff[tl[m] + l], depth depths[m]; all share the root cube (o,
    size). N has length 1 (shared) or len(P), as r. Per point: the read's bin weights w_m(N)
    (`bake.cache.normal_bins.read_weights`), then for each bin with w_m > 0 its filtered
    read (rgb_m, cov_m, rounded to float32 as a plain read's result is), summed as
    num = sum w_m cov_m rgb_m and den = sum w_m cov_m in bin order; rgb = num / den (0
    where den = 0), coverage = min(den, 1). A bin's coverage weighs its colour, so a bin
    that holds nothing near P gives way to those that do. seed >= 0: each read picks one of
    its two levels, the same choice in every bin (`_level_pair`).
    """
    n = P.shape[0]
    C = data.shape[1] - 1
    hi_x, hi_y, hi_z = o[0] + size, o[1] + size, o[2] + size
    for chunk in prange((n + _CHUNK - 1) // _CHUNK):
        bk = np.empty(8, np.int64)
        acc = np.empty(C + 1, np.float64)
        num = np.empty(C, np.float64)
        one = np.empty((1, C), np.float32)  # one bin's read, in the plain read's precision
        one_cov = np.empty(1, np.float32)
        for i in range(chunk * _CHUNK, min(n, (chunk + 1) * _CHUNK)):
            for c in range(C):
                rgb[i, c] = 0.0
            cover[i] = 0.0
            px, py, pz = np.float64(P[i, 0]), np.float64(P[i, 1]), np.float64(P[i, 2])
            if not (o[0] <= px <= hi_x and o[1] <= py <= hi_y and o[2] <= pz <= hi_z):
                continue  # (NaN too, as in lookup_kernel: every bin would read nothing)
            j = i if N.shape[0] > 1 else 0
            w = read_weights(N[j, 0], N[j, 1], N[j, 2])
            ri = r[i] if r.shape[0] > 1 else r[0]
            u = _read_uniform(i, seed)
            for c in range(C):
                num[c] = 0.0
            den = 0.0
            for m in range(len(w)):  # tl and depths have one entry per bin
                wm = w[m]
                if not wm > 0.0:
                    continue
                l0, fr = _level_pair(size, depths[m], ri, -1, u)
                for c in range(C):
                    one[0, c] = 0.0
                one_cov[0] = 0.0
                _filtered_read(px, py, pz, l0, fr, depths[m], o, size, data, tk, ti, toff,
                               tbits, tl[m], bk, acc, one, one_cov, 0)
                wc = wm * np.float64(one_cov[0])
                for c in range(C):
                    num[c] += wc * np.float64(one[0, c])
                den += wc
            if den > 0.0:
                inv_den = 1.0 / den
                for c in range(C):
                    rgb[i, c] = num[c] * inv_den
            cover[i] = min(den, 1.0)
