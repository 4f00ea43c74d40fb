"""The sample allocation against the uniform count: error and time, seed by seed.

`preview.allocate` drops samples where a pilot finds a reflector quiet. Whether that pays is
a question of both error and time on the same machine in one sitting: this renders the
cache method with `--allocate uniform` and `objects` alternately over several seeds (the
allocation's pilot has the seed's random numbers, so it can decide differently per seed),
and prints per mode the mean RMSE against a traced reference (made once and kept in
`--out`, as the report keeps its own), the median reflection pass, the pilot's share and
the rays per reflector pixel.

Rerun: `python -m preview.bench.allocate [SCENE] [--cache FILE] [--size 320x180]
[--samples 16] [--seeds 6] [--reference-samples 256] [--out DIR]`. Not a test: it prints
figures with the machine they ran on.
"""

from __future__ import annotations

import statistics

import numpy as np

from bake.machine import describe
from preview.allocate import MODES
from preview.bench.common import (
    add_reference_options,
    cache_bench_parser,
    load_cache_bench,
    load_reference,
)
from preview.metrics import rmse
from preview.reflect import render


def main(argv=None):
    p = cache_bench_parser("python -m preview.bench.allocate", __doc__)
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--seeds", type=int, default=6)
    add_reference_options(p, 256, "bench-allocate")
    a = p.parse_args(argv)
    if a.seeds < 1 or a.samples < 1:
        p.error("--seeds and --samples must be positive")
    scene, ctx, brickmap = load_cache_bench(a)
    ref, mask, _noise = load_reference(a, scene, ctx)
    render(ctx, "cache", a.samples, brickmap=brickmap, size=a.size, seed=10_000)  # warm up
    rows = {m: [] for m in MODES}
    for seed in range(1, a.seeds + 1):
        for mode in MODES:
            r = render(ctx, "cache", a.samples, brickmap=brickmap, size=a.size, seed=seed,
                       allocation=mode)
            rows[mode].append((rmse(ref, r.image, mask), r.stats["seconds_reflect"],
                               r.stats["seconds_reflect_in_pilot"], r.stats["samples_mean"]))
    print(f"{a.scene.name}, {a.size[0]}x{a.size[1]}, cache@{a.samples}, {a.seeds} seeds "
          f"alternately, against traced@{a.reference_samples}")
    print("| allocation | RMSE (mean, sd) | reflection pass s (median) | pilot s | rays a pixel |")
    print("|---|---|---|---|---|")
    for mode, got in rows.items():
        e, t, pilot, n = (np.array(x) for x in zip(*got, strict=True))
        print(f"| {mode} | {e.mean():.5f} +- {e.std(ddof=1) if len(e) > 1 else 0:.5f} | "
              f"{statistics.median(t):.3f} | {statistics.median(pilot):.3f} | "
              f"{n.mean():.2f} |")
    print(f"machine: {describe()}")
    return rows


if __name__ == "__main__":
    main()
