"""Brickmap benchmark: ``python -m preview.bench.brickmap [n_points] [--lookups N]``. Not a test.

A synthetic scene (a sphere in a corner of floor and two walls, diced in parameter order
as a Reyes dicer would emit micropolygons) is baked and read back; prints the machine,
build and lookup rates and the memory per voxel against a dense grid.
"""

from __future__ import annotations

import argparse
import os
import time

import numba
import numpy as np

from bake.cache.brickmap import build_brickmap, lookup
from bake.machine import describe


def synthetic_scene(n: int, rng):
    """~n micropolygons on a sphere (r 0.5) and three 2x2 planes; returns P, area, radiance."""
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
    for pts in ((a, wall, b), (wall, a, b), (a, b, wall)):
        parts.append((np.stack(pts, axis=1), np.full(a.size, (2 / m) ** 2)))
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
    parts.append((np.concatenate([r[0] for r in rows]), np.concatenate([r[1] for r in rows])))
    P = np.concatenate([p for p, _ in parts])
    area = np.concatenate([w for _, w in parts])
    radiance = (0.5 + 0.5 * np.sin(P * np.array([7.0, 11.0, 5.0]))).astype(np.float32)
    return P, area, radiance, h


def _timed(f, repeats):
    """Best wall time of `repeats` runs, and the process CPU time of that run.

    CPU time (all threads) only counts while this process runs, so on a shared machine
    n / cpu * 2 estimates the rate on 2 otherwise idle cores; wall time is what was seen.
    """
    best = (np.inf, np.inf)
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        f()
        best = min(best, (time.perf_counter() - w, time.process_time() - c))
    return best


def _per_2_cores(n, cpu):
    return f"{2 * n / cpu / 1e6:.2f}" if cpu > 0 else "n/a"


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m preview.bench.brickmap",
                                description=__doc__.splitlines()[0])
    p.add_argument("n_points", nargs="?", type=lambda s: int(float(s)), default=1_500_000,
                   help="micropolygons in the synthetic scene (1.5e6 is read as 1500000)")
    p.add_argument("--lookups", type=lambda s: int(float(s)), default=1_000_000,
                   help="query points per lookup timing")
    args = p.parse_args(argv)
    rng = np.random.default_rng(1)
    P, area, radiance, h = synthetic_scene(args.n_points, rng)
    print(f"machine: {describe()}, numba {numba.__version__} with {numba.get_num_threads()}"
          f" threads")
    # Other work on the machine skews every figure below: say how busy it was.
    print("load average (1, 5, 15 min) before: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(f"points: {P.shape[0]:,}, micropolygon edge {h:.4g}, finest_voxel = edge")

    build_brickmap(P[:1000], area[:1000], radiance[:1000], h)  # JIT / cache load
    wall, cpu = _timed(lambda: build_brickmap(P, area, radiance, h), 2)
    bm = build_brickmap(P, area, radiance, h)
    # Part of a build is serial numpy, so its CPU time is reported as is, not as a rate.
    print(f"build: {wall:.3f} s = {P.shape[0] / wall / 1e6:.2f} M points/s wall"
          f" (CPU time {cpu:.3f} s, all threads); depth {bm.depth},"
          f" bricks per level {bm.brick_counts()}")

    nq = args.lookups
    Q = P[rng.integers(0, P.shape[0], nq)] + rng.normal(0, h * 0.3, (nq, 3))
    r = np.exp(rng.uniform(np.log(bm.voxel_size(bm.depth)), np.log(bm.voxel_size(0)), nq))
    lookup(bm, Q[:100], r[:100])
    wall, cpu = _timed(lambda: lookup(bm, Q, r), 7)
    cov = lookup(bm, Q, r)[1]
    print(f"lookup (two levels blended, {nq:,} surface points, log-uniform r): {wall * 1e3:.1f} ms"
          f" = {nq / wall / 1e6:.2f} M lookups/s wall ({_per_2_cores(nq, cpu)} M/s per 2 cores"
          f" of CPU time); mean coverage {cov.mean():.3f}")

    voxels = sum(bm.brick_counts()) * 512
    filled = sum(int(np.count_nonzero(lv.data[..., -1])) for lv in bm.levels)
    dense = (8 * 2**bm.depth) ** 3 * (bm.channels + 1) * 4
    print(f"memory: {bm.nbytes / 2**20:.1f} MiB; {bm.nbytes / voxels:.2f} bytes per stored voxel,"
          f" {bm.nbytes / filled:.2f} per non-empty voxel ({filled / voxels:.1%} of stored),"
          f" {bm.nbytes / P.shape[0]:.0f} per point")
    print("load average after: {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    print(f"dense finest grid ({8 * 2**bm.depth}^3 x {bm.channels + 1} float32):"
          f" {dense / 2**20:.1f} MiB; brickmap is {bm.nbytes / dense:.2%} of it")


if __name__ == "__main__":
    main()
