"""Frame times of every viewer mode offscreen (EGL), e.g. on llvmpipe:
``python -m preview.viewer.bench [--scene assets/kitchen.toml] [--cache C] [--size 1280x720]``.

Each mode: median of `--frames` frames of `Renderer.draw` (+ glFinish), after one warm-up
frame (shader compilation); bricks mode also with its voxel points (weight > 0): all levels
(with outlines over cache, and alone over beauty), the finest level, and the finest level in
a slab through the middle of the cache, after building them once (`voxel_build_seconds`);
side-by-side: the time to the first progressive frame and to the final one (both methods,
`--samples`), in the worker thread as the window runs it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def machine(ctx):
    from bake.machine import machine_info
    from preview.viewer.offscreen import describe

    return {**machine_info(), "gl": describe(ctx)}


def time_frames(ctx, renderer, settings, size, frames):
    renderer.draw(settings, size)
    ctx.finish()
    times = []
    for _ in range(frames):
        t = time.perf_counter()
        renderer.draw(settings, size)
        ctx.finish()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main(argv=None):
    from bake.scene import load_scene
    from preview.cli import _size
    from preview.reflect import Context
    from preview.viewer.commands import load_or_bake
    from preview.viewer.modes import Settings
    from preview.viewer.offscreen import create_context
    from preview.viewer.probe import auto_probe, probe_pixel
    from preview.viewer.renderer import Renderer
    from preview.viewer.sidebyside import CAPTION_HEIGHT, Progressive

    p = argparse.ArgumentParser(prog="python -m preview.viewer.bench", description=__doc__)
    p.add_argument("--scene", default=str(ROOT / "assets" / "kitchen.toml"))
    p.add_argument("--cache", default=None, help="default: bake the scene first")
    p.add_argument("--size", type=_size, default=(1280, 720))
    p.add_argument("--frames", type=int, default=5)
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    ctx = create_context()
    scene = load_scene(args.scene)
    bm = load_or_bake(scene, args.cache, quiet=args.json)
    size = args.size
    t = time.perf_counter()
    renderer = Renderer(ctx, scene, bm)
    upload = time.perf_counter() - t
    rctx = Context.build(scene)
    out = {"machine": machine(ctx), "scene": args.scene, "size": list(size),
           "bricks": bm.brick_counts(), "upload_seconds": upload,
           "gpu_bytes": renderer.gpu_bm.nbytes, "frame_seconds": {}}
    pixel = auto_probe(rctx, size)
    renderer.probe = probe_pixel(rctx, pixel, size, args.samples, brickmap=bm)
    cases = {"beauty": Settings(mode="beauty"),
             "cache": Settings(mode="cache"),
             "cache (radius blend)": Settings(mode="cache", radius=bm.voxel_size(bm.depth - 0.5)),
             "bricks over cache": Settings(mode="bricks"),
             "bricks over beauty": Settings(mode="bricks", over="beauty"),
             "spheres": Settings(mode="spheres", samples=args.samples)}
    t = time.perf_counter()
    voxels = renderer.voxel_points()
    out["voxel_build_seconds"] = time.perf_counter() - t
    out["voxels"] = voxels.counts
    out["voxel_gpu_bytes"] = voxels.nbytes
    mid = float(bm.origin[0] + bm.size / 2)
    slab = (0, mid, bm.size / 16)
    cases.update({
        "bricks + voxels (all)": Settings(mode="bricks", voxel_color="radiance"),
        "voxels (all) over beauty": Settings(mode="bricks", voxel_color="radiance",
                                             over="beauty", outlines=False),
        "bricks + voxels (finest)": Settings(mode="bricks", voxel_color="radiance",
                                             level=bm.depth),
        "bricks + voxels in slab": Settings(mode="bricks", voxel_color="radiance",
                                            level=bm.depth, slice=slab)})
    for name, s in cases.items():
        s.hud = False
        out["frame_seconds"][name] = time_frames(ctx, renderer, s, size, args.frames)
    panel = (size[0] // 3, size[1] - CAPTION_HEIGHT)
    prog = Progressive(rctx, bm, args.samples, panel)
    first = final = None
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 600:
        item = prog.latest()
        if isinstance(item, Exception):
            raise item
        if item is not None:
            first = first or time.perf_counter() - t0
            if item.final:
                final = time.perf_counter() - t0
                break
        time.sleep(0.005)
    out["side_by_side"] = {"panel": list(panel), "samples": args.samples,
                           "first_frame_seconds": first, "final_seconds": final}
    if args.json:
        print(json.dumps(out))
        return
    m = out["machine"]
    print(f"machine: {m['cpu']}, {m['cores']} cores; {m['gl']}")
    print(f"scene {args.scene} at {size[0]}x{size[1]}; bricks per level {out['bricks']}"
          f" ({out['gpu_bytes'] / 2**20:.1f} MiB on the GPU, uploaded in {upload:.2f} s)")
    print(f"voxels (weight > 0) per level {out['voxels']} ({sum(out['voxels'])} in all, "
          f"{out['voxel_gpu_bytes'] / 2**20:.1f} MiB more, built in "
          f"{out['voxel_build_seconds']:.2f} s); slab: x in {mid - slab[2] / 2:.4g}.."
          f"{mid + slab[2] / 2:.4g}")
    for name, sec in out["frame_seconds"].items():
        print(f"  {name:24s} {1e3 * sec:8.1f} ms  {1 / sec:6.1f} fps")
    sb = out["side_by_side"]
    print(f"  side-by-side {panel[0]}x{panel[1]} panels, s={args.samples}: first progressive "
          f"frame {sb['first_frame_seconds']:.2f} s, final {sb['final_seconds']:.2f} s")


if __name__ == "__main__":
    main()
