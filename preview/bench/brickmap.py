"""Brickmap benchmark: build and lookup rates, and the memory, of a map. Not a test.

``python -m preview.bench.brickmap [n_points] [--lookups N] [--normal-bins 6]
[--scene SCENE.toml] [--repeats K]``.

A synthetic scene (a sphere in a corner of floor and two walls, diced in parameter order
as a Reyes dicer would emit micropolygons) is baked and read back; prints the machine,
build and lookup rates and the memory per voxel against a dense grid. ``--scene`` bakes a
real scene instead (`bake.pipeline.bakery.bake_scene`) and reads it at its own diced
micropolygons. ``--normal-bins 6`` also builds the normal bins (`bake.cache.normal_bins`)
and times the binned read (each query weighs the bins by its surface normal) against the
plain read of the same points and radii, interleaved so a change of load hits both alike;
it prints their time ratio and the bytes with and without the bins, the two costs that
decide whether bins are worth turning on.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numba
import numpy as np

from bake.cache.brickmap import build_brickmap, lookup
from bake.cache.normal_bins import BIN_COUNTS, BIN_NAMES
from bake.machine import describe
from bake.pipeline.bakery import bake_scene
from bake.pipeline.dice import dice_scene
from bake.scene.load import load_scene


def synthetic_scene(n: int, rng):
    """~n micropolygons on a sphere (r 0.5) and three 2x2 planes; returns P, area, radiance,
    the unit normals N and the micropolygon edge."""
    sphere_area, plane_area = 4 * np.pi * 0.25, 4.0
    total = sphere_area + 3 * plane_area
    h = np.sqrt(total / n)  # micropolygon edge
    parts = []
    # Planes: floor y=-1, walls x=-1 and z=-1, each spanning [-1, 1]^2.
    m = int(2 / h)
    a, b = np.meshgrid((np.arange(m) + 0.5) * (2 / m) - 1, (np.arange(m) + 0.5) * (2 / m) - 1,
                       indexing="ij")
    a, b = a.ravel(), b.ravel()
    wall = np.full_like(a, -1.0)
    for axis, pts in ((1, (a, wall, b)), (0, (wall, a, b)), (2, (a, b, wall))):
        parts.append((np.stack(pts, axis=1), np.full(a.size, (2 / m) ** 2),
                      np.tile(np.eye(3)[axis], (a.size, 1))))  # facing into the corner
    # Sphere: latitude-longitude dicing with area-correct weights.
    nt = int(np.pi * 0.5 / h)
    th = (np.arange(nt) + 0.5) * (np.pi / nt)
    rows = []
    for t in th:
        k = max(3, int(2 * np.pi * 0.5 * np.sin(t) / h))
        ph = (np.arange(k) + 0.5) * (2 * np.pi / k)
        pts = 0.5 * np.stack([np.sin(t) * np.cos(ph), np.cos(t) * np.ones(k),
                              np.sin(t) * np.sin(ph)], axis=1)
        rows.append((pts, np.full(k, 0.25 * np.sin(t) * (np.pi / nt) * (2 * np.pi / k))))
    sphere = np.concatenate([r[0] for r in rows])
    parts.append((sphere, np.concatenate([r[1] for r in rows]), sphere / 0.5))
    P = np.concatenate([p for p, _, _ in parts])
    area = np.concatenate([w for _, w, _ in parts])
    N = np.concatenate([n for _, _, n in parts])
    radiance = (0.5 + 0.5 * np.sin(P * np.array([7.0, 11.0, 5.0]))).astype(np.float32)
    return P, area, radiance, N, h


def _timed(fns, repeats):
    """Median wall time of `repeats` runs of each of `fns` (a dict), and the process CPU time
    of that run; the functions take turns, so a change of load slows them alike.

    CPU time (all threads) only counts while this process runs, so on a shared machine
    n / cpu * 2 estimates the rate on 2 otherwise idle cores; wall time is what was seen.
    Returns ({name: (wall, cpu)}, {name: [wall of each run]}); the median of an even count is
    the lower middle run.
    """
    runs = {name: [] for name in fns}
    for _ in range(repeats):
        for name, f in fns.items():
            w, c = time.perf_counter(), time.process_time()
            f()
            runs[name].append((time.perf_counter() - w, time.process_time() - c))
    return ({name: sorted(t)[(len(t) - 1) // 2] for name, t in runs.items()},
            {name: [w for w, _ in t] for name, t in runs.items()})


def _per_2_cores(n, cpu):
    return f"{2 * n / cpu / 1e6:.2f}" if cpu > 0 else "n/a"


def _plain_nbytes(bm):
    """Bytes of the plain map alone (`Brickmap.nbytes` counts its bins too)."""
    return bm.nbytes - sum(b.nbytes for b in bm.bins or ())


def _count(s):
    return int(float(s))  # 1.5e6 is read as 1500000


def _synthetic(args, rng):
    """The synthetic scene, built (and timed) here: (map, surface points, their normals, h)."""
    P, area, radiance, N, h = synthetic_scene(args.n_points, rng)
    print(f"points: {P.shape[0]:,}, micropolygon edge {h:.4g}, finest_voxel = edge")
    kw = dict(normals=N, normal_bins=args.normal_bins)
    build_brickmap(P[:1000], area[:1000], radiance[:1000], h, normals=N[:1000],
                   normal_bins=args.normal_bins)  # JIT / cache load
    (wall, cpu), = _timed({"build": lambda: build_brickmap(P, area, radiance, h, **kw)},
                          2)[0].values()
    bm = build_brickmap(P, area, radiance, h, **kw)
    # Part of a build is serial numpy, so its CPU time is reported as is, not as a rate.
    bins = f", with {len(bm.bins)} normal bins" if bm.bins else ""
    print(f"build{bins}: {wall:.3f} s = {P.shape[0] / wall / 1e6:.2f} M points/s wall"
          f" (CPU time {cpu:.3f} s, all threads); depth {bm.depth},"
          f" bricks per level {bm.brick_counts()}")
    return bm, P, N, h


def _baked(args):
    """A real scene, baked: (map, its diced micropolygons' positions and normals, rate)."""
    scene = load_scene(args.scene)
    scene.normal_bins = args.normal_bins
    bake_scene(scene, rate=scene.rate * 8)  # compile every kernel first
    res = bake_scene(scene)
    bm, s = res.brickmap, res.seconds
    # The same dicing the bake splatted: reflection hits land on these surfaces.
    mp = dice_scene(scene)
    print(f"scene: {args.scene}, rate {scene.rate}, {res.points:,} points; bake {s['total']:.2f} s")
    bins = f", with {len(bm.bins)} normal bins" if bm.bins else ""
    print(f"build{bins}: {s['build']:.3f} s = {res.points / s['build'] / 1e6:.2f} M points/s wall"
          f" (in the bake); depth {bm.depth}, bricks per level {bm.brick_counts()}")
    return bm, mp.surface.P, mp.surface.N, scene.rate


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m preview.bench.brickmap",
                                description=__doc__.splitlines()[0])
    p.add_argument("n_points", nargs="?", type=_count, default=1_500_000,
                   help="micropolygons in the synthetic scene (1.5e6 is read as 1500000)")
    p.add_argument("--lookups", type=_count, default=1_000_000,
                   help="query points per lookup timing")
    p.add_argument("--normal-bins", type=int, choices=BIN_COUNTS, default=0,
                   help="6: build the normal bins too and time the binned read against the plain")
    p.add_argument("--scene", type=Path, default=None,
                   help="bake this scene (at its rate) instead of the synthetic one")
    p.add_argument("--repeats", type=int, default=7, help="timed runs of each read")
    args = p.parse_args(argv)
    rng = np.random.default_rng(1)
    print(f"machine: {describe()}, numba {numba.__version__} with {numba.get_num_threads()}"
          f" threads")
    # Other work on the machine skews every figure below: say how busy it was.
    print("load average (1, 5, 15 min) before: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    bm, P, N, h = _baked(args) if args.scene else _synthetic(args, rng)

    nq = args.lookups
    pick = rng.integers(0, P.shape[0], nq)
    Q = P[pick] + rng.normal(0, h * 0.3, (nq, 3))
    NQ = np.ascontiguousarray(N[pick])
    r = np.exp(rng.uniform(np.log(bm.voxel_size(bm.depth)), np.log(bm.voxel_size(0)), nq))
    reads = {"plain": lambda: lookup(bm, Q, r)}
    if bm.bins:
        reads["binned"] = lambda: lookup(bm, Q, r, N=NQ)
    for f in reads.values():  # JIT / cache load, first touch of the tables
        f()
    times, runs = _timed(reads, args.repeats)
    wall, cpu = times["plain"]
    cov = lookup(bm, Q, r)[1]
    print(f"lookup (two levels blended, {nq:,} surface points, log-uniform r): {wall * 1e3:.1f} ms"
          f" = {nq / wall / 1e6:.2f} M lookups/s wall ({_per_2_cores(nq, cpu)} M/s per 2 cores"
          f" of CPU time); mean coverage {cov.mean():.3f}")
    if bm.bins:
        wall, cpu = times["binned"]
        cov = lookup(bm, Q, r, N=NQ)[1]
        ratio = np.median(np.array(runs["binned"]) / np.array(runs["plain"]))
        print(f"binned lookup (the {len(bm.bins)} bins weighed by each point's normal, same"
              f" points and r): {wall * 1e3:.1f} ms = {nq / wall / 1e6:.2f} M lookups/s wall"
              f" ({_per_2_cores(nq, cpu)} M/s per 2 cores of CPU time); mean coverage"
              f" {cov.mean():.3f}")
        print(f"binned/plain time: {ratio:.2f} (median over {args.repeats} interleaved pairs)")

    plain = _plain_nbytes(bm)
    voxels = sum(bm.brick_counts()) * 512
    filled = sum(int(np.count_nonzero(lv.data[..., -1])) for lv in bm.levels)
    dense = (8 * 2**bm.depth) ** 3 * (bm.channels + 1) * 4
    print(f"memory: {plain / 2**20:.1f} MiB; {plain / voxels:.2f} bytes per stored voxel,"
          f" {plain / filled:.2f} per non-empty voxel ({filled / voxels:.1%} of stored),"
          f" {plain / P.shape[0]:.0f} per point")
    if bm.bins:
        each = ", ".join(f"{name} {b.nbytes / 2**20:.1f}"
                         for name, b in zip(BIN_NAMES, bm.bins, strict=True))
        print(f"memory with bins: {bm.nbytes / 2**20:.1f} MiB = {bm.nbytes / plain:.2f} x the"
              f" plain map (bins {each} MiB)")
    print("load average after: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(f"dense finest grid ({8 * 2**bm.depth}^3 x {bm.channels + 1} float32):"
          f" {dense / 2**20:.1f} MiB; brickmap is {plain / dense:.2%} of it")


if __name__ == "__main__":
    main()
