"""Normal-aware voxels: one brickmap per normal direction bin, read by the hit's normal.

The seed paper's second known error: the filter is a voxelized sphere, so two surfaces
closer than the filter radius (the two sides of a thin wall) mix. Here every micropolygon is
splatted with weight ``area * w_k(N)`` into bin k of six axis bins (+X, -X, +Y, -Y, +Z, -Z),
``w_k(N) = max(0, N . a_k)^2``, which sums to 1 over the bins for a unit normal: the bins
partition each micropolygon's area, so the six maps' sums add up to the plain map's.
A read with the hit's normal N weighs bin k's normalized value by ``w_k(N) * coverage_k``:
opposite faces (N and -N) share no bin, so a thin wall's sides never mix; surfaces at 90
degrees overlap only through their shared bins' small weights.

Each bin is a full `Brickmap` (built and read by `bake.cache.brickmap`) over the same root
cube (so levels align), sparse on its own:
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
