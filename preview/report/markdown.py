"""The report as text: ``report.md`` and the summary printed on the terminal.

Both are made from the report's dict alone (what ``report.json`` holds), never from the run
that produced it, so a saved report can be written out again. Numbers are rounded for
reading (`fmt`); the JSON keeps them whole.
"""

from __future__ import annotations

import sys
from pathlib import Path

from preview.report.analysis import rmse_stalls
from preview.report.rows import Rows


def fmt(x, digits=3):
    """A number for a table: "-" for none, `digits` significant digits, thousands grouped."""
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
    for r in Rows.from_dicts(report["rows"]):
        with_bake = fmt(r.seconds_with_bake) if r.method == "cache" else ""
        lines.append(f"| {r.method} | {r.kernel or ''} | {r.samples} | "
                     f"{fmt(r.seconds)} | {fmt(r.seconds_reflect)} | {with_bake} | "
                     f"{fmt(r.rays)} | "
                     f"{r.rmse:.4g} | {r.flip:.4g} |")
    return "\n".join(lines)


def markdown(report) -> str:
    m, ref, b, c, sp = (report["machine"], report["reference"], report["bake"], report["claim"],
                        report["speedup"])
    rows = Rows.from_dicts(report["rows"])
    w, h = report["size"]
    kv = report["kernels"]
    yes = {True: "**yes**", False: "**no**"}
    lines = [
        f"# Speed against error: {Path(report['scene']).name if report['scene'] else 'scene'}",
        "",
        f"- Scene: `{report['scene']}` (content hash `{report['scene_hash'][:16]}`), "
        f"{w}x{h}, seed {report['seed']}.",
        f"- Reference: ray-traced, {ref['samples']} samples, {fmt(ref['seconds'])} s "
        f"({'reused from' if ref['cached'] else 'saved to'} `{Path(ref['path']).name}`).",
        f"- Machine: {m['platform']}; {m['cpu']}; {m['cores']} cores "
        f"({m['usable_cores']} usable); Python {m['python']}, numpy {m['numpy']}, "
        f"flip-evaluator {m['flip_evaluator']}.",
        f"- Times: wall clock of the whole render (own shading included, identical in both "
        f"methods), median of {report['repeats']} run(s). Errors on the "
        f"{next(iter(rows)).reflector_pixels:,} reflector pixels only.",
        "",
        f"**Bake** (one run): {fmt(b['seconds']['total'])} s (dice {fmt(b['seconds']['dice'])}, "
        f"shade {fmt(b['seconds']['shade'])}, build {fmt(b['seconds']['build'])}); "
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
        f"- Time {fmt(c['cache_seconds'])} s, {fmt(c['cache_seconds_with_bake'])} s with the "
        f"bake, vs {fmt(c['traced_seconds'])} s. Faster including the bake: "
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
                     f"{s['cache_error']:.4g} | {fmt(s['traced_seconds_at_equal_error'])} | "
                     f"{fmt(s['with_bake'])}x | {fmt(s['bake_reused'])}x | "
                     f"{fmt(s['reflection_pass'])}x |")
    stalls = rmse_stalls(rows)
    if stalls:
        where = ", ".join(f"{a} -> {b}" for a, b in stalls)
        lines += ["", f"Note: traced RMSE stops falling ({where} samples): the reference's own "
                  "noise (a few bright outlier pixels) bounds it there; FLIP is the steadier "
                  "measure, or raise --reference-samples."]
    at = sp["at_traced_samples"]
    lines += [
        "",
        f"At traced@{c['traced_samples']}'s time: {fmt(at['with_bake'])}x with the bake, "
        f"{fmt(at['bake_reused'])}x with the bake reused.",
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
        f"- `report.json`: every figure here. Report run: {fmt(report['seconds'])} s.",
        "",
    ]
    return "\n".join(lines)


def print_summary(report, stream=None):
    """The table and one line of conclusions, for the terminal."""
    stream = stream or sys.stdout
    c, sp = report["claim"], report["speedup"]
    print(markdown_table(report), file=stream)
    print(f"bake: {report['bake']['seconds']['total']:.2f} s; claim (cache@{c['cache_samples']} "
          f"error <= traced@{c['traced_samples']}, faster with the bake): "
          f"{'holds' if c['holds'] else 'does not hold'}; speedup at equal RMSE: "
          f"{fmt(sp['with_bake'])}x with bake, {fmt(sp['bake_reused'])}x bake reused; "
          f"closer kernel: {report['kernels']['closer']}", file=stream)
    print(f"wrote {report['files']['markdown']}, {report['files']['json']}, "
          f"{report['files']['plot']}, {report['files']['side_by_side']}", file=stream)
