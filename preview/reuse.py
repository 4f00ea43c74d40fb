"""Spatial reuse of reflection samples: each reflector pixel also counts its neighbours' rays.

A glossy reflection at 16 samples is noisy mostly where the lobe straddles a visibility edge
(the cup's silhouette against the wall): the cache's filter radius smooths what each ray
reads, not which object it hits. The rays of nearby pixels sample almost the same lobe, and
their hits are already paid for, so each pixel p also takes the kept samples (`SHARED` of
its s, spread evenly) of about `neighbours` pixels q around it, reconnected to its own
point (Stachowiak 2015, "Stochastic screen-space reflections"; Lumen reconstructs its
reflections the same way):

    d' = (x - P_p) / |x - P_p|      x: q's hit point (a miss keeps its direction, at infinity)
    p_q(x) = pdf_q(d_q) |x - P_p|^2 / |x - P_q|^2     q's density, over p's directions
    p_c(x) = pdf_p(d')                                 p's own lobe (cone, or GGX)

(the cosines at x are taken as equal). Weighting each reused sample by p_c / p_q alone would
be biased wherever q's lobe covers only part of p's (a scratched counter: every pixel's
mirror direction differs), since the overlap would count twice. The weights are pairwise
MIS instead (Bitterli 2022, ch. 9.1), O(K) per sample for K neighbours, with p's own s
samples as the canonical technique, counted n_c (`canonical_count`), each neighbour q's
m_q (its kept samples: pixels may have counts of their own, `preview.allocate`):

    neighbour sample x of q:  (1/K) p_c L / (m_q p_q + (n_c/K) p_c)
    own sample x:             weight w_c = (1/K) sum_q (n_c/K) p_c / (m_q p_q + (n_c/K) p_c)

These sum to one at every direction (a partition of unity), so the estimate is unbiased
where p's own samples can reach and the reconnection holds. Own samples enter as the mean of
all s minus (1/m_p) sum over the kept ones of (1 - w_c) L, so their strata stay whole; the sum
is divided by the sum of the weights (1 in expectation), so a constant reads back exactly.

What makes a neighbour unusable for p, because reconnecting assumes the segment from P_p to
x is as unoccluded as the one from P_q:
- q is another object, faces another way (N_q . N_p < cos 25 deg), or lies off p's or q's
  tangent plane by more than its distance along it (a step, a crease);
- seen from the nearest hit of either pixel, the two points are more than `BASELINE` times
  the narrower of their lobe widths apart: at a contact, where parallax between the pixels
  is large, hits and misses would swap between them;
and a sample (for every technique's density alike): x much closer to one point than the
other (|x - P_p| / |x - P_q| outside [0.8, 1.25]), or d' under p's geometric surface.

Neighbours are drawn per pair: each pixel pair {p, q} of a disk of `radius` is drawn with
probability `neighbours` / (the disk's pixel count), a hash of the pair and the seed, and
the tests above are symmetric, so q reuses p exactly when p reuses q. That halves the work:
p's samples seen from q give q's neighbour sum and p's own weights against q from the
same densities (and the other way round), so each sample is reconnected once per linked
neighbour, for both (`_pair_sums`, which reads a row of neighbours' samples as one run).
The image stays a function of the seed, not of the thread count. The
traced method does not reuse by default: it is the reference the cache is measured against.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bake.scene.noise import splitmix64, unit_float

# Pixels each pixel reuses, on average before the tests (the cache's default): all 28 of
# the disk's. Swept with the pairs evaluated once (cache@16, 320x180 against traced@256, 3
# seeds, RMSE): 16 of 28 -> all 28 took kitchen 0.0104 -> 0.0099, potato 0.00117 -> 0.00107,
# shiny 0.0178 -> 0.0153 (FLIP 1.5-2% lower) for 40% more reuse time; all 48 of radius 4
# gained little more (0.0097, 0.00107, 0.0151) for another 37%; 8 of 16 samples kept per
# pixel lost 16-38% RMSE.
NEIGHBOURS = 28
SHARED = 16  # samples per pixel offered to its neighbours (bounds the memory: k x SHARED)
RADIUS = 3.0  # pixels: the disk the neighbours come from (28 pixels)
COS_NORMALS = math.cos(math.radians(25.0))  # normals further apart: two surfaces
_PARALLAX = 1.25  # largest ratio of the two reconnection distances
# The pair kernels compute in float32 (`F`): 8 lanes to a vector where float64 has 4, and
# half the bytes to read (1.47x on the kitchen's pairs); their constants are float32 too, or
# numba would promote each expression to float64. _TINY guards divisions (float32's 1e-300 is 0)
F = np.float32
_ZERO, _ONE, _TINY = F(0.0), F(1.0), F(1e-30)
_PARALLAX2 = F(_PARALLAX * _PARALLAX)
FULL_WEIGHT_BELOW = 16  # samples: see `canonical_count`
BASELINE = 0.5  # largest |P_p - P_q| over (lobe tan x nearest hit distance)


# Each point's record as the kernels read it, one row of G (k, 19): its position, geometric
# and shading normals, lobe axis, view direction, then the lobe: cos of the cone's half-angle
# and 1 / its solid angle (a cone), or GGX's alpha^2 (GGX: G[j, _GGX] = 1).
_P, _NG, _N, _R, _WO = 0, 3, 6, 9, 12
_COS, _INV_OMEGA, _A2, _GGX = 15, 16, 17, 18


# The two inner loops run over one point's kept samples with the other point fixed, over
# arrays of one field each (`_S*` rows of S), without branches (selects instead of `if`:
# whether a sample is a miss or refused changes from one to the next): so LLVM vectorizes
# them. `_FAST` lets it reorder their sums (the image changes in the last bits only); inf and
# NaN keep their meaning.
_FAST = {"reassoc", "contract", "nsz", "arcp"}
# Each kept sample's record, one column of S (9, n): x (the hit point, or a miss's
# direction), hit (1; 0 for a miss), 1 / |x - its own point|^2 (1 for a miss; 0 for x at
# the point: refused), its density in its own point's lobe, its radiance. The reciprocal
# is taken once per sample (`_own_densities`), not once per pair it enters (`_seen_from`).
_SX, _SHIT, _SINV2, _SSRC, _SL = 0, 3, 4, 5, 6


@njit(cache=True, inline="always")
def _row(G, j):
    """Point j's record as a tuple, read once before a loop over the other point's samples."""
    return (G[j, 0], G[j, 1], G[j, 2], G[j, 3], G[j, 4], G[j, 5], G[j, 6], G[j, 7], G[j, 8],
            G[j, 9], G[j, 10], G[j, 11], G[j, 12], G[j, 13], G[j, 14], G[j, 15], G[j, 16],
            G[j, 17], G[j, 18])


@njit(cache=True, inline="always", fastmath=_FAST)
def _pdf(g, u0, u1, u2, lu):
    """Solid-angle pdf in the lobe of point record g of the direction of u (length lu > 0),
    as `bake.render.sampling`'s cone and ggx_reflect_pdf have it: the cone's test is
    u.R >= cos lu, and GGX's pdf, in the unnormalised half vector h = wo + u / lu, is
    homogeneous of degree 0 in h:
        D(h) (n.h) / (4 wo.h) = a2 |h|^4 (n.h) / (4 pi ((n.h)^2 (a2 - 1) + |h|^2)^2 (wo.h))
    and 0 where |h| < 1e-6 (d = -wo: no half vector; float32 cannot resolve a smaller one).
    Both wo and u / lu are unit, so wo.h = 1 + wo.u/lu = |h|^2 / 2 and the pdf is
    a2 |h|^2 (n.h) / (2 pi (...)^2): no wo.h to compute (and round), and the sampler's floor
    wo.h >= 1e-12 |h| never binds where |h| >= 1e-6 (a sqrt and a division saved per
    sample, 7% of the pair pass). h is made from
    the unit direction, not lu times it, so that its powers stay in float32's range at a
    contact (lu = 1e-5 m: lu^5 underflows float32)."""
    if g[_GGX] == _ZERO:
        inside = u0 * g[_R] + u1 * g[_R + 1] + u2 * g[_R + 2] >= g[_COS] * lu
        return g[_INV_OMEGA] * F(inside)
    inv = _ONE / lu
    hx, hy, hz = g[_WO] + u0 * inv, g[_WO + 1] + u1 * inv, g[_WO + 2] + u2 * inv
    hl2 = hx * hx + hy * hy + hz * hz
    hn = hx * g[_N] + hy * g[_N + 1] + hz * g[_N + 2]
    den = hn * hn * (g[_A2] - _ONE) + hl2
    pdf = g[_A2] * hl2 * hn / (F(2.0 * math.pi) * max(den * den, _TINY))
    return pdf * F((hn > _ZERO) & (hl2 >= F(1e-12)))


@njit(cache=True, inline="always", fastmath=_FAST)
def _seen_from(g, S, i):
    """Kept sample i (of some point) reconnected to the point of record g: the direction u
    from it (not normalised; a miss: its own direction), its length, and the change of
    solid-angle measure |x - P|^2 / |x - the sample's own point|^2 (a miss: 1), or 0 where
    the reconnection is refused: the two distances too unequal, or u under g's surface."""
    h = S[_SHIT, i]
    u0 = S[_SX, i] - h * g[_P]
    u1 = S[_SX + 1, i] - h * g[_P + 1]
    u2 = S[_SX + 2, i] - h * g[_P + 2]
    lj2 = u0 * u0 + u1 * u1 + u2 * u2
    jac = lj2 * S[_SINV2, i]
    ok = ((lj2 > _ZERO) & (S[_SINV2, i] > _ZERO) & (jac <= _PARALLAX2)
          & (jac * _PARALLAX2 >= _ONE)
          & (u0 * g[_NG] + u1 * g[_NG + 1] + u2 * g[_NG + 2] > _ZERO))
    return u0, u1, u2, math.sqrt(lj2), jac * F(ok)


@njit(parallel=True, cache=True)
def _own_densities(G, miss, start, S):
    """Fill the columns of S that the pass did not (`SharedSamples`: x and L are there) for
    the samples of every point j (columns start[j] to start[j + 1]): hit, 1 / |x - P_j|^2 and their
    density in j's own lobe (0 outside what the lobe's pdf says: mirrored under the surface)."""
    for j in prange(G.shape[0]):
        g = _row(G, j)
        for i in range(start[j], start[j + 1]):
            if miss[i]:
                e0, e1, e2, length = S[_SX, i], S[_SX + 1, i], S[_SX + 2, i], _ONE
                S[_SHIT, i], S[_SINV2, i] = _ZERO, _ONE
            else:
                e0, e1, e2 = S[_SX, i] - g[_P], S[_SX + 1, i] - g[_P + 1], S[_SX + 2, i] - g[_P + 2]
                d2 = e0 * e0 + e1 * e1 + e2 * e2
                S[_SHIT, i], S[_SINV2, i] = _ONE, _ONE / d2 if d2 > _ZERO else _ZERO
                length = max(math.sqrt(d2), _TINY)
            S[_SSRC, i] = _pdf(g, e0, e1, e2, length)


@njit(parallel=True, cache=True)
def _nearest_hits(P, miss, start, S, out):
    """out[j]: the distance from P[j] (less the samples' origin) to its nearest kept hit."""
    for j in prange(P.shape[0]):
        best = np.inf
        for i in range(start[j], start[j + 1]):
            if not miss[i]:
                e0, e1, e2 = S[_SX, i] - P[j, 0], S[_SX + 1, i] - P[j, 1], S[_SX + 2, i] - P[j, 2]
                best = min(best, math.sqrt(e0 * e0 + e1 * e1 + e2 * e2))
        out[j] = best


@njit(cache=True, inline="always", fastmath=_FAST)
def _seen_by(g, S, first, n, m_a, nc_a, k_a, mb, ncb, wc):
    """The n kept samples in S's columns first.. (a run of point a's neighbours, each
    sample's point b's kept count in mb and canonical count in ncb, per column) reconnected
    to point a (record g; m_a kept samples of its own): both uses the linked pair of a and b
    has for each, from one density. Returned: a's neighbour sum, sum of
    (1/K_a) p_a L / (m_b p_b + nc_a p_a) and of its weights (p_a: a's density of the
    reconnected direction, p_b: b's own, times the measure change). Added to wc (per
    column): b's own weight against a, nc_b p_b / (m_a p_a + nc_b p_b), or 1 where the
    reconnection is refused (a cannot sample it). Each technique counts its own kept
    samples: pixels of different sample counts (`preview.allocate`) reuse each other."""
    a0 = a1 = a2 = wsum = _ZERO
    ma = F(m_a)
    # an unsigned index: numba wraps a possibly negative signed one lane by lane, which
    # keeps LLVM from loading consecutive columns as one vector (3.9x slower pairs)
    base = np.uint64(first)
    for t in range(n):
        i = base + np.uint64(t)
        d0, d1, d2, lu, jac = _seen_from(g, S, i)
        pa = _pdf(g, d0, d1, d2, lu)
        src = S[_SSRC, i]
        sj = src * jac
        f = pa / (k_a * max(mb[i] * sj + nc_a * pa, _TINY)) * F((src > _ZERO) & (jac > _ZERO))
        a0 += f * S[_SL, i]
        a1 += f * S[_SL + 1, i]
        a2 += f * S[_SL + 2, i]
        wsum += f
        own = ncb[i] * sj / max(ma * pa + ncb[i] * sj, _TINY)
        wc[i] += own if jac > _ZERO else _ONE
    return a0, a1, a2, wsum


@njit(cache=True, inline="always")
def _drawn(a, b, seed, chance):
    """Whether the pixel pair {a, b} (flat indices) is drawn, with probability `chance`: a
    hash of the unordered pair and the seed, so a and b agree."""
    if chance >= 1.0:
        return True
    lo, hi = np.uint64(min(a, b)), np.uint64(max(a, b))
    h = splitmix64(splitmix64(lo * np.uint64(0x9E3779B97F4A7C15) + np.uint64(seed)) + hi)
    return unit_float(h) < chance


@njit(cache=True, inline="always")
def _linked(p, q, G, obj, eligible, spread, nearest, baseline):
    """Whether reflector pixels p and q may reuse each other's samples (the module
    docstring): the same test both ways round."""
    if not (eligible[p] and eligible[q]) or obj[q] != obj[p]:
        return False
    if (G[q, _N] * G[p, _N] + G[q, _N + 1] * G[p, _N + 1]
            + G[q, _N + 2] * G[p, _N + 2]) < COS_NORMALS:
        return False
    ex, ey, ez = G[q, _P] - G[p, _P], G[q, _P + 1] - G[p, _P + 1], G[q, _P + 2] - G[p, _P + 2]
    apart2 = ex * ex + ey * ey + ez * ez
    # off either one's tangent plane by more than along it: a step, a crease
    off_p = abs(ex * G[p, _NG] + ey * G[p, _NG + 1] + ez * G[p, _NG + 2])
    off_q = abs(ex * G[q, _NG] + ey * G[q, _NG + 1] + ez * G[q, _NG + 2])
    off2 = max(off_p, off_q) ** 2
    if off2 > apart2 - off2:
        return False
    # parallax: seen from the nearest thing either pixel reflects, the two points must
    # subtend a small part of the narrower lobe, or hits and misses swap between them
    limit = baseline * min(spread[p], spread[q]) * min(nearest[p], nearest[q])
    return apart2 <= limit * limit


@njit(parallel=True, cache=True, error_model="numpy")
def _count_links(width, height, px, py, index, G, obj, offsets, seed, chance, spread,
                 nearest, baseline, eligible, links, linked):
    """links[p]: how many pixels of the disk around p are drawn with it and linked; bit o
    of linked[p]: whether the one at offsets[o] is (the pair pass reads it, not the tests)."""
    for p in prange(px.shape[0]):
        K = 0
        bits = np.int64(0)
        for o in range(offsets.shape[0]):
            qx, qy = px[p] + offsets[o, 0], py[p] + offsets[o, 1]
            if qx < 0 or qy < 0 or qx >= width or qy >= height:
                continue
            q = index[qy * width + qx]
            if (q >= 0 and _drawn(py[p] * width + px[p], qy * width + qx, seed, chance)
                    and _linked(p, q, G, obj, eligible, spread, nearest, baseline)):
                K += 1
                bits |= np.int64(1) << o
        links[p] = K
        linked[p] = bits


@njit(parallel=True, cache=True, fastmath=_FAST, error_model="numpy")
def _pair_sums(width, height, stripe, order, index, offsets, G, start, kept, S, links, linked,
               nc, mb, ncb, sums, wc):
    """Each point a's neighbour sums (sums[a, :4]) from its linked neighbours' kept samples
    (`_seen_by`), and each neighbour's own weights against a, added to wc: every ordered
    pair once. Linked neighbours of consecutive indices (a row of the disk, within one
    object) have consecutive columns (`SharedSamples`), so they are read as one run: loops
    of tens of samples with a's record fixed, which LLVM's vectors pipeline (a loop per
    neighbour, of 4-16 samples, runs at its latency: 2.2x slower on the kitchen). A point
    writes at most `stripe` rows up or down, so stripes of that many rows three apart never
    write the same pixel: order[c] lists the stripes of colour c (-1: padding), run in
    parallel per colour; within a stripe one thread walks the pixels in order, so the sums
    do not depend on the thread count."""
    for c in range(order.shape[0]):
        for j in prange(order.shape[1]):
            s = order[c, j]
            if s < 0:
                continue
            for y in range(s * stripe, min((s + 1) * stripe, height)):
                for x in range(width):
                    a = index[y * width + x]
                    if a < 0 or links[a] == 0:
                        continue
                    g, ka = _row(G, a), F(links[a])
                    a0 = a1 = a2 = aw = 0.0  # float64, as sums: the runs add up there
                    lo = hi = -1  # the run of neighbour indices [lo, hi)
                    for o in range(offsets.shape[0] + 1):
                        b = -1
                        if o < offsets.shape[0] and (linked[a] >> o) & 1:
                            b = index[(y + offsets[o, 1]) * width + x + offsets[o, 0]]
                            if b == hi:
                                hi += 1
                                continue
                        if hi > lo:
                            r0, r1, r2, rw = _seen_by(g, S, start[lo], start[hi] - start[lo],
                                                      kept[a], nc[a], ka, mb, ncb, wc)
                            a0, a1, a2, aw = a0 + r0, a1 + r1, a2 + r2, aw + rw
                        lo, hi = (b, b + 1) if b >= 0 else (-1, -1)
                    sums[a, 0] += a0
                    sums[a, 1] += a1
                    sums[a, 2] += a2
                    sums[a, 3] += aw


@njit(parallel=True, cache=True, fastmath=_FAST, error_model="numpy")
def _finish(start, S, mean, links, sums, wc, out):
    """Each pixel's estimate from its neighbour sums and own weights (module docstring)."""
    for p in prange(mean.shape[0]):
        first, m = start[p], float(start[p + 1] - start[p])
        out[p, 0], out[p, 1], out[p, 2] = mean[p, 0], mean[p, 1], mean[p, 2]
        K = links[p]
        if K == 0:
            continue
        a0, a1, a2, wsum = sums[p, 0], sums[p, 1], sums[p, 2], sums[p, 3]
        # the own samples keep w_c = (1/K) sum_q nc p_c / (m p_q + nc p_c) of their weight
        # (1 for one outside what its lobe's pdf says, which no neighbour can take). All s
        # of them are in the mean, only the kept m are known one by one: the mean weighs
        # their average w_c and the kept ones add their deviation from it, so the strata of
        # all s stay whole (exactly (1/s) sum w_c L when all are kept)
        wbar = 0.0
        for i in range(first, start[p + 1]):
            wc[i] = wc[i] / K if S[_SSRC, i] > 0.0 else 1.0
            wbar += wc[i]
        wbar /= m
        a0, a1, a2, wsum = a0 + wbar * mean[p, 0], a1 + wbar * mean[p, 1], \
            a2 + wbar * mean[p, 2], wsum + wbar
        for i in range(first, start[p + 1]):
            f = (wc[i] - wbar) / m
            a0, a1, a2 = a0 + f * S[_SL, i], a1 + f * S[_SL + 1, i], a2 + f * S[_SL + 2, i]
        # normalised by the weights' sum (1 in expectation): a constant reads back exactly
        if wsum > 1e-6:
            out[p, 0], out[p, 1], out[p, 2] = a0 / wsum, a1 / wsum, a2 / wsum


def _stripe_order(n: int, colours: int = 3) -> np.ndarray:
    """(colours, ceil(n / colours)): stripes 0, 3, 6.. of n, then 1, 4, 7.., then 2, 5, 8..
    (-1 padding), each colour in a fixed shuffled order so that the threads' contiguous
    shares of it hold about as many reflector pixels (reflectors crowd into some rows: a
    counter, a floor)."""
    rng = np.random.default_rng(0x57121E)
    order = np.full((colours, -(-n // colours)), -1, np.int64)
    for c in range(colours):
        own = np.arange(c, n, colours)
        order[c, :len(own)] = rng.permutation(own)
    return order


def disk_offsets(radius: float) -> np.ndarray:
    """Every pixel offset (dx, dy) != 0 with dx^2 + dy^2 <= radius^2, int64 (m, 2), row by
    row. At most 63 (a pixel's links are the bits of one int64): radius <= 4."""
    r = int(np.floor(radius))
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    off = np.stack([dx.ravel(), dy.ravel()], axis=1)
    d2 = (off ** 2).sum(axis=1)
    off = off[(d2 > 0) & (d2 <= radius * radius)].astype(np.int64)
    if len(off) > 63:
        raise ValueError(f"a reuse radius of {radius} pixels has {len(off)} neighbours; "
                         "at most 63 (radius 4)")
    return off


def canonical_count(s: int) -> float:
    """The count n_c the pixel's own s samples enter the MIS weights with: s up to
    FULL_WEIGHT_BELOW samples, then s^2 / FULL_WEIGHT_BELOW. Own samples are a stratified set
    (their mean's error falls faster than 1/sqrt(s)) read with the filter radius of s samples,
    so as s grows a neighbour's few kept samples, as noisy as s's radius makes them, should
    count for less; any positive count keeps the weights a partition of unity (unbiased), and
    with this one the neighbours' share falls as 1/s."""
    s = np.asarray(s, np.float64)
    out = np.where(s <= FULL_WEIGHT_BELOW, s, s * s / FULL_WEIGHT_BELOW)
    return float(out) if out.ndim == 0 else out


class SharedSamples:
    """min(s, `shared`) of the s samples of each of k reflector pixels, spread evenly
    (`reflect_kernels.kept_slot`), kept by the reflection pass for its neighbours: radiance
    `L` (n, 3), `miss`, and `X`: the hit point less `origin` (a miss: its direction).
    `samples` is one count or one per pixel (`preview.allocate`); `kept` (k,) how many each
    pixel keeps, in rows [start[j], start[j + 1]) (`rows`), pixel after pixel with no gaps,
    so the samples of consecutive pixels are consecutive rows (the pair pass reads a row of
    neighbours as one run); `slots`, the most any pixel keeps. X and L are views of the
    columns the reuse kernel reads (S, one row per field, float32), so the pass writes them
    where they are read.
    Positions are kept relative to `origin` (the reflectors' centre) because float32 holds a
    coordinate to 6e-8 of its size: 10 km from the scene's origin that is a millimetre, a
    contact's whole reconnection."""

    def __init__(self, k: int, samples, shared: int = SHARED, origin=(0.0, 0.0, 0.0)):
        counts = np.broadcast_to(np.asarray(samples, np.int64), (int(k),))
        self.kept = np.minimum(counts, max(int(shared), 0)).astype(np.int64)
        self.start = np.zeros(int(k) + 1, np.int64)
        np.cumsum(self.kept, out=self.start[1:])
        self.slots = int(self.kept.max(initial=0)) if k else \
            min(int(np.max(samples, initial=0)), max(int(shared), 0))
        n = int(self.start[-1])
        self.S = np.zeros((9, n), F)
        self.miss = np.zeros(n, np.bool_)
        self.origin = np.asarray(origin, np.float64).reshape(3)

    def rows(self, first: int, stop: int) -> slice:
        """The rows of pixels first..stop-1."""
        return slice(int(self.start[first]), int(self.start[stop]))

    def nearest(self, P) -> np.ndarray:
        """(k,) each pixel's distance from its point P (k, 3) to its nearest kept hit (inf:
        none): where the parallax between neighbouring pixels is largest (`reuse`,
        `preview.smoothing`)."""
        out = np.empty(len(self.kept))
        rel = np.ascontiguousarray(np.asarray(P, np.float64) - self.origin, F)
        _nearest_hits(rel, self.miss, self.start, self.S, out)
        return out

    @property
    def X(self) -> np.ndarray:
        return self.S[_SX:_SX + 3].T

    @property
    def L(self) -> np.ndarray:
        return self.S[_SL:_SL + 3].T


@njit(parallel=True, cache=True)
def _fill_records(P, Ng, N, R, wo, theta, alpha, is_ggx, origin, G):
    """`point_records`' rows, in one pass over the points."""
    for j in prange(G.shape[0]):
        for c in range(3):
            G[j, _P + c] = P[j, c] - origin[c]
            G[j, _NG + c] = Ng[j, c]
            G[j, _N + c] = N[j, c]
            G[j, _R + c] = R[j, c]
            G[j, _WO + c] = wo[j, c]
        cos_max = math.cos(theta[j])
        G[j, _COS] = cos_max
        G[j, _INV_OMEGA] = 1.0 / (2.0 * math.pi * max(1.0 - cos_max, 1e-12))
        G[j, _A2] = max(alpha[j], 1e-4) ** 2
        G[j, _GGX] = is_ggx[j]


def point_records(surf, wo, lobe, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Each point's record G (k, 19) as the kernels read it (the `_P`.. columns; positions
    less `origin`, as `SharedSamples` keeps them; each float rounded once, to float32)."""
    G = np.empty((len(wo), 19), F)
    _fill_records(np.asarray(surf.P, np.float64), surf.Ng, surf.N, lobe.R, np.asarray(wo),
                  np.asarray(lobe.theta, np.float64), np.asarray(lobe.alpha, np.float64),
                  np.asarray(lobe.is_ggx, np.bool_), np.asarray(origin, np.float64).reshape(3),
                  G)
    return G


def reuse(mean, samples: SharedSamples, s, rpix, width, height, surf, wo, lobe, *,
          neighbours=NEIGHBOURS, radius=RADIUS, baseline=None, seed=0, eligible=None,
          nearest=None, spread=None):
    """Each reflector pixel's mean reflected radiance (k,3) with its neighbours' samples
    reused (the module docstring); `mean` is its own s samples' mean (s: one count, or one
    per pixel), `rpix` the pixels
    (flat, row-major), `surf`/`wo`/`lobe` their surface, view and lobe records; `eligible`
    (k,) bool, the pixels that take part (default all): a pixel whose rays are all traced
    and shaded (a lobe sharper than its trace_below) keeps its own mean, as the traced
    reference has it. `neighbours`: how many of the pixels within `radius` each pixel
    reuses on average, before the tests (each pair drawn with probability neighbours over
    the disk's pixel count; as many or more: all of them). `nearest`: `samples.nearest`
    of the pixels' points, and `spread`: `lobe.spread()`, where the caller has them."""
    k = len(rpix)
    out = np.empty((k, 3))
    if k == 0 or neighbours <= 0 or samples.slots == 0:
        out[:] = mean
        return out
    index = np.full(width * height, -1, np.int64)
    index[rpix] = np.arange(k)
    G = point_records(surf, wo, lobe, samples.origin)
    S, start, kept = samples.S, samples.start, samples.kept
    _own_densities(G, samples.miss, start, S)
    nearest = samples.nearest(surf.P) if nearest is None else nearest
    spread = lobe.spread() if spread is None else spread
    px, py = (rpix % width).astype(np.int64), (rpix // width).astype(np.int64)
    offsets = disk_offsets(radius)
    chance = min(1.0, float(neighbours) / max(len(offsets), 1))
    obj = np.ascontiguousarray(surf.obj, np.int64)
    eligible = (np.ones(k, np.bool_) if eligible is None
                else np.ascontiguousarray(eligible, np.bool_))
    baseline = float(BASELINE if baseline is None else baseline)
    seed = int(seed) & 0xFFFFFFFF
    links, linked = np.empty(k, np.int64), np.empty(k, np.int64)
    _count_links(int(width), int(height), px, py, index, G, obj, offsets, seed, chance,
                 spread, nearest, baseline, eligible, links, linked)
    nc = (canonical_count(s) / np.maximum(links, 1)).astype(F)
    # each column's point's kept and canonical counts: a run of neighbours is read per column
    mb, ncb = np.repeat(kept.astype(F), kept), np.repeat(nc, kept)
    stripe = max(1, int(np.floor(radius)))
    sums, wc = np.zeros((k, 4)), np.zeros(len(mb), F)
    _pair_sums(int(width), int(height), stripe, _stripe_order(-(-int(height) // stripe)),
               index, offsets, G, start, kept, S, links, linked, nc, mb, ncb, sums, wc)
    _finish(start, S, np.ascontiguousarray(mean, np.float64), links, sums, wc, out)
    return out

