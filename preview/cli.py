"""`preview`: render, report, shot, view, demo, export (see the README for each)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bake.args import cone, count, image_size, positive_int, prim_path
from bake.errors import BakeError, user_error_message
from bake.pipeline.bakery import DEFAULT_NEED, bake_scene
from bake.progress import Progress
from bake.scene.load import load_scene
from bake.scene.types import KERNELS
from preview import demo, report, watch
from preview.allocate import MODES as ALLOCATIONS
from preview.caches import add_hit_lighting_option, load_cache_for, with_hit_lighting
from preview.images import write_image
from preview.reflect import COMPONENTS, Context, render
from preview.vct import render_vct
from preview.viewer import commands

# Modules that add subcommands: each has register(subparsers), adding parsers whose
# `func(args)` runs the command (raising BakeError for user mistakes).
COMMAND_MODULES = (report, demo, commands, watch)


def cmd_render(args):
    out = Path(args.output)
    if out.suffix.lower() not in (".exr", ".png"):
        raise BakeError(f"{out}: the image must end in .exr or .png")
    progress = Progress(enabled=False if args.json else None)
    scene = with_hit_lighting(load_scene(args.scene, args.camera), args.hit_lighting)
    ctx = Context.build(scene)
    brickmap = None
    if args.method in ("cache", "vct"):
        brickmap = _cache_for(scene, args.cache, progress, args.allow_stale, args.json)
    if args.method == "vct":  # cones marched through the cache (preview.vct): no rays
        result = render_vct(ctx, args.samples, brickmap=brickmap, cone_deg=args.cone,
                            size=args.size, progress=progress.stage("reflect"))
    else:
        result = render(ctx, args.method, args.samples, brickmap=brickmap, cone_deg=args.cone,
                        kernel=args.kernel, size=args.size, seed=args.seed,
                        progress=progress.stage("reflect"), reuse_neighbours=args.reuse,
                        allocation=args.allocate, smoothing=args.smooth)
    image = result.component(args.component)
    write_image(out, image)
    other = out.with_suffix(".png" if out.suffix.lower() == ".exr" else ".exr")
    write_image(other, image)
    summary = {"seconds": result.seconds, "rays": result.rays, "image": str(out),
               "rays_per_second": result.rays / max(result.seconds, 1e-9), **result.stats}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{out}: {result.rays} rays in {result.seconds:.2f} s "
              f"({summary['rays_per_second'] / 1e6:.2f} M rays/s)")


def _cache_for(scene, cache_path, progress, allow_stale, quiet):
    if cache_path is not None:
        # --json keeps stderr quiet too; a stale cache is refused all the same
        return load_cache_for(cache_path, scene, allow_stale=allow_stale,
                              **({"note": lambda line: None} if quiet else {}))

    progress.note("no --cache given: baking the scene first")
    return bake_scene(scene, progress=progress, need=DEFAULT_NEED).brickmap


def build_parser():
    p = argparse.ArgumentParser(prog="preview", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render reflections from the cache or ray-traced")
    r.add_argument("scene")
    r.add_argument("--method", choices=("cache", "traced", "vct"), required=True,
                   help="cache: rays, then a cache read at each hit; traced: rays shaded at "
                        "each hit; vct: cones marched through the cache (samples = sub-cones)")
    r.add_argument("--samples", type=positive_int, required=True)
    r.add_argument("--cone", type=cone, default=None, help="override every cone half-angle (deg)")
    r.add_argument("--kernel", choices=KERNELS, default=None)
    r.add_argument("--component", choices=COMPONENTS, default="all",
                   help="reflected: reflectivity x the mean reflected radiance alone (0 off the "
                        "reflectors), so methods compare without the reflectors' own shading")
    add_hit_lighting_option(r)
    r.add_argument("--allocate", choices=ALLOCATIONS, default=None,
                   help="objects: at most --samples, fewer for a reflector whose reflection "
                        "a pilot finds quiet (its model lets the image's variance grow 5%%); "
                        "uniform: --samples for every reflector pixel (default: the cache "
                        "method by object, traced uniformly)")
    r.add_argument("--reuse", type=count, default=None,
                   help="neighbours whose samples each reflector pixel reuses (0: none; "
                        "default: the cache method reuses, traced does not)")
    r.add_argument("--smooth", type=count, default=None,
                   help="a-trous levels of lobe-guided smoothing after the reuse (0: none; "
                        "default: the cache method smooths, traced does not)")
    r.add_argument("--cache", default=None)
    r.add_argument("--allow-stale", action="store_true",
                   help="read a cache whose scene changed since the bake (warns)")
    r.add_argument("--size", type=image_size, default=None)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--camera", type=prim_path, default=None, metavar="/PRIM/PATH",
                   help="the UsdGeomCamera to view a USD stage through (default: its first camera)")
    r.add_argument("-o", "--output", required=True)
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_render)
    for module in COMMAND_MODULES:
        module.register(sub)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (BakeError, OSError) as e:
        print(f"preview: error: {user_error_message(e)}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
