"""Scaling benchmark: ``python -m preview.bench.scaling [-o DIR] [--quick]``. Not a test.

Grows the work three ways on a synthetic scene (a glossy floor reflecting a grid of
spheres, every object a built-in generator) and measures how the costs grow:

- more objects (1, 2, 4, 8, 16 spheres at a fixed dicing rate) and finer dicing (the rate
  divided by sqrt(2) per step, so micropolygons double): bake time (dice + shade + build),
  cache bytes, and the time per brickmap lookup (a fixed set of query points on the
  geometry, with filter radii spread over the finest three levels);
- higher resolution (the cache method at 16 samples, pixels x4 per step): render time.

Each series is fitted with a power law, y = a x^k, by least squares in log-log; the
exponents k are printed and written. Expected: bake time and bytes linear in micropolygons
(k ~ 1), time per lookup flat in cache size (k ~ 0), render time linear in pixels (k ~ 1).
Writes DIR/scaling.json, DIR/scaling.md and DIR/scaling.png (DIR defaults to out/scaling).
--spheres, --rate, --rates, --sizes and --lookups replace the series' steps (smoke tests run
them tiny); a fit over fewer than two distinct x is none ("-").
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bake.args import image_size, positive_int
from bake.cache.brickmap import lookup
from bake.machine import machine_info
from bake.pipeline.bakery import bake_scene
from bake.scene.load import scene_from_dict
from preview.reflect import Context, render

LOOKUPS = 400_000


def scene_dict(spheres: int, rate: float) -> dict:
    """A 3 m glossy floor, and `spheres` spheres (radius 0.25) on a grid in front of the
    camera; shading kept cheap (4 AO rays, one 4-sample area light)."""
    side = int(np.ceil(np.sqrt(spheres)))
    objects = [{"name": "floor", "generator": "plane", "params": {"width": 3.0, "depth": 3.0},
                "material": "floor"}]
    for i in range(spheres):
        gx, gz = i % side, i // side
        x = (gx - (side - 1) / 2) * 0.7
        z = -(gz - (side - 1) / 2) * 0.7
        objects.append({"name": f"ball{i}", "generator": "sphere",
                        "params": {"radius": 0.25, "subdivisions": 32},
                        "transform": {"translate": [x, 0.25, z]}, "material": "ball"})
    return {
        "scene": {"rate": rate, "ao_samples": 4, "seed": 3},
        "camera": {"position": [0.0, 1.6, 3.2], "look_at": [0.0, 0.0, 0.0], "fov": 45.0,
                   "resolution": [160, 90]},
        "environment": {"color": [0.3, 0.33, 0.36]},
        "lights": [{"type": "area", "position": [-0.5, 3.0, -0.5], "u": [1.0, 0.0, 0.0],
                    "v": [0.0, 0.0, 1.0], "intensity": 5.0, "samples": 4}],
        "materials": {"floor": {"color": [0.2, 0.2, 0.2], "reflectivity": 0.7, "cone": 12.0},
                      "ball": {"texture": {"kind": "checker", "scale": 8.0}}},
        "objects": objects,
    }


def make_scene(spheres, rate):

    return scene_from_dict(scene_dict(spheres, rate), Path(tempfile.gettempdir()) / "s.toml")


def query_points(n, spheres, rng):
    """n points on the scene's surfaces: half on the floor's centre, half on the spheres."""
    side = int(np.ceil(np.sqrt(spheres)))
    nf = n // 2
    floor = np.c_[rng.uniform(-1.2, 1.2, nf), np.zeros(nf), rng.uniform(-1.2, 1.2, nf)]
    ns = n - nf
    d = rng.normal(size=(ns, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    i = rng.integers(0, spheres, ns)
    c = np.c_[((i % side) - (side - 1) / 2) * 0.7, np.full(ns, 0.25),
              -((i // side) - (side - 1) / 2) * 0.7]
    return np.concatenate([floor, c + 0.25 * d])


def time_lookup(bm, P, rng, repeats=3):

    finest = bm.voxel_size(bm.depth)
    r = finest * 2.0 ** rng.uniform(0.0, 3.0, len(P))
    lookup(bm, P[:1000], r[:1000])  # compile / load the kernel
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        lookup(bm, P, r)
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs) / len(P)


def bake_point(spheres, rate, rng, lookups=LOOKUPS):

    scene = make_scene(spheres, rate)
    b = bake_scene(scene)
    bm = b.brickmap
    per_lookup = time_lookup(bm, query_points(lookups, spheres, rng), rng)
    return {"spheres": spheres, "rate": rate, "micropolygons": int(b.points),
            "bake_seconds": float(b.seconds["total"]),
            "seconds": {k: float(v) for k, v in b.seconds.items()},
            "bytes": int(bm.nbytes), "bricks": int(sum(bm.brick_counts())),
            "levels": len(bm.levels), "lookup_ns": per_lookup * 1e9}


def fit(x, y):
    """Exponent k and prefactor a of y = a x^k (least squares in log-log)."""
    x, y = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    if len(x) < 2 or np.ptp(x) == 0:
        return None
    k, loga = np.polyfit(x, y, 1)
    return {"exponent": float(k), "prefactor": float(np.exp(loga))}


def run(out_dir, quick=False, log=print, *, counts=None, base_rate=0.014, rates=None,
        sizes=None, lookups=LOOKUPS):
    """Every series (None: the default steps, fewer with `quick`); writes and returns the
    results."""
    rng = np.random.default_rng(5)
    if counts is None:
        counts = (1, 4, 16) if quick else (1, 2, 4, 8, 16)
    # Halving the rate puts one more level in the map (its finest voxel is the rate) and
    # multiplies micropolygons by 4; between powers of two the bytes would stay flat.
    if rates is None:
        rates = [0.028 / 2**i for i in range(3)] if quick else [0.056 / 2**i for i in range(4)]
    if sizes is None:
        sizes = [(80, 45), (160, 90), (320, 180)] + ([] if quick else [(640, 360)])

    bake_scene(make_scene(1, 0.1))  # warm up: kernels compiled or loaded before any timing
    objects = []
    for n in counts:
        objects.append(bake_point(n, base_rate, rng, lookups))
        log(f"objects {n:3d}: {objects[-1]['micropolygons']:>9,} mp, "
            f"bake {objects[-1]['bake_seconds']:.2f} s, {objects[-1]['bytes'] / 2**20:.1f} MiB, "
            f"{objects[-1]['lookup_ns']:.0f} ns/lookup")
    dicing = []
    for rate in rates:
        dicing.append(bake_point(4, float(rate), rng, lookups))
        log(f"rate {rate:.4f}: {dicing[-1]['micropolygons']:>9,} mp, "
            f"bake {dicing[-1]['bake_seconds']:.2f} s, {dicing[-1]['bytes'] / 2**20:.1f} MiB, "
            f"{dicing[-1]['lookup_ns']:.0f} ns/lookup")

    scene = make_scene(4, base_rate)
    bm = bake_scene(scene).brickmap
    ctx = Context.build(scene)
    render(ctx, "cache", 1, brickmap=bm, size=sizes[0])  # warm up
    resolution = []
    for w, h in sizes:
        runs = []
        for _ in range(2):
            t0 = time.perf_counter()
            r = render(ctx, "cache", 16, brickmap=bm, size=(w, h))
            runs.append(time.perf_counter() - t0)
        resolution.append({"width": w, "height": h, "pixels": w * h,
                           "reflector_pixels": int(r.reflector.sum()), "rays": int(r.rays),
                           "render_seconds": statistics.median(runs)})
        log(f"size {w}x{h}: cache@16 {resolution[-1]['render_seconds']:.2f} s")

    points = objects + dicing
    series = {"objects": objects, "dicing": dicing}
    mp = [p["micropolygons"] for p in points]
    fits = {
        "bake_seconds_vs_micropolygons": fit(mp, [p["bake_seconds"] for p in points]),
        "bytes_vs_micropolygons": fit(mp, [p["bytes"] for p in points]),
        **{f"{q}_vs_micropolygons_{name}": fit([p["micropolygons"] for p in pts],
                                              [p[q] for p in pts])
           for name, pts in series.items() for q in ("bake_seconds", "bytes")},
        "lookup_ns_vs_bytes": fit([p["bytes"] for p in points],
                                  [p["lookup_ns"] for p in points]),
        "render_seconds_vs_pixels": fit([r["pixels"] for r in resolution],
                                        [r["render_seconds"] for r in resolution]),
        "render_seconds_vs_reflector_pixels": fit(
            [r["reflector_pixels"] for r in resolution],
            [r["render_seconds"] for r in resolution]),
    }
    result = {"machine": machine_info(), "lookups": lookups, "objects": objects,
              "dicing": dicing, "resolution": resolution, "fits": fits}
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "scaling.json").write_text(json.dumps(result, indent=1))
    (out / "scaling.md").write_text(markdown(result))
    plot(result, out / "scaling.png")
    return result


def markdown(res) -> str:
    m = res["machine"]
    lines = ["# Scaling", "",
             f"Machine: {m['platform']}; {m['cpu']}; {m['cores']} cores; Python {m['python']}, "
             f"numpy {m['numpy']}. Lookups: {res['lookups']:,} points per timing (median of 3).",
             "", "| series | spheres | rate | micropolygons | bake (s) | MiB | bricks | "
             "ns/lookup |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name in ("objects", "dicing"):
        for p in res[name]:
            lines.append(f"| {name} | {p['spheres']} | {p['rate']:.4g} | "
                         f"{p['micropolygons']:,} | {p['bake_seconds']:.2f} | "
                         f"{p['bytes'] / 2**20:.2f} | {p['bricks']:,} | {p['lookup_ns']:.0f} |")
    lines += ["", "| size | pixels | reflector pixels | cache@16 render (s) |",
              "|---|---:|---:|---:|"]
    for r in res["resolution"]:
        lines.append(f"| {r['width']}x{r['height']} | {r['pixels']:,} | "
                     f"{r['reflector_pixels']:,} | {r['render_seconds']:.3f} |")
    lines += ["", "Power-law exponents (y = a x^k, least squares in log-log):", "",
              "| fit | k |", "|---|---:|"]
    for k, v in res["fits"].items():
        lines.append(f"| {k.replace('_', ' ')} | {v['exponent']:.3f} |" if v else f"| {k} | - |")
    return "\n".join(lines) + "\n"


def _k(fit_):
    return "no fit" if fit_ is None else f"k={fit_['exponent']:.2f}"


def plot(res, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = res["objects"] + res["dicing"]
    mp = np.array([p["micropolygons"] for p in pts])
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    for series, marker in (("objects", "o"), ("dicing", "s")):
        x = [p["micropolygons"] for p in res[series]]
        ax[0].plot(x, [p["bake_seconds"] for p in res[series]], marker, label=f"bake ({series})")
        ax[0].plot(x, [p["bytes"] / 2**20 for p in res[series]], marker, mfc="none",
                   label=f"MiB ({series})")
        ax[1].plot([p["bytes"] / 2**20 for p in res[series]],
                   [p["lookup_ns"] for p in res[series]], marker, label=series)
    f = res["fits"]
    xs = np.array([mp.min(), mp.max()])
    for key, scale, name in (("bake_seconds_vs_micropolygons", 1, "bake"),
                             ("bytes_vs_micropolygons", 2**-20, "MiB")):
        if f[key]:
            ax[0].plot(xs, scale * f[key]["prefactor"] * xs ** f[key]["exponent"], "k:", lw=0.8)
            ax[0].annotate(f"{name}: k={f[key]['exponent']:.2f}", (xs[1], scale *
                           f[key]["prefactor"] * xs[1] ** f[key]["exponent"]), fontsize=8,
                           ha="right", va="bottom")
    ax[0].set(xscale="log", yscale="log", xlabel="micropolygons", title="bake time, cache size")
    ax[1].set(xscale="log", yscale="log", xlabel="cache MiB", ylabel="ns per lookup",
              title=f"lookup ({_k(f['lookup_ns_vs_bytes'])})")
    px = [r["pixels"] for r in res["resolution"]]
    ax[2].plot(px, [r["render_seconds"] for r in res["resolution"]], "o-")
    ax[2].set(xscale="log", yscale="log", xlabel="pixels", ylabel="s",
              title=f"cache@16 render ({_k(f['render_seconds_vs_pixels'])})")
    for a in ax:
        a.grid(True, which="both", alpha=0.25)
    ax[0].legend(fontsize=7)
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _list(kind):
    def parse(text):
        return [kind(x) for x in text.split(",")]

    return parse


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m preview.bench.scaling", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", default="out/scaling")
    p.add_argument("--quick", action="store_true", help="fewer, smaller steps")
    p.add_argument("--spheres", type=_list(positive_int), default=None,
                   help="the objects series' sphere counts, e.g. 1,2,4")
    p.add_argument("--rate", type=float, default=0.014, help="the objects series' dicing rate")
    p.add_argument("--rates", type=_list(float), default=None,
                   help="the dicing series' rates (4 spheres), e.g. 0.056,0.028")
    p.add_argument("--sizes", type=_list(image_size), default=None,
                   help="the resolution series, e.g. 80x45,160x90")
    p.add_argument("--lookups", type=positive_int, default=LOOKUPS,
                   help="query points per lookup timing")
    args = p.parse_args(argv)
    res = run(args.output, quick=args.quick, counts=args.spheres, base_rate=args.rate,
              rates=args.rates, sizes=args.sizes, lookups=args.lookups)
    print(markdown(res))
    print(f"wrote {Path(args.output) / 'scaling.md'}, scaling.json, scaling.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
