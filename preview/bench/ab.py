"""Two source trees on one scene, interleaved: where a change moved a render's time.

This VM (and any shared machine) has spells: the same tree's kitchen render took 3.1-3.9 s
at one hour and 4.4-4.6 s at the next, so timings taken minutes apart do not compare. This
runs `preview render ... --json` in fresh processes, alternately with `PYTHONPATH` on the
other tree and on this one, `rounds` times, and prints each stage's range per tree (the
figures `render --json` reports: the camera pass, the reflection pass and its embree,
lookup and reuse parts) with the machine and the CPU time the hypervisor stole meanwhile
(Linux's /proc/stat "steal": a high share flags a spell).

Rerun: `python -m preview.bench.ab OTHER_TREE [SCENE] [--method cache traced] [--rounds 3]
[--size 640x360] [--samples 16] [--cache FILE]` (OTHER_TREE: a checkout, e.g. made with
`git worktree add /tmp/base COMMIT`; the cache method reads FILE, else one bake by this
tree, which both read). Each tree renders once untimed first, so numba's compiling a
changed kernel is not a round's figure. Not a test: it prints figures with the machine
they ran on.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from bake.machine import describe
from preview.bench.common import cache_file

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = ROOT / "assets" / "kitchen.toml"
STAGES = ("seconds", "seconds_primary", "seconds_reflect", "seconds_reflect_in_embree",
          "seconds_reflect_in_lookup", "seconds_reflect_in_reuse", "seconds_reflect_in_smoothing")


def steal_jiffies() -> int | None:
    """The machine's stolen CPU time so far (/proc/stat), None where there is none."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8])
    except (OSError, IndexError, ValueError):
        return None


def render_once(tree: Path, scene: Path, method: str, size: str, samples: int, cache, out):
    """One `preview render --json` in a fresh process with `tree` first on the path: its
    figures (STAGES) and the steal share of its wall time (None where unknown)."""
    cmd = [sys.executable, "-m", "preview.cli", "render", str(scene), "--method", method,
           "--samples", str(samples), "--size", size, "--json", "-o", str(out)]
    if method == "cache":
        cmd += ["--cache", str(cache)]
    env = {**os.environ, "PYTHONPATH": str(tree)}
    before = steal_jiffies()
    done = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True)
    after = steal_jiffies()
    if done.returncode != 0:
        raise SystemExit(f"ab: {tree}: render failed:\n{done.stderr.strip()[-2000:]}")
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    row = {k: float(figures.get(k, 0.0)) for k in STAGES}
    ticks = os.sysconf("SC_CLK_TCK") * (os.cpu_count() or 1)
    row["steal"] = (None if before is None or after is None or row["seconds"] <= 0 else
                    (after - before) / ticks / row["seconds"])
    return row


def table(results: dict) -> str:
    """Markdown: per method and stage, each tree's range over the rounds."""
    trees = list(results)
    methods = list(results[trees[0]])
    lines = ["| wall s | " + " | ".join(f"{m}, {t}" for m in methods for t in trees) + " |",
             "|---|" + "---|" * (len(methods) * len(trees))]
    for stage in (*STAGES, "steal"):
        cells = []
        for m in methods:
            for t in trees:
                vals = [r[stage] for r in results[t][m] if r[stage] is not None]
                cells.append(f"{min(vals):.2f}-{max(vals):.2f}" if vals else "-")
        name = stage.replace("seconds_", "").replace("seconds", "whole render")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m preview.bench.ab", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("other", type=Path, help="the other source tree (a checkout)")
    p.add_argument("scene", nargs="?", type=Path, default=DEFAULT)
    p.add_argument("--method", nargs="+", choices=("cache", "traced"),
                   default=["cache", "traced"])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--size", default="640x360")
    p.add_argument("--samples", type=int, default=16)
    p.add_argument("--cache", type=Path, help="the cache both trees read (default: a bake)")
    a = p.parse_args(argv)
    other = a.other.resolve()
    if not (other / "preview" / "cli.py").is_file():
        p.error(f"{a.other} is not a source tree of this project (no preview/cli.py)")
    if a.rounds < 1:
        p.error(f"--rounds must be positive, got {a.rounds}")
    scene = a.scene.resolve()
    trees = {"other": other, "this": ROOT}
    with tempfile.TemporaryDirectory() as tmp:
        cache = cache_file(a.cache, scene, tmp, "ab.rcache") if "cache" in a.method else None
        results = {t: {m: [] for m in a.method} for t in trees}
        # one untimed render per tree and method first: a tree whose kernels changed (or a
        # fresh checkout) compiles them into numba's cache on its first run (a minute here)
        for m in a.method:
            for tree in trees.values():
                render_once(tree, scene, m, a.size, a.samples, cache, Path(tmp) / "ab.png")
        for _ in range(a.rounds):
            for m in a.method:
                for name, tree in trees.items():
                    results[name][m].append(render_once(tree, scene, m, a.size, a.samples,
                                                        cache, Path(tmp) / "ab.png"))
    print(f"{scene.name}, {a.size}, {a.samples} samples, {a.rounds} interleaved rounds;"
          f" other = {other}, this = {ROOT}")
    print(table(results))
    print(f"machine: {describe()}")
    return results


if __name__ == "__main__":
    main()
