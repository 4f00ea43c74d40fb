"""Speed against error: ``preview report SCENE [-o DIR] [--json]``.

For each sample count of the sweep, the scene is rendered ray-traced and from the cache
(with both filter kernels, ``footprint`` and ``paper``); each render is timed (wall clock,
median of ``--repeats`` runs) and compared on the reflector pixels with a high-sample
traced reference (``preview.metrics``: RMSE of linear radiance, FLIP of the sRGB image).
The bake is timed on its own and the cache's time is given with and without it (a bake is
reused across looks and frames).

The reference is computed once and kept in DIR, keyed by the scene's content (every mesh
array, material, light, camera and setting, plus the source of the shading and tracing
code, so a changed shader never compares against a stale reference), the image size, the
sample count and the seed.

The paper's comparison is always part of the sweep: the cache at 16 samples against tracing
at 64. *Speedup at equal error*: traced's error-time curve, interpolated linearly in log-log
between its two sample counts that bracket the cache@16 error (extrapolated from the end
segment, and flagged, where no two do), gives the time tracing needs for the cache's error;
divided by the cache's time with the bake, and without it.

Outputs in DIR: ``report.md``, ``report.json``, ``error_vs_time.png``, ``side_by_side.png``
and the cached ``reference-*.npz`` (with an EXR of it for looking at).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import statistics
import sys
import time
from dataclasses import fields, is_dataclass
from pathlib import Path

import numpy as np

from bake import machine
from bake.errors import BakeError
from bake.files import atomic_write
from bake.pipeline.bakery import bake_scene
from bake.progress import Progress
from bake.scene.load import load_scene
from bake.scene.types import KERNELS
from preview.args import image_size, positive_int
from preview.hard_cases import markdown as hard_cases_markdown
from preview.hard_cases import run_hard_cases
from preview.images import srgb_encode, write_exr
from preview.metrics import flip, flip_map, rmse
from preview.reflect import Context, render

DEFAULT_SAMPLES = (1, 4, 16, 64, 256)
DEFAULT_REFERENCE_SAMPLES = 1024
CACHE_SAMPLES, TRACED_SAMPLES = 16, 64  # the paper's comparison (Fig. 1)

# Every report (and report.json) has these keys; every row of report["rows"] has ROW_FIELDS.
REPORT_FIELDS = ("scene", "scene_hash", "size", "seed", "samples", "repeats", "machine",
                 "reference", "bake", "rows", "kernels", "claim", "speedup", "files", "seconds")
ROW_FIELDS = ("method", "kernel", "samples", "seconds", "seconds_runs", "seconds_reflect",
              "seconds_with_bake",
              "rays", "rmse", "flip", "reflector_pixels")

# The code a traced reference depends on, hashed into its key: every module of `bake`
# (shading, tracing, sampling, textures and the numba kernels they call) except those a
# traced render never runs, and preview/reflect.py.
_NOT_IN_A_TRACED_RENDER = ("bakery.py", "brickmap.py", "brickmap_kernels.py", "cachefile.py",
                           "cli.py", "dice.py", "progress.py", "errors.py", "hair.py")


def _reference_sources(root: Path):
    files = sorted(p for p in (root / "bake").glob("*.py")
                   if p.name not in _NOT_IN_A_TRACED_RENDER and not p.name.startswith("bench"))
    return files + [root / "preview" / "reflect.py"]


# ---------------------------------------------------------------------------------------
# Machine and hashing


def machine_info() -> dict:

    try:
        from importlib.metadata import version

        flip_version = version("flip-evaluator")
    except Exception:  # noqa: BLE001 - only informative
        flip_version = None
    return {**machine.machine_info(), "flip_evaluator": flip_version}


def _feed(h, value):
    """Hash a value: dataclasses, dicts, sequences, arrays and scalars, by content."""
    if is_dataclass(value) and not isinstance(value, type):
        h.update(type(value).__name__.encode())
        for f in fields(value):
            if f.name == "path":
                continue  # where the scene lives is not what it is
            h.update(f.name.encode())
            _feed(h, getattr(value, f.name))
    elif isinstance(value, dict):
        h.update(b"{")
        for k in sorted(value, key=str):
            h.update(str(k).encode())
            _feed(h, value[k])
        h.update(b"}")
    elif isinstance(value, (list, tuple)):
        h.update(b"[")
        for v in value:
            _feed(h, v)
        h.update(b"]")
    elif isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    else:
        h.update(repr(value).encode())


def scene_hash(scene) -> str:
    """Hex digest of the scene's content and of the code its reference image depends on."""
    h = hashlib.sha256()
    _feed(h, scene)
    root = Path(__file__).resolve().parents[1]
    for p in _reference_sources(root):
        if p.exists():
            h.update(p.relative_to(root).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _timed(ctx, method, samples, repeats, **kw):
    """Render `repeats` times; the first render and the wall times of all runs."""

    first, runs, reflect = None, [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = render(ctx, method, samples, **kw)
        runs.append(time.perf_counter() - t0)
        reflect.append(r.stats["seconds_reflect"])
        if first is None:
            first = r
    first.stats["seconds_reflect_median"] = statistics.median(reflect)
    return first, runs


def reference_image(ctx, scene, size, samples, seed, directory, digest, progress=None):
    """The traced reference: loaded from `directory` when this scene/size/samples/seed was
    rendered before, else rendered and saved there. Returns (dict, image, reflector)."""

    w, h = size
    key = f"{digest[:16]}-{w}x{h}-s{samples}-seed{seed}"
    path = Path(directory) / f"reference-{key}.npz"
    if path.exists():
        try:
            with np.load(path) as z:
                image, mask = z["image"], z["reflector"]
                seconds, rays = float(z["seconds"]), int(z["rays"])
            if image.shape == (h, w, 3) and mask.shape == (h, w):
                return ({"samples": samples, "seed": seed, "seconds": seconds, "rays": rays,
                         "cached": True, "path": str(path), "key": key}, image, mask)
        except (OSError, KeyError, ValueError):
            pass  # unreadable: render it again
    t0 = time.perf_counter()
    r = render(ctx, "traced", samples, size=size, seed=seed, progress=progress)
    seconds = time.perf_counter() - t0

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, image=r.image, reflector=r.reflector, seconds=seconds, rays=r.rays)

    atomic_write(path, write)
    write_exr(path.with_suffix(".exr"), r.image)
    return ({"samples": samples, "seed": seed, "seconds": seconds, "rays": r.rays,
             "cached": False, "path": str(path), "key": key}, r.image, r.reflector)


def interpolate_time(points, error):
    """Time at which a curve of (seconds, error) points, in sample order, reaches `error`:
    linear in log-log between the first two consecutive points that bracket it, else
    extrapolated from the nearest end segment. Returns (seconds, extrapolated)."""
    pts = [(t, e) for t, e in points if t > 0 and e > 0]
    if error <= 0 or not pts:
        return None, True
    if len(pts) == 1:
        return pts[0][0], pts[0][1] != error
    lt = [math.log(t) for t, _ in pts]
    le = [math.log(e) for _, e in pts]
    x = math.log(error)
    for i in range(len(pts) - 1):
        lo, hi = sorted((le[i], le[i + 1]))
        if lo <= x <= hi:
            if le[i + 1] == le[i]:
                return pts[i][0], False
            f = (x - le[i]) / (le[i + 1] - le[i])
            return math.exp(lt[i] + f * (lt[i + 1] - lt[i])), False
    # Outside the curve's range: extend the end segment whose end is nearer in error.
    i = len(pts) - 2 if abs(x - le[-1]) < abs(x - le[0]) else 0
    if le[i + 1] == le[i]:
        return pts[i][0], True
    slope = (lt[i + 1] - lt[i]) / (le[i + 1] - le[i])
    return math.exp(lt[i] + slope * (x - le[i])), True


def _row(method, kernel, samples, r, runs, bake_seconds, ref, mask):
    sec = statistics.median(runs)
    return {"method": method, "kernel": kernel, "samples": samples, "seconds": sec,
            "seconds_runs": runs,
            # the reflection pass alone: the camera pass (primary rays, every pixel's own
            # shading) is the same work in both methods and not what the cache speeds up
            "seconds_reflect": r.stats["seconds_reflect_median"],
            "seconds_with_bake": sec + bake_seconds if method == "cache" else sec,
            "rays": int(r.rays), "rmse": rmse(ref, r.image, mask),
            "flip": flip(ref, r.image, mask), "reflector_pixels": int(mask.sum())}


def _find(rows, method, kernel, samples):
    for r in rows:
        if r["method"] == method and r["kernel"] == kernel and r["samples"] == samples:
            return r
    return None


def _curve(rows, method, kernel):
    return sorted((r for r in rows if r["method"] == method and r["kernel"] == kernel),
                  key=lambda r: r["samples"])


def compare_kernels(rows) -> dict:
    """Which cache kernel is closer to the reference: per sample count and overall."""
    per = []
    for s in sorted({r["samples"] for r in rows if r["method"] == "cache"}):
        a, b = _find(rows, "cache", "footprint", s), _find(rows, "cache", "paper", s)
        if a and b:
            per.append({"samples": s, "rmse": "footprint" if a["rmse"] <= b["rmse"] else "paper",
                        "flip": "footprint" if a["flip"] <= b["flip"] else "paper",
                        "rmse_ratio_paper_over_footprint": b["rmse"] / max(a["rmse"], 1e-300)})
    if not per:
        return {"closer": None, "per_samples": per}
    wins = sum(p["rmse"] == "footprint" for p in per)
    logratio = sum(math.log(max(p["rmse_ratio_paper_over_footprint"], 1e-300)) for p in per)
    closer = ("footprint" if wins * 2 > len(per) or (wins * 2 == len(per) and logratio >= 0)
              else "paper")
    return {"closer": closer, "footprint_wins": wins, "of": len(per),
            "geometric_mean_rmse_ratio_paper_over_footprint": math.exp(logratio / len(per)),
            "per_samples": per}


def claim_and_speedup(rows, bake_seconds, kernel):
    """The paper's claim (cache@16 vs traced@64) and the speedups at equal error."""
    c, t = _find(rows, "cache", kernel, CACHE_SAMPLES), _find(rows, "traced", None,
                                                               TRACED_SAMPLES)
    claim = {"kernel": kernel, "cache_samples": CACHE_SAMPLES, "traced_samples": TRACED_SAMPLES,
             "cache_rmse": c["rmse"], "traced_rmse": t["rmse"],
             "cache_flip": c["flip"], "traced_flip": t["flip"],
             "cache_seconds": c["seconds"], "cache_seconds_with_bake": c["seconds"] + bake_seconds,
             "traced_seconds": t["seconds"],
             "error_at_most_traced_rmse": c["rmse"] <= t["rmse"],
             "error_at_most_traced_flip": c["flip"] <= t["flip"],
             "faster_with_bake": c["seconds"] + bake_seconds < t["seconds"],
             "faster_bake_reused": c["seconds"] < t["seconds"]}
    claim["holds"] = claim["error_at_most_traced_rmse"] and claim["faster_with_bake"]
    claim["holds_bake_reused"] = claim["error_at_most_traced_rmse"] and claim["faster_bake_reused"]
    traced = _curve(rows, "traced", None)
    speedup = {"kernel": kernel, "cache_samples": CACHE_SAMPLES}
    for metric in ("rmse", "flip"):
        tt, extra = interpolate_time([(r["seconds"], r[metric]) for r in traced], c[metric])
        tr, _ = interpolate_time([(r["seconds_reflect"], r[metric]) for r in traced], c[metric])
        speedup[metric] = {
            "cache_error": c[metric], "traced_seconds_at_equal_error": tt, "extrapolated": extra,
            "with_bake": tt / (c["seconds"] + bake_seconds) if tt else None,
            "bake_reused": tt / c["seconds"] if tt else None,
            "reflection_pass": tr / c["seconds_reflect"] if tr else None}
    speedup["with_bake"] = speedup["rmse"]["with_bake"]
    speedup["bake_reused"] = speedup["rmse"]["bake_reused"]
    speedup["at_traced_samples"] = {"with_bake": t["seconds"] / (c["seconds"] + bake_seconds),
                                    "bake_reused": t["seconds"] / c["seconds"]}
    return claim, speedup


def run_report(scene, out_dir, *, size=None, samples=DEFAULT_SAMPLES,
               reference_samples=DEFAULT_REFERENCE_SAMPLES, repeats=1, seed=0, progress=None,
               bake=None, kernels=KERNELS, hard_cases=False) -> dict:
    """Run the sweep and write report.md/json and the figures into out_dir; returns the dict.

    `scene` is a path or a loaded Scene; `bake` an existing BakeResult to reuse (its
    recorded seconds are reported), else the scene is baked here."""

    t_start = time.perf_counter()
    if not isinstance(scene, (str, os.PathLike)):
        scene_obj = scene
    else:
        scene_obj = load_scene(scene)
    if repeats < 1:
        raise BakeError(f"repeats must be positive, got {repeats}")
    samples = tuple(sorted(set(int(s) for s in samples)))
    if not samples or samples[0] < 1:
        raise BakeError(f"sample counts must be positive, got {samples}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    size = tuple(size or (scene_obj.camera.width, scene_obj.camera.height))
    stage = progress.stage if progress else (lambda label: None)
    note = progress.note if progress else (lambda text: None)
    kernel = scene_obj.kernel if scene_obj.kernel in kernels else kernels[0]

    ctx = Context.build(scene_obj)
    digest = scene_hash(scene_obj)
    ref_info, ref, mask = reference_image(ctx, scene_obj, size, reference_samples, seed, out,
                                          digest, stage(f"reference {reference_samples}"))
    if not mask.any():
        raise BakeError(f"{scene_obj.path or '<scene>'}: no reflector pixels at {size[0]}x"
                        f"{size[1]}: nothing to compare")
    note(f"reference: {'reused ' if ref_info['cached'] else ''}{ref_info['path']}")

    if bake is None:
        # A coarse bake first, untimed: the first run on a machine compiles the numba
        # kernels (tens of seconds), which is not the bake's cost.
        bake_scene(scene_obj, rate=scene_obj.extent / 16)
        bake = bake_scene(scene_obj, progress=progress)
    bm = bake.brickmap
    bake_seconds = float(bake.seconds["total"])
    bake_info = {"seconds": dict(bake.seconds), "points": int(bake.points),
                 "bytes": int(bm.nbytes), "bricks": int(sum(bm.brick_counts())),
                 "levels": int(len(bm.levels))}

    # Warm up (numba kernels compiled or loaded, embree scenes committed) so no row pays.
    render(ctx, "traced", 1, size=size, seed=seed)
    render(ctx, "cache", 1, brickmap=bm, kernel=kernel, size=size, seed=seed)

    plan = [("traced", None, s) for s in sorted(set(samples) | {TRACED_SAMPLES})]
    for k in kernels:
        plan += [("cache", k, s) for s in sorted(set(samples) | {CACHE_SAMPLES})]
    rows, images = [], {}
    for method, k, s in plan:
        label = f"{method}{'/' + k if k else ''} {s}"
        r, runs = _timed(ctx, method, s, repeats, brickmap=bm if method == "cache" else None,
                         kernel=k, size=size, seed=seed, progress=stage(label))
        rows.append(_row(method, k, s, r, runs, bake_seconds if method == "cache" else 0.0,
                         ref, mask))
        if (method, k, s) in (("cache", kernel, CACHE_SAMPLES), ("traced", None, TRACED_SAMPLES)):
            images[method] = r.image

    claim, speedup = claim_and_speedup(rows, bake_seconds, kernel)
    files = {"markdown": str(out / "report.md"), "json": str(out / "report.json"),
             "plot": str(out / "error_vs_time.png"),
             "side_by_side": str(out / "side_by_side.png"), "reference": ref_info["path"]}
    report = {"scene": str(scene_obj.path) if scene_obj.path else None, "scene_hash": digest,
              "size": list(size), "seed": seed, "samples": list(samples), "repeats": repeats,
              "machine": machine_info(), "reference": ref_info, "bake": bake_info,
              "rows": rows, "kernels": compare_kernels(rows), "claim": claim,
              "speedup": speedup, "files": files, "seconds": None}

    plot_error_vs_time(report, out / "error_vs_time.png")
    side_by_side(images["cache"], images["traced"], ref, mask, out / "side_by_side.png",
                 kernel=kernel)
    if hard_cases:  # the paper's known errors, before and after (preview.hard_cases)

        report["hard_cases"] = run_hard_cases(size=(160, 90), progress=note)
    report["seconds"] = time.perf_counter() - t_start
    text = json.dumps(report, indent=1)
    atomic_write(out / "report.json", lambda tmp: Path(tmp).write_text(text))
    md = markdown(report)
    if report.get("hard_cases"):

        md += "\n\n" + hard_cases_markdown(report["hard_cases"])
    atomic_write(out / "report.md", lambda tmp: Path(tmp).write_text(md))
    return report


# ---------------------------------------------------------------------------------------
# Writing


def _f(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, float):
        if x == 0:
            return "0"
        if abs(x) >= 100:
            return f"{x:,.0f}"
        return f"{x:.{digits}g}"
    return f"{x:,}" if isinstance(x, int) else str(x)


def markdown_table(report) -> str:
    lines = ["| method | kernel | samples | time (s) | reflection pass (s) | time + bake (s) "
             "| rays | RMSE | FLIP |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in report["rows"]:
        with_bake = _f(r["seconds_with_bake"]) if r["method"] == "cache" else ""
        lines.append(f"| {r['method']} | {r['kernel'] or ''} | {r['samples']} | "
                     f"{_f(r['seconds'])} | {_f(r['seconds_reflect'])} | {with_bake} | "
                     f"{_f(r['rays'])} | "
                     f"{r['rmse']:.4g} | {r['flip']:.4g} |")
    return "\n".join(lines)


def markdown(report) -> str:
    m, ref, b, c, sp = (report["machine"], report["reference"], report["bake"], report["claim"],
                        report["speedup"])
    w, h = report["size"]
    kv = report["kernels"]
    yes = {True: "**yes**", False: "**no**"}
    lines = [
        f"# Speed against error: {Path(report['scene']).name if report['scene'] else 'scene'}",
        "",
        f"- Scene: `{report['scene']}` (content hash `{report['scene_hash'][:16]}`), "
        f"{w}x{h}, seed {report['seed']}.",
        f"- Reference: ray-traced, {ref['samples']} samples, {_f(ref['seconds'])} s "
        f"({'reused from' if ref['cached'] else 'saved to'} `{Path(ref['path']).name}`).",
        f"- Machine: {m['platform']}; {m['cpu']}; {m['cores']} cores "
        f"({m['usable_cores']} usable); Python {m['python']}, numpy {m['numpy']}, "
        f"flip-evaluator {m['flip_evaluator']}.",
        f"- Times: wall clock of the whole render (own shading included, identical in both "
        f"methods), median of {report['repeats']} run(s). Errors on the "
        f"{report['rows'][0]['reflector_pixels']:,} reflector pixels only.",
        "",
        f"**Bake** (one run): {_f(b['seconds']['total'])} s (dice {_f(b['seconds']['dice'])}, "
        f"shade {_f(b['seconds']['shade'])}, build {_f(b['seconds']['build'])}); "
        f"{b['points']:,} micropolygons, {b['bricks']:,} bricks in {b['levels']} levels, "
        f"{b['bytes'] / 2**20:.1f} MiB.",
        "",
        markdown_table(report),
        "",
        "## The paper's claim",
        "",
        f"Cache ({c['kernel']}) at {c['cache_samples']} samples against tracing at "
        f"{c['traced_samples']}:",
        "",
        f"- RMSE {c['cache_rmse']:.4g} vs {c['traced_rmse']:.4g}; FLIP {c['cache_flip']:.4g} vs "
        f"{c['traced_flip']:.4g}. Error at most traced's (RMSE): "
        f"{yes[c['error_at_most_traced_rmse']]}; (FLIP): {yes[c['error_at_most_traced_flip']]}.",
        f"- Time {_f(c['cache_seconds'])} s, {_f(c['cache_seconds_with_bake'])} s with the bake, "
        f"vs {_f(c['traced_seconds'])} s. Faster including the bake: "
        f"{yes[c['faster_with_bake']]}; with the bake reused: {yes[c['faster_bake_reused']]}.",
        f"- **Claim holds** (error at most traced@{c['traced_samples']}'s, in less total time "
        f"with the bake): {yes[c['holds']]}; with the bake reused: {yes[c['holds_bake_reused']]}.",
        "",
        "Speedup at equal error (traced's time-error curve interpolated in log-log to the "
        f"cache@{c['cache_samples']} error):",
        "",
        "| error | cache error | traced time at it (s) | with bake | bake reused "
        "| reflection pass alone |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for metric in ("rmse", "flip"):
        s = sp[metric]
        lines.append(f"| {metric.upper()}{' (extrapolated)' if s['extrapolated'] else ''} | "
                     f"{s['cache_error']:.4g} | {_f(s['traced_seconds_at_equal_error'])} | "
                     f"{_f(s['with_bake'])}x | {_f(s['bake_reused'])}x | "
                     f"{_f(s['reflection_pass'])}x |")
    traced = _curve(report["rows"], "traced", None)
    stalls = [(a["samples"], b["samples"]) for a, b in zip(traced, traced[1:], strict=False)
              if b["rmse"] >= a["rmse"]]
    if stalls:
        where = ", ".join(f"{a} -> {b}" for a, b in stalls)
        lines += ["", f"Note: traced RMSE stops falling ({where} samples): the reference's own "
                  "noise (a few bright outlier pixels) bounds it there; FLIP is the steadier "
                  "measure, or raise --reference-samples."]
    at = sp["at_traced_samples"]
    lines += [
        "",
        f"At traced@{c['traced_samples']}'s time: {_f(at['with_bake'])}x with the bake, "
        f"{_f(at['bake_reused'])}x with the bake reused.",
        "",
        "## Kernels",
        "",
    ]
    if kv["closer"]:
        per = ", ".join(f"{p['samples']}: {p['rmse']}" for p in kv["per_samples"])
        lines.append(
            f"**{kv['closer']}** is closer to the reference: lower RMSE at "
            f"{kv['footprint_wins']} of {kv['of']} sample counts for footprint ({per}); paper's "
            f"RMSE is {kv['geometric_mean_rmse_ratio_paper_over_footprint']:.3g}x footprint's "
            "(geometric mean).")
    lines += [
        "",
        "## Files",
        "",
        "- `error_vs_time.png`: error against time, log-log, one curve per method and kernel; "
        "dashed: the cache with its bake time added.",
        f"- `side_by_side.png`: cache@{c['cache_samples']} | traced@{c['traced_samples']} | "
        f"FLIP error map of cache@{c['cache_samples']} against the reference | reference.",
        f"- `report.json`: every figure here. Report run: {_f(report['seconds'])} s.",
        "",
    ]
    return "\n".join(lines)


_COLORS = {("traced", None): "tab:blue", ("cache", "footprint"): "tab:orange",
           ("cache", "paper"): "tab:green"}


def plot_error_vs_time(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, bake = report["rows"], report["bake"]["seconds"]["total"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.4))
    for ax, metric in zip(axes, ("rmse", "flip"), strict=True):
        for (method, kernel), color in _COLORS.items():
            cur = _curve(rows, method, kernel)
            if not cur:
                continue
            t = [r["seconds"] for r in cur]
            e = [r[metric] for r in cur]
            name = method if kernel is None else f"cache ({kernel})"
            ax.plot(t, e, "o-", color=color, label=name)
            for r in cur:
                ax.annotate(str(r["samples"]), (r["seconds"], r[metric]), fontsize=7,
                            textcoords="offset points", xytext=(3, 3), color=color)
            if method == "cache":
                ax.plot([x + bake for x in t], e, "s--", color=color, alpha=0.6, ms=4,
                        label=f"{name} + bake")
        c = report["claim"]
        ax.axhline(c[f"cache_{metric}"], color="gray", lw=0.7, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel(f"{metric.upper()} on reflector pixels")
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=8)
    name = Path(report["scene"]).name if report["scene"] else "scene"
    w, h = report["size"]
    fig.suptitle(f"{name} {w}x{h}: error against time (reference: traced "
                 f"{report['reference']['samples']} samples; bake {bake:.3g} s)", fontsize=10)
    fig.tight_layout()
    atomic_write(Path(path), lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def side_by_side(cache_img, traced_img, reference, mask, path, *, kernel="footprint",
                 cache_samples=CACHE_SAMPLES, traced_samples=TRACED_SAMPLES):
    """cache | traced | FLIP heatmap (cache against the reference) | reference, labelled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    h, w = reference.shape[:2]
    heat = flip_map(reference, cache_img, mask)
    panels = [
        (srgb_encode(cache_img), None, f"cache ({kernel}) @ {cache_samples}  "
         f"RMSE {rmse(reference, cache_img, mask):.3g}"),
        (srgb_encode(traced_img), None, f"traced @ {traced_samples}  "
         f"RMSE {rmse(reference, traced_img, mask):.3g}"),
        (heat, "magma", f"FLIP(cache, reference), mean {heat[mask].mean():.3g}"),
        (srgb_encode(reference), None, "reference (traced)"),
    ]
    scale = max(1, math.ceil(320 / w))  # small images are enlarged so the labels fit
    pw, ph, top, dpi = w * scale, h * scale, 22, 100
    fig = plt.figure(figsize=(4 * pw / dpi, (ph + top) / dpi), dpi=dpi)
    for i, (img, cmap, title) in enumerate(panels):
        ax = fig.add_axes([i / 4, 0, 1 / 4, ph / (ph + top)])
        ax.imshow(img, cmap=cmap, vmin=0, vmax=1, interpolation="nearest")
        ax.set_axis_off()
        fig.text((i + 0.5) / 4, 1 - 0.5 * top / (ph + top), title, ha="center", va="center",
                 fontsize=8)
    atomic_write(Path(path), lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    plt.close(fig)


# ---------------------------------------------------------------------------------------
# Command line


def _samples_list(text):
    import argparse

    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") \
            from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"sample counts must be positive, got {text!r}")
    return values


def print_summary(report, stream=None):
    stream = stream or sys.stdout
    c, sp = report["claim"], report["speedup"]
    print(markdown_table(report), file=stream)
    print(f"bake: {report['bake']['seconds']['total']:.2f} s; claim (cache@{c['cache_samples']} "
          f"error <= traced@{c['traced_samples']}, faster with the bake): "
          f"{'holds' if c['holds'] else 'does not hold'}; speedup at equal RMSE: "
          f"{_f(sp['with_bake'])}x with bake, {_f(sp['bake_reused'])}x bake reused; "
          f"closer kernel: {report['kernels']['closer']}", file=stream)
    print(f"wrote {report['files']['markdown']}, {report['files']['json']}, "
          f"{report['files']['plot']}, {report['files']['side_by_side']}", file=stream)


def cmd_report(args):

    progress = Progress(enabled=False if args.json else None)
    report = run_report(args.scene, args.output, size=args.size, samples=args.samples,
                        reference_samples=args.reference_samples, repeats=args.repeats,
                        seed=args.seed, progress=progress, hard_cases=args.hard_cases)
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
                   help="runs per timing; the median is reported")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hard-cases", action="store_true",
                   help="add the 'Hard cases' section (the paper's known errors, ~1 min)")
    p.set_defaults(func=cmd_report)
