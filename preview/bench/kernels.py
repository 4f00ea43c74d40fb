"""Where a render's reflection pass goes, kernel by kernel, on one thread.

`render --json` splits the pass into embree, lookup, reuse and smoothing; this splits it by
function: each run is one warm render profiled by cProfile in a fresh process with one numba
thread and a one-thread tracer (so a kernel's figure is its own work, not shared cores),
and each function's own time (`tottime`, summed over its calls: a numba kernel is one
function to the profiler) is printed for the functions that take the most. With `--other
TREE` the same runs alternate with that checkout's (`PYTHONPATH`), round by round, as
`preview.bench.ab` does, so a change's effect is read in one stretch of the machine's time.

Rerun: `python -m preview.bench.kernels [SCENE] [--method cache traced] [--cache FILE]
[--size 640x360] [--samples 16] [--rounds 2] [--other TREE] [--top 12]` (the cache method
reads FILE, else one bake by this tree). Not a test: it prints figures with the machine
they ran on.
"""

from __future__ import annotations

import argparse
import cProfile
import inspect
import json
import os
import pstats
import subprocess
import sys
import tempfile
from pathlib import Path

from bake.cache.cachefile import load_brickmap
from bake.machine import describe
from bake.scene.load import load_scene
from preview.bench.common import cache_file
from preview.reflect import Context, render

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = ROOT / "assets" / "kitchen.toml"
PASS = "reflection pass"  # the row of the pass's own wall time


def profile_render(scene_path, method, size, samples, cache) -> dict:
    """One warm render (after an untimed one) under cProfile: {function: own seconds} and
    the reflection pass's wall seconds under PASS. Its source is what a child runs
    (`run_child`), after `_CHILD_PRELUDE` for the names it uses: nothing else of this file."""
    scene = load_scene(scene_path)
    brickmap = load_brickmap(cache) if method == "cache" else None
    ctx = Context.build(scene, threads=1)
    render(ctx, method, samples, brickmap=brickmap, size=size)  # compile, commit, warm up
    prof = cProfile.Profile()
    prof.enable()
    r = render(ctx, method, samples, brickmap=brickmap, size=size, seed=1)
    prof.disable()
    own = {}
    for (path, _line, name), (_cc, _nc, tottime, _ct, _callers) in pstats.Stats(prof).stats.items():
        key = f"{Path(path).stem}.{name}" if path != "~" else name
        own[key] = own.get(key, 0.0) + tottime
    own[PASS] = float(r.stats["seconds_reflect"])
    return own


# What `profile_render` uses, for the child that runs its source in another tree (which may
# be older than this file, or lack it): the same names as this module's imports above.
_CHILD_PRELUDE = f"""import cProfile, json, pstats
from pathlib import Path
from bake.cache.cachefile import load_brickmap
from bake.scene.load import load_scene
from preview.reflect import Context, render
PASS = {PASS!r}
"""


def run_child(tree: Path, scene: Path, method: str, size: str, samples: int, cache) -> dict:
    """`profile_render` in a fresh process with `tree` first on the path and one thread:
    its source, not this file (the other tree may be older than it)."""
    w, h = (int(v) for v in size.lower().split("x"))
    call = (f"print(json.dumps(profile_render({str(scene)!r}, {method!r}, ({w}, {h}), "
            f"{int(samples)}, {None if cache is None else str(cache)!r})))")
    code = _CHILD_PRELUDE + inspect.getsource(profile_render) + call
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree,
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"kernels: {tree}: render failed:\n{done.stderr.strip()[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def table(results: dict, top: int) -> str:
    """Markdown: per method and tree, each function's range over the rounds, for the `top`
    functions of the most time in any column, and the pass's wall time first."""
    columns = [(m, t) for t in results for m in results[t]]
    worst = {}
    for m, t in columns:
        for run in results[t][m]:
            for name, sec in run.items():
                if name != PASS:
                    worst[name] = max(worst.get(name, 0.0), sec)
    names = [PASS] + sorted(worst, key=worst.get, reverse=True)[:top]
    lines = ["| one thread, s | " + " | ".join(f"{m}, {t}" for m, t in columns) + " |",
             "|---|" + "---|" * len(columns)]
    for name in names:
        cells = []
        for m, t in columns:
            vals = [run.get(name, 0.0) for run in results[t][m]]
            cells.append(f"{min(vals):.3f}-{max(vals):.3f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m preview.bench.kernels", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scene", nargs="?", type=Path, default=DEFAULT)
    p.add_argument("--method", nargs="+", choices=("cache", "traced"), default=["cache"])
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--size", default="640x360")
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--cache", type=Path, help="the cache the runs read (default: a bake)")
    p.add_argument("--other", type=Path, help="a checkout to alternate with (optional)")
    p.add_argument("--top", type=int, default=12, help="functions listed (default 12)")
    a = p.parse_args(argv)
    try:
        _w, _h = (int(v) for v in a.size.lower().split("x"))
    except ValueError:
        p.error(f"--size must be WxH, got {a.size!r}")
    if a.rounds < 1 or a.top < 1 or a.samples < 1:
        p.error("--rounds, --top and --samples must be positive")
    trees = {"this": ROOT}
    if a.other is not None:
        other = a.other.resolve()
        if not (other / "preview" / "cli.py").is_file():
            p.error(f"{a.other} is not a source tree of this project (no preview/cli.py)")
        trees = {"other": other, "this": ROOT}
    scene = a.scene.resolve()
    with tempfile.TemporaryDirectory() as tmp:
        cache = cache_file(a.cache, scene, tmp, "kernels.rcache") if "cache" in a.method \
            else None
        results = {t: {m: [] for m in a.method} for t in trees}
        for _ in range(a.rounds):
            for m in a.method:
                for name, tree in trees.items():
                    results[name][m].append(run_child(tree, scene, m, a.size, a.samples,
                                                      cache))
    print(f"{scene.name}, {a.size}, {a.samples} samples, {a.rounds} round(s), one thread, "
          f"cProfile's own time per function" + (", trees interleaved" if a.other else ""))
    print(table(results, a.top))
    print(f"machine: {describe()}")
    return results


if __name__ == "__main__":
    main()
