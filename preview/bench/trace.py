"""Ray throughput of `bake.render.trace.Tracer` (threaded batches) against a plain single-threaded
embreex call over the same rays, and against those plain calls spread over the tracer's threads
(embree's own scaling on the machine). Rerun: `python -m preview.bench.trace [SCENE] [--rays N]`."""

from __future__ import annotations

import argparse
import os
import statistics
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from bake.machine import describe
from bake.render.geometry import Geometry
from bake.render.trace import CHUNK, Tracer
from bake.scene.load import load_scene

DEFAULT = Path(__file__).resolve().parents[2] / "assets" / "kitchen.toml"


def median_times(fns, repeats):
    """{name: median wall seconds} of each function, the repeats interleaved (one call of
    each in turn), so that a change in the machine's load reaches every column alike."""
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("scene", nargs="?", default=str(DEFAULT))
    p.add_argument("--rays", type=int, default=2_000_000)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    scene = load_scene(args.scene)
    geo = Geometry(scene)
    rng = np.random.default_rng(0)
    # incoherent rays from points on the surfaces: the bake's and the reflections' kind
    face = rng.choice(len(geo.F), args.rays, p=geo.face_area / geo.face_area.sum())
    b = rng.dirichlet([1, 1, 1], args.rays)
    P = np.einsum("kv,kvx->kx", b, geo.V[geo.F[face]])
    d = rng.normal(size=P.shape)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    Ng = geo.FN[face]
    tr = geo.tracer
    # the same local-frame float32 rays for the plain call, offset the same way
    o32 = tr.local_origins(P, d, Ng)
    d32 = d.astype(np.float32)
    plain = rtcs.EmbreeScene()
    TriangleMesh(plain, ((geo.V - tr.center) / tr.scale).astype(np.float32), geo.F)

    far = np.full(CHUNK, np.inf, np.float32)  # read, never written, by OCCLUDED

    def plain_chunk(s, query):
        e = min(s + CHUNK, args.rays)
        if query == "INTERSECT":
            plain.run(o32[s:e], d32[s:e], output=1)
        else:
            plain.run(o32[s:e], d32[s:e], dists=far[: e - s], query="OCCLUDED")

    starts = range(0, args.rays, CHUNK)
    pool = ThreadPoolExecutor(tr.threads)

    def plain_loop(query="INTERSECT"):
        for s in starts:
            plain_chunk(s, query)

    # the plain calls spread over the tracer's threads: embree's own scaling on this
    # machine, what no threading of it can pass
    def plain_threads(query="INTERSECT"):
        list(pool.map(lambda s: plain_chunk(s, query), starts))

    one = Tracer(geo.V, geo.F, threads=1)  # the same engine on one thread: its own scaling
    plain_loop()  # warm up the scenes (BVH build, first-touch, every thread's buffers)
    tr.intersect(P, d, normals=Ng)
    one.intersect(P[:1000], d[:1000], normals=Ng[:1000])
    load = os.getloadavg()
    t = median_times({
        "plain": plain_loop, "ours": lambda: tr.intersect(P, d, normals=Ng),
        "one": lambda: one.intersect(P, d, normals=Ng), "threads": plain_threads,
        "plain_occ": lambda: plain_loop("OCCLUDED"),
        "ours_occ": lambda: tr.occluded(P, d, np.inf, normals=Ng),
        "one_occ": lambda: one.occluded(P, d, np.inf, normals=Ng),
        "threads_occ": lambda: plain_threads("OCCLUDED")}, args.repeats)
    pool.shutdown()
    print(f"machine: {describe()}")
    print("load average (1, 5, 15 min) before: {:.2f} {:.2f} {:.2f}; after: {:.2f} {:.2f} "
          "{:.2f}".format(*load, *os.getloadavg()))
    print(f"scene: {args.scene}: {len(geo.F)} triangles; {args.rays} incoherent rays, "
          f"median of {args.repeats}, interleaved")
    print(f"{'query':<10} {'plain 1-thread Mrays/s':>24} {'bake.render.trace Mrays/s':>20} "
          f"{'speedup':>8} {'bake.render.trace 1-thread':>20} {'its scaling':>12}")
    for name, a, b_, c in (("intersect", t["plain"], t["ours"], t["one"]),
                           ("occluded", t["plain_occ"], t["ours_occ"], t["one_occ"])):
        print(f"{name:<10} {args.rays / a / 1e6:>24.2f} {args.rays / b_ / 1e6:>20.2f} "
              f"{a / b_:>7.2f}x {args.rays / c / 1e6:>20.2f} {c / b_:>11.2f}x")
    print(f"plain calls on {tr.threads} threads (embree's own scaling, the ceiling for "
          f"threading it): intersect {args.rays / t['threads'] / 1e6:.2f} Mrays/s "
          f"{t['plain'] / t['threads']:.2f}x, occluded {args.rays / t['threads_occ'] / 1e6:.2f}"
          f" Mrays/s {t['plain_occ'] / t['threads_occ']:.2f}x")
    print("(bake.render.trace times include spawning origins in the local frame and the hit"
          " records; the plain call gets its float32 rays ready-made)")


if __name__ == "__main__":
    main()
