"""Speed against error: ``preview report SCENE [-o DIR] [--json]``.

For each sample count of the sweep, the scene is rendered ray-traced and from the cache (on
every hit-lighting rung, ``radiance`` and ``material``, with the scene's filter kernel, and
with the other kernel on the scene's rung) and cone traced through the scene's rung's map
(``preview.vct``, one cone per lobe and sub-cones up to 16); each render is timed (wall
clock, median of ``--repeats`` runs) and compared on the reflector pixels with a high-sample
traced reference (``preview.metrics``: RMSE of linear radiance, FLIP of the sRGB image).
Each rung's bake is timed on its own and the cache's time is given with and without it (a
bake is reused across looks and frames). The paper's comparison, the cache at 16 samples
against tracing at 64, is always part of the sweep, and is made for the scene's rung and
kernel.

Outputs in DIR: ``report.md``, ``report.json``, ``error_vs_time.png``, ``side_by_side.png``
and the cached ``reference-*.npz`` (with an EXR of it for looking at).

The package's modules, each importing only those above it:

- `rows`: a row of the sweep (a typed record) and the rows, found by (method, kernel,
  hit_lighting, samples)
- `digest`: the reference's cache key, the scene's content and the code that renders it
- `reference`: the traced reference, rendered once and kept on disk
- `machine`: the machine a report ran on
- `analysis`: the paper's claim, the speedup at equal error, the closer kernel and rung,
  cone tracing against cache@16 and traced@64
- `markdown`: ``report.md`` and the terminal summary
- `plots`: ``error_vs_time.png`` and ``side_by_side.png``
- `run`: the sweep itself (render, time, measure) and writing the report
- `command`: the ``preview report`` subcommand

This file only gathers the names other code uses (`preview.cli` calls `register`).
"""

from __future__ import annotations

from bake.scene.types import HIT_LIGHTING, KERNELS
from preview.report.analysis import (
    claim_and_speedup,
    compare_kernels,
    compare_rungs,
    interpolate_time,
    less_reference_noise,
    speedup_at_equal_error,
)
from preview.report.command import register
from preview.report.digest import reference_sources, scene_hash
from preview.report.machine import machine_info
from preview.report.markdown import markdown, markdown_table, print_summary
from preview.report.plots import draw_error_vs_time, plot_error_vs_time, side_by_side
from preview.report.reference import DEFAULT_REFERENCE_SAMPLES, reference_image
from preview.report.rows import CACHE_SAMPLES, ROW_FIELDS, TRACED_SAMPLES, ReportRow, Rows
from preview.report.run import DEFAULT_SAMPLES, REPORT_FIELDS, run_report

__all__ = [
    "CACHE_SAMPLES", "DEFAULT_REFERENCE_SAMPLES", "DEFAULT_SAMPLES", "HIT_LIGHTING", "KERNELS",
    "REPORT_FIELDS", "ROW_FIELDS", "TRACED_SAMPLES", "ReportRow", "Rows", "claim_and_speedup",
    "compare_kernels", "compare_rungs", "draw_error_vs_time", "interpolate_time",
    "machine_info", "markdown", "markdown_table", "plot_error_vs_time", "print_summary",
    "reference_image", "reference_sources", "register", "run_report", "scene_hash",
    "side_by_side", "speedup_at_equal_error", "less_reference_noise",
]
