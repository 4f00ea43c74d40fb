"""What the rows say: the paper's claim, the speedup at equal error, the closer kernel and rung.

*The claim* (Shah et al., Fig. 1): the cache at `CACHE_SAMPLES` has at most the error of
tracing at `TRACED_SAMPLES`, in less time, bake included. It is made for one kernel and one
hit-lighting rung, the scene's defaults (what a user of the scene gets).

*Speedup at equal error*: two methods rarely reach the same error at any sample count, so
traced's error-time curve is interpolated, linearly in log-log (error falls about as a power
of time), between its two sample counts that bracket the cache@16 error. Where no two do,
the result is flagged ``extrapolated``: the sample count at which traced would reach the
error comes from its error-samples curve's end segment nearer in error, extended in log-log
(the renders are seeded, so a row's error has no timing noise in it), and its time from the
least-squares line of seconds against samples over every traced row (a traced render costs
a fixed camera pass plus the same per sample). Extending the time-error segment instead
raised the two end rows' timing noise to the power of its slope: the kitchen's speedup read
8.86x, 8.87x and 10.5x in three runs of one tree; the fit gives 9.96x, 10.3x and 10.4x on
the same rows. (On exact rows, a cost of 0.5 s plus 0.065 s a sample, the extended segment
read 10% low: a fixed cost is no power of the error.) The time tracing needs for the
cache's error, over the cache's time (with the bake, and with it reused), is the speedup.

*Kernels* and *rungs*: which of the cache's filter kernels (on the default rung), and which
of its hit-lighting rungs (with the default kernel), is closer to the reference: the lower
error at each sample count all of them ran, and overall the most such wins (ties broken by
the lower geometric mean error, then by the order they are listed in). The rungs differ in
what they bake and what a read costs, so they are also compared on speed against error: the
traced-equivalent speedup at equal error of each rung's cache@16, as above, the same yardstick
for all of them (higher: the rung buys more error reduction per second).

*Cone tracing* (`"method": "vct"` rows): each sub-cone count's error and time next to the
claim's cache@16 and traced@64, as ratios (error over theirs, time over theirs; the
reflection pass alone too, since the camera pass is the same in all three), and the same
traced-equivalent speedup at equal error; `wins` names what it beats each of them on.

Everything here is arithmetic on `preview.report.rows.Rows`; nothing renders or writes.
"""

from __future__ import annotations

import math

from preview.report.rows import CACHE_SAMPLES, TRACED_SAMPLES, ReportRow, Rows

METRICS = ("rmse", "flip")


def interpolate_time(points, error):
    """Time at which a curve of (samples, seconds, error) points, in sample order, reaches
    `error`: linear in log-log between the first two consecutive points that bracket it;
    else extrapolated (the module docstring): the samples from the end segment nearer in
    error, extended in log-log, and their seconds from the least-squares line of seconds
    against samples. Returns (seconds, extrapolated)."""
    pts = [(s, t, e) for s, t, e in points if s > 0 and t > 0 and e > 0]
    if error <= 0 or not pts:
        return None, True
    if len(pts) == 1:
        return pts[0][1], pts[0][2] != error
    lt = [math.log(t) for _, t, _ in pts]
    le = [math.log(e) for _, _, e in pts]
    x = math.log(error)
    for i in range(len(pts) - 1):
        lo, hi = sorted((le[i], le[i + 1]))
        if lo <= x <= hi:
            if le[i + 1] == le[i]:
                return pts[i][1], False
            f = (x - le[i]) / (le[i + 1] - le[i])
            return math.exp(lt[i] + f * (lt[i + 1] - lt[i])), False
    # Outside the curve's range: the end segment whose end is nearer in error gives the
    # samples, the line through every point the seconds.
    i = len(pts) - 2 if abs(x - le[-1]) < abs(x - le[0]) else 0
    if le[i + 1] == le[i]:
        return pts[i][1], True
    ls = [math.log(s) for s, _, _ in pts]
    samples = math.exp(ls[i] + (ls[i + 1] - ls[i]) / (le[i + 1] - le[i]) * (x - le[i]))
    return max(_seconds_at(pts, samples), 0.0), True


def _seconds_at(pts, samples):
    """The least-squares line of seconds against samples through (samples, seconds, error)
    points, at `samples` (one distinct sample count: its mean time)."""
    n = len(pts)
    ms, mt = sum(s for s, _, _ in pts) / n, sum(t for _, t, _ in pts) / n
    var = sum((s - ms) ** 2 for s, _, _ in pts)
    if var == 0:
        return mt
    slope = sum((s - ms) * (t - mt) for s, t, _ in pts) / var
    return mt + slope * (samples - ms)


def _matched(rows: Rows, curves: dict) -> list[tuple[int, dict[str, ReportRow]]]:
    """(samples, {name: row}) at every cache sample count where each of `curves` (name ->
    (method, kernel, hit_lighting)) has a row."""
    out = []
    for s in rows.sample_counts("cache"):
        found = {name: rows.find(*key, s) for name, key in curves.items()}
        if all(found.values()):
            out.append((s, found))
    return out


def _lowest(found: dict[str, ReportRow], metric) -> str:
    """The name whose row has the lowest `metric` (the first listed on a tie)."""
    return min(found, key=lambda name: getattr(found[name], metric))


def _overall(matched, metric) -> tuple[str, dict[str, int], dict[str, float]]:
    """The closer overall by `metric`: (name, wins per name, geometric mean per name)."""
    names = list(matched[0][1])
    wins = dict.fromkeys(names, 0)
    logs = dict.fromkeys(names, 0.0)
    for _s, found in matched:
        wins[_lowest(found, metric)] += 1
        for name, row in found.items():
            logs[name] += math.log(max(getattr(row, metric), 1e-300))
    gmean = {name: math.exp(logs[name] / len(matched)) for name in names}
    closer = min(names, key=lambda name: (-wins[name], gmean[name]))
    return closer, wins, gmean


def compare_kernels(rows: Rows, hit_lighting) -> dict:
    """Which cache kernel is closer to the reference, on rung `hit_lighting`: per sample
    count and overall."""
    matched = _matched(rows, {k: ("cache", k, hit_lighting) for k in ("footprint", "paper")})
    per = [{"samples": s, "rmse": _lowest(found, "rmse"), "flip": _lowest(found, "flip"),
            "rmse_ratio_paper_over_footprint":
                found["paper"].rmse / max(found["footprint"].rmse, 1e-300)}
           for s, found in matched]
    if not per:
        return {"closer": None, "per_samples": per}
    closer, wins, gmean = _overall(matched, "rmse")
    return {"closer": closer, "footprint_wins": wins["footprint"], "of": len(per),
            "geometric_mean_rmse_ratio_paper_over_footprint":
                gmean["paper"] / max(gmean["footprint"], 1e-300),
            "per_samples": per}


def less_reference_noise(rmse, noise_mse):
    """What an RMSE measured against a noisy reference would be against the noise-free
    image: the reference's noise is independent of the render's error, so it adds its mean
    square `noise_mse` to every MSE; sqrt(rmse^2 - noise_mse), None where the error is
    within the reference's noise (unresolved)."""
    left = rmse * rmse - noise_mse
    return math.sqrt(left) if left > 0 else None


def _speedup(traced, c: ReportRow, bake_seconds, error_of) -> dict:
    """How much longer tracing takes to reach `c`'s error (`error_of(row)`) than `c` takes."""
    error = error_of(c)
    tt, extra = interpolate_time([(r.samples, r.seconds, error_of(r) or 0.0) for r in traced],
                                 error or 0.0)
    tr, _ = interpolate_time([(r.samples, r.seconds_reflect, error_of(r) or 0.0)
                              for r in traced], error or 0.0)
    return {"cache_error": error, "traced_seconds_at_equal_error": tt, "extrapolated": extra,
            "with_bake": tt / (c.seconds + bake_seconds) if tt else None,
            "bake_reused": tt / c.seconds if tt else None,
            "reflection_pass": tr / c.seconds_reflect if tr else None}


def speedup_at_equal_error(rows: Rows, c: ReportRow, bake_seconds, reference_noise=None) -> dict:
    """Per metric: how much longer tracing takes to reach the error of cache row `c`, over
    `c`'s time (with its bake, with the bake reused, and for the reflection pass alone).
    With the reference's own noise (`reference_noise`, its mean square on the reflector
    pixels) also ``rmse_less_reference_noise``: the same on every RMSE less that noise
    (`less_reference_noise`; traced rows whose error it leaves unresolved drop out)."""
    traced = rows.curve("traced", None, None)
    out = {metric: _speedup(traced, c, bake_seconds, lambda r, m=metric: getattr(r, m))
           for metric in METRICS}
    if reference_noise:
        out["rmse_less_reference_noise"] = {
            **_speedup(traced, c, bake_seconds,
                       lambda r: less_reference_noise(r.rmse, reference_noise)),
            "reference_noise_mse": reference_noise}
    return out


def compare_rungs(rows: Rows, kernel, default, bake_seconds: dict) -> dict:
    """The hit-lighting rungs against each other, with `kernel`: which is closer to the
    reference (per sample count and overall, by RMSE and by FLIP) and which wins on speed
    against error (the larger traced-equivalent speedup at equal RMSE of its cache@16, with
    the bake reused, and with it added). `default` is the scene's rung (the claim's);
    `bake_seconds` each rung's bake time. With one rung swept nothing is compared: the
    verdicts are None, its speedup is still given."""
    swept = [r for r in rows.rungs() if rows.curve("cache", kernel, r)]
    speedup = {}
    for rung in swept:
        c = rows.find("cache", kernel, rung, CACHE_SAMPLES)
        if c:
            speedup[rung] = {"cache_samples": CACHE_SAMPLES, "bake_seconds": bake_seconds[rung],
                             **speedup_at_equal_error(rows, c, bake_seconds[rung])}
    out = {"default": default, "kernel": kernel, "swept": swept, "closer": None,
           "closer_flip": None, "faster": None, "faster_with_bake": None, "of": 0,
           "rmse_wins": {}, "flip_wins": {}, "geometric_mean_rmse": {},
           "geometric_mean_flip": {}, "per_samples": [], "speedup": speedup}
    if len(swept) < 2:
        return out
    matched = _matched(rows, {r: ("cache", kernel, r) for r in swept})
    out["per_samples"] = [
        {"samples": s, "rmse": _lowest(found, "rmse"), "flip": _lowest(found, "flip"),
         "rmse_by_rung": {r: row.rmse for r, row in found.items()},
         "flip_by_rung": {r: row.flip for r, row in found.items()}}
        for s, found in matched]
    if matched:
        out["closer"], out["rmse_wins"], out["geometric_mean_rmse"] = _overall(matched, "rmse")
        out["closer_flip"], out["flip_wins"], out["geometric_mean_flip"] = _overall(matched,
                                                                                    "flip")
        out["of"] = len(matched)
    for key, when in (("faster", "bake_reused"), ("faster_with_bake", "with_bake")):
        ranked = {r: s["rmse"][when] for r, s in speedup.items() if s["rmse"][when]}
        if len(ranked) >= 2:
            out[key] = max(ranked, key=ranked.get)
    return out


def claim_and_speedup(rows: Rows, bake_seconds, kernel, hit_lighting, reference_noise=None):
    """The paper's claim (cache@16 with `kernel` on rung `hit_lighting`, vs traced@64) and the
    speedups at equal error; `bake_seconds` is that rung's bake."""
    c = rows["cache", kernel, hit_lighting, CACHE_SAMPLES]
    t = rows["traced", None, None, TRACED_SAMPLES]
    claim = {"kernel": kernel, "hit_lighting": hit_lighting, "cache_samples": CACHE_SAMPLES,
             "traced_samples": TRACED_SAMPLES,
             "cache_rmse": c.rmse, "traced_rmse": t.rmse,
             "cache_flip": c.flip, "traced_flip": t.flip,
             "cache_seconds": c.seconds, "cache_seconds_with_bake": c.seconds + bake_seconds,
             "traced_seconds": t.seconds,
             "error_at_most_traced_rmse": c.rmse <= t.rmse,
             "error_at_most_traced_flip": c.flip <= t.flip,
             "faster_with_bake": c.seconds + bake_seconds < t.seconds,
             "faster_bake_reused": c.seconds < t.seconds}
    claim["holds"] = claim["error_at_most_traced_rmse"] and claim["faster_with_bake"]
    claim["holds_bake_reused"] = claim["error_at_most_traced_rmse"] and claim["faster_bake_reused"]
    speedup = {"kernel": kernel, "hit_lighting": hit_lighting, "cache_samples": CACHE_SAMPLES,
               **speedup_at_equal_error(rows, c, bake_seconds, reference_noise)}
    speedup["with_bake"] = speedup["rmse"]["with_bake"]
    speedup["bake_reused"] = speedup["rmse"]["bake_reused"]
    speedup["at_traced_samples"] = {"with_bake": t.seconds / (c.seconds + bake_seconds),
                                    "bake_reused": t.seconds / c.seconds}
    return claim, speedup


def rmse_stalls(rows: Rows) -> list[tuple[int, int]]:
    """The consecutive traced sample counts (a, b) where RMSE does not fall from a to b: the
    reference's own noise bounds the error there."""
    traced = rows.curve("traced", None, None)
    return [(a.samples, b.samples) for a, b in zip(traced, traced[1:], strict=False)
            if b.rmse >= a.rmse]


def compare_cone_tracing(rows: Rows, kernel, hit_lighting, bake_seconds) -> dict:
    """The vct rows (rung `hit_lighting`) against cache@16 (`kernel`, the same rung) and
    traced@64: per sub-cone count, the errors and times, their ratios to the two, the
    speedup at equal error, and where it wins (`wins`: lower "rmse", "flip", shorter
    "time", "reflection_pass" than each). Empty `rows` list when the sweep has no vct row."""
    c = rows.find("cache", kernel, hit_lighting, CACHE_SAMPLES)
    t = rows.find("traced", None, None, TRACED_SAMPLES)
    others = {name: row for name, row in (("cache", c), ("traced", t)) if row}
    out = []
    for v in rows.curve("vct", None, hit_lighting):
        entry = {"samples": v.samples, "rmse": v.rmse, "flip": v.flip, "seconds": v.seconds,
                 "seconds_reflect": v.seconds_reflect, "against": {}}
        for name, o in others.items():
            ratios = {"rmse": v.rmse / max(o.rmse, 1e-300), "flip": v.flip / max(o.flip, 1e-300),
                      "time": v.seconds / o.seconds,
                      "reflection_pass": v.seconds_reflect / max(o.seconds_reflect, 1e-300)}
            entry["against"][name] = {"samples": o.samples, "ratio": ratios,
                                      "wins": [k for k, x in ratios.items() if x < 1.0]}
        entry["speedup"] = speedup_at_equal_error(rows, v, bake_seconds)
        out.append(entry)
    return {"hit_lighting": hit_lighting, "cache_kernel": kernel,
            "cache_samples": CACHE_SAMPLES, "traced_samples": TRACED_SAMPLES, "rows": out}
