"""Running the sweep: render, time and measure every row, then write the report.

Timing rules (DESIGN.md, "Error and speed, measured the same way everywhere"): every render
is timed by wall clock, the median of `repeats` runs (in rounds: every row once per
round, `_timed_rounds`); before the first row both methods
render once untimed (the cache once per rung: each rung's read runs its own code), so no row
pays for compiling the numba kernels or committing the embree scenes; each bake is timed on
its own (after an untimed coarse bake of the same rung, which compiles its kernels) and each
cache row is also given with its rung's bake added. Errors are measured against the traced
reference (`preview.report.reference`) on its reflector pixels only.

Every hit-lighting rung (DESIGN.md, "Hit lighting: a ladder, measured") is its own bake, of
a copy of the scene with only `hit_lighting` changed, and its own rows. The sweep is the
requested sample counts for tracing; for the cache, every rung with the default kernel and
every other kernel on the default rung only, so the kernel comparison stays without
multiplying the sweep by the kernels; plus the paper's pair (cache@16, traced@64) whatever
was asked, since the claim and the speedup are defined on it. The claim is made for the
scene's kernel and rung (the rung can be named instead), or for the first swept where the
scene's is not swept. Cone tracing (`preview.vct`) reads the claim's rung's map: its rows
are that rung's sub-cone counts up to `VCT_MAX_SUB_CONES` among those asked (1, one cone per
lobe, always), placed with the others on the plot and in the table, and compared with
cache@16 and traced@64 in ``report["cone_tracing"]``. `run_report` returns the report as a
dict with `REPORT_FIELDS` (what ``report.json`` holds) and writes the files into the output
folder.
"""

from __future__ import annotations

import json
import os
import statistics
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from bake.errors import BakeError
from bake.files import atomic_write
from bake.pipeline.bakery import DEFAULT_NEED, bake_scene
from bake.render.hit_lighting import cache_rung
from bake.scene.load import load_scene
from bake.scene.types import HIT_LIGHTING, KERNELS
from preview.hard_cases import markdown as hard_cases_markdown
from preview.hard_cases import run_hard_cases
from preview.metrics import flip, rmse
from preview.reflect import Context, render
from preview.report.analysis import (
    claim_and_speedup,
    compare_cone_tracing,
    compare_kernels,
    compare_rungs,
)
from preview.report.digest import scene_hash
from preview.report.machine import machine_info
from preview.report.markdown import markdown
from preview.report.plots import curve_name, plot_error_vs_time, side_by_side
from preview.report.reference import DEFAULT_REFERENCE_SAMPLES, reference_image
from preview.report.rows import CACHE_SAMPLES, TRACED_SAMPLES, ReportRow, Rows
from preview.vct import render_vct

DEFAULT_SAMPLES = (1, 4, 16, 64, 256)
# Sub-cones cost a march each and narrow every read (finer levels, more steps): past 16 a vct
# row costs more than cache@16 for no gain measured (README, "Cone tracing").
VCT_MAX_SUB_CONES = 16

# Every report (and report.json) has these keys; every row of report["rows"] has ROW_FIELDS.
REPORT_FIELDS = ("scene", "scene_hash", "size", "seed", "samples", "repeats", "machine",
                 "reference", "bake", "rows", "kernels", "rungs", "claim", "speedup", "files",
                 "camera_pass", "seconds", "cone_tracing")


def _render(ctx, method, samples, *, brickmap, kernel, size, seed, progress, reuse_neighbours,
            smoothing):
    """One render of a row: the ray methods (`preview.reflect.render`) or the cone march
    (`preview.vct.render_vct`: no kernel, seed, reuse or smoothing; its samples are
    sub-cones)."""
    if method == "vct":
        return render_vct(ctx, samples, brickmap=brickmap, size=size, progress=progress)
    return render(ctx, method, samples, brickmap=brickmap, kernel=kernel, size=size, seed=seed,
                  progress=progress, reuse_neighbours=reuse_neighbours, smoothing=smoothing)


# the reflection pass's figures a row keeps, as `render --json` names them
_REFLECT_PARTS = ("seconds_reflect", "seconds_reflect_in_embree", "seconds_reflect_in_lookup",
                  "seconds_reflect_in_reuse", "seconds_reflect_in_smoothing")


@dataclass
class _Timed:
    """One row's runs: its first render's measures (error, rays, reuse) and every run's
    time (`Render.seconds`: the reflection pass, measured, plus the camera pass the context
    computed once, at what it cost then, so rows compare like for like) and its parts."""

    rmse: float
    flip: float
    rays: int
    reuse_neighbours: int
    smoothing_levels: int
    samples_mean: float
    runs: list = field(default_factory=list)
    parts: dict = field(default_factory=lambda: {k: [] for k in _REFLECT_PARTS})

    def add(self, r):
        self.runs.append(r.seconds)
        for k, values in self.parts.items():
            values.append(r.stats.get(k, 0.0))


def _timed_rounds(plan, repeats, render_row, ref, mask, keep, start_round=None):
    """Every row of `plan` rendered `repeats` times, in rounds of one render per row, so a
    machine whose speed drifts (this VM's spells: 30-40% within minutes) slows each round's
    rows alike and each row's median is over the same stretches of time as every other's
    (back to back, the traced rows ran in one stretch and the cache rows in a later one).
    `start_round()`, if given, runs before each round's rows (the report times the camera
    pass there, which the round's rows reuse). The first round measures the errors; only the
    images `keep(row)` asks for are held. Returns ({row: _Timed}, {row: image})."""
    timed, images = {}, {}
    for round_ in range(repeats):
        if start_round is not None:
            start_round()
        for row in plan:
            r = render_row(row)
            if round_ == 0:
                timed[row] = _Timed(rmse(ref, r.image, mask), flip(ref, r.image, mask),
                                    int(r.rays), int(r.stats.get("reuse_neighbours", 0)),
                                    int(r.stats.get("smoothing_levels", 0)),
                                    float(r.stats.get("samples_mean", 0.0)))
                if keep(row):
                    images[row] = r.image
            timed[row].add(r)
    return timed, images


def _row(method, kernel, hit_lighting, samples, t: _Timed, bake_seconds, mask) -> ReportRow:
    """The row of `t`'s runs: the medians of its times, its first render's errors."""
    sec = statistics.median(t.runs)
    med = {k: statistics.median(v) for k, v in t.parts.items()}
    return ReportRow(method=method, kernel=kernel, hit_lighting=hit_lighting, samples=samples,
                     seconds=sec, seconds_runs=t.runs, seconds_reflect=med["seconds_reflect"],
                     seconds_with_bake=sec + bake_seconds if method != "traced" else sec,
                     rays=t.rays, rmse=t.rmse, flip=t.flip, reflector_pixels=int(mask.sum()),
                     reuse_neighbours=t.reuse_neighbours,
                     smoothing_levels=t.smoothing_levels, samples_mean=t.samples_mean,
                     **{k: med[k] for k in _REFLECT_PARTS[1:]})


def _swept_rungs(rungs, hit_lighting, scene_rung) -> tuple[tuple[str, ...], str]:
    """The rungs to sweep (cheapest first, as HIT_LIGHTING lists them) and the default one:
    `hit_lighting` if given (it must be swept), else the scene's if swept, else the first."""
    asked = tuple(dict.fromkeys(rungs))
    unknown = [r for r in asked if r not in HIT_LIGHTING]
    if not asked or unknown:
        raise BakeError(f"hit-lighting rungs must be some of {', '.join(HIT_LIGHTING)}, got "
                        f"{', '.join(map(str, asked)) or 'none'}")
    swept = tuple(r for r in HIT_LIGHTING if r in asked)
    if hit_lighting is not None and hit_lighting not in swept:
        raise BakeError(f"the claim's hit lighting {hit_lighting!r} is not among the swept "
                        f"rungs ({', '.join(swept)})")
    default = hit_lighting or (scene_rung if scene_rung in swept else swept[0])
    return swept, default


def _bake_info(bake) -> dict:
    """What the report says of one bake."""
    bm = bake.brickmap
    return {"seconds": dict(bake.seconds), "points": int(bake.points), "bytes": int(bm.nbytes),
            "bricks": int(sum(bm.brick_counts())), "levels": int(len(bm.levels))}


def run_report(scene, out_dir, *, size=None, samples=DEFAULT_SAMPLES,
               reference_samples=DEFAULT_REFERENCE_SAMPLES, repeats=1, seed=0, progress=None,
               bake=None, kernels=KERNELS, hit_lighting=None, rungs=HIT_LIGHTING,
               hard_cases=False, reuse_neighbours=None, smoothing=None) -> dict:
    """Run the sweep and write report.md/json and the figures into out_dir; returns the dict.

    `scene` is a path or a loaded Scene; `bake` an existing BakeResult to reuse for the rung
    its map holds (its recorded seconds are reported), the other rungs are baked here;
    `hit_lighting` the rung the claim is made for (default: the scene's); `rungs` those
    swept (default: all); `reuse_neighbours` the cache rows' spatial reuse (None: the cache
    method's default; traced rows never reuse: they are the curve the cache is measured
    against); `smoothing` the cache rows' a-trous levels (`preview.smoothing`; None: the
    cache method's default; traced rows never smooth)."""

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
    rungs, rung = _swept_rungs(rungs, hit_lighting, scene_obj.hit_lighting)
    if bake is not None and cache_rung(bake.brickmap) not in rungs:
        raise BakeError(f"the bake given holds the {cache_rung(bake.brickmap)!r} rung, which "
                        f"is not swept ({', '.join(rungs)})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    size = tuple(size or (scene_obj.camera.width, scene_obj.camera.height))
    stage = progress.stage if progress else (lambda label: None)
    note = progress.note if progress else (lambda text: None)
    kernel = scene_obj.kernel if scene_obj.kernel in kernels else kernels[0]

    # The traced reference does not depend on the rung: one scene (and one key) for all.
    ctx = Context.build(scene_obj)
    digest = scene_hash(scene_obj)
    ref_info, ref, mask = reference_image(ctx, size, reference_samples, seed, out, digest,
                                          stage(f"reference {reference_samples}"))
    if not mask.any():
        raise BakeError(f"{scene_obj.path or '<scene>'}: no reflector pixels at {size[0]}x"
                        f"{size[1]}: nothing to compare")
    note(f"reference: {'reused ' if ref_info['cached'] else ''}{ref_info['path']}")

    bakes = {cache_rung(bake.brickmap): bake} if bake is not None else {}
    for r in rungs:
        if r not in bakes:
            scene_r = replace(scene_obj, hit_lighting=r)
            note(f"bake: {r} hit lighting")
            # A coarse bake first, untimed: the first run on a machine compiles the numba
            # kernels (tens of seconds; each rung shades with its own), not the bake's cost.
            bake_scene(scene_r, rate=scene_r.extent / 16)
            bakes[r] = bake_scene(scene_r, progress=progress, need=DEFAULT_NEED)
    by_rung = {r: _bake_info(bakes[r]) for r in rungs}
    bake_seconds = {r: float(bakes[r].seconds["total"]) for r in rungs}

    # Warm up (numba kernels compiled or loaded, embree scenes committed) so no row pays.
    render(ctx, "traced", 1, size=size, seed=seed)
    for r in rungs:
        render(ctx, "cache", 1, brickmap=bakes[r].brickmap, kernel=kernel, size=size, seed=seed)
    render_vct(ctx, 1, brickmap=bakes[rung].brickmap, size=size)
    camera_runs = []

    def camera_pass_again():
        # Each round the camera pass again, warm and timed as the rows are: the round's rows
        # reuse it and count what it cost then. Timed once for all rounds, one spell's speed
        # at that moment went into every row (0.32-0.34 s in one minute, 0.51-0.62 s in the
        # next, the same pass in one process).
        ctx.camera_passes.clear()
        camera_runs.append(ctx.camera_pass(*size)[0])

    plan = [("traced", None, None, s) for s in sorted(set(samples) | {TRACED_SAMPLES})]
    for k in kernels:
        for r in rungs if k == kernel else (rung,):
            plan += [("cache", k, r, s) for s in sorted(set(samples) | {CACHE_SAMPLES})]
    plan += [("vct", None, rung, s)
             for s in sorted({s for s in samples if s <= VCT_MAX_SUB_CONES} | {1})]
    shown = {("cache", kernel, rung, CACHE_SAMPLES): "cache",
             ("traced", None, None, TRACED_SAMPLES): "traced", ("vct", None, rung, 1): "vct"}

    def render_row(row):
        method, k, r, s = row
        label = f"{method}{'/' + k if k else ''}{'/' + r if r else ''} {s}"
        return _render(ctx, method, s, brickmap=bakes[r].brickmap if r else None, kernel=k,
                       size=size, seed=seed, progress=stage(label),
                       reuse_neighbours=reuse_neighbours if method == "cache" else 0,
                       smoothing=smoothing if method == "cache" else 0)

    timed, kept = _timed_rounds(plan, repeats, render_row, ref, mask, shown.__contains__,
                                camera_pass_again)
    images = {shown[row]: image for row, image in kept.items()}
    rows = Rows()
    for method, k, r, s in plan:
        rows.add(_row(method, k, r, s, timed[method, k, r, s],
                      bake_seconds[r] if r else 0.0, mask))

    claim, speedup = claim_and_speedup(rows, bake_seconds[rung], kernel, rung,
                                       ref_info["noise_mse"])
    files = {"markdown": str(out / "report.md"), "json": str(out / "report.json"),
             "plot": str(out / "error_vs_time.png"),
             "side_by_side": str(out / "side_by_side.png"),
             "cone_tracing": str(out / "cone_tracing.png"), "reference": ref_info["path"]}
    report = {"scene": str(scene_obj.path) if scene_obj.path else None, "scene_hash": digest,
              "size": list(size), "seed": seed, "samples": list(samples), "repeats": repeats,
              "machine": machine_info(), "reference": ref_info,
              "bake": {**by_rung[rung], "by_rung": by_rung},
              "rows": rows.to_dicts(), "kernels": compare_kernels(rows, rung),
              "rungs": compare_rungs(rows, kernel, rung, bake_seconds), "claim": claim,
              "speedup": speedup, "files": files,
              "camera_pass": {"seconds": statistics.median([c.seconds for c in camera_runs]),
                              "seconds_runs": [c.seconds for c in camera_runs],
                              "rays": camera_runs[0].rays, "rows_reusing_it": len(plan)},
              "seconds": None,
              "cone_tracing": compare_cone_tracing(rows, kernel, rung, bake_seconds[rung])}

    plot_error_vs_time(report, out / "error_vs_time.png")
    side_by_side(images["cache"], images["traced"], ref, mask, out / "side_by_side.png",
                 kernel=kernel, hit_lighting=rung)
    # where cone tracing errs (README, "Cone tracing": own plane, contacts, leaks)
    side_by_side(images["vct"], images["cache"], ref, mask, out / "cone_tracing.png",
                 first=f"vct ({rung}) @ 1 cone",
                 second=f"{curve_name('cache', kernel, rung)} @ {CACHE_SAMPLES}")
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
