"""Side-by-side: cached | traced | difference, from `preview.reflect.render` itself (the
panels are its images, pixel for pixel), and a progressive worker for the window that
refines them off the GL thread."""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from preview.reflect import Render, render

CAPTION_HEIGHT = 22


def rmse(a, b, mask):
    if not mask.any():
        return 0.0
    return float(np.sqrt(np.mean((a[mask] - b[mask]) ** 2)))


def heatmap(cached, traced, mask):
    """|cached - traced| (mean over channels) through matplotlib's inferno, scaled so the
    99th percentile over reflector pixels is the top; returns (image, scale)."""
    from matplotlib import colormaps

    d = np.abs(cached.astype(np.float64) - traced).mean(axis=2)
    top = float(np.percentile(d[mask], 99)) if mask.any() else 0.0
    top = top if top > 0 else 1.0
    rgb = colormaps["inferno"](np.clip(d / top, 0, 1))[..., :3]
    # The colormap is sRGB; the panels are linear (the present pass encodes them).
    lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    return lin.astype(np.float32), top


@dataclass
class Comparison:
    cached: Render
    traced: Render
    diff: np.ndarray
    scale: float
    error: float  # RMSE of cached against traced on reflector pixels
    samples: int
    size: tuple
    final: bool = True
    stats: dict = field(default_factory=dict)

    def captions(self):
        c, t = self.cached, self.traced
        mean = c.stats.get("samples_mean", self.samples)
        # the cache's allocation can take fewer where a reflector is quiet: say how many
        s = f"{self.samples}" if mean >= self.samples else f"{self.samples} ({mean:.1f} mean)"
        return [f"cached  s={s}  {c.seconds:.3f} s  RMSE {self.error:.4f}",
                f"traced  s={self.samples}  {t.seconds:.3f} s  ({t.rays} rays)",
                f"|cached - traced|  top = {self.scale:.3g}  RMSE {self.error:.4f}"]

    def summary(self):
        return {"samples": self.samples, "size": list(self.size),
                "cached_seconds": self.cached.seconds, "traced_seconds": self.traced.seconds,
                "rmse": self.error, "diff_scale": self.scale, "final": self.final}


def compare(ctx, brickmap, samples, size, *, cone_deg=None, kernel=None, seed=0,
            progress=None):
    kw = dict(cone_deg=cone_deg, kernel=kernel, size=size, seed=seed, progress=progress)
    cached = render(ctx, "cache", samples, brickmap=brickmap, **kw)
    traced = render(ctx, "traced", samples, **kw)
    mask = cached.reflector
    diff, scale = heatmap(cached.image, traced.image, mask)
    return Comparison(cached, traced, diff, scale, rmse(cached.image, traced.image, mask),
                      samples, tuple(size))


class Cancelled(Exception):
    pass


def schedule(samples, size):
    """Progressive steps: a quarter-size preview at s=1, half-size ones at s = 4, 16, ...
    below `samples`, then the full size at `samples`. Every step renders both methods
    afresh, so each one delays the final frame by its own cost: at half size a step costs a
    quarter of a full-size one (its own camera pass included), so the refinements add
    under a tenth of the final frame's samples at s = 16. Timed step by step on the
    kitchen's 426x698 panels: full-size steps at s = 1 and 4 took 1.64 and 1.86 s (the
    first with the full-size camera pass, 0.85 s, which the final step then reuses), a
    half-size s = 4 step 0.80 s."""
    w, h = size
    steps = [((max(1, w // 4), max(1, h // 4)), 1)]
    s = 4
    while s < samples:
        steps.append(((max(1, w // 2), max(1, h // 2)), s))
        s *= 4
    steps.append((tuple(size), samples))
    return steps


def upscale(cmp: Comparison, size):
    """A low-resolution comparison blown up (nearest) to the panel size, for display."""
    w, h = size
    sh, sw = cmp.diff.shape[:2]
    ys = np.minimum(np.arange(h) * sh // h, sh - 1)
    xs = np.minimum(np.arange(w) * sw // w, sw - 1)

    def up(a):
        return a[ys][:, xs]

    from copy import copy

    c, t = copy(cmp.cached), copy(cmp.traced)
    c.image, c.reflector = up(c.image), up(c.reflector)
    t.image, t.reflector = up(t.image), up(t.reflector)
    out = copy(cmp)
    out.cached, out.traced, out.diff = c, t, up(cmp.diff)
    return out


class Progressive:
    """Runs `schedule` in a worker thread; the GL thread polls `latest()` each frame."""

    def __init__(self, ctx, brickmap, samples, size, **kw):
        self._q = queue.Queue()
        self._stop = threading.Event()
        self.started = time.perf_counter()
        self.first_seconds = None
        self.args = (ctx, brickmap, samples, tuple(size), kw)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        ctx, bm, samples, size, kw = self.args

        def check(done, total):
            if self._stop.is_set():
                raise Cancelled

        steps = schedule(samples, size)
        try:
            for i, (sz, s) in enumerate(steps):
                cmp = compare(ctx, bm, s, sz, progress=check, **kw)
                cmp.final = i == len(steps) - 1
                if sz != size:
                    cmp = upscale(cmp, size)
                self._q.put(cmp)
        except Cancelled:
            return
        except Exception as e:  # shown in the window rather than lost in a thread
            self._q.put(e)

    def latest(self):
        """The newest finished comparison (or exception) since the last call, or None."""
        item = None
        while True:
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                break
        if item is not None and self.first_seconds is None:
            self.first_seconds = time.perf_counter() - self.started
        return item

    def cancel(self):
        self._stop.set()
