"""Fewer samples where they matter least: a render's reflection rays shared out by a pilot.

`--samples s` asks for s reflection rays per reflector pixel. Spent uniformly, many go where
they change little: on the kitchen (640x360, cache@16, 4 seeds against traced@1024) the
tiled backsplash is half the reflector pixels and 0.3% of the image's variance, the
scratched counter the other half and 96% of it. The pass renders each reflector object at
its own count, at most s, and drops samples where they buy least: object g of P_g pixels at
n samples has variance P_g sigma_g^2 (s/n)^ALPHA (in units of a pixel's at s) and costs
P_g c_g n, so a step down the ladder n -> n' adds P_g sigma_g^2 ((s/n')^ALPHA - (s/n)^ALPHA)
of variance for P_g c_g (n - n') of time; the steps are taken cheapest-variance-per-time
first while the variance added stays within `TOLERANCE` of the image's at s (the
cost-minimising dual of Neyman's 1934 allocation: n ~ sigma / sqrt(c) under the cap).

sigma_g comes from a *pilot* before the pass (one reflector pixel in `PILOT_STRIDE`, each
with `PILOT_SAMPLES` rays of the render's own method): the spread of reflectivity times
radiance over each pilot pixel's samples, pooled over the object's pilot pixels (an object
with fewer than `MIN_PILOT` keeps s), and c_g from the share of those rays that hit
something (`ray_cost`). The pilot draws its own random numbers and none of its samples
enter the image, so each count is fixed before its pixels are sampled: no pixel's estimate
is biased at its count. Counts stay on a short ladder (`ladder`: 4, 8, 16 for s = 16), each
count being chunks of the pass of its own; an allocation that saves under `WORTH` of the
pass is dropped for the uniform count. Spatial reuse links pixels of any counts
(`preview.reuse`: each technique counts its own kept samples).

Never more than s, and per object, not per tile, because the pilot's per-sample variance
knows nothing of spatial reuse. A first version gave the noisiest 16-pixel tiles up to 4 s
(Neyman's allocation at the same budget): per tile, the variance a render measured over the
pilot's prediction spread over 0.01-0.4 on the kitchen and 0.001-1.3 on the shiny scene
(reuse had averaged the noise away in some tiles, not in others), and reuse weighs a
pixel's own samples up as s^2 / 16 above 16 samples, so a pixel given more gets less from its
neighbours: the kitchen came out 12% lower in RMSE for 5% more time, but shiny 2.7% higher
for 13-24% more; taking samples away from quiet tiles instead (this module at tile
granularity) saved 15-36% of the pass for 1.4-16% more RMSE, the variance added far beyond
TOLERANCE on shiny. Pooled over a whole object the estimate is steady and the steps down
stayed within it. ALPHA > 1 because below 16 samples the cache's filter radius widens
(r ~ 1/sqrt(n)) and reuse keeps fewer: the counter's variance was 896, 317, 135 at 4, 8, 16
samples (x1e-6), n^-1.4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

PILOT_STRIDE = 64  # one reflector pixel in this many is a pilot pixel (1 in 16: the same)
PILOT_SAMPLES = 8  # rays per pilot pixel
MIN_PILOT = 4  # pilot pixels an object needs for its own sigma
FLOOR = 4  # fewest samples a pixel is given
ALPHA = 1.5  # a pixel's variance ~ n^-ALPHA below s (measured n^-1.4: a little cautious)
# The variance the steps down may add, a share of the image's at s. Swept on the kitchen
# (`preview.bench.allocate`, 4 seeds at 640x360 against traced@256; RMSE / reflection pass
# against uniform's 0.01040 / 1.41-1.57 s): 0.02: 0.01037 / -13%; 0.05: 0.01044 / -26%;
# 0.1: 0.01058 / -23%. At 320x180 (6 seeds) 0.05 took the kitchen +1.3% / -22%, shiny
# +0.7% / -3%, and left potato uniform.
TOLERANCE = 0.05
# A ray that hits something costs 1 + HIT_COST misses (its hit read or shaded): the
# kitchen's cached pass at 640x360, moving 0.93 M of 3.15 M rays from misses to hits, took
# 0.37 s more (0.36 us a hit, 0.24 us a ray, warm, 2 cores)
HIT_COST = 1.5
# An allocation predicted to save less than this share of the pass's time is dropped for
# the uniform count (its pilot is spent; its extra chunks are not)
WORTH = 0.05
MODES = ("objects", "uniform")


@dataclass(frozen=True)
class Allocation:
    """Each reflector pixel's sample count and how it was chosen."""

    samples: np.ndarray  # (k,) int64 per reflector pixel
    groups: int  # objects it was chosen over (0: uniform)
    seconds: float  # what the pilot cost (wall)
    # the pilot's prediction of the share of the pass's cost it saves (0: none)
    saving: float = 0.0

    @classmethod
    def uniform(cls, k, s):
        return cls(np.full(k, int(s), np.int64), 0, 0.0)

    @property
    def mean(self) -> float:
        return float(self.samples.mean()) if len(self.samples) else 0.0

    def per_object(self, obj) -> dict:
        """Object index -> (least, mean, most) of its pixels' counts."""
        obj = np.asarray(obj)
        objects, inverse, _ = _objects_of(obj)
        own = {int(o): self.samples[inverse == g] for g, o in enumerate(objects)}
        return {o: (int(n.min()), float(n.mean()), int(n.max())) for o, n in own.items()}


def _objects_of(obj):
    """np.unique(obj, return_inverse=True, return_counts=True) for object indices (small
    non-negative ints) by counting, not sorting: 9 ms -> 1 ms for the kitchen's 200k pixels."""
    obj = np.asarray(obj, np.int64).ravel()
    present = np.bincount(obj)
    objects = np.flatnonzero(present)
    group = np.zeros(len(present), np.int64)
    group[objects] = np.arange(len(objects))
    return objects, group[obj], present[objects]


def ladder(s: int, floor: int | None = None) -> np.ndarray:
    """The counts a pixel may be given for s asked: min(floor, s) doubled while under s,
    and s (s = 16: 4, 8, 16). Never more than s (the module docstring says why); every
    count is a chunk of the pass of its own (fixed costs: a material's relief call, the
    at-hit set-up), so few of them. `floor` None: FLOOR, read at the call (a benchmark can
    set it; as a default argument it was read once, at import)."""
    s = int(s)
    lo = min(int(FLOOR if floor is None else floor), s)
    return np.asarray([*(lo << i for i in range(32) if lo << i < s), s], np.int64)


def variance_at(n, s):
    """The model of a pixel's variance at n samples, over its variance at s: (s/n)^ALPHA."""
    return (float(s) / np.asarray(n, np.float64)) ** ALPHA


def economise(pixels, sigma, cost, s: int, tolerance: float = TOLERANCE) -> np.ndarray:
    """Counts (m,) on `ladder(s)` for m groups of `pixels` (m,) pixels, per-sample deviations
    `sigma` (m,) and ray costs `cost` (m,): from s, the steps down that save the most cost
    per unit of variance they add, while the variance added stays within `tolerance` of
    the image's at s (the module docstring). Equal sigmas and costs move all groups alike."""
    pixels, sigma, cost = (np.asarray(x, np.float64) for x in (pixels, sigma, cost))
    if not (pixels.shape == sigma.shape == cost.shape) or (pixels < 0).any() \
            or not (np.isfinite(sigma).all() and np.isfinite(cost).all()) \
            or (sigma < 0).any() or (cost <= 0).any():
        raise ValueError("pixels, sigma and cost must be equal-length and finite; pixels and "
                         "sigma non-negative, cost positive")
    steps = ladder(s)
    top = len(steps) - 1
    out = np.full(len(pixels), top, np.int64)
    var = pixels * sigma ** 2  # each group's variance at s (in units of sigma^2 / s)
    allowed = float(tolerance) * var.sum()
    if len(pixels) == 0 or top == 0:
        return steps[out]
    if not var.sum() > 0:  # nothing varies (a constant sky): every sample beyond one lattice
        return np.full(len(pixels), steps[0], np.int64)  # of the floor's is wasted
    # every step down (group g, from steps[i + 1] to steps[i]): the variance it adds and
    # the cost it saves; along a group's ladder each step adds more per cost saved than the
    # one above it, so taking steps in that order keeps each group's steps in order
    g = np.repeat(np.arange(len(pixels)), top)
    i = np.tile(np.arange(top), len(pixels))
    added = var[g] * (variance_at(steps[i], s) - variance_at(steps[i + 1], s))
    saved = pixels[g] * cost[g] * (steps[i + 1] - steps[i])
    order = np.lexsort((-i, added / saved))  # ties (equal groups): the higher step first
    taken = order[np.cumsum(added[order]) <= allowed]
    np.subtract.at(out, g[taken], 1)
    return steps[out]


def pilot_rows(k: int, stride: int = PILOT_STRIDE) -> np.ndarray:
    """The pilot pixels among k reflector pixels (in the camera pass's raster order): every
    stride-th, so each object holds about its pixels / stride of them."""
    return np.arange(0, int(k), int(stride), dtype=np.int64)


def pixel_variance(L, reflectivity) -> np.ndarray:
    """Each pilot pixel's per-sample variance of its contribution to the image: the sample
    variance (ddof 1) of L (n, samples, 3) over its samples, channels averaged, times
    reflectivity^2 (the mean is scaled by it)."""
    L = np.asarray(L, np.float64)
    if L.shape[1] < 2:
        raise ValueError("the pilot needs at least two samples per pixel")
    return L.var(axis=1, ddof=1).mean(axis=1) * np.asarray(reflectivity, np.float64) ** 2


def ray_cost(hit_fraction) -> np.ndarray:
    """A ray's cost in units of a miss's: 1 + HIT_COST x the share of the rays that hit."""
    return 1.0 + HIT_COST * np.asarray(hit_fraction, np.float64)


def allocate(obj, s: int, pilot: np.ndarray, var: np.ndarray, cost: np.ndarray,
             seconds: float) -> Allocation:
    """Per-pixel counts for k reflector pixels of objects `obj` (k,), from the pilot
    pixels' rows `pilot`, variances `var` (`pixel_variance`) and ray costs `cost`
    (`ray_cost`): each object's sigma^2 and cost pooled over its pilot pixels, then
    `economise` over the objects with at least MIN_PILOT of them; the others keep s."""
    objects, inverse, pixels = _objects_of(obj)
    ok = np.isfinite(var) & np.isfinite(cost)
    at = inverse[pilot][ok]
    n = np.bincount(at, minlength=len(objects))
    sig2 = np.bincount(at, var[ok], minlength=len(objects)) / np.maximum(n, 1)
    c = np.bincount(at, cost[ok], minlength=len(objects)) / np.maximum(n, 1)
    measured = n >= MIN_PILOT
    counts = np.full(len(objects), int(s), np.int64)
    if measured.any():
        counts[measured] = economise(pixels[measured], np.sqrt(sig2[measured]), c[measured], s)
    c = np.where(measured, c, 1.0)
    full = (pixels * c).sum() * s
    saving = float(1.0 - (pixels * c * counts).sum() / full) if full > 0 else 0.0
    if saving < WORTH:  # too little to save for the pass's extra chunks: uniform after all
        return Allocation(np.full(len(obj), int(s), np.int64), 0, seconds, 0.0)
    return Allocation(counts[inverse].astype(np.int64), int(measured.sum()), seconds, saving)
