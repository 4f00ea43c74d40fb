"""Spatial reuse of reflection samples: each reflector pixel also counts its neighbours' rays.

A glossy reflection at 16 samples is noisy mostly where the lobe straddles a visibility edge
(the cup's silhouette against the wall): the cache's filter radius smooths what each ray
reads, not which object it hits. The rays of nearby pixels sample almost the same lobe, and
their hits are already paid for, so each pixel p also takes the kept samples (`SHARED` of
its s, every stride-th) of up to `neighbours` pixels q around it, reconnected to its own
point (Stachowiak 2015, "Stochastic screen-space reflections"; Lumen reconstructs its
reflections the same way):

    d' = (x - P_p) / |x - P_p|      x: q's hit point (a miss keeps its direction, at infinity)
    p_q(x) = pdf_q(d_q) |x - P_p|^2 / |x - P_q|^2     q's density, over p's directions
    p_c(x) = pdf_p(d')                                 p's own lobe (cone, or GGX)

(the cosines at x are taken as equal). Weighting each reused sample by p_c / p_q alone would
be biased wherever q's lobe covers only part of p's (a scratched counter: every pixel's
mirror direction differs), since the overlap would count twice. The weights are pairwise
MIS instead (Bitterli 2022, ch. 9.1), O(K) per sample for K neighbours, with p's own s
samples as the canonical technique, counted n_c (`canonical_count`), each neighbour's m:

    neighbour sample x of q:  (1/K) p_c L / (m p_q + (n_c/K) p_c)
    own sample x:             weight w_c = (1/K) sum_q (n_c/K) p_c / (m p_q + (n_c/K) p_c)

These sum to one at every direction (a partition of unity), so the estimate is unbiased
where p's own samples can reach and the reconnection holds. Own samples enter as the mean of
all s minus (1/m) sum over the kept ones of (1 - w_c) L, so their strata stay whole; the sum
is divided by the sum of the weights (1 in expectation), so a constant reads back exactly.

What makes a neighbour unusable for p, because reconnecting assumes the segment from P_p to
x is as unoccluded as the one from P_q:
- q is another object, faces another way (N_q . N_p < cos 25 deg), or lies off p's tangent
  plane by more than its distance along it (a step, a crease);
- seen from the nearest hit of either pixel, the two points are more than `BASELINE` times
  p's lobe width apart: at a contact, where parallax between the pixels is large, hits and
  misses would swap between them;
and a sample (for every technique's density alike): x much closer to one point than the
other (|x - P_p| / |x - P_q| outside [0.8, 1.25]), or d' under p's geometric surface.

Neighbours are drawn per pixel from the pixels of a disk of `radius` (a run of a fixed
shuffled list from a start hashed per pixel, so no two are the same pixel and the pattern
does not show as structure); the image stays a function of the seed. The traced method does
not reuse by default: it is the reference the cache is measured against.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bake.scene.noise import splitmix64

NEIGHBOURS = 16  # pixels whose samples each pixel reuses (the cache method's default)
SHARED = 16  # samples per pixel offered to its neighbours (bounds the memory: k x SHARED)
RADIUS = 3.0  # pixels: the disk the neighbours come from
_COS_NORMALS = math.cos(math.radians(25.0))
_PARALLAX = 1.25  # largest ratio of the two reconnection distances
FULL_WEIGHT_BELOW = 16  # samples: see `neighbour_weight`
BASELINE = 0.5  # largest |P_p - P_q| over (lobe tan x nearest hit distance)


@njit(cache=True, inline="always")
def _lobe_pdf(d0, d1, d2, j, R, cos_max, N, wo, alpha, is_ggx):
    """Solid-angle pdf of direction d in point j's lobe (`bake.render.sampling`'s cone and
    ggx_reflect_pdf)."""
    if not is_ggx[j]:
        if d0 * R[j, 0] + d1 * R[j, 1] + d2 * R[j, 2] < cos_max[j]:
            return 0.0
        return 1.0 / (2.0 * math.pi * max(1.0 - cos_max[j], 1e-12))
    hx, hy, hz = wo[j, 0] + d0, wo[j, 1] + d1, wo[j, 2] + d2
    hl = math.sqrt(hx * hx + hy * hy + hz * hz)
    if hl < 1e-12:
        return 0.0
    hx, hy, hz = hx / hl, hy / hl, hz / hl
    cos_h = hx * N[j, 0] + hy * N[j, 1] + hz * N[j, 2]
    if cos_h <= 0.0:
        return 0.0
    woh = max(wo[j, 0] * hx + wo[j, 1] * hy + wo[j, 2] * hz, 1e-12)
    a2 = max(alpha[j], 1e-4) ** 2
    den = cos_h * cos_h * (a2 - 1.0) + 1.0
    return a2 / (math.pi * den * den) * cos_h / (4.0 * woh)


@njit(parallel=True, cache=True)
def _nearest_hits(P, X, miss, shared, out):
    """out[j]: the distance to point j's nearest kept hit (inf when all its kept samples
    missed)."""
    for j in prange(out.shape[0]):
        best = np.inf
        for t in range(shared):
            i = j * shared + t
            if not miss[i]:
                v0, v1, v2 = X[i, 0] - P[j, 0], X[i, 1] - P[j, 1], X[i, 2] - P[j, 2]
                best = min(best, math.sqrt(v0 * v0 + v1 * v1 + v2 * v2))
        out[j] = best


@njit(cache=True, inline="always")
def _density(j, p, x0, x1, x2, is_miss, P, Ng, R, cos_max, N, wo, alpha, is_ggx):
    """The density with which point j's lobe sends a ray to the hit point x (a miss: the
    direction x), as a density over the directions seen from point p: pdf_j(d_j) times
    |x - P_p|^2 / |x - P_j|^2 (p == j: its own pdf). 0 where the reconnection is refused
    (parallax too large, x under p's surface), so every technique's density and the weights
    built on it refuse the same rays."""
    if is_miss:
        e0, e1, e2 = x0, x1, x2
        d0, d1, d2 = x0, x1, x2
        jac = 1.0
    else:
        v0, v1, v2 = x0 - P[j, 0], x1 - P[j, 1], x2 - P[j, 2]
        lj = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        u0, u1, u2 = x0 - P[p, 0], x1 - P[p, 1], x2 - P[p, 2]
        lp = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        if lj <= 0.0 or lp <= 0.0 or lp > _PARALLAX * lj or lj > _PARALLAX * lp:
            return 0.0
        e0, e1, e2 = v0 / lj, v1 / lj, v2 / lj
        d0, d1, d2 = u0 / lp, u1 / lp, u2 / lp
        jac = (lp * lp) / (lj * lj)
    if d0 * Ng[p, 0] + d1 * Ng[p, 1] + d2 * Ng[p, 2] <= 0.0:
        return 0.0
    return _lobe_pdf(e0, e1, e2, j, R, cos_max, N, wo, alpha, is_ggx) * jac


@njit(cache=True, inline="always")
def _canonical_weight(p, i, K, nc, m, chosen, X, miss, P, Ng, R, cos_max, N, wo, alpha,
                      is_ggx):
    """w_c of p's own kept sample i: (1/K) sum over its K chosen neighbours q of
    nc p_c / (m p_q + nc p_c); 1 for a sample outside what its lobe's pdf says (mirrored
    under the surface), which no neighbour can take."""
    pc = _density(p, p, X[i, 0], X[i, 1], X[i, 2], miss[i], P, Ng, R, cos_max, N, wo, alpha,
                  is_ggx)
    if pc <= 0.0:
        return 1.0
    w = 0.0
    for a in range(K):
        pq = _density(chosen[p, a], p, X[i, 0], X[i, 1], X[i, 2], miss[i], P, Ng, R, cos_max,
                      N, wo, alpha, is_ggx)
        w += nc * pc / (m * pq + nc * pc)
    return w / K


@njit(parallel=True, cache=True)
def _reuse(width, height, px, py, index, P, Ng, N, R, wo, cos_max, alpha, is_ggx, obj, s,
           shared, X, miss, L, offsets, seed, spread, nearest, baseline, canonical, eligible,
           mean, chosen, wc, out):
    k = px.shape[0]
    n_off = offsets.shape[0]
    budget = chosen.shape[1]
    m = float(shared)
    for p in prange(k):
        out[p, 0], out[p, 1], out[p, 2] = mean[p, 0], mean[p, 1], mean[p, 2]
        if not eligible[p]:
            continue
        # this pixel's neighbours: `budget` consecutive offsets of the (shuffled) disk, from
        # a start hashed from its position and the seed; distinct, so none counts twice
        h = splitmix64(np.uint64(py[p] * width + px[p]) * np.uint64(0x9E3779B97F4A7C15)
                       + np.uint64(seed))
        start = int(h % np.uint64(n_off))
        K = 0
        for o in range(min(budget, n_off)):
            qx = px[p] + offsets[(start + o) % n_off, 0]
            qy = py[p] + offsets[(start + o) % n_off, 1]
            if qx < 0 or qy < 0 or qx >= width or qy >= height:
                continue
            q = index[qy * width + qx]
            if q < 0 or q == p or not eligible[q] or obj[q] != obj[p]:
                continue
            if N[q, 0] * N[p, 0] + N[q, 1] * N[p, 1] + N[q, 2] * N[p, 2] < _COS_NORMALS:
                continue
            ex, ey, ez = P[q, 0] - P[p, 0], P[q, 1] - P[p, 1], P[q, 2] - P[p, 2]
            off_plane = abs(ex * Ng[p, 0] + ey * Ng[p, 1] + ez * Ng[p, 2])
            apart2 = ex * ex + ey * ey + ez * ez
            if off_plane * off_plane > apart2 - off_plane * off_plane:
                continue
            # parallax: seen from the nearest thing either pixel reflects, the two points
            # must subtend a small part of p's lobe, or hits and misses swap between them
            limit = baseline * spread[p] * min(nearest[p], nearest[q])
            if apart2 > limit * limit:
                continue
            chosen[p, K] = q
            K += 1
        if K == 0:
            continue
        # pairwise MIS: n_c p_c / K against each neighbour's n_i p_i (module docstring)
        nc = canonical / K
        a0 = a1 = a2 = wsum = 0.0
        # the neighbours' samples: sum_i sum_j (1/K) p_c L / (m p_i + nc p_c)
        for a in range(K):
            q = chosen[p, a]
            for t in range(shared):
                i = q * shared + t
                pc = _density(p, p, X[i, 0], X[i, 1], X[i, 2], miss[i], P, Ng, R, cos_max,
                              N, wo, alpha, is_ggx)
                if pc <= 0.0:
                    continue
                pi = _density(q, p, X[i, 0], X[i, 1], X[i, 2], miss[i], P, Ng, R, cos_max,
                              N, wo, alpha, is_ggx)
                if pi <= 0.0:
                    continue
                f = pc / (K * (m * pi + nc * pc))
                a0, a1, a2, wsum = a0 + f * L[i, 0], a1 + f * L[i, 1], a2 + f * L[i, 2], wsum + f
        # the own samples keep w_c = (1/K) sum_q nc p_c / (m p_q + nc p_c) of their weight.
        # All s of them are in the mean, only the kept m are known one by one: the mean
        # weighs their average w_c and the kept ones add their deviation from it, so the
        # strata of all s stay whole (exactly (1/s) sum w_c L when all are kept)
        wbar = 0.0
        for t in range(shared):
            i = p * shared + t
            wc[p, t] = _canonical_weight(p, i, K, nc, m, chosen, X, miss, P, Ng, R, cos_max,
                                         N, wo, alpha, is_ggx)
            wbar += wc[p, t]
        wbar /= m
        a0, a1, a2, wsum = a0 + wbar * mean[p, 0], a1 + wbar * mean[p, 1], \
            a2 + wbar * mean[p, 2], wsum + wbar
        for t in range(shared):
            i = p * shared + t
            f = (wc[p, t] - wbar) / m
            a0, a1, a2 = a0 + f * L[i, 0], a1 + f * L[i, 1], a2 + f * L[i, 2]
        # normalised by the weights' sum (1 in expectation): a constant reads back exactly
        if wsum > 1e-6:
            out[p, 0], out[p, 1], out[p, 2] = a0 / wsum, a1 / wsum, a2 / wsum


def disk_offsets(radius: float) -> np.ndarray:
    """Every pixel offset (dx, dy) != 0 with dx^2 + dy^2 <= radius^2, int64 (m, 2), in a
    fixed shuffled order, so that any run of consecutive entries spreads over the disk."""
    r = int(np.floor(radius))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    off = np.stack([dx.ravel(), dy.ravel()], axis=1)
    d2 = (off ** 2).sum(axis=1)
    off = off[(d2 > 0) & (d2 <= radius * radius)]
    return off[np.random.default_rng(0x2E05E).permutation(len(off))].astype(np.int64)


def canonical_count(s: int) -> float:
    """The count n_c the pixel's own s samples enter the MIS weights with: s up to
    FULL_WEIGHT_BELOW samples, then s^2 / FULL_WEIGHT_BELOW. Own samples are a stratified set
    (their mean's error falls faster than 1/sqrt(s)) read with the filter radius of s samples,
    so as s grows a neighbour's few kept samples, as noisy as s's radius makes them, should
    count for less; any positive count keeps the weights a partition of unity (unbiased), and
    with this one the neighbours' share falls as 1/s."""
    s = float(s)
    return s if s <= FULL_WEIGHT_BELOW else s * s / FULL_WEIGHT_BELOW


class SharedSamples:
    """Up to `shared` of the s samples of each of k reflector pixels (every `stride`-th),
    kept by the reflection pass for its neighbours: radiance `L` (k*shared, 3), `miss`, and
    `X`: the hit point (a miss: its direction). Rows of pixel j: [j*shared, (j+1)*shared)."""

    def __init__(self, k: int, samples: int, shared: int = SHARED):
        self.stride = -(-int(samples) // max(int(shared), 1))
        self.shared = -(-int(samples) // self.stride)
        n = k * self.shared
        self.L = np.zeros((n, 3), np.float32)
        self.X = np.zeros((n, 3))
        self.miss = np.zeros(n, np.bool_)


def reuse(mean, samples: SharedSamples, s, rpix, width, height, surf, wo, lobe, *,
          neighbours=NEIGHBOURS, radius=RADIUS, baseline=None, seed=0, eligible=None):
    """Each reflector pixel's mean reflected radiance (k,3) with its neighbours' samples
    reused (the module docstring); `mean` is its own s samples' mean, `rpix` the pixels
    (flat, row-major), `surf`/`wo`/`lobe` their surface, view and lobe records; `eligible`
    (k,) bool, the pixels that take part (default all): a pixel whose rays are all traced
    and shaded (a lobe sharper than its trace_below) keeps its own mean, as the traced
    reference has it."""
    k = len(rpix)
    out = np.empty((k, 3))
    if k == 0 or neighbours <= 0 or samples.shared == 0:
        out[:] = mean
        return out
    index = np.full(width * height, -1, np.int64)
    P = np.ascontiguousarray(surf.P, np.float64)
    nearest = np.empty(k)
    _nearest_hits(P, samples.X, samples.miss, samples.shared, nearest)
    # the lobe's angular half-width as a tangent: the cone's, or about 2 alpha for GGX
    spread = np.where(lobe.is_ggx, 2.0 * lobe.alpha, np.tan(lobe.theta))
    index[rpix] = np.arange(k)
    f64 = np.ascontiguousarray
    _reuse(int(width), int(height), (rpix % width).astype(np.int64),
           (rpix // width).astype(np.int64), index, P,
           f64(surf.Ng, np.float64), f64(surf.N, np.float64), f64(lobe.R, np.float64),
           f64(wo, np.float64), np.cos(lobe.theta), f64(lobe.alpha, np.float64),
           f64(lobe.is_ggx, np.bool_), f64(surf.obj, np.int64), int(s), samples.shared,
           samples.X, samples.miss, samples.L, disk_offsets(radius),
           int(seed) & 0xFFFFFFFF, spread, nearest,
           float(BASELINE if baseline is None else baseline), canonical_count(s),
           np.ones(k, np.bool_) if eligible is None else f64(eligible, np.bool_),
           f64(mean, np.float64), np.empty((k, int(neighbours)), np.int64),
           np.empty((k, samples.shared)), out)
    return out
