"""Where a cache read and the shading disagree: both at the same reflection hits.

A cached render's bias against the traced reference is the sum, over what its rays hit, of
(read - shading) at those hits. This traces the reflection rays of one reflector object's
pixels (`--object`, optionally only a band of its rows, `--rows A,B` as fractions from its
top), reads the cache at their hits as the cached pass does (the filter radius of
`--samples` rays, the rung's at-hit read) and shades the same hits as the traced pass does,
with `--shade-samples` light and AO samples so its own noise is small, then per object hit:
hits, the mean shading, the mean read, their relative difference and its share of the
reflector's pixel mean (reflectivity x the difference, over the pixels' rays). Hits in the
near field (`Scene.near_field`: the cached pass shades them too) are left out and counted.
The rays are the cached pass's stand-ins' (a groom's coarse strands): the traced reference
traces the full groom, so a groom's row compares the read with the stand-in's shading.

Measured with it (kitchen, 640x360, the pot's upper half, cache@16, 16 shading samples):
flat surfaces read within 1.2% of their shading, the pot seen in itself 17% under it (most
of the upper pot's bias), the board 34%, the pan 23%. Split further (README, "Where the bias
is, read by read"): the pot's inner floor shares its voxels and normal bin with the
counter 4 mm below, and the board's top is mixed with the counter by the filter radius.

Rerun: `python -m preview.bench.hits [SCENE] --cache FILE --object NAME [--rows 0,1]
[--size 320x180] [--samples 16] [--shade-samples 16] [--seed 1]`. Not a test: it prints
figures with the machine they ran on.
"""

from __future__ import annotations

import numpy as np

from bake.machine import describe
from bake.render.hit_lighting import pattern_seed
from bake.render.lobes import face_forward, filter_radius, reflection_lobe, trace_lobe
from bake.render.shade import shade, with_detail
from preview.bench.common import cache_bench_parser, load_cache_bench
from preview.reflect import near_field_radius, read_at_hits


def _band(text):
    a, b = (float(x) for x in text.split(","))
    if not 0.0 <= a < b <= 1.0:
        raise ValueError(text)
    return a, b


def pixels_of(ctx, size, name, band):
    """Rows of the camera pass (`Context.camera_pass`) on object `name`, within `band`
    (fractions of its rows of pixels, from its top)."""
    cp, _ = ctx.camera_pass(*size)
    names = [o.name for o in ctx.scene.objects]
    if name not in names:
        raise ValueError(f"no object {name!r}; the scene has {', '.join(names)}")
    on = np.flatnonzero(cp.surf.obj == names.index(name))
    if not len(on):
        raise ValueError(f"{name!r} covers no pixel at {size[0]}x{size[1]}")
    y = cp.pix[on] // size[0]
    lo, hi = y.min(), y.max() + 1
    keep = (y >= lo + band[0] * (hi - lo)) & (y < lo + band[1] * (hi - lo))
    return cp, on[keep]


def compare(ctx, brickmap, cp, rows, samples, shade_samples, seed):
    """{object index: (hits, shaded mean, read mean, share of the pixel mean)} at the hits
    of `samples` reflection rays from camera-pass rows `rows`, and the near-field hits."""
    scene = ctx.scene
    wo = cp.wo[rows]
    surf = face_forward(cp.surf.subset(rows), wo)
    lobe = reflection_lobe(scene, surf, wo)
    if not (lobe.reflectivity > 0).any():
        raise ValueError("those pixels show no reflection")
    rng = np.random.default_rng(seed)
    ls = trace_lobe(ctx.reflected, surf, wo, lobe, samples, rng.random((len(rows), 2)))
    hit = np.flatnonzero(ls.hits.hit)
    hs = ctx.reflected.hits_surface(ls.hits)  # the hit rows only, in order
    d, rep = ls.d[hit], ls.rep[hit]
    h = ls.hits.t[hit] * np.einsum("ij,ij->i", d, lobe.R[rep])
    far = ~(h * ls.tan_theta[hit] < near_field_radius(scene, brickmap))
    hs, d, h, rep = hs.subset(far), d[far], h[far], rep[far]
    r = filter_radius(scene.kernel, h, ls.tan_theta[hit][far], samples)
    read = read_at_hits(scene, brickmap, hs, -d, r, r / np.maximum(h, 1e-300),
                        pattern_seed(seed, 0), ls.hits.prim[hit][far], ctx.reflected)
    read = np.asarray(read, np.float64)[:, :3]
    shaded = np.asarray(shade(scene, ctx.visible, with_detail(scene, hs), -d, rng,
                              light_samples=shade_samples, ao_samples=shade_samples),
                        np.float64)
    weight = lobe.reflectivity[rep] / (len(rows) * samples)
    out = {}
    for o in np.unique(hs.obj):
        m = hs.obj == o
        out[int(o)] = (int(m.sum()), float(shaded[m].mean()), float(read[m].mean()),
                       float(((read[m] - shaded[m]).mean(axis=1) * weight[m]).sum()))
    return out, int((~far).sum())


def main(argv=None):
    p = cache_bench_parser("python -m preview.bench.hits", __doc__)
    p.add_argument("--object", required=True, help="the reflector whose pixels' rays are traced")
    p.add_argument("--rows", default="0,1", help="a band of its pixel rows, as fractions A,B")
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--shade-samples", type=int, default=16)
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args(argv)
    if a.samples < 1 or a.shade_samples < 1:
        p.error("--samples and --shade-samples must be positive")
    try:
        band = _band(a.rows)
    except ValueError:
        p.error(f"--rows must be two fractions 0 <= A < B <= 1, got {a.rows!r}")
    if a.cache is None:
        p.error("--cache is needed: the read compared is that cache's")
    scene, ctx, brickmap = load_cache_bench(a)
    try:
        cp, rows = pixels_of(ctx, a.size, a.object, band)
        got, near = compare(ctx, brickmap, cp, rows, a.samples, a.shade_samples, a.seed)
    except ValueError as e:
        p.error(str(e))
    names = [o.name for o in scene.objects]
    print(f"{a.scene.name}, {a.size[0]}x{a.size[1]}, {a.object} rows {band[0]:g}-{band[1]:g} "
          f"({len(rows)} pixels), {a.samples} rays each, shading at {a.shade_samples} light "
          f"and AO samples; {near} near-field hits left out (shaded in both)")
    print("| hit object | hits | shaded | read | read / shaded - 1 | share of the pixel mean |")
    print("|---|---:|---:|---:|---:|---:|")
    for o, (n, s, r, share) in sorted(got.items(), key=lambda kv: kv[1][3]):
        rel = r / s - 1.0 if s > 0 else float("nan")
        print(f"| {names[o]} | {n} | {s:.4f} | {r:.4f} | {rel:+.3f} | {share:+.5f} |")
    print(f"machine: {describe()}")
    return {names[o]: v for o, v in got.items()}, near


if __name__ == "__main__":
    main()
