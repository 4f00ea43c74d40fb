"""`preview view`, `preview shot` and `preview export` (registered by preview.cli)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from bake.args import cone, image_size, positive_int, positive_length, prim_path
from bake.cache.cachefile import load_brickmap
from bake.errors import BakeError
from bake.pipeline.bakery import bake_scene
from bake.progress import Progress
from bake.scene.load import load_scene
from bake.scene.types import KERNELS
from preview.caches import add_hit_lighting_option, load_cache_for, with_hit_lighting
from preview.export import export_vtk
from preview.images import to_png_bytes_array, write_png_bytes
from preview.reflect import COMPONENTS
from preview.viewer.app import check_display, run
from preview.viewer.hot_reload import HotReload
from preview.viewer.modes import (
    AXES,
    CACHE_READS,
    CHANNELS,
    REGISTRY,
    VIEW_VCT_SCALE,
    VOXEL_COLORS,
    Settings,
)
from preview.viewer.offscreen import create_context
from preview.viewer.renderer import Renderer
from preview.watch import LookdevSession, SceneWatcher


def _parse_slice(text):
    """AXIS,POS,THICKNESS (axis x|y|z or 0|1|2; world units) -> (axis, pos, thickness)."""
    import argparse

    try:
        a, pos, thickness = text.split(",")
        axis = AXES.index(a.strip().lower()) if a.strip().lower() in AXES else int(a)
        pos, thickness = float(pos), float(thickness)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected AXIS,POS,THICKNESS (axis x, y or z), got "
                                         f"{text!r}") from None
    if axis not in (0, 1, 2) or not thickness > 0:
        raise argparse.ArgumentTypeError(f"slice axis must be x, y or z and thickness > 0, "
                                         f"got {text!r}")
    return axis, pos, thickness


def _parse_probe(text):
    import argparse

    try:
        x, y = (int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y pixel, got {text!r}") from None
    return x, y


def _common(p, cache_read):

    p.add_argument("scene")
    p.add_argument("--cache", default=None, help="cache file (default: bake the scene first)")
    add_hit_lighting_option(p)
    p.add_argument("--allow-stale", action="store_true",
                   help="read a cache whose scene changed since the bake (warns)")
    p.add_argument("--rate", type=positive_length, default=None,
                   help="dicing rate when baking here")
    p.add_argument("--level", type=int, default=None,
                   help="bricks: that level's outlines; cache: read that level only")
    p.add_argument("--radius", type=float, default=None, help="cache: filter radius of the read")
    p.add_argument("--samples", type=positive_int, default=16)
    p.add_argument("--cone", type=cone, default=None)
    p.add_argument("--kernel", choices=KERNELS, default=None)
    p.add_argument("--exposure", type=float, default=0.0)
    p.add_argument("--channel", choices=CHANNELS, default="rgb")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", type=image_size, default=None, help="WxH (side-by-side: each panel)")
    p.add_argument("--voxels", choices=VOXEL_COLORS, default=None,
                   help="bricks: draw the voxel centres (weight > 0) coloured by this")
    p.add_argument("--slice", type=_parse_slice, default=None, metavar="AXIS,POS,THICKNESS",
                   help="bricks: only outlines and voxels in this slab (world units), "
                        "e.g. x,0.5,0.1")
    p.add_argument("--no-outlines", dest="outlines", action="store_false",
                   help="bricks: leave out the brick outlines")
    p.add_argument("--cache-read", choices=CACHE_READS, default=cache_read,
                   help="cache surfaces: the GLSL read per fragment (exact), reads stored on a "
                        "display lattice (lattice), or lattice while the camera moves and "
                        f"exact when it stops (auto); default {cache_read}")


def register(sub):
    s = sub.add_parser("shot", help="render a viewer mode offscreen (EGL) to a PNG")
    _common(s, "exact")
    s.add_argument("--mode", choices=tuple(REGISTRY), required=True)
    s.add_argument("--component", choices=COMPONENTS, default="all",
                   help="reflections mode: the reflection term alone (reflected) or the own "
                        "shading alone (own), to compare with render --component")
    s.add_argument("--probe", type=_parse_probe, default=None, help="spheres: reflector pixel X,Y")
    s.add_argument("--over", choices=("cache", "beauty"), default="cache",
                   help="bricks/spheres: what the overlay is drawn over")
    s.add_argument("--camera", type=prim_path, default=None, metavar="/PRIM/PATH",
                   help="the UsdGeomCamera to view a USD stage through (default: its first camera)")
    s.add_argument("-o", "--output", required=True)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_shot)
    v = sub.add_parser("view", help="the interactive window")
    _common(v, "auto")
    v.add_argument("--mode", choices=tuple(REGISTRY), default=None,
                   help="default: reflections (cone traced) with a cache, else beauty")
    v.add_argument("--no-watch", dest="watch", action="store_false",
                   help="do not reload on saves of the scene or the files it names (and no "
                        "panel edits)")
    v.set_defaults(func=cmd_view)
    e = sub.add_parser("export", help="write a cache for ParaView (VTK)")
    e.add_argument("cache")
    e.add_argument("--vtk", required=True, help="output .vtm (a multiblock of bricks)")
    e.add_argument("--levels", default=None, help="comma-separated levels (default: all)")
    e.add_argument("--json", action="store_true")
    e.set_defaults(func=cmd_export)


def load_or_bake(scene, cache, rate=None, quiet=False, allow_stale=False):
    """The cache file for `scene`, checked against it (`preview.caches`), or a fresh bake."""
    if cache is not None:
        return load_cache_for(cache, scene, allow_stale=allow_stale)

    progress = Progress(enabled=False if quiet else None)
    return bake_scene(scene, rate=rate, progress=progress).brickmap


def settings_from(args, mode):

    return Settings(mode=mode, level=args.level, radius=args.radius, cone=args.cone,
                    samples=args.samples, kernel=args.kernel, exposure=args.exposure,
                    channel=args.channel, probe=getattr(args, "probe", None),
                    over=getattr(args, "over", "cache"), seed=args.seed,
                    voxel_color=args.voxels, slice=args.slice, outlines=args.outlines,
                    cache_read=args.cache_read,
                    component=getattr(args, "component", "all")).check()


def make_shot(ctx, scene, brickmap, settings, size, reflect_ctx=None, renderer=None):
    """Render one shot: (uint8 image, report dict, renderer). The one place `preview shot`
    and the tests go through. renderer: one of this scene and brickmap to draw with;
    reflect_ctx: a `preview.reflect.Context` of the scene for the modes that trace
    (spheres, side-by-side), built here when None."""

    mode = REGISTRY[settings.check().mode]
    r = renderer or Renderer(ctx, scene, brickmap)
    report = {"mode": settings.mode, "size": list(size)}
    if brickmap is not None:
        report["brick_counts"] = brickmap.brick_counts()
    if settings.level is not None and brickmap is not None and not (
            0 <= settings.level <= brickmap.depth):
        raise BakeError(f"--level {settings.level} outside 0..{brickmap.depth}")
    mode.prepare_shot(r, settings, size, report, reflect_ctx)
    image = r.shot(settings, size) if settings.component == "all" else _component(r, settings,
                                                                                 size)
    mode.finish_report(r, settings, report)
    report["frame"] = [image.shape[1], image.shape[0]]
    return image, report, r


def _component(r, settings, size):
    """The reflections mode's reflection term alone (its frame less beauty's, linear) or its
    own shading alone (beauty's), encoded as the present pass encodes rgb."""
    plain = replace(settings, hud=False, component="all")
    r.draw(replace(plain, mode="beauty"), size)
    own = r.read_linear()[..., :3]
    if settings.component == "own":
        return to_png_bytes_array(own, settings.exposure)
    r.draw(plain, size)
    return to_png_bytes_array(np.maximum(r.read_linear()[..., :3] - own, 0.0), settings.exposure)


def cmd_shot(args):

    out = Path(args.output)
    if out.suffix.lower() != ".png":
        raise BakeError(f"{out}: a shot is written as .png")
    ctx = create_context()
    scene = with_hit_lighting(load_scene(args.scene, args.camera), args.hit_lighting)
    size = args.size or (scene.camera.width, scene.camera.height)
    needs_cache = REGISTRY[args.mode].needs_cache
    bm = (load_or_bake(scene, args.cache, args.rate, quiet=args.json,
                       allow_stale=args.allow_stale) if needs_cache else None)
    try:
        settings = settings_from(args, args.mode)
    except ValueError as e:
        raise BakeError(str(e)) from None
    image, report, _ = make_shot(ctx, scene, bm, settings, size)
    write_png_bytes(out, image)
    report["image"] = str(out)
    if args.json:
        print(json.dumps(report))
        return
    print(f"{out}: {args.mode} {report['frame'][0]}x{report['frame'][1]}")
    if "brick_counts" in report:
        print("bricks per level: " + ", ".join(f"L{i} {n}" for i, n in
                                               enumerate(report["brick_counts"])))
    if "voxel_counts" in report:
        print("voxels (weight > 0) per level: " + ", ".join(
            f"L{i} {n}" for i, n in enumerate(report["voxel_counts"])))
    for row in report.get("probe", {}).get("rays", []):
        print(f"  ray {row['ray']}: miss" if row.get("miss") else
              f"  ray {row['ray']}: h {row['h']:.5g}  r {row['r']:.5g}  level {row['level']:.2f}")
    if "comparison" in report:
        c = report["comparison"]
        print(f"cached {c['cached_seconds']:.3f} s | traced {c['traced_seconds']:.3f} s | "
              f"RMSE {c['rmse']:.5f}")


def start_hot_reload(scene_path, scene, cache=None, rate=None, hit_lighting=None,
                     allow_stale=False, samples=16, seed=0, quiet=False):
    """The viewer's lookdev session on `scene`, started (its bake, or the `cache` file read:
    a material edit then rebakes, the file keeping no micropolygons), its files watched from
    before the bake on."""
    watcher = SceneWatcher(scene_path)
    session = LookdevSession(Path(scene_path), samples=samples, seed=seed, rate=rate,
                             hit_lighting=hit_lighting,
                             progress=Progress(enabled=False if quiet else None))
    bm = load_cache_for(cache, scene, allow_stale=allow_stale) if cache is not None else None
    session.start(scene, brickmap=bm)
    return HotReload(session, watcher)


def cmd_view(args):

    check_display()
    scene = with_hit_lighting(load_scene(args.scene), args.hit_lighting)
    hot = None
    if args.watch:
        hot = start_hot_reload(args.scene, scene, args.cache, args.rate, args.hit_lighting,
                               args.allow_stale, args.samples, args.seed)
        bm = hot.session.bake.brickmap
    else:
        bm = load_or_bake(scene, args.cache, args.rate, allow_stale=args.allow_stale)
    # The window opens on the cache's own view, reflections cone traced through it.
    mode = args.mode or ("reflections" if bm is not None else "beauty")
    try:
        settings = settings_from(args, mode)
    except ValueError as e:
        raise BakeError(str(e)) from None
    settings.vct_scale = VIEW_VCT_SCALE  # live: one cone per few pixels (shots trace each)
    run(scene, bm, settings, size=args.size, hot=hot)


def cmd_export(args):

    bm = load_brickmap(args.cache)
    levels = None
    if args.levels:
        try:
            levels = [int(x) for x in args.levels.split(",")]
        except ValueError:
            raise BakeError(f"--levels: expected integers, got {args.levels!r}") from None
    report = export_vtk(bm, args.vtk, levels=levels)
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{report['path']}: {report['blocks']} bricks in {len(report['levels'])} levels")
