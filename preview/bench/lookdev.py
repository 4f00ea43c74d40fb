"""Lookdev benchmark: ``python -m preview.bench.lookdev [--scene S] [--object NAME]``. Not a test.

Times what `preview watch` does after a save, on a copy of the scene: the initial (full,
uniform) bake, a reflector edit (its cone widened: re-render only), and a reflected object's
material edit (its colour: that object re-shaded alone), each against a fresh bake and render
of the edited scene (RMSE of linear radiance) and the re-shade against the full bake's time.
For each edit it prints the first (coarse) frame's time from the save (the reload, what the
edit needs redone, the coarse render: `preview.watch.COARSE_*`) and the final frame's; the
reflector edit is repeated (`--repeats`, cone widened each time) and every figure printed, as
the machine's other load makes single timings noisy.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import tomli_w

from bake.args import image_size, positive_int
from bake.machine import describe
from bake.pipeline.bakery import bake_scene
from bake.scene.load import load_scene, tomllib
from preview.images import read_exr
from preview.reflect import Context, render
from preview.watch import LookdevSession

ASSETS = Path(__file__).resolve().parents[2] / "assets"


def _edit(path: Path, change):
    data = tomllib.loads(path.read_text())
    change(data)
    path.write_text(tomli_w.dumps(data))


def _fresh_rmse(session, image):
    scene = load_scene(session.scene_path)
    ctx = Context.build(scene)
    bm = bake_scene(scene, geometry=ctx.visible).brickmap
    want = render(ctx, session.method, session.samples, brickmap=bm, size=session.size,
                  seed=session.seed).image
    return float(np.sqrt(np.mean((read_exr(image) - want) ** 2)))


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m preview.bench.lookdev", description=__doc__)
    p.add_argument("--scene", default=str(ASSETS / "potato.toml"))
    p.add_argument("--object", default="potato", help="the reflected object whose colour changes")
    p.add_argument("--reflector", default=None, help="the reflector whose cone widens "
                                                     "(default: the first material with a cone)")
    p.add_argument("--size", type=image_size, default=(640, 360))
    p.add_argument("--samples", type=positive_int, default=16)
    p.add_argument("--repeats", type=positive_int, default=3, help="reflector edits timed")
    args = p.parse_args(argv)
    print(f"machine: {describe()}")
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(args.scene)
        shutil.copytree(src.parent, Path(tmp) / "scene", dirs_exist_ok=True)
        path = Path(tmp) / "scene" / src.name
        session = LookdevSession(path, Path(tmp) / "out", None, size=args.size,
                                 samples=args.samples)
        t0 = time.perf_counter()
        first = session.initial()
        full = first.seconds_bake
        print(f"{src.name} {args.size[0]}x{args.size[1]}, {args.samples} samples: initial bake "
              f"{full:.2f} s, render {first.seconds_render:.2f} s "
              f"(wall {time.perf_counter() - t0:.2f} s)")
        data = tomllib.loads(path.read_text())
        mats = data["materials"]
        refl = args.reflector or next(k for k, m in mats.items() if "cone" in m)
        obj = next(o for o in data["objects"] if o["name"] == args.object)

        def cone(d):
            d["materials"][refl]["cone"] = d["materials"][refl]["cone"] * 1.5

        def colour(d):
            m = d["materials"][obj["material"]]
            m.pop("texture", None)
            m["color"] = [0.2, 0.7, 0.3]

        edits = [(f"reflector {refl}: cone x1.5", cone)] * args.repeats
        for label, change in edits + [(f"material of {args.object}: colour", colour)]:
            _edit(path, change)
            frames = []
            t0 = time.perf_counter()
            u = session.update(on_frame=frames.append)
            wall = time.perf_counter() - t0
            err = _fresh_rmse(session, Path(u.image).with_suffix(".exr"))
            share = f", {u.seconds_bake / full:.1%} of the full bake" if u.seconds_bake else ""
            first = frames[0]
            h, w = first.render.image.shape[:2]
            print(f"{label}: {u.change}, rebaked {u.rebaked}, bake {u.seconds_bake:.3f} s"
                  f"{share}; first (coarse {w}x{h}, s={first.render.stats['samples']}, camera "
                  f"pass {'reused' if first.render.stats['camera_pass_reused'] else 'made'}) "
                  f"frame {first.seconds:.2f} s after the save, final {wall:.2f} s; RMSE "
                  f"against a fresh bake {err:.2e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
