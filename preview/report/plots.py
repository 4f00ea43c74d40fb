"""The report's figures: ``error_vs_time.png`` and ``side_by_side.png``.

*Error against time* is log-log, one curve per method, kernel and hit-lighting rung (the
cache's and the cone tracer's, `vct`, also dashed with its own rung's bake time added), each
point labelled with its sample count; a curve's colour is fixed by its kernel and rung
(`curve_color`), so the same curve looks the same in every report, and one legend beside
both panels names them. Its time axis spans anything from a fraction of a decade to several,
and matplotlib's default log ticks then label minor ticks in scientific notation ("2x10^0
3x10^0 4x10^0 ..."), which run into one unreadable row. So the time axis gets few major
ticks in plain numbers (`time_axis`): one per decade (or per few decades) on a wide axis,
1-2-5 steps on a narrower one, round numbers evenly spaced on a very narrow one, and no
labels on minor ticks.

*Side by side*: cache@16 (the claim's kernel and rung) | traced@64 | FLIP error map of
cache@16 against the reference | the reference, labelled with their errors; small images are
enlarged so the labels fit.

matplotlib is imported where a figure is first drawn (with the Agg backend: files only, no
window), so the report's other code loads without it.
"""

from __future__ import annotations

import math
from pathlib import Path

from bake.files import atomic_write
from bake.scene.types import HIT_LIGHTING, KERNELS
from preview.images import srgb_encode
from preview.metrics import flip_map, rmse
from preview.report.rows import CACHE_SAMPLES, TRACED_SAMPLES, Rows

TRACED_COLOR = "tab:blue"
VCT_COLOR = "black"  # one map per report is cone traced (the claim's rung)
# The cache's curves, rung by rung, kernel by kernel (the seed's radiance rung keeps the
# colours the kernels had before there were rungs).
CACHE_COLORS = ("tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                "tab:olive", "tab:cyan")
MAX_TIME_TICKS = 6  # labelled ticks on the time axis, at most


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def curve_color(method, kernel, hit_lighting) -> str:
    """The colour of one curve: traced's, vct's, or the cache's for its rung and kernel."""
    if method == "traced":
        return TRACED_COLOR
    if method == "vct":
        return VCT_COLOR
    i = HIT_LIGHTING.index(hit_lighting) * len(KERNELS) + KERNELS.index(kernel)
    return CACHE_COLORS[i % len(CACHE_COLORS)]


def curve_name(method, kernel, hit_lighting) -> str:
    """A curve's legend: "traced", "cache (footprint, radiance)" or "vct (radiance)"."""
    if method == "traced":
        return method
    return f"vct ({hit_lighting})" if method == "vct" else f"cache ({kernel}, {hit_lighting})"


def time_axis(ax):
    """Few, plain, non-overlapping tick labels on a log time axis (call after plotting)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, MaxNLocator, NullFormatter

    lo, hi = ax.get_xlim()
    if hi / lo >= 100:  # decades (every few, on a wide axis)
        major = LogLocator(base=10, subs=(1.0,), numticks=MAX_TIME_TICKS)
    elif hi / lo >= 5:  # 1-2-5 steps: at least two of them in any range this wide
        major = LogLocator(base=10, subs=(1.0, 2.0, 5.0), numticks=MAX_TIME_TICKS)
    else:  # narrower still: evenly spaced round numbers (near enough linear here)
        major = MaxNLocator(nbins=MAX_TIME_TICKS - 2)
    ax.xaxis.set_major_locator(major)
    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _pos: f"{x:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())


def draw_error_vs_time(report):
    """The error-against-time figure of a report (dict), not yet saved."""
    plt = _pyplot()
    rows = Rows.from_dicts(report["rows"])
    fig, axes = plt.subplots(1, 2, figsize=(13.5, 4.4))
    for ax, metric in zip(axes, ("rmse", "flip"), strict=True):
        for key in rows.curve_keys():
            cur = rows.curve(*key)
            color, name = curve_color(*key), curve_name(*key)
            t = [r.seconds for r in cur]
            e = [getattr(r, metric) for r in cur]
            ax.plot(t, e, "o-", color=color, label=name)
            for r, x, y in zip(cur, t, e, strict=True):
                ax.annotate(str(r.samples), (x, y), fontsize=7,
                            textcoords="offset points", xytext=(3, 3), color=color)
            if key[0] != "traced":
                ax.plot([r.seconds_with_bake for r in cur], e, "s--", color=color, alpha=0.6,
                        ms=4, label=f"{name} + bake")
        c = report["claim"]
        ax.axhline(c[f"cache_{metric}"], color="gray", lw=0.7, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        time_axis(ax)
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel(f"{metric.upper()} on reflector pixels")
        ax.grid(True, which="both", alpha=0.25)
    # One legend for both panels, beside them: a curve per rung and kernel is too many to
    # keep inside an axis without covering the points.
    fig.legend(*axes[0].get_legend_handles_labels(), loc="center right", fontsize=8)
    name = Path(report["scene"]).name if report["scene"] else "scene"
    w, h = report["size"]
    bakes = ", ".join(f"{r} {b['seconds']['total']:.3g} s"
                      for r, b in report["bake"]["by_rung"].items())
    fig.suptitle(f"{name} {w}x{h}: error against time (reference: traced "
                 f"{report['reference']['samples']} samples; bake {bakes})", fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.8, 1))
    return fig


def _save(fig, path, dpi):
    atomic_write(Path(path), lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    _pyplot().close(fig)


def plot_error_vs_time(report, path):
    _save(draw_error_vs_time(report), path, dpi=110)


def side_by_side(cache_img, traced_img, reference, mask, path, *, kernel="footprint",
                 hit_lighting="radiance", cache_samples=CACHE_SAMPLES,
                 traced_samples=TRACED_SAMPLES, first=None, second=None):
    """cache | traced | FLIP heatmap (cache against the reference) | reference, labelled.
    `first`, `second`: other names for the first two panels (the cone-tracing figure:
    vct@1 | cache@16 | FLIP(vct, reference) | reference)."""
    plt = _pyplot()
    h, w = reference.shape[:2]
    heat = flip_map(reference, cache_img, mask)
    first = first or f"{curve_name('cache', kernel, hit_lighting)} @ {cache_samples}"
    second = second or f"traced @ {traced_samples}"
    panels = [
        (srgb_encode(cache_img), None, f"{first}  RMSE {rmse(reference, cache_img, mask):.3g}"),
        (srgb_encode(traced_img), None,
         f"{second}  RMSE {rmse(reference, traced_img, mask):.3g}"),
        (heat, "magma", f"FLIP({first.split(' @')[0].split(' (')[0]}, reference), mean "
         f"{heat[mask].mean():.3g}"),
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
    _save(fig, path, dpi=dpi)

