"""Normal-aware voxels: one brickmap per normal direction bin, read by the hit's normal.

The seed paper's second known error: the filter is a voxelized sphere, so two surfaces
closer than the filter radius (the two sides of a thin wall) mix. Here every micropolygon is
splatted with weight ``area * w_k(N)`` into bin k of six axis bins (+X, -X, +Y, -Y, +Z, -Z),
``w_k(N) = max(0, N . a_k)^2``, which sums to 1 over the bins for a unit normal: the bins
partition each micropolygon's area, so the six maps' sums add up to the plain map's (and a
binned build makes the plain map as that sum, `brickmap.plain_of_bins`, not by a seventh
splat of every point).
A read with the hit's normal N weighs bin k's normalized value by ``v_k(N) * coverage_k``:
opposite faces (N and -N) share no bin, so a thin wall's sides never mix; surfaces at 90
degrees overlap only through their shared bins' small weights. The read's weights are the
splat's less a floor, ``v_k = max(0, w_k - READ_FLOOR)`` renormalized (`read_weights`):
still continuous in N (the largest w_k is at least 1/3, so the sum never vanishes), but a
bin the normal barely leans into is not read at all. An axis-aligned scene's normals are
rarely exact, (0, 1, 1e-4) weighs the Z bins 1e-8 and each such bin cost a full read: on
the kitchen's reflection hits the floor takes the bins read per hit from 2.02 to 1.30.

Each bin is a full `Brickmap` (built and read by `bake.cache.brickmap`) over the same root
cube (so levels align), sparse on its own:
a plane facing +Y stores bricks in the +Y bin only. Bytes: about (1 + 1..3) times the
plain map (points of curved or oblique surfaces land in up to three bins; 3.4x on the
kitchen, 3.1x on the slab). A read is one kernel pass that reads each bin with w_k > 0 as
the plain read reads its map (bins with w_k = 0 are skipped), so it costs about the number
of bins a normal touches times a plain read (`python -m preview.bench.brickmap --normal-bins
6 --scene SCENE`).

The weights are defined once, in `normal_weights` (one normal, scalars): it is
`register_jitable`, so the bake's `bin_weights` (through a small compiled loop) and the
brickmap's one-pass binned read (`bake.cache.kernels.lookup_bins_kernel`) compile the same
function. The viewer's GLSL keeps its own copy (`preview/viewer/shaders/brickmap.glsl`),
tested against the CPU read.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba.extending import register_jitable

AXES = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
BIN_NAMES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")  # AXES, in order
BIN_COUNTS = (0, 6)  # 0: off (the plain map only)
READ_FLOOR = 0.02  # a read skips the bins whose splat weight is at most this (`read_weights`)


@register_jitable
def normal_weights(nx, ny, nz):
    """The six bin weights (a tuple, in AXES order) of one normal (nx, ny, nz): w_k =
    max(0, N . a_k)^2 over their sum. A normal that is zero, has a NaN or inf component, or
    whose squares overflow or underflow to a zero sum weighs every bin 1/6: such a hit still
    reads the cache (as the plain map would), it just cannot pick a side.

    N . a_k is one component of N or its negation, so it is written out per axis (a general
    dot product would also turn 0 * inf into NaN); the sum runs in AXES order.
    """
    if math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nz):
        px, mx = max(nx, 0.0), max(-nx, 0.0)
        py, my = max(ny, 0.0), max(-ny, 0.0)
        pz, mz = max(nz, 0.0), max(-nz, 0.0)
        px, mx, py, my, pz, mz = px * px, mx * mx, py * py, my * my, pz * pz, mz * mz
        total = px + mx + py + my + pz + mz
        if math.isfinite(total) and total > 0.0:
            return (px / total, mx / total, py / total, my / total, pz / total, mz / total)
    s = 1.0 / 6.0
    return (s, s, s, s, s, s)


@register_jitable
def read_weights(nx, ny, nz):
    """The six weights a read at normal (nx, ny, nz) gives the bins: `normal_weights` less
    READ_FLOOR, clamped at 0, over their sum (positive: the largest weight is >= 1/6)."""
    w = normal_weights(nx, ny, nz)
    v0, v1 = max(w[0] - READ_FLOOR, 0.0), max(w[1] - READ_FLOOR, 0.0)
    v2, v3 = max(w[2] - READ_FLOOR, 0.0), max(w[3] - READ_FLOOR, 0.0)
    v4, v5 = max(w[4] - READ_FLOOR, 0.0), max(w[5] - READ_FLOOR, 0.0)
    total = v0 + v1 + v2 + v3 + v4 + v5
    return (v0 / total, v1 / total, v2 / total, v3 / total, v4 / total, v5 / total)


@njit(cache=True, error_model="numpy")
def _weights_of(N, out):
    for i in range(N.shape[0]):
        w = normal_weights(N[i, 0], N[i, 1], N[i, 2])
        for k in range(6):
            out[i, k] = w[k]


def bin_weights(N) -> np.ndarray:
    """(n, 6) bin weights of normals N (n,3), `normal_weights` of each row; rows sum to 1."""
    N = np.ascontiguousarray(np.asarray(N, dtype=np.float64).reshape(-1, 3))
    out = np.empty((N.shape[0], len(AXES)))
    _weights_of(N, out)
    return out
