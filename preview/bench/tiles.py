"""Can a render predict where its own noise is? Per-tile variance after spatial reuse.

`preview.allocate` shares samples out per reflector object because a pilot's per-sample
variance did not predict the variance left after spatial reuse tile by tile (the
allocation's module docstring: measured over predicted spread over 0.01-0.4). This asks the
question a two-pass, tile-by-tile allocation would stand on: from two independent renders
at `--low` samples (each reused as the cache method reuses), does the squared difference
of their images, averaged over a tile, predict the tile's variance at the full count?

It renders the cache method with `--allocate uniform` at each count of the ladder (`--low`
doubled up to 8x) over `--seeds` seeds; per tile of `--tile` pixels the *truth* is the
variance over seeds of each reflector pixel's reflected term (reflectivity x the mean
reflected radiance, mean over RGB), averaged over the tile's reflector pixels, at each
count; the *prediction* is the mean over the tile of (a - b)^2 / 2 for two seeds a, b at
`--low`. It prints how the prediction correlates with the truth at 2x `--low` (log-log,
over the tiles holding reflectors), how its ratio to the truth at `--low` spreads, and the
image's variance left by allocations of the ladder's counts at a mean of 2x `--low` per
reflector pixel (greedy: the largest predicted drop per added sample first, every tile at
least `--low`), driven by the truth itself (an oracle) and by the prediction (its variance
at n modelled as (low / n)^1.4), each against the uniform count, both evaluated on the truth.
The evaluation takes each tile's variance at a count from the uniform renders, so a tile
reusing neighbours of other counts, the two passes' samples and the two renders the
prediction is made from (2x `--low` rays a pixel: as many as the allocation shares out) are
not modelled: the figures bound what such an allocation could gain, they do not measure one.

Rerun: `python -m preview.bench.tiles [SCENE] [--cache FILE] [--size 320x180] [--low 8]
[--seeds 12] [--tile 4]`. Not a test: it prints figures with the machine they ran on.
"""

from __future__ import annotations

import heapq

import numpy as np

from bake.machine import describe
from preview.bench.common import cache_bench_parser, load_cache_bench
from preview.reflect import render

ALPHA = 1.4  # a tile's variance ~ n^-ALPHA between counts (`preview.allocate`'s measure)


def tile_means(a, mask, tile):
    """(..., H, W) values over reflector pixels -> (..., H/tile, W/tile) means per tile's
    reflector pixels (H and W cut to multiples of tile), and each tile's reflector count."""
    h, w = (mask.shape[0] // tile) * tile, (mask.shape[1] // tile) * tile
    m = mask[:h, :w].astype(np.float64)

    def blocks(x):
        return x.reshape(*x.shape[:-2], h // tile, tile, w // tile, tile).sum(axis=(-3, -1))

    count = blocks(m)
    return blocks(a[..., :h, :w] * m) / np.maximum(count, 1.0), count


def allocate_tiles(predicted: dict, count, ladder, mean):
    """Per tile an index into `ladder`: all start at ladder[0], then the upgrade with the
    largest predicted variance drop per added ray, while the mean rays per reflector pixel
    stay within `mean`. predicted: {n: per-tile variance per pixel}."""
    tiles = [tuple(t) for t in np.argwhere(count > 0)]
    choice = dict.fromkeys(tiles, 0)
    budget = (mean - ladder[0]) * count.sum()
    heap = []

    def offer(t):
        i = choice[t]
        if i + 1 < len(ladder):
            drop = predicted[ladder[i]][t] - predicted[ladder[i + 1]][t]
            heapq.heappush(heap, (-drop / (ladder[i + 1] - ladder[i]), t))

    for t in tiles:
        offer(t)
    while heap:
        _, t = heapq.heappop(heap)
        extra = (ladder[choice[t] + 1] - ladder[choice[t]]) * count[t]
        if extra <= budget:
            budget -= extra
            choice[t] += 1
            offer(t)
    return choice


def variance_of(choice, truth, count, ladder):
    """The image's variance (summed over reflector pixels) and mean rays of an allocation."""
    var = sum(truth[ladder[i]][t] * count[t] for t, i in choice.items())
    rays = sum(ladder[i] * count[t] for t, i in choice.items()) / count.sum()
    return float(var), float(rays)


def main(argv=None):
    p = cache_bench_parser("python -m preview.bench.tiles", __doc__)
    p.add_argument("--low", type=int, default=8)
    p.add_argument("--seeds", type=int, default=12)
    p.add_argument("--tile", type=int, default=4)
    a = p.parse_args(argv)
    if a.low < 1 or a.seeds < 2 or a.tile < 1:
        p.error("--low and --tile must be positive, --seeds at least 2")
    scene, ctx, brickmap = load_cache_bench(a)
    ladder = [a.low << i for i in range(4)]
    images, mask = {}, None
    for n in ladder:
        runs = [render(ctx, "cache", n, brickmap=brickmap, size=a.size, seed=100 + s,
                       allocation="uniform") for s in range(a.seeds)]
        images[n] = np.array([r.reflected.astype(np.float64).mean(axis=-1) for r in runs])
        mask = runs[0].reflector
    truth, count = {}, None
    for n in ladder:
        truth[n], count = tile_means(images[n].var(axis=0, ddof=1), mask, a.tile)
    low, full = ladder[0], ladder[1]
    pairs = [(2 * i, 2 * i + 1) for i in range(a.seeds // 2)]
    held = count > 0
    print("machine:", describe())
    print(f"{a.scene.name}, {a.size[0]}x{a.size[1]}, tiles of {a.tile}x{a.tile} pixels "
          f"({int(held.sum())} with reflectors), {a.seeds} seeds at each of {ladder} samples")
    uniform = variance_of(dict.fromkeys([tuple(t) for t in np.argwhere(held)], 1), truth,
                          count, ladder)[0]
    noisy = held & (truth[full] > 0)
    spread = np.percentile(np.log10(truth[full][noisy]), [10, 50, 90])
    print(f"truth at {full}: log10 variance per pixel over the {int(noisy.sum())} tiles with "
          "any, 10/50/90%: " + " / ".join(f"{x:.2f}" for x in spread))
    oracle = allocate_tiles(truth, count, ladder, full)
    v, rays = variance_of(oracle, truth, count, ladder)
    print(f"oracle allocation at a mean of {full}: {v / uniform:.3f} of uniform's variance "
          f"({rays:.2f} rays a pixel)")
    rows = []
    for s0, s1 in pairs:
        pred, _ = tile_means((images[low][s0] - images[low][s1]) ** 2 / 2, mask, a.tile)
        # (logs over the tiles where both are positive: a tile of lobes sharper than their
        # trace_below is shaded as the reference is, the same at every seed, variance 0)
        both = held & (pred > 0) & (truth[full] > 0) & (truth[low] > 0)
        lp, lt = np.log10(pred[both]), np.log10(truth[full][both])
        corr = float(np.corrcoef(lp, lt)[0, 1]) if len(lp) > 1 else float("nan")
        ratio = lp - np.log10(truth[low][both])
        model = {n: pred * (low / n) ** ALPHA for n in ladder}
        v, rays = variance_of(allocate_tiles(model, count, ladder, full), truth, count, ladder)
        rows.append((corr, *np.percentile(ratio, [10, 50, 90]), v / uniform, rays))
        print(f"seeds {s0},{s1}: corr(log prediction, log truth at {full}) {corr:.3f}; "
              f"log10 prediction / truth at {low}, 10/50/90%: "
              f"{rows[-1][1]:.2f} / {rows[-1][2]:.2f} / {rows[-1][3]:.2f}; allocation from it: "
              f"{v / uniform:.3f} of uniform's variance ({rays:.2f} rays a pixel)")
    return rows


if __name__ == "__main__":
    main()
