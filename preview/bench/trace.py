"""Ray throughput of `bake.render.trace.Tracer` (threaded batches) against a plain single-threaded
embreex call over the same rays. Rerun: `python -m preview.bench.trace [SCENE] [--rays N]`."""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from bake.machine import describe
from bake.render.geometry import Geometry
from bake.render.trace import CHUNK, Tracer
from bake.scene.load import load_scene

DEFAULT = Path(__file__).resolve().parents[2] / "assets" / "kitchen.toml"


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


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

    def plain_loop():
        for s in range(0, args.rays, CHUNK):
            plain.run(o32[s:s + CHUNK], d32[s:s + CHUNK], output=1)

    def plain_occluded():
        far = np.full(CHUNK, np.inf, np.float32)
        for s in range(0, args.rays, CHUNK):
            e = min(s + CHUNK, args.rays)
            plain.run(o32[s:e], d32[s:e], dists=far[: e - s], query="OCCLUDED")

    plain_loop()  # warm up both scenes (BVH build, first-touch)
    tr.intersect(P[:1000], d[:1000], normals=Ng[:1000])
    t_plain = median_time(plain_loop, args.repeats)
    t_ours = median_time(lambda: tr.intersect(P, d, normals=Ng), args.repeats)
    t_plain_occ = median_time(plain_occluded, args.repeats)
    t_ours_occ = median_time(lambda: tr.occluded(P, d, np.inf, normals=Ng), args.repeats)
    one = Tracer(geo.V, geo.F, threads=1)  # the same engine on one thread: its own scaling
    one.intersect(P[:1000], d[:1000], normals=Ng[:1000])
    t_one = median_time(lambda: one.intersect(P, d, normals=Ng), args.repeats)
    t_one_occ = median_time(lambda: one.occluded(P, d, np.inf, normals=Ng), args.repeats)
    print(f"machine: {describe()}")
    print(f"scene: {args.scene}: {len(geo.F)} triangles; {args.rays} incoherent rays, "
          f"median of {args.repeats}")
    print(f"{'query':<10} {'plain 1-thread Mrays/s':>24} {'bake.render.trace Mrays/s':>20} "
          f"{'speedup':>8} {'bake.render.trace 1-thread':>20} {'its scaling':>12}")
    for name, a, b_, c in (("intersect", t_plain, t_ours, t_one),
                           ("occluded", t_plain_occ, t_ours_occ, t_one_occ)):
        print(f"{name:<10} {args.rays / a / 1e6:>24.2f} {args.rays / b_ / 1e6:>20.2f} "
              f"{a / b_:>7.2f}x {args.rays / c / 1e6:>20.2f} {c / b_:>11.2f}x")
    print("(bake.render.trace times include spawning origins in the local frame and the hit"
          " records; the plain call gets its float32 rays ready-made)")


if __name__ == "__main__":
    main()
