"""Where a cached render's error is: noise or bias, which object, how many pixels.

The report gives one RMSE per row. To know what would lower it, this splits the cache's
error over `--seeds` renders against a traced reference (made once and kept in `--out`,
as the report keeps its own) on the reflector pixels, as the report measures it:

    MSE (mean over seeds) = variance (over seeds, unbiased) + bias^2 + the reference's noise

The last two are one figure from the renders alone (the seeds' mean image against the
reference, less its variance share); the reference's own noise is known apart, from the
difference of its two independent halves (`preview.report.reference.noise_of_halves`).
What is left is the bias the reference can resolve. Then per reflector object its
pixels' share of the MSE and its variance, and how concentrated the variance is: the share
held by the noisiest 1, 5, 10 and 25% of reflector pixels (the lever for where samples go).
`--area-samples` sets the at-hit area-light points (`hit_lighting.AREA_SAMPLES`) to see
their share of the noise.

Rerun: `python -m preview.bench.noise [SCENE] [--cache FILE] [--size 320x180]
[--samples 16] [--seeds 6] [--reference-samples 1024] [--area-samples N]
[--out DIR]`. Not a test: it prints figures with the machine they ran on.
"""

from __future__ import annotations

import numpy as np

from bake.machine import describe
from bake.render import hit_lighting
from preview.bench.common import (
    add_reference_options,
    cache_bench_parser,
    load_cache_bench,
    load_reference,
)
from preview.reflect import render

SHARES = (0.01, 0.05, 0.1, 0.25)  # noisiest pixels' fractions whose variance share is printed


def decompose(images, reference, mask):
    """(mse, variance, bias2_and_reference) per reflector pixel of `images` (n, H, W, 3),
    n >= 2 seeds, against `reference` (H, W, 3), each averaged over channels: mse = variance
    + bias2_and_reference exactly (the unbiased variance over the seeds; the rest is the
    seeds' mean against the reference, less the variance's share in it)."""
    d = images[:, mask].astype(np.float64) - reference[mask].astype(np.float64)
    n = len(images)
    mse = (d ** 2).mean(axis=(0, 2))
    var = d.var(axis=0, ddof=1).mean(axis=1)
    rest = (d.mean(axis=0) ** 2).mean(axis=1) - var / n
    return mse, var, rest


def concentration(var, shares=SHARES):
    """The share of the summed `var` held by the largest `share` of its entries, per share."""
    top = np.sort(np.asarray(var, np.float64))[::-1]
    total = top.sum()
    return [float(top[: max(1, int(round(len(top) * f)))].sum() / total) if total > 0
            else 0.0 for f in shares]


def main(argv=None):
    p = cache_bench_parser("python -m preview.bench.noise", __doc__)
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--seeds", type=int, default=6)
    p.add_argument("--area-samples", type=int, default=None,
                   help="at-hit area-light points (default: hit_lighting.AREA_SAMPLES)")
    add_reference_options(p, 1024, "bench-noise")
    a = p.parse_args(argv)
    if a.seeds < 2 or a.samples < 1 or a.reference_samples < 2:
        p.error("--seeds and --reference-samples must be at least 2 (the reference's noise "
                "is its halves' difference); --samples positive")
    if a.area_samples is not None and a.area_samples < 0:
        p.error("--area-samples must not be negative")
    scene, ctx, brickmap = load_cache_bench(a)
    ref, mask, ref_noise = load_reference(a, scene, ctx)
    area = hit_lighting.AREA_SAMPLES
    try:
        if a.area_samples is not None:
            hit_lighting.AREA_SAMPLES = a.area_samples
        images = np.array([render(ctx, "cache", a.samples, brickmap=brickmap, size=a.size,
                                  seed=1 + s).image for s in range(a.seeds)])
    finally:
        hit_lighting.AREA_SAMPLES = area
    mse, var, rest = decompose(images, ref, mask)
    cp, _ = ctx.camera_pass(*a.size)
    obj = np.full(a.size[0] * a.size[1], -1)
    obj[cp.pix] = cp.surf.obj
    obj = obj.reshape(a.size[1], a.size[0])[mask]
    print(f"{a.scene.name}, {a.size[0]}x{a.size[1]}, cache@{a.samples} over {a.seeds} seeds "
          f"(area points {a.area_samples if a.area_samples is not None else area}), against "
          f"traced@{a.reference_samples}; {int(mask.sum())} reflector pixels")
    print(f"MSE {mse.mean():.4g} = variance {var.mean():.4g} + bias^2 and the reference's "
          f"noise {rest.mean():.4g}; the reference's noise alone {ref_noise:.4g} (its halves' "
          f"difference), so bias^2 {rest.mean() - ref_noise:.4g}")
    print("| object | pixels | MSE | variance | share of MSE |")
    print("|---|---:|---:|---:|---:|")
    rows = {}
    for o in np.unique(obj):
        sel = obj == o
        rows[scene.objects[o].name] = (int(sel.sum()), float(mse[sel].mean()),
                                       float(var[sel].mean()), float(mse[sel].sum() / mse.sum()))
        print(f"| {scene.objects[o].name} | {sel.sum()} | {mse[sel].mean():.4g} | "
              f"{var[sel].mean():.4g} | {mse[sel].sum() / mse.sum():.3f} |")
    held = concentration(var)
    print("variance held by the noisiest " + ", ".join(
        f"{f:.0%}: {h:.2f}" for f, h in zip(SHARES, held, strict=True)) + " of reflector pixels")
    print(f"machine: {describe()}")
    return {"mse": float(mse.mean()), "variance": float(var.mean()),
            "rest": float(rest.mean()), "reference_noise": ref_noise, "objects": rows,
            "concentration": held}


if __name__ == "__main__":
    main()
