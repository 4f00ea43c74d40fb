"""Bake memory benchmark: peak resident memory and time against micropolygon count, for the
streaming bake (the default above `bake.pipeline.bakery.STREAM_ABOVE` micropolygons) against
the one-shot bake (every micropolygon diced, shaded and splatted at once), and the time of the
Dask bake (`bake --dask local:N`, `bake.pipeline.distributed`) on N local workers.

Rerun: `python -m preview.bench.bake_memory [SCENE] [--rates 0.005,0.0035,0.0025]
[--modes one-shot,streaming,local:1,local:2] [--rung radiance|material] [--repeat K]`. Every
bake is uniform (`--need all`) and runs in a fresh subprocess, so its peak (ru_maxrss, which
never goes down) is its own: a bake at a coarse rate first loads the compiled kernels (and
starts the cluster), then the measured bake. For Dask the peak is the client's (the workers
hold a chunk each). `--repeat` runs the modes in turn K times (A/B interleaved: a shared
machine's load drifts). Not a test: it prints figures with the machine they ran on.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from bake.machine import describe
from bake.pipeline import bakery
from bake.pipeline.distributed import bake_on_dask, dask_client
from bake.scene.load import load_scene

DEFAULT = Path(__file__).resolve().parents[2] / "assets" / "kitchen.toml"
MODES = ("one-shot", "streaming")  # and local:N, the Dask bake on N local worker processes


def _peak_bytes():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: KiB


def child(scene_path, rate, mode, chunk, rung=None):
    """One bake in this process; its figures as a dict."""
    # one-shot: no bake is large enough to stream; streaming: the default budget (or --chunk)
    bakery.STREAM_ABOVE = float("inf") if mode == "one-shot" else 0
    bakery.CHUNK_POINTS = chunk or bakery.CHUNK_POINTS
    scene = load_scene(scene_path)
    scene.hit_lighting = rung or scene.hit_lighting
    if mode.startswith("local"):
        with dask_client(mode) as client:
            return _measure(lambda r: bake_on_dask(scene, client, rate=r), rate, mode)
    return _measure(lambda r: bakery.bake_scene(scene, rate=r), rate, mode)


def _measure(bake, rate, mode):
    bake(rate * 8)  # kernels loaded (or compiled) first
    before = _peak_bytes()
    t0 = time.perf_counter()
    res = bake(rate)
    seconds = time.perf_counter() - t0
    return {"rate": rate, "mode": mode, "points": res.points, "peak_bytes": _peak_bytes(),
            "warm_peak_bytes": before, "cache_bytes": res.brickmap.nbytes, "seconds": seconds,
            "stages": res.seconds}


def run(scene_path, rate, mode, chunk, rung=None):
    cmd = [sys.executable, "-m", "preview.bench.bake_memory", str(scene_path), "--child",
           "--rates", repr(rate), "--modes", mode]
    if chunk:
        cmd += ["--chunk", str(chunk)]
    if rung:
        cmd += ["--rung", rung]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("scene", nargs="?", default=str(DEFAULT))
    p.add_argument("--rates", default="0.005,0.0035,0.0025")
    p.add_argument("--modes", default=",".join(MODES))
    p.add_argument("--chunk", type=int, default=None,
                   help="micropolygons a streaming chunk holds (default CHUNK_POINTS)")
    p.add_argument("--rung", choices=("radiance", "material"), default=None,
                   help="hit-lighting rung (default: the scene's)")
    p.add_argument("--repeat", type=int, default=1, help="rounds of every mode, interleaved")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    rates = [float(r) for r in args.rates.split(",")]
    modes = args.modes.split(",")
    if args.child:
        print(json.dumps(child(args.scene, rates[0], modes[0], args.chunk, args.rung)))
        return 0
    print(f"machine: {describe()}")
    print(f"scene: {Path(args.scene).name}, uniform (--need all), rung "
          f"{args.rung or load_scene(args.scene).hit_lighting}, streaming chunk "
          f"{args.chunk or bakery.CHUNK_POINTS} micropolygons; peak = ru_maxrss of a fresh "
          f"process (Dask: the client's); load average {os.getloadavg()[0]:.2f} at start")
    print("warm MiB: the peak before the measured bake (after the kernels' warm-up bake)")
    print(f"{'mode':<10} {'rate':>8} {'points':>10} {'peak MiB':>9} {'warm MiB':>9} "
          f"{'cache MiB':>9} {'B/point':>8} {'seconds':>8} {'dice':>6} {'shade':>6} "
          f"{'build':>6}")
    results = []
    for rate in rates:
        for mode in [m for _ in range(args.repeat) for m in modes]:
            r = run(args.scene, rate, mode, args.chunk, args.rung)
            results.append(r)
            st = r["stages"]
            print(f"{mode:<10} {rate:>8.4g} {r['points']:>10} {r['peak_bytes'] / 2**20:>9.0f} "
                  f"{r['warm_peak_bytes'] / 2**20:>9.0f} {r['cache_bytes'] / 2**20:>9.0f} "
                  f"{r['peak_bytes'] / r['points']:>8.0f} "
                  f"{r['seconds']:>8.2f} {st['dice']:>6.2f} {st['shade']:>6.2f} "
                  f"{st['build']:>6.2f}", flush=True)
    return results


if __name__ == "__main__":
    main()
