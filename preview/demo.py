"""``preview demo [-o DIR]``: bake the default scene and write its side-by-side image and a
short speed-against-error report (to ./out unless told otherwise).

To stay under three minutes on two cores the demo is smaller than ``preview report``: the
kitchen at 320x180 instead of 640x360, samples 1, 4, 16 and 64 (no 256), one timing run per
render, and a 256-sample traced reference instead of 1024 (kept in DIR, so a second demo
reuses it). The full figures come from ``preview report assets/kitchen.toml``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from bake.errors import BakeError
from bake.progress import Progress
from preview.report import print_summary, run_report

DEMO_SIZE = (320, 180)
DEMO_SAMPLES = (1, 4, 16, 64)
DEMO_REFERENCE_SAMPLES = 256


def default_scene() -> Path:
    return Path(__file__).resolve().parents[1] / "assets" / "kitchen.toml"


def run_demo(out_dir="out", progress=None, scene=None):

    return run_report(scene or default_scene(), out_dir, size=DEMO_SIZE, samples=DEMO_SAMPLES,
                      reference_samples=DEMO_REFERENCE_SAMPLES, repeats=1, progress=progress)


def cmd_demo(args):

    scene = default_scene()
    if not scene.exists():
        raise BakeError(f"{scene}: the default scene is missing from the installation")
    progress = Progress(enabled=False if args.json else None)
    w, h = DEMO_SIZE
    progress.note(f"demo: {scene.name} at {w}x{h}, samples {','.join(map(str, DEMO_SAMPLES))}, "
                  f"reference traced at {DEMO_REFERENCE_SAMPLES} samples")
    t0 = time.perf_counter()
    report = run_demo(args.output, progress)
    seconds = time.perf_counter() - t0
    if args.json:
        print(json.dumps({**report, "demo_seconds": seconds}))
        return
    print_summary(report)
    out = Path(args.output).resolve()
    print(f"demo done in {seconds:.0f} s: side-by-side image {out / 'side_by_side.png'}, "
          f"report {out / 'report.md'}")


def register(sub):
    p = sub.add_parser("demo", help="bake the default scene; write its side-by-side and report")
    p.add_argument("-o", "--output", default="out", help="output folder (default ./out)")
    p.add_argument("--json", action="store_true", help="print one JSON object, no progress")
    p.set_defaults(func=cmd_demo)
