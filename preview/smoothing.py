"""Lobe-guided smoothing of the cached reflection term: what spatial reuse leaves, averaged
over the neighbours that see what the pixel sees.

After reuse (`preview.reuse`) the kitchen's cached error at 16 samples is still nearly all
noise (640x360, 3 seeds against traced@1024: variance 66e-6 of MSE 79e-6), 93% of it on the
scratched steel counter, where each ray lands on the lit backsplash or on an object in front
of it. Reuse reaches 3 pixels. Two pixels whose lobes point the same way from nearly the same
place integrate nearly the same directions, so each estimates the other's reflection; what
tells them apart is the mirror direction (the scratches turn it by more than the lobe's width
from one pixel to the next: a tolerance of half to one lobe width took the kitchen's MSE
x5 to x17) and parallax (a shift of P seen from a surface at distance h turns the
directions by |dP| / h).

So the filter is an edge-avoiding a-trous transform (Dammertz et al. 2010, "Edge-avoiding
A-Trous Wavelet Transform for fast Global Illumination Filtering"): `LEVELS` passes of the
5x5 B3-spline kernel with holes (steps 1, 2, 4: 29 pixels across), whose edge-stopping
weights are the reflection's own. Pixel q counts for p with weight

    h(dx) h(dy) exp(-|P_q - P_p|^2 / (2 F^2) - |R_q - R_p|^2 / (2 (KR t)^2))

- t = the narrower of the two lobes' half-widths as tangents (`Lobe.spread`), R the mirror
  directions: lobes within a few hundredths of their width of each other (a scratch's
  pixels share one, so the filter runs along the scratch);
- F = `FOOTPRINT` x t x the nearer of the two nearest kept hits (`SharedSamples.nearest`):
  an eighth of the lobe in parallax, seen from the nearest thing either pixel reflects; at
  a contact the filter shrinks to the pixel; where every kept ray missed (the environment,
  at infinity) there is no parallax;
- and, as reuse requires, the same object, normals within 25 degrees (reuse's
  `COS_NORMALS`; here the geometric normals, where reuse compares the shading ones), and
  neither off the other's tangent plane by more than its distance along it (a step, a
  crease).
Weights are normalised, so a constant reflection reads back exactly, and no pixel takes
anything from another object; a mirror lobe (t = 0), and a pixel whose rays are all traced
(sharper than trace_below), keep their own value. Averaging shifted lobes blurs the
reflection by their spread of directions: sigmas of 0.04 t and 0.125 t against a cone's own
t / 2 per axis widen it by under 4%, so what the filter averages away is mostly noise.

Measured (cache@16, 3 seeds, MSE / FLIP without -> with; kitchen 640x360 against
traced@1024, shiny and potato 320x180 against traced@256): kitchen 79.0e-6 / 0.0165 ->
62.5e-6 / 0.0152, shiny 287e-6 / 0.0211 -> 269e-6 / 0.0203, potato 1.37e-6 / 0.0033 ->
0.84e-6 / 0.0033. Tuned on the kitchen alone (F at half the footprint, KR 0.06) it took the
kitchen to 56.4e-6 but blurred the shiny objects' tight highlights in the lacquered table
(751e-6 / 0.0239) and the potato's reflection in the floor (FLIP 0.0048): one scene's
noise is another's detail. Tried and not kept: a first-order regression on the mirror
direction (the scratches are not linear in it: MSE x2.2 on the kitchen), stopping on the
values' difference over their variance (SVGF's; with it, wider constants took the kitchen
to 58.8e-6 and shiny to 250e-6 but the potato to 0.92e-6 / FLIP 0.0034). The traced
reference does not smooth by default: it is what the cache is measured against.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from bake.render.lobes import Lobe
from preview.reuse import COS_NORMALS

LEVELS = 3  # a-trous passes (steps 1, 2, 4): the cache method's default
FOOTPRINT = 0.125  # the spatial sigma over the lobe's footprint at the nearest hit
KR = 0.04  # the mirror directions' sigma, in lobe widths
_COS_NORMALS = np.float32(COS_NORMALS)  # reuse's limit, as the planes' float32
_B3 = np.array([1 / 16, 1 / 4, 3 / 8, 1 / 4, 1 / 16], np.float32)
# The kernel runs over image planes, one field each (float32), so that for each of a level's
# 25 offsets a row of pixels and its neighbours are contiguous: branch-free (masks instead
# of `if`), LLVM vectorizes the row loop (a record per pixel with the tests as branches
# took 85 ms a level on the kitchen, one thread; these planes 28-40). `_FAST` lets it
# reorder the sums.
_FAST = {"reassoc", "contract", "nsz", "arcp"}
_PX, _NG, _R, _IF, _IR, _OBJ = 0, 3, 6, 9, 10, 11
_PLANES = 12
_ONE, _ZERO = np.float32(1.0), np.float32(0.0)


@njit(cache=True, inline="always", fastmath=_FAST)
def _falloff(e):
    """exp(-e) as (1 - e/8)^8 (0 past e = 8): without a libm call per pixel, which would
    keep the loop scalar; within 0.036 of exp (at e = 1.9), and compact."""
    u = max(_ONE - np.float32(0.125) * e, _ZERO)
    u *= u
    u *= u
    return u * u


@njit(parallel=True, cache=True, fastmath=_FAST, error_model="numpy")
def _atrous(step, F, src, dst):
    """One a-trous pass with holes of `step` pixels over the planes F (`_PLANES`, H, W):
    point, geometric normal, mirror direction, 1 / (2 F^2), 1 / (2 (KR t)^2) and object (-1
    where the pixel does not take part), of the radiance src (3, H, W) into dst (3, H, W)
    where F's object is not -1."""
    H, W = F.shape[1], F.shape[2]
    centre = _B3[2] * _B3[2]
    for yy in prange(H):
        # unsigned indices: numba wraps a possibly negative signed one lane by lane, which
        # keeps LLVM from loading consecutive pixels as one vector
        y = np.uint64(yy)
        acc = np.empty((4, W), np.float32)
        for x in range(W):  # the pixel itself: its own weight, no test
            for c in range(3):
                acc[c, x] = centre * src[c, y, x]
            acc[3, x] = centre
        for j in range(5):
            if yy + (j - 2) * step < 0 or yy + (j - 2) * step >= H:
                continue
            qy = np.uint64(yy + (j - 2) * step)
            for i in range(5):
                dx = (i - 2) * step
                lo, hi = max(0, -dx), min(W, W - dx)
                if (i == 2 and j == 2) or hi <= lo:
                    continue
                kw = _B3[i] * _B3[j]
                first, qfirst = np.uint64(lo), np.uint64(lo + dx)
                for t in range(hi - lo):
                    x, qx = first + np.uint64(t), qfirst + np.uint64(t)
                    e0 = F[_PX, qy, qx] - F[_PX, y, x]
                    e1 = F[_PX + 1, qy, qx] - F[_PX + 1, y, x]
                    e2 = F[_PX + 2, qy, qx] - F[_PX + 2, y, x]
                    d2 = e0 * e0 + e1 * e1 + e2 * e2
                    nn = F[_NG, y, x] * F[_NG, qy, qx] + F[_NG + 1, y, x] * F[_NG + 1, qy, qx] \
                        + F[_NG + 2, y, x] * F[_NG + 2, qy, qx]
                    off_p = abs(e0 * F[_NG, y, x] + e1 * F[_NG + 1, y, x] + e2 * F[_NG + 2, y, x])
                    off_q = abs(e0 * F[_NG, qy, qx] + e1 * F[_NG + 1, qy, qx]
                                + e2 * F[_NG + 2, qy, qx])
                    off = max(off_p, off_q)
                    rr = _ONE - (F[_R, y, x] * F[_R, qy, qx] + F[_R + 1, y, x] * F[_R + 1, qy, qx]
                                 + F[_R + 2, y, x] * F[_R + 2, qy, qx])
                    e = d2 * max(F[_IF, y, x], F[_IF, qy, qx]) \
                        + np.float32(2.0) * max(rr, _ZERO) * max(F[_IR, y, x], F[_IR, qy, qx])
                    # q's object is -1 where it does not take part: no pixel that does has it
                    ok = (F[_OBJ, qy, qx] == F[_OBJ, y, x]) & (nn >= _COS_NORMALS) \
                        & (np.float32(2.0) * off * off <= d2)
                    w = kw * _falloff(e) * np.float32(ok)
                    acc[0, x] += w * src[0, qy, qx]
                    acc[1, x] += w * src[1, qy, qx]
                    acc[2, x] += w * src[2, qy, qx]
                    acc[3, x] += w
        for x in range(W):
            if F[_OBJ, y, x] >= _ZERO:
                for c in range(3):
                    dst[c, y, x] = acc[c, x] / acc[3, x]


@njit(parallel=True, cache=True)
def _scatter(rpix, width, P, Ng, R, inv_f, inv_r, obj, L, F, out):
    """The points' fields into their pixels of the planes F and their radiance into out."""
    for j in prange(rpix.shape[0]):
        y, x = rpix[j] // width, rpix[j] % width
        for c in range(3):
            F[_PX + c, y, x] = P[j, c]
            F[_NG + c, y, x] = Ng[j, c]
            F[_R + c, y, x] = R[j, c]
            out[c, y, x] = L[j, c]
        F[_IF, y, x], F[_IR, y, x], F[_OBJ, y, x] = inv_f[j], inv_r[j], obj[j]


def smooth(reflected, rpix, width, height, surf, lobe: Lobe, nearest, *, levels=LEVELS,
           footprint=FOOTPRINT, kr=KR, eligible=None, spread=None) -> np.ndarray:
    """The reflector pixels' reflected radiance (k, 3) smoothed (the module docstring):
    `reflected` each pixel's estimate, `rpix` the pixels (flat, row-major, in `reflected`'s
    order), `surf`/`lobe` their surface and lobe records, `nearest` (k,) the distance to each
    pixel's nearest kept hit (inf: none, all misses). `eligible` (k,) bool: the pixels that
    take part (default all); the others keep their value and lend nothing. `spread`:
    `lobe.spread()`, where the caller has it."""
    if not (footprint > 0 and kr > 0):
        raise ValueError(f"footprint and kr must be positive, got {footprint}, {kr}")
    reflected = np.asarray(reflected, np.float64)
    k = len(rpix)
    if k == 0 or levels <= 0:
        return reflected.copy()
    t = lobe.spread() if spread is None else spread
    take = np.ones(k, bool) if eligible is None else np.asarray(eligible, bool).copy()
    take &= t > 0
    # F and KR t as the reciprocals the kernel multiplies by, capped where float32 would
    # overflow, and only where the pixel takes part (a mirror lobe's t = 0 times an infinite
    # nearest hit is no number); an infinite footprint (all misses) gives 0
    f = np.where(take, footprint * t * np.where(take, nearest, 1.0), 1.0)
    with np.errstate(over="ignore", divide="ignore"):
        inv_f = np.minimum(1.0 / (2.0 * f * f), 1e30)
        inv_r = np.minimum(1.0 / (2.0 * (kr * np.where(take, t, 1.0)) ** 2), 1e30)
    # positions about the pixels' centre: float32 holds them to 6e-8 of their size
    P = np.asarray(surf.P, np.float64)
    P = P - P.mean(axis=0)
    obj = np.where(take, np.asarray(surf.obj, np.float64), -1.0)
    F = np.zeros((_PLANES, height, width), np.float32)
    F[_OBJ] = -1.0
    # two buffers the levels alternate between, zero where no pixel takes part (a weight of
    # 0 times what lies there must be 0)
    L = np.zeros((2, 3, height, width), np.float32)
    _scatter(np.asarray(rpix, np.int64), width, P, np.asarray(surf.Ng, np.float64),
             np.asarray(lobe.R, np.float64), inv_f, inv_r, obj, reflected, F, L[0])
    L[1] = L[0]
    for level in range(int(levels)):
        _atrous(1 << level, F, L[level % 2], L[(level + 1) % 2])
    y, x = np.divmod(np.asarray(rpix, np.int64), width)
    result = L[int(levels) % 2][:, y, x].T.astype(np.float64)
    # pixels that did not take part keep their value to the bit (float32 planes round it)
    result[~take] = reflected[~take]
    return result
