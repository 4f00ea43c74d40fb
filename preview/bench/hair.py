"""Grooms: trace time, memory and error of the cached reflection at reflection granularity
g = 1, 0.5 and 0.1 (the seed paper's section 2.1), on assets/fur.toml.

    python -m preview.bench.hair [--scene assets/fur.toml] [--samples 16] [--repeats 3]

One bake (the full groom, as every granularity bakes it) serves every g: only the geometry
reflection rays trace changes. Per g: the reflection geometry's triangles and bytes (the
float32 vertices and int32 faces embree is given; its BVH, which embreex does not report,
grows with the triangles too), the median seconds inside embree for the reflection rays and of the
whole cached render, and the error against g = 1 (same cache, same seed): relative RMSE on
the reflector pixels whose reflection shows fur, and on every reflector pixel. For scale it
also prints the g = 1 render against itself with another seed (the sampling noise).
"""

from __future__ import annotations

import argparse
import copy
import statistics
from pathlib import Path

import numpy as np

from bake.machine import describe
from bake.pipeline.bakery import bake_scene
from bake.render.geometry import Geometry, reflection_geometry
from bake.scene.load import load_scene, scene_from_dict, tomllib
from preview.metrics import rmse
from preview.reflect import Context, render

ROOT = Path(__file__).resolve().parents[2]


def _scene(data, path, g):
    d = copy.deepcopy(data)
    for groom in d.get("grooms", []):
        groom["reflection_granularity"] = g
    return scene_from_dict(d, path)


def _context(scene):
    visible = Geometry(scene)
    ids = reflection_geometry(scene, visible).object_ids
    reflected = Geometry(scene, ids)  # its own, even where it could share `visible`
    return Context(scene, visible, reflected)


def _timed(ctx, samples, bm, repeats, seed=0):
    embree, total, img = [], [], None
    for _ in range(repeats):
        s0 = ctx.reflected.tracer.seconds
        r = render(ctx, "cache", samples, brickmap=bm, seed=seed)
        embree.append(ctx.reflected.tracer.seconds - s0)
        total.append(r.seconds)
        img = r
    return img, statistics.median(embree), statistics.median(total)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "assets" / "fur.toml"))
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    path = Path(args.scene)
    data = tomllib.loads(path.read_text())
    print(f"machine: {describe()}")
    print(f"scene: {path}, {args.samples} samples, median of {args.repeats} renders")
    full = load_scene(path)
    strands = sum(len(o.hair.strands) for o in full.objects
                  if o.hair is not None and "bake" in o.visibility)
    b = bake_scene(_scene(data, path, 1.0))
    print(f"bake (full groom, {strands} strands): {b.points} points, "
          f"{b.seconds['total']:.2f} s")
    rows, ref, mask = [], None, None
    for g in (1.0, 0.5, 0.1):
        scene = _scene(data, path, g)
        ctx = _context(scene)
        groom = [i for i in ctx.reflected.object_ids if scene.objects[i].hair is not None]
        tris = sum(len(scene.objects[i].faces) for i in groom)
        nbytes = sum(len(scene.objects[i].vertices) * 12 + len(scene.objects[i].faces) * 12
                     for i in groom)
        img, embree, total = _timed(ctx, args.samples, b.brickmap, args.repeats)
        if ref is None:
            ref = img
            others = [i for i in ctx.reflected.object_ids if scene.objects[i].hair is None]
            bare = Context(scene, ctx.visible, Geometry(scene, others))
            no_fur = render(bare, "cache", args.samples, brickmap=b.brickmap).image
            mask = ref.reflector & (np.abs(no_fur - ref.image).max(axis=2) > 1e-3)
            scale = float(ref.image[mask].mean())
            scale_all = float(ref.image[ref.reflector].mean())
            noise = rmse(ref.image, render(ctx, "cache", args.samples, brickmap=b.brickmap,
                                           seed=1).image, mask) / scale
            bare_err = rmse(ref.image, no_fur, mask) / scale
        err = rmse(ref.image, img.image, mask) / scale
        err_all = rmse(ref.image, img.image, ref.reflector) / scale_all
        rows.append((g, tris, nbytes, embree, total, err, err_all))
    print(f"\n{'g':>5} {'triangles':>10} {'MB (V+F)':>9} {'embree s':>9} "
          f"{'render s':>9} {'rel RMSE fur px':>16} {'all refl px':>12}")
    for g, tris, nbytes, embree, total, err, err_all in rows:
        print(f"{g:5.2f} {tris:10d} {nbytes / 1e6:9.2f} {embree:9.3f} "
              f"{total:9.3f} {err:16.4f} {err_all:12.4f}")
    print(f"\nfor scale, on the {int(mask.sum())} fur pixels: another seed at g = 1 "
          f"{noise:.4f}; no fur in the reflection rays {bare_err:.4f}")


if __name__ == "__main__":
    main()
