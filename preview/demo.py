"""``preview demo [-o DIR]``: bake the default scene and write its side-by-side image and a
short speed-against-error report (to ./out unless told otherwise).

To stay under three minutes on two cores the demo is smaller than ``preview report``: the
kitchen at 320x180 instead of 640x360, samples 1, 4, 16 and 64 (no 256), one timing run per
render, and a 256-sample traced reference instead of 1024 (kept in DIR, so a second demo
reuses it). The full figures come from ``preview report assets/kitchen.toml``.

Like the report it is, the demo sweeps every hit-lighting rung (a bake each: about 80 s in
all on two cores), but what it shows is the scene's default rung, the one a user of the
scene gets: the side-by-side image is that rung's cache@16, and the claim is made for it; the
output names the rung, so a reader knows which one the picture is.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from bake.errors import BakeError
from bake.progress import Progress
from bake.scene.load import load_scene
from preview.report import print_summary, run_report

DEMO_SIZE = (320, 180)
DEMO_SAMPLES = (1, 4, 16, 64)
DEMO_REFERENCE_SAMPLES = 256


def default_scene() -> Path:
    return Path(__file__).resolve().parents[1] / "assets" / "kitchen.toml"


def run_demo(out_dir="out", progress=None, scene=None):
    """The demo's report: `scene` (a path or a loaded Scene; default the kitchen)."""

    return run_report(scene or default_scene(), out_dir, size=DEMO_SIZE, samples=DEMO_SAMPLES,
                      reference_samples=DEMO_REFERENCE_SAMPLES, repeats=1, progress=progress)


def cmd_demo(args):

    path = default_scene()
    if not path.exists():
        raise BakeError(f"{path}: the default scene is missing from the installation")
    scene = load_scene(path)
    progress = Progress(enabled=False if args.json else None)
    w, h = DEMO_SIZE
    progress.note(f"demo: {path.name} at {w}x{h}, samples {','.join(map(str, DEMO_SAMPLES))}, "
                  f"reference traced at {DEMO_REFERENCE_SAMPLES} samples, every hit-lighting "
                  f"rung (shown: {scene.hit_lighting}, the scene's)")
    t0 = time.perf_counter()
    report = run_demo(args.output, progress, scene)
    seconds = time.perf_counter() - t0
    if args.json:
        print(json.dumps({**report, "demo_seconds": seconds}))
        return
    print_summary(report)
    out = Path(args.output).resolve()
    c = report["claim"]
    print(f"demo done in {seconds:.0f} s: side-by-side image {out / 'side_by_side.png'} "
          f"(cache@{c['cache_samples']}, {c['kernel']} kernel, {c['hit_lighting']} hit "
          f"lighting), report {out / 'report.md'}")


def register(sub):
    p = sub.add_parser("demo", help="bake the default scene; write its side-by-side and report")
    p.add_argument("-o", "--output", default="out", help="output folder (default ./out)")
    p.add_argument("--json", action="store_true", help="print one JSON object, no progress")
    p.set_defaults(func=cmd_demo)
