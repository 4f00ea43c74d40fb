"""A terminal progress display that stays quiet when output is not a terminal or is JSON."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, enabled=None, stream=None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.label, self.t0 = "", time.perf_counter()

    def stage(self, label):
        """Start a named stage; returns a callback(done, total) for its progress."""
        self.label, self.t0 = label, time.perf_counter()

        def update(done, total):
            if not self.enabled:
                return
            frac = done / max(total, 1)
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r{self.label:<10} [{bar:<30}] {100 * frac:5.1f}% "
                              f"{time.perf_counter() - self.t0:6.1f}s")
            if done >= total:
                self.stream.write("\n")
            self.stream.flush()

        return update

    def note(self, text):
        if self.enabled:
            self.stream.write(text + "\n")
            self.stream.flush()
