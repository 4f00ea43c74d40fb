"""``preview report SCENE [-o DIR] [--json]``: the subcommand's arguments and its output.

`preview.cli` finds the subcommand through the package's `register`; the work is
`preview.report.run.run_report`. With ``--json`` the whole report is printed as one JSON
object and no progress is shown; otherwise the table and a line of conclusions.

Every hit-lighting rung is swept unless ``--rungs`` names fewer (each is a bake of its own,
and its rows); ``--hit-lighting`` picks the rung the claim and the speedup are made for
without editing the scene file (default: the scene's ``hit_lighting``).
"""

from __future__ import annotations

import argparse
import json

from bake.args import count, image_size, positive_int
from bake.progress import Progress
from bake.scene.types import HIT_LIGHTING
from preview.report.markdown import print_summary
from preview.report.reference import DEFAULT_REFERENCE_SAMPLES
from preview.report.run import DEFAULT_SAMPLES, run_report


def _samples_list(text):
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") \
            from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"sample counts must be positive, got {text!r}")
    return values


def _rungs_list(text):
    values = list(dict.fromkeys(x.strip() for x in text.split(",") if x.strip()))
    unknown = [v for v in values if v not in HIT_LIGHTING]
    if not values or unknown:
        raise argparse.ArgumentTypeError(f"expected comma-separated rungs of "
                                         f"{', '.join(HIT_LIGHTING)}, got {text!r}")
    return values


def cmd_report(args):
    progress = Progress(enabled=False if args.json else None)
    report = run_report(args.scene, args.output, size=args.size, samples=args.samples,
                        reference_samples=args.reference_samples, repeats=args.repeats,
                        seed=args.seed, progress=progress, hit_lighting=args.hit_lighting,
                        rungs=args.rungs, hard_cases=args.hard_cases,
                        reuse_neighbours=args.reuse, smoothing=args.smooth)
    if args.json:
        print(json.dumps(report))
    else:
        print_summary(report)


def register(sub):
    p = sub.add_parser("report", help="speed against error: table, plot and side-by-side image")
    p.add_argument("scene")
    p.add_argument("-o", "--output", default="report", help="output folder (default ./report)")
    p.add_argument("--json", action="store_true", help="print one JSON object, no progress")
    p.add_argument("--size", type=image_size, default=None,
                   help="WxH (default: the scene camera's)")
    p.add_argument("--samples", type=_samples_list, default=list(DEFAULT_SAMPLES),
                   help="comma-separated sample counts (default 1,4,16,64,256)")
    p.add_argument("--reference-samples", type=positive_int, default=DEFAULT_REFERENCE_SAMPLES)
    p.add_argument("--repeats", type=positive_int, default=1,
                   help="runs per timing, in rounds of one run per row; the median is reported")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hit-lighting", choices=HIT_LIGHTING, default=None,
                   help="the rung the claim and the speedup are made for (default: the scene's)")
    p.add_argument("--rungs", type=_rungs_list, default=list(HIT_LIGHTING),
                   help=f"comma-separated hit-lighting rungs to sweep (default "
                        f"{','.join(HIT_LIGHTING)})")
    p.add_argument("--hard-cases", action="store_true",
                   help="add the 'Hard cases' section (the paper's known errors, ~1 min)")
    p.add_argument("--reuse", type=count, default=None,
                   help="neighbours whose samples each cached pixel reuses (0: none; default "
                        "the cache method's, preview.reuse); traced rows never reuse")
    p.add_argument("--smooth", type=count, default=None,
                   help="a-trous levels of lobe-guided smoothing of the cached rows (0: none; "
                        "default the cache method's, preview.smoothing); traced rows never "
                        "smooth")
    p.set_defaults(func=cmd_report)
