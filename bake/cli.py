"""`bake SCENE.toml [-o CACHE] [--rate R] [--need all|auto] [--max-points N]
[--dask ADDRESS|local[:N]] [--camera /PRIM/PATH] [--json]`: build a scene's radiance cache."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from bake.args import positive_length, prim_path, whole_count
from bake.errors import BakeError, user_error_message


def default_cache_path(scene_path):
    return Path(scene_path).with_suffix(".rcache")


def main(argv=None):
    p = argparse.ArgumentParser(prog="bake", description=__doc__)
    p.add_argument("scene")
    p.add_argument("-o", "--output", default=None, help="cache file (default: SCENE.rcache)")
    p.add_argument("--rate", type=positive_length, default=None,
                   help="dicing rate: micropolygon edge length in world units")
    p.add_argument("--need", choices=("all", "auto"), default=None,
                   help="auto (the default, bake.pipeline.bakery.DEFAULT_NEED): a low-sample "
                        "pre-trace from the camera picks the objects and rates to bake; all: "
                        "every reflected object at the scene's rate")
    p.add_argument("--max-points", type=whole_count, default=None, metavar="N",
                   help="the bake's memory budget, as this many in-process micropolygons "
                        "(default bake.pipeline.bakery.MAX_POINTS, 2^25, about 12.5 GiB): an "
                        "in-process bake of more is refused; a streaming one (above "
                        "STREAM_ABOVE, or --dask) is refused if its cache and a chunk would "
                        "not fit in those bytes")
    p.add_argument("--dask", default=None, metavar="ADDRESS|local[:N]",
                   help="run the bake's chunks as dask.distributed tasks: on the scheduler at "
                        "ADDRESS (tcp://host:8786, tls://...), or on N local worker "
                        "processes listening on 127.0.0.1 (default: one per core)")
    p.add_argument("--camera", type=prim_path, default=None, metavar="/PRIM/PATH",
                   help="the UsdGeomCamera to view a USD stage through (default: its first camera)")
    p.add_argument("--json", action="store_true", help="print one JSON object, no progress")
    args = p.parse_args(argv)
    from bake.cache.cachefile import save_brickmap
    from bake.pipeline.bakery import DEFAULT_NEED, MAX_POINTS, bake_scene
    from bake.progress import Progress
    from bake.scene.load import load_scene

    try:
        if args.dask is not None:  # a malformed address fails before the scene loads
            from bake.pipeline.distributed import bake_on_dask, dask_client, parse_address

            parse_address(args.dask)
        scene = load_scene(args.scene, args.camera)
        out = Path(args.output) if args.output else default_cache_path(args.scene)
        need = "auto" if (args.need or DEFAULT_NEED) == "auto" else None
        options = dict(rate=args.rate, need=need, max_points=args.max_points or MAX_POINTS,
                       progress=Progress(enabled=False if args.json else None))
        if args.dask is not None:
            with dask_client(args.dask) as client:
                result = bake_on_dask(scene, client, **options)
        else:
            result = bake_scene(scene, **options)
        save_brickmap(out, result.brickmap)
    except (BakeError, OSError) as e:
        print(f"bake: error: {user_error_message(e)}", file=sys.stderr)
        return 2
    bm = result.brickmap
    report = {"points": result.points, "bricks": int(sum(bm.brick_counts())),
              "levels": bm.depth + 1, "bytes": int(out.stat().st_size),
              "seconds": result.seconds, "cache": str(out)}
    if result.need is not None:
        report["need"] = result.need.summary(scene)
    if args.json:
        print(json.dumps(report))
    else:
        print(f"{out}: {report['points']} points, {report['bricks']} bricks in "
              f"{report['levels']} levels, {report['bytes'] / 2**20:.1f} MiB, "
              f"{result.seconds['total']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
