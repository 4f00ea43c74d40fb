"""What the rows say: the paper's claim, the speedup at equal error, the closer kernel.

*The claim* (Shah et al., Fig. 1): the cache at `CACHE_SAMPLES` has at most the error of
tracing at `TRACED_SAMPLES`, in less time, bake included.

*Speedup at equal error*: two methods rarely reach the same error at any sample count, so
traced's error-time curve is interpolated, linearly in log-log (error falls about as a power
of time), between its two sample counts that bracket the cache@16 error; where no two do,
the end segment nearer in error is extended and the result flagged ``extrapolated``. The
time tracing needs for the cache's error, over the cache's time (with the bake, and with it
reused), is the speedup.

*Kernels*: which of the cache's filter kernels is closer to the reference, by RMSE at each
sample count both ran, and overall by majority (ties broken by the geometric mean ratio).

Everything here is arithmetic on `preview.report.rows.Rows`; nothing renders or writes.
"""

from __future__ import annotations

import math

from preview.report.rows import CACHE_SAMPLES, TRACED_SAMPLES, Rows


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


def compare_kernels(rows: Rows) -> dict:
    """Which cache kernel is closer to the reference: per sample count and overall."""
    per = []
    for s in rows.sample_counts("cache"):
        a, b = rows.find("cache", "footprint", s), rows.find("cache", "paper", s)
        if a and b:
            per.append({"samples": s, "rmse": "footprint" if a.rmse <= b.rmse else "paper",
                        "flip": "footprint" if a.flip <= b.flip else "paper",
                        "rmse_ratio_paper_over_footprint": b.rmse / max(a.rmse, 1e-300)})
    if not per:
        return {"closer": None, "per_samples": per}
    wins = sum(p["rmse"] == "footprint" for p in per)
    logratio = sum(math.log(max(p["rmse_ratio_paper_over_footprint"], 1e-300)) for p in per)
    closer = ("footprint" if wins * 2 > len(per) or (wins * 2 == len(per) and logratio >= 0)
              else "paper")
    return {"closer": closer, "footprint_wins": wins, "of": len(per),
            "geometric_mean_rmse_ratio_paper_over_footprint": math.exp(logratio / len(per)),
            "per_samples": per}


def claim_and_speedup(rows: Rows, bake_seconds, kernel):
    """The paper's claim (cache@16 vs traced@64) and the speedups at equal error."""
    c, t = rows["cache", kernel, CACHE_SAMPLES], rows["traced", None, TRACED_SAMPLES]
    claim = {"kernel": kernel, "cache_samples": CACHE_SAMPLES, "traced_samples": TRACED_SAMPLES,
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
    traced = rows.curve("traced", None)
    speedup = {"kernel": kernel, "cache_samples": CACHE_SAMPLES}
    for metric in ("rmse", "flip"):
        error = getattr(c, metric)
        tt, extra = interpolate_time([(r.seconds, getattr(r, metric)) for r in traced], error)
        tr, _ = interpolate_time([(r.seconds_reflect, getattr(r, metric)) for r in traced], error)
        speedup[metric] = {
            "cache_error": error, "traced_seconds_at_equal_error": tt, "extrapolated": extra,
            "with_bake": tt / (c.seconds + bake_seconds) if tt else None,
            "bake_reused": tt / c.seconds if tt else None,
            "reflection_pass": tr / c.seconds_reflect if tr else None}
    speedup["with_bake"] = speedup["rmse"]["with_bake"]
    speedup["bake_reused"] = speedup["rmse"]["bake_reused"]
    speedup["at_traced_samples"] = {"with_bake": t.seconds / (c.seconds + bake_seconds),
                                    "bake_reused": t.seconds / c.seconds}
    return claim, speedup


def rmse_stalls(rows: Rows) -> list[tuple[int, int]]:
    """The consecutive traced sample counts (a, b) where RMSE does not fall from a to b: the
    reference's own noise bounds the error there."""
    traced = rows.curve("traced", None)
    return [(a.samples, b.samples) for a, b in zip(traced, traced[1:], strict=False)
            if b.rmse >= a.rmse]
