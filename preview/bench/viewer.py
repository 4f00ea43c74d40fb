"""Frame times of every viewer mode offscreen (EGL), e.g. on llvmpipe:
``python -m preview.bench.viewer [--scene assets/kitchen.toml] [--cache C] [--size 1280x720]
[--refine-depth 8]``.

Each mode: median of `--frames` frames of `Renderer.draw` (+ glFinish) after one warm-up
frame (shader compilation, lattice read, outline segments), the camera orbiting 1 degree a
frame so no frame is a reused one. "moving" rows are what the window draws while the camera
moves (cache-coloured surfaces from the display lattice), "still" rows what it draws once
the camera stops (the exact per-fragment read) and what `preview shot` writes. A frame is
the window's: opaque modes drawn straight into the 8-bit display frame and copied to the
target (`Renderer.direct`), the others drawn into the float frame and presented.
Bricks mode also with its voxel points (weight > 0): all levels (with outlines over cache,
and alone over beauty), the finest level, and the finest level in a slab through the middle
of the cache, after building them once (`voxel_build_seconds`); side-by-side: the time to
the first progressive frame and to the final one (both methods, `--samples`), in the worker
thread as the window runs it.

``--reflections``: only beauty and the reflections mode at one cone per 1, 2 and 4 pixels
squared (`Settings.vct_scale`; `preview view` opens at 4), still and (at 2, 4 and 8)
moving (the window's frame while the camera moves: beauty without per-fragment detail, no
fallback cone), those at a fixed scale, and "adaptive from 4x4": the window's moving frame,
whose pixels per cone rise while frames run over `Settings.vct_budget_ms` (each frame's
time fed to `Renderer.frame_timed` as the window does; the scale carries over from round
to round as it does from drag to drag, and the scales it drew at are listed). Each case
is timed `--repeat` times, interleaved (the machine is shared: the spread is part of the
figure), with the load average before and after, and the process's CPU time per frame
(llvmpipe's threads included: steadier than the wall time under load); the cone term's
own cost is the frame's less beauty's in the same state.

``--refine-depth D``: a cache with many more bricks over the same surfaces: the reflected
objects resampled with about one point per finest voxel of depth D, each carrying the
loaded cache's read there, rebuilt to depth D (the kitchen at D = 8 has about 150k bricks).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from bake.args import image_size
from bake.cache.brickmap import build_brickmap, lookup
from bake.machine import machine_info
from bake.scene.load import load_scene
from preview.reflect import Context
from preview.viewer.commands import load_or_bake
from preview.viewer.modes import Settings
from preview.viewer.offscreen import create_context, describe
from preview.viewer.probe import auto_probe, probe_pixel
from preview.viewer.renderer import Renderer
from preview.viewer.sidebyside import CAPTION_HEIGHT, Progressive

ROOT = Path(__file__).resolve().parents[2]


def machine(ctx):

    return {**machine_info(), "gl": describe(ctx)}


def window_frame(ctx, renderer, settings, size, target):
    """What the window does each frame (`app.ViewerWindow.on_render`, without imgui)."""
    if renderer.direct(settings):
        ctx.copy_framebuffer(target, renderer.display(settings, size))
    else:
        renderer.draw(settings, size)
        ctx.viewport = (0, 0, *target.size)
        renderer.present(target, settings)
    ctx.finish()


def time_frames(ctx, renderer, settings, size, frames, moving, timings=None):
    """Median seconds of the window's frame, the camera orbiting 1 degree a frame; each
    frame's time fed to `Renderer.frame_timed` as the window does. timings: a dict given
    the median process CPU seconds per frame ("cpu") and each timed frame's pixels per cone
    ("scales")."""
    renderer.moving = moving
    if moving and renderer.lattice is not None:  # read while still, as the window prefetches
        renderer.lattice.update(*renderer.cache_read_args(settings))
    start = renderer.camera.copy()
    target = ctx.framebuffer([ctx.texture(renderer.frame_size(settings, size), 4)])
    t = time.perf_counter()
    window_frame(ctx, renderer, settings, size, target)
    renderer.frame_timed(settings, 1e3 * (time.perf_counter() - t))
    times, cpu, scales = [], [], []
    for _ in range(frames):
        renderer.camera.orbit(1.0, 0.0)
        scales.append(renderer.vct_frame(settings)[0])
        t, c = time.perf_counter(), time.process_time()
        window_frame(ctx, renderer, settings, size, target)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        renderer.frame_timed(settings, 1e3 * times[-1])
    target.release()
    renderer.camera = start
    renderer.moving = False
    if timings is not None:
        timings.update(cpu=float(np.median(cpu)), scales=scales)
    return float(np.median(times))


def refined_cache(scene, bm, depth, seed=0):
    """The cache rebuilt to `depth` from points on its reflected objects, ~1 per finest
    voxel area, each carrying `bm`'s finest read there (for frame times with many bricks)."""

    voxel = bm.size / (8 * 2**depth)
    rng = np.random.default_rng(seed)
    P, area = [], []
    for o in scene.objects:
        if not o.reflected or "bake" not in o.visibility:
            continue
        tri = o.vertices[o.faces]
        a = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        n = rng.poisson(a / voxel**2 + 1e-12)
        t = np.repeat(np.arange(len(tri)), n)
        u, v = rng.random((2, len(t)))
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        T = tri[t]
        P.append(T[:, 0] + u[:, None] * (T[:, 1] - T[:, 0]) + v[:, None] * (T[:, 2] - T[:, 0]))
        area.append(a[t] / np.maximum(n[t], 1))
    if not P:
        raise SystemExit("--refine-depth: the scene has no reflected object to resample")
    P, area = np.concatenate(P), np.concatenate(area)
    rgb, _ = lookup(bm, P, 0.0)
    bounds = (bm.origin, bm.origin + bm.size)
    return build_brickmap(P, area, rgb, voxel, bounds=bounds, meta={"refined_from": bm.meta})


def main(argv=None, ctx=None):
    """Run the benchmark, print its report (or its JSON) and return the figures; `ctx`: a
    moderngl context to draw in (default: a new offscreen EGL one)."""
    p = argparse.ArgumentParser(prog="python -m preview.bench.viewer", description=__doc__)
    p.add_argument("--scene", default=str(ROOT / "assets" / "kitchen.toml"))
    p.add_argument("--cache", default=None, help="default: bake the scene first")
    p.add_argument("--size", type=image_size, default=(1280, 720))
    p.add_argument("--frames", type=int, default=5)
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--refine-depth", type=int, default=None,
                   help="rebuild the cache to this depth first (many more bricks)")
    p.add_argument("--no-side-by-side", dest="side_by_side", action="store_false")
    p.add_argument("--reflections", action="store_true",
                   help="only beauty and the reflections mode at 1, 2, 4 pixels per cone")
    p.add_argument("--repeat", type=int, default=3, help="--reflections: timings per case")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    ctx = ctx or create_context()
    scene = load_scene(args.scene)
    bm = load_or_bake(scene, args.cache, quiet=args.json)
    refine_seconds = None
    if args.refine_depth is not None:
        t = time.perf_counter()
        bm = refined_cache(scene, bm, args.refine_depth)
        refine_seconds = time.perf_counter() - t
    size = args.size
    t = time.perf_counter()
    renderer = Renderer(ctx, scene, bm)
    upload = time.perf_counter() - t
    rctx = Context.build(scene)
    out = {"machine": machine(ctx), "scene": args.scene, "size": list(size),
           "bricks": bm.brick_counts(), "upload_seconds": upload,
           "refine_depth": args.refine_depth, "refine_seconds": refine_seconds,
           "gpu_bytes": renderer.gpu_bm.nbytes, "frame_seconds": {}}
    if args.reflections:
        return reflections_report(reflections_bench(ctx, renderer, size, args, out), args.json)
    pixel = auto_probe(rctx, size)
    renderer.probe = probe_pixel(rctx, pixel, size, args.samples, brickmap=bm)
    blend = bm.voxel_size(bm.depth - 0.5)
    cases = {"beauty": (Settings(mode="beauty"), False),
             "reflections (cone traced)": (Settings(mode="reflections"), False),
             "cache, moving": (Settings(mode="cache", cache_read="auto"), True),
             "cache, still": (Settings(mode="cache", cache_read="auto"), False),
             "cache (radius blend), moving": (Settings(mode="cache", radius=blend,
                                                       cache_read="auto"), True),
             "cache (radius blend), still": (Settings(mode="cache", radius=blend), False),
             "bricks over cache, moving": (Settings(mode="bricks", cache_read="auto"), True),
             "bricks over cache, still": (Settings(mode="bricks"), False),
             "bricks over beauty": (Settings(mode="bricks", over="beauty"), False),
             "bricks (finest) over cache, moving": (Settings(mode="bricks", level=bm.depth,
                                                             cache_read="auto"), True),
             "spheres, moving": (Settings(mode="spheres", samples=args.samples,
                                          cache_read="auto"), True)}
    t = time.perf_counter()
    voxels = renderer.voxel_points()
    out["voxel_build_seconds"] = time.perf_counter() - t
    out["voxels"] = voxels.counts
    out["voxel_gpu_bytes"] = voxels.nbytes
    mid = float(bm.origin[0] + bm.size / 2)
    slab = (0, mid, float(bm.size / 16))
    out["slab"] = list(slab)
    cases.update({
        "bricks + voxels (all)": (Settings(mode="bricks", voxel_color="radiance"), False),
        "voxels (all) over beauty": (Settings(mode="bricks", voxel_color="radiance",
                                              over="beauty", outlines=False), False),
        "bricks + voxels (finest)": (Settings(mode="bricks", voxel_color="radiance",
                                              level=bm.depth), False),
        "bricks + voxels in slab": (Settings(mode="bricks", voxel_color="radiance",
                                             level=bm.depth, slice=slab), False)})
    for name, (s, moving) in cases.items():
        s.hud = False
        out["frame_seconds"][name] = time_frames(ctx, renderer, s, size, args.frames, moving)
    lat = renderer.lattice
    lat.key = None  # time one re-read, as after moving the level or radius slider
    t = time.perf_counter()
    lat.update(None, bm.voxel_size(bm.depth))
    out["lattice"] = {"points": lat.n_points, "spacing_voxels": lat.spacing_voxels,
                      "read_seconds": time.perf_counter() - t, "gpu_bytes": lat.nbytes}
    out["outline_segments"] = [renderer.outlines.count(i) for i in range(bm.depth + 1)]
    if not args.side_by_side:
        return report(out, args.json)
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
    return report(out, args.json)


VCT_SCALES = (1, 2, 4)  # the scales timed still
MOVING_SCALES = (2, 4, 8)  # ... and moving (1 is a still frame's, not a drag's)
ADAPTIVE_FROM = 4  # the panel's scale of the adaptive moving case (`preview view`'s)


def reflection_cases():
    """name -> (settings, moving): beauty moving and still, the reflections mode still at
    each of VCT_SCALES, moving at MOVING_SCALES (a moving frame: beauty without per-fragment
    detail, `Renderer.fragment_detail`, no fallback cone, `Renderer.vct_frame`) with the
    budget off, and moving from ADAPTIVE_FROM with the default budget."""
    cases = {f"beauty, {m}": (Settings(mode="beauty", hud=False), m == "moving")
             for m in ("moving", "still")}
    for s in sorted({*VCT_SCALES, *MOVING_SCALES}):
        for m in ("moving", "still"):
            if (s in MOVING_SCALES) if m == "moving" else (s in VCT_SCALES):
                cases[f"reflections, 1 cone per {s}x{s} px, {m}"] = (
                    Settings(mode="reflections", hud=False, vct_scale=s, vct_budget_ms=0),
                    m == "moving")
    cases[f"reflections, adaptive from {ADAPTIVE_FROM}x{ADAPTIVE_FROM}, moving"] = (
        Settings(mode="reflections", hud=False, vct_scale=ADAPTIVE_FROM), True)
    return cases


def reflections_bench(ctx, renderer, size, args, out):
    """`reflection_cases`: `--repeat` rounds, each timing every case once (the median of
    `--frames` frames; interleaved, so a change of the machine's load falls on all alike),
    the load average around them."""
    cases = reflection_cases()
    out["load_before"] = list(os.getloadavg())
    runs = {name: [] for name in cases}
    cpu = {name: [] for name in cases}
    scales = {name: [] for name in cases}
    for _ in range(args.repeat):
        for name, (s, moving) in cases.items():
            timings = {}
            runs[name].append(time_frames(ctx, renderer, s, size, args.frames, moving,
                                          timings))
            cpu[name].append(timings["cpu"])
            scales[name] += timings["scales"]
    out["frame_seconds_runs"] = runs
    out["frame_cpu_seconds_runs"] = cpu
    out["frame_scales"] = scales
    out["frame_seconds"].update({name: float(np.median(r)) for name, r in runs.items()})
    out["frame_cpu_seconds"] = {name: float(np.median(r)) for name, r in cpu.items()}
    out["load_after"] = list(os.getloadavg())
    return out


def reflections_report(out, as_json=False):
    """Print what `reflections_bench` measured (or its JSON); returns it."""
    if as_json:
        print(json.dumps(out))
        return out
    m, (w, h) = out["machine"], out["size"]
    print(f"machine: {m['cpu']}, {m['cores']} cores; {m['gl']}; load average "
          f"{' '.join(f'{x:.1f}' for x in out['load_before'])} before, "
          f"{' '.join(f'{x:.1f}' for x in out['load_after'])} after")
    print(f"scene {out['scene']} at {w}x{h}")
    for name, sec in out["frame_seconds"].items():
        runs = ", ".join(f"{1e3 * x:.0f}" for x in out["frame_seconds_runs"][name])
        motion = name.rsplit(", ", 1)[1]
        beauty = out["frame_seconds"][f"beauty, {motion}"]
        cpu = out["frame_cpu_seconds"][name]
        term = ("" if name.startswith("beauty")
                else f"  (cone term {1e3 * (sec - beauty):.0f} ms)")
        scales = sorted(set(out["frame_scales"][name]))
        drawn = (f"  (drawn at {', '.join(f'{x}x{x}' for x in scales)})"
                 if "adaptive" in name else "")
        print(f"  {name:44s} {1e3 * sec:8.1f} ms  {1 / sec:6.2f} fps  cpu {1e3 * cpu:6.1f} ms"
              f"  [runs {runs} ms]{term}{drawn}")
    return out


def report(out, as_json=False):
    """Print `out` (what `main` measured) as JSON or as text; returns it."""
    if as_json:
        print(json.dumps(out))
        return out
    m = out["machine"]
    _, mid, thickness = out["slab"]
    size = out["size"]
    print(f"machine: {m['cpu']}, {m['cores']} cores; {m['gl']}")
    if out["refine_depth"] is not None:
        print(f"cache refined to depth {out['refine_depth']} in {out['refine_seconds']:.1f} s")
    print(f"scene {out['scene']} at {size[0]}x{size[1]}; bricks per level {out['bricks']} "
          f"= {sum(out['bricks'])} ({out['gpu_bytes'] / 2**20:.1f} MiB on the GPU, uploaded "
          f"in {out['upload_seconds']:.2f} s)")
    print(f"outline segments per level {out['outline_segments']} "
          f"(12 edges a brick would be {12 * sum(out['bricks'])})")
    lat = out["lattice"]
    print(f"display lattice: {lat['points']} reads at {lat['spacing_voxels']:.2g} voxel "
          f"spacing, re-read in {lat['read_seconds']:.2f} s, {lat['gpu_bytes'] / 2**20:.1f} MiB")
    print(f"voxels (weight > 0) per level {out['voxels']} ({sum(out['voxels'])} in all, "
          f"{out['voxel_gpu_bytes'] / 2**20:.1f} MiB more, built in "
          f"{out['voxel_build_seconds']:.2f} s); slab: x in {mid - thickness / 2:.4g}.."
          f"{mid + thickness / 2:.4g}")
    for name, sec in out["frame_seconds"].items():
        print(f"  {name:36s} {1e3 * sec:8.1f} ms  {1 / sec:6.1f} fps")
    sb = out.get("side_by_side")
    if sb:
        print(f"  side-by-side {sb['panel'][0]}x{sb['panel'][1]} panels, s={sb['samples']}: "
              f"first progressive frame {sb['first_frame_seconds']:.2f} s, final "
              f"{sb['final_seconds']:.2f} s")
    return out


if __name__ == "__main__":
    main()
