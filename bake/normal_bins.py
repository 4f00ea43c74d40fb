"""Normal-aware voxels: one brickmap per normal direction bin, read by the hit's normal.

The seed paper's second known error: the filter is a voxelized sphere, so two surfaces
closer than the filter radius (the two sides of a thin wall) mix. Here every micropolygon is
splatted with weight ``area * w_k(N)`` into bin k of six axis bins (+X, -X, +Y, -Y, +Z, -Z),
``w_k(N) = max(0, N . a_k)^2``, which sums to 1 over the bins for a unit normal: the bins
partition each micropolygon's area, so the six maps' sums add up to the plain map's.
A read with the hit's normal N weighs bin k's normalized value by ``w_k(N) * coverage_k``:
opposite faces (N and -N) share no bin, so a thin wall's sides never mix; surfaces at 90
degrees overlap only through their shared bins' small weights.

Each bin is a full `Brickmap` over the same root cube (so levels align), sparse on its own:
a plane facing +Y stores bricks in the +Y bin only. Bytes: about (1 + 1..3) times the
plain map (points of curved or oblique surfaces land in up to three bins), and a read costs
at most three level reads of the plain map's cost (bins with w_k = 0 are skipped).
"""

from __future__ import annotations

import numpy as np

AXES = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
BIN_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")  # AXES, in order
BIN_COUNTS = (0, 6)  # 0: off (the plain map only)


def bin_weights(N) -> np.ndarray:
    """(n, 6) bin weights of normals N (n,3); rows sum to 1 (a zero normal, or one with a NaN
    or inf component: 1/6 each)."""
    N = np.asarray(N, dtype=np.float64).reshape(-1, 3)
    with np.errstate(invalid="ignore", over="ignore"):  # NaN or inf components: 1/6 each
        w = np.maximum(N @ AXES.T, 0.0) ** 2
    total = w.sum(axis=1, keepdims=True)
    good = np.isfinite(total) & (total > 0)
    return np.where(good, w / np.where(good, total, 1.0), 1.0 / 6.0)


def build_bins(P, area, radiance, N, finest_voxel, origin, size, point_size=None):
    """Six brickmaps over the cube (origin, size), bin k splatted with area * w_k(N)."""
    from bake.brickmap import build_brickmap

    w = bin_weights(N)
    cube = (np.asarray(origin, np.float64), float(size))
    maps = []
    for k in range(len(AXES)):
        sel = np.flatnonzero(w[:, k] > 0)
        ps = None if point_size is None else np.asarray(point_size)[sel]
        maps.append(build_brickmap(np.asarray(P)[sel], np.asarray(area)[sel] * w[sel, k],
                                   np.asarray(radiance)[sel], finest_voxel, cube=cube,
                                   point_size=ps))
    return maps


def lookup_bins(bins, P, r, N, read):
    """Normal-weighted read of the bin maps; `read(map, P, r)` is the plain filtered read."""
    P = np.asarray(P, dtype=np.float64)
    lead = P.shape[:-1]
    flat = P.reshape(-1, 3)
    n = flat.shape[0]
    r = np.asarray(r, dtype=np.float64)
    r = np.broadcast_to(r.reshape(1) if r.size == 1 else r.reshape(-1), (n,))
    w = bin_weights(np.broadcast_to(np.asarray(N, np.float64).reshape(-1, 3), (n, 3)))
    C = bins[0].channels
    num = np.zeros((n, C))
    den = np.zeros(n)
    for k, m in enumerate(bins):
        sel = np.flatnonzero(w[:, k] > 0)
        if not len(sel) or not any(m.brick_counts()):
            continue
        rgb, cov = read(m, flat[sel], np.ascontiguousarray(r[sel]))
        wk = w[sel, k] * cov
        num[sel] += wk[:, None] * rgb
        den[sel] += wk
    rgb = np.where(den[:, None] > 0, num / np.where(den > 0, den, 1.0)[:, None], 0.0)
    return (rgb.astype(np.float32).reshape(*lead, C),
            np.minimum(den, 1.0).astype(np.float32).reshape(lead))
