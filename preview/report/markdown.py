"""The report as text: ``report.md`` and the summary printed on the terminal.

The table has a row per (method, kernel, hit-lighting rung, samples), the rung in a column
of its own; a section says which rung is closer to the reference and which wins on speed
against error; another sets the cone-traced rows beside cache@16 and traced@64. The text and
the summary are made from the report's dict alone (what ``report.json`` holds), never from
the run that produced it, so a saved report can be written out again. Numbers are rounded
for reading (`fmt`); the JSON keeps them whole.
"""

from __future__ import annotations

import sys
from pathlib import Path

from preview.report.analysis import rmse_stalls
from preview.report.rows import CACHE_SAMPLES, Rows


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
    lines = ["| method | kernel | hit lighting | samples | time (s) | reflection pass (s) "
             "| of it: embree / lookup / reuse / smoothing | time + bake (s) | rays | RMSE "
             "| FLIP |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in Rows.from_dicts(report["rows"]):
        with_bake = fmt(r.seconds_with_bake) if r.uses_bake else ""
        shares = r.reflect_shares()
        shares = " / ".join(f"{100 * x:.0f}%" for x in shares) if shares else ""
        lines.append(f"| {r.method} | {r.kernel or ''} | {r.hit_lighting or ''} | {r.samples} | "
                     f"{fmt(r.seconds)} | {fmt(r.seconds_reflect)} | {shares} | {with_bake} | "
                     f"{fmt(r.rays)} | "
                     f"{r.rmse:.4g} | {r.flip:.4g} |")
    return "\n".join(lines)


def _bake_line(rung, b) -> str:
    """One bake: its time, its steps, what it made."""
    sec = b["seconds"]
    return (f"{rung}: {fmt(sec['total'])} s (dice {fmt(sec['dice'])}, shade {fmt(sec['shade'])}, "
            f"build {fmt(sec['build'])}); {b['points']:,} micropolygons, {b['bricks']:,} bricks "
            f"in {b['levels']} levels, {b['bytes'] / 2**20:.1f} MiB")


def rungs_markdown(rv) -> list[str]:
    """The "Hit lighting" section: which rung is closer, and which wins on speed against
    error (`preview.report.analysis.compare_rungs`)."""
    lines = ["## Hit lighting", "",
             f"Rungs swept: {', '.join(rv['swept'])}, with the {rv['kernel']} kernel; the "
             f"scene's default (the claim's): **{rv['default']}**.", ""]
    if rv["closer"]:
        per = ", ".join(f"{p['samples']}: {p['rmse']}" for p in rv["per_samples"])
        per_flip = ", ".join(f"{p['samples']}: {p['flip']}" for p in rv["per_samples"])
        gm = ", ".join(f"{r} {g:.4g}" for r, g in rv["geometric_mean_rmse"].items())
        wins = rv["rmse_wins"][rv["closer"]]
        tie = list(rv["rmse_wins"].values()).count(wins) > 1
        lines += [
            f"**{rv['closer']}** is the closer rung to the reference: lower RMSE at {wins} of "
            f"{rv['of']} sample counts ({per}; geometric mean RMSE: {gm}"
            f"{', which breaks the tie' if tie else ''}). By FLIP: **{rv['closer_flip']}** "
            f"({per_flip}).", ""]
    else:
        lines += ["One rung swept: no rung comparison.", ""]
    if rv["speedup"]:
        lines += [f"Speed against error: traced's time to reach each rung's "
                  f"cache@{CACHE_SAMPLES} error, over that rung's time:", "",
                  "| rung | bake (s) | RMSE | speedup with bake | bake reused | FLIP "
                  "| speedup with bake | bake reused |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|"]
        for r, sp in rv["speedup"].items():
            cells = [f"{sp[m]['cache_error']:.4g}{' (extrapolated)' * sp[m]['extrapolated']}"
                     f" | {fmt(sp[m]['with_bake'])}x | {fmt(sp[m]['bake_reused'])}x"
                     for m in ("rmse", "flip")]
            lines.append(f"| {r} | {fmt(sp['bake_seconds'])} | {cells[0]} | {cells[1]} |")
    if rv["faster"]:
        lines += ["", f"**{rv['faster']}** wins on speed against error (the larger speedup at "
                  f"equal RMSE with the bake reused); with the bake: "
                  f"**{rv['faster_with_bake']}**."]
    return lines


def cone_tracing_markdown(ct) -> list[str]:
    """The "Cone tracing" section (`preview.report.analysis.compare_cone_tracing`): each
    sub-cone count's error and time as multiples of cache@16's and traced@64's."""
    if not ct or not ct["rows"]:
        return []
    lines = ["## Cone tracing", "",
             f"`preview.vct` marches the {ct['hit_lighting']} map (no rays; samples are "
             f"sub-cones per lobe), against cache@{ct['cache_samples']} "
             f"({ct['cache_kernel']}, the same map) and traced@{ct['traced_samples']}: "
             f"multiples of their RMSE, FLIP, time and reflection-pass time (below 1: vct "
             f"wins).", "",
             "| sub-cones | RMSE | FLIP | time (s) | reflection pass (s) | vs cache: RMSE, FLIP, "
             "time, pass | vs traced: RMSE, FLIP, time, pass | traced's time at equal RMSE |",
             "|---:|---:|---:|---:|---:|---|---|---:|"]
    for e in ct["rows"]:
        vs = [", ".join(f"{fmt(x)}x" for x in e["against"][n]["ratio"].values())
              if n in e["against"] else "-" for n in ("cache", "traced")]
        sp = e["speedup"]["rmse"]
        at = (f"{fmt(sp['traced_seconds_at_equal_error'])} s"
              f"{' (extrapolated)' * sp['extrapolated']}")
        lines.append(f"| {e['samples']} | {e['rmse']:.4g} | {e['flip']:.4g} | "
                     f"{fmt(e['seconds'])} | {fmt(e['seconds_reflect'])} | {vs[0]} | {vs[1]} "
                     f"| {at} |")
    return lines


def _cache_values(rows, attr) -> str | None:
    """The cache rows' distinct values of `attr`, listed ("16, 28"); None where all are 0."""
    values = sorted({getattr(r, attr) for r in rows if r.method == "cache"})
    return None if values in ([], [0]) else ", ".join(map(str, values))


def _reuse_line(rows) -> str:
    """How the cache rows reused their neighbours' samples (`preview.reuse`)."""
    counts = _cache_values(rows, "reuse_neighbours")
    if counts is None:
        return "- Spatial reuse: none (each pixel averages its own samples)."
    return (f"- Spatial reuse (cache rows): each reflector pixel also weighs the samples of "
            f"up to {counts} neighbouring pixels (pairwise MIS, `preview.reuse`); traced rows "
            f"average their own samples only.")


def _smoothing_line(rows) -> str:
    """How the cache rows smoothed their reflections (`preview.smoothing`)."""
    levels = _cache_values(rows, "smoothing_levels")
    if levels is None:
        return "- Smoothing: none."
    return (f"- Smoothing (cache rows): {levels} a-trous level(s) over the pixels whose lobes "
            f"see the same reflection (`preview.smoothing`); traced rows are not smoothed.")


def _allocation_line(rows) -> str | None:
    """Where the cache rows took fewer samples than their count (`preview.allocate`)."""
    means = {r.samples: r.samples_mean for r in rows
             if r.method == "cache" and 0 < r.samples_mean < r.samples}
    if not means:
        return None
    fewer = [f"{s} -> {m:.1f}" for s, m in sorted(means.items())]
    return (f"- Sample allocation (cache rows): fewer rays where a pilot finds a reflector "
            f"quiet (`preview.allocate`), per reflector pixel on average: {', '.join(fewer)}; "
            f"traced rows take their count everywhere.")


def _reference_noise(ref, claim) -> str:
    """The reference line's account of its own noise (`reference.noise_of_halves`)."""
    noise = ref.get("noise_mse")
    if noise is None:
        return ""
    share = noise / max(claim["cache_rmse"] ** 2, 1e-300)
    return (f"; its own noise, from its two independent halves: MSE {noise:.3g}, "
            f"{share:.0%} of cache@{claim['cache_samples']}'s (it adds to every row's; "
            "the speedup below is also given on errors less it)")


def _less_noise(sp) -> str:
    less = sp.get("rmse_less_reference_noise")
    return (f" ({fmt(less['bake_reused'])}x on errors less the reference's noise)"
            if less else "")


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
        f"({'reused from' if ref['cached'] else 'saved to'} `{Path(ref['path']).name}`)"
        f"{_reference_noise(ref, c)}.",
        f"- Machine: {m['platform']}; {m['cpu']}; {m['cores']} cores "
        f"({m['usable_cores']} usable); Python {m['python']}, numpy {m['numpy']}, "
        f"flip-evaluator {m['flip_evaluator']}.",
        f"- Times: wall clock of the whole render (own shading included, identical in both "
        f"methods), median of {report['repeats']} run(s). The camera pass (primary rays and "
        f"own shading, {fmt(report['camera_pass']['seconds'])} s, the median of its runs) is "
        f"computed once per round and reused by the round's "
        f"{report['camera_pass']['rows_reusing_it']} rows; each row counts its round's cost. "
        f"Errors on the "
        f"{next(iter(rows)).reflector_pixels:,} reflector pixels only.",
        _reuse_line(rows),
        _smoothing_line(rows),
        *filter(None, [_allocation_line(rows)]),
        "",
        f"**Bake** (one run per hit-lighting rung): "
        f"{'; '.join(_bake_line(r, rb) for r, rb in b['by_rung'].items())}.",
        "",
        markdown_table(report),
        "",
        "## The paper's claim",
        "",
        f"Cache ({c['kernel']} kernel, {c['hit_lighting']} hit lighting) at "
        f"{c['cache_samples']} samples against tracing at "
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
        f"cache@{c['cache_samples']} error; extrapolated: its samples from the error-samples "
        "curve, their time from a line through traced's times against samples):",
        "",
        "| error | cache error | traced time at it (s) | with bake | bake reused "
        "| reflection pass alone |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    names = {"rmse": "RMSE", "flip": "FLIP",
             "rmse_less_reference_noise": "RMSE less the reference's noise"}
    for metric, name in names.items():
        if metric not in sp:  # (no noise known: a one-sample reference, an old report)
            continue
        s = sp[metric]
        lines.append(f"| {name}{' (extrapolated)' if s['extrapolated'] else ''} | "
                     f"{fmt(s['cache_error'], 4)} | {fmt(s['traced_seconds_at_equal_error'])} | "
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
            f"**{kv['closer']}** is closer to the reference (on the {c['hit_lighting']} "
            f"rung): lower RMSE at "
            f"{kv['footprint_wins']} of {kv['of']} sample counts for footprint ({per}); paper's "
            f"RMSE is {kv['geometric_mean_rmse_ratio_paper_over_footprint']:.3g}x footprint's "
            "(geometric mean).")
    lines += ["", *rungs_markdown(report["rungs"])]
    ct = cone_tracing_markdown(report.get("cone_tracing"))
    if ct:
        lines += ["", *ct]
    lines += [
        "",
        "## Files",
        "",
        "- `error_vs_time.png`: error against time, log-log, one curve per method, kernel "
        "and hit-lighting rung; dashed: the cache (and vct) with its rung's bake time added.",
        f"- `side_by_side.png`: cache@{c['cache_samples']} ({c['kernel']}, "
        f"{c['hit_lighting']}) | traced@{c['traced_samples']} | "
        f"FLIP error map of cache@{c['cache_samples']} against the reference | reference.",
        "- `cone_tracing.png`: vct (one cone per lobe) | cache@16 | FLIP error map of vct "
        "against the reference | reference.",
        f"- `report.json`: every figure here. Report run: {fmt(report['seconds'])} s.",
        "",
    ]
    return "\n".join(lines)


def _verdict(c) -> str:
    """The claim's verdict, and which half fails where it does not hold (a lighter reading
    "does not hold" should not have to open the report to learn it is the bake's time)."""
    if c["holds"]:
        return "holds"
    error = "yes" if c["error_at_most_traced_rmse"] else "no"
    faster = "yes" if c["faster_with_bake"] else "no"
    reused = "holds" if c["holds_bake_reused"] else "does not hold"
    return (f"does not hold (error: {error}; faster with the bake: {faster}, "
            f"{fmt(c['cache_seconds_with_bake'])} s against {fmt(c['traced_seconds'])} s; "
            f"with the bake reused it {reused})")


def print_summary(report, stream=None):
    """The table and one line of conclusions, for the terminal."""
    stream = stream or sys.stdout
    c, sp = report["claim"], report["speedup"]
    print(markdown_table(report), file=stream)
    rv = report["rungs"]
    bakes = ", ".join(f"{r} {b['seconds']['total']:.2f} s"
                      for r, b in report["bake"]["by_rung"].items())
    w, h = report["size"]
    print(f"bake: {bakes}; claim at {w}x{h} (cache@{c['cache_samples']}, {c['hit_lighting']} "
          f"hit lighting, error <= traced@{c['traced_samples']}, faster with the bake): "
          f"{_verdict(c)}; speedup at equal RMSE: "
          f"{fmt(sp['with_bake'])}x with bake, {fmt(sp['bake_reused'])}x bake reused"
          f"{_less_noise(sp)}; closer kernel: {report['kernels']['closer']}; "
          f"closer rung: {rv['closer']}, "
          f"faster rung (speed against error): {rv['faster']}", file=stream)
    print(f"wrote {report['files']['markdown']}, {report['files']['json']}, "
          f"{report['files']['plot']}, {report['files']['side_by_side']}", file=stream)
