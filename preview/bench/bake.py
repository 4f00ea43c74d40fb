"""Bake benchmark: dicing, shading and build throughput, lookups per second, storage, and
the need-driven bake against a uniform one at their errors against the traced reference.

Rerun: `python -m preview.bench.bake [SCENE] [--size WxH] [--reference-samples N]`.
Not a test: it prints figures with the machine they ran on.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bake.args import image_size
from bake.cache.brickmap import lookup
from bake.machine import describe
from bake.pipeline.bakery import bake_scene
from bake.pipeline.need import estimate_need
from bake.render.geometry import Geometry
from bake.render.lobes import camera_rays
from bake.scene.load import load_scene
from preview.metrics import rmse
from preview.reflect import Context, render

DEFAULT = Path(__file__).resolve().parents[2] / "assets" / "kitchen.toml"


def lookups_per_second(bm, P, repeats=3):
    rng = np.random.default_rng(1)
    r = rng.uniform(bm.voxel_size(bm.depth), bm.voxel_size(max(bm.depth - 3, 0)), len(P))
    lookup(bm, P[:1000], r[:1000])  # compiled already; first touch of the tables
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        lookup(bm, P, r)
        best = min(best, time.perf_counter() - t0)
    return len(P) / best


def storage(bm):
    voxels = sum(len(level.keys) for level in bm.levels) * 512
    filled = sum(int((level.data[..., -1] > 0).sum()) for level in bm.levels)
    dense = (8 << bm.depth) ** 3 * bm.levels[0].data.shape[-1] * 4
    return {"bytes": bm.nbytes, "voxels": voxels, "filled_voxels": filled,
            "bytes_per_voxel": bm.nbytes / voxels, "bytes_per_filled_voxel": bm.nbytes / filled,
            "dense_finest_bytes": dense, "dense_ratio": dense / bm.nbytes}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("scene", nargs="?", default=str(DEFAULT))
    p.add_argument("--size", type=image_size, default=(320, 180))
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--reference-samples", type=int, default=256)
    args = p.parse_args(argv)
    scene = load_scene(args.scene)
    geo = Geometry(scene)
    bake_scene(scene, rate=scene.rate * 8, geometry=geo)  # compile every kernel first
    print(f"machine: {describe()}")
    print(f"scene: {args.scene}, rate {scene.rate}")
    uniform = bake_scene(scene, geometry=geo)
    s = uniform.seconds
    print(f"uniform bake: {uniform.points} points; dice {s['dice']:.2f} s, shade "
          f"{s['shade']:.2f} s, build {s['build']:.2f} s, total {s['total']:.2f} s")
    print(f"  dice+shade {uniform.points / (s['dice'] + s['shade']) / 1e3:.0f} k points/s, "
          f"build {uniform.points / s['build'] / 1e6:.2f} M points/s")
    st = storage(uniform.brickmap)
    print(f"  brickmap {st['bytes'] / 2**20:.1f} MiB in {sum(uniform.brickmap.brick_counts())} "
          f"bricks ({uniform.brickmap.brick_counts()}), {st['bytes_per_voxel']:.0f} B per "
          f"stored voxel, {st['bytes_per_filled_voxel']:.0f} B per non-empty voxel; a dense "
          f"grid of the finest level would be {st['dense_ratio']:.0f}x larger")
    ctx = Context.build(scene)
    O_hits = np.tile(ctx.visible.hits_surface(ctx.visible.tracer.intersect(
        *_rays_for_lookups(scene))).P, (4, 1))
    print(f"  lookups: {lookups_per_second(uniform.brickmap, O_hits) / 1e6:.2f} M/s "
          f"({len(O_hits)} surface points, radii over the 4 finest levels, 2 levels each)")
    t0 = time.perf_counter()
    need = estimate_need(scene, geo)
    t_need = time.perf_counter() - t0
    needed = bake_scene(scene, geometry=geo, need=need)
    ref = render(ctx, "traced", args.reference_samples, size=args.size, seed=99)
    m = ref.reflector
    rows = []
    for name, res in (("uniform", uniform), ("need", needed)):
        img = render(ctx, "cache", args.samples, brickmap=res.brickmap, size=args.size)
        rows.append((name, res.points, res.brickmap.nbytes, res.seconds["total"],
                     rmse(ref.image, img.image, m)))
    traced = render(ctx, "traced", args.samples, size=args.size)
    print(f"need estimate: {need.rays} rays in {t_need:.2f} s; objects: "
          f"{[scene.objects[i].name for i in need.objects]}")
    print(f"errors: RMSE on reflector pixels against traced@{args.reference_samples}, "
          f"{args.size[0]}x{args.size[1]}, cache@{args.samples} (traced@{args.samples}: "
          f"{rmse(ref.image, traced.image, m):.5f})")
    print(f"{'bake':<8} {'points':>9} {'MiB':>7} {'bake s':>7} {'RMSE':>9}")
    for name, pts, nbytes, sec, err in rows:
        print(f"{name:<8} {pts:>9} {nbytes / 2**20:>7.1f} {sec:>7.2f} {err:>9.5f}")
    print(f"need/uniform: points {rows[1][1] / rows[0][1]:.2f}, bytes "
          f"{rows[1][2] / rows[0][2]:.2f}, time {rows[1][3] / rows[0][3]:.2f}, "
          f"error {rows[1][4] / rows[0][4]:.2f} (need includes its pre-trace)")


def _rays_for_lookups(scene):

    return camera_rays(scene.camera)


if __name__ == "__main__":
    main()
