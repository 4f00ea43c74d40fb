"""The report's rows: one timed, measured render per (method, kernel, samples).

A row is a typed record (`ReportRow`) rather than a dict, so a misspelt field is an error
where it is written, not a `KeyError` (or a silent `None`) where it is read; and the sweep's
rows live in a `Rows` collection indexed by their key, so "the row for cache@16" is one
lookup, not a scan repeated wherever a figure needs it. ``report.json`` is a documented
output: it still holds each row as a plain object with exactly the record's fields, in the
record's order (`ReportRow.to_dict`), and `Rows.from_dicts` reads them back, so the text and
the plots can be made again from a saved report.

The paper's comparison (the cache at 16 samples against tracing at 64, its Fig. 1) is part
of every sweep; its sample counts live here because both the sweep (which rows to run) and
the analysis (which rows to compare) need them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

CACHE_SAMPLES, TRACED_SAMPLES = 16, 64  # the paper's comparison (Fig. 1)


@dataclass(frozen=True)
class ReportRow:
    """One render of the sweep: its timings (wall clock, seconds) and its error against the
    reference on the reflector pixels."""

    method: str  # "cache" or "traced"
    kernel: str | None  # the cache's filter kernel; None for traced
    samples: int
    seconds: float  # median wall time of the whole render
    seconds_runs: list[float]  # every run's wall time
    # the reflection pass alone: the camera pass (primary rays, every pixel's own shading) is
    # the same work in both methods and not what the cache speeds up
    seconds_reflect: float
    seconds_with_bake: float  # the cache's time with its bake; traced: `seconds`
    rays: int
    rmse: float  # of linear radiance
    flip: float  # of the sRGB image
    reflector_pixels: int

    @property
    def key(self) -> tuple[str, str | None, int]:
        return (self.method, self.kernel, self.samples)

    def to_dict(self) -> dict:
        """The row as report.json holds it."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ReportRow:
        return cls(**{name: d[name] for name in ROW_FIELDS})


# Every row of report["rows"] (and of report.json) has exactly these keys, in this order.
ROW_FIELDS = tuple(f.name for f in fields(ReportRow))


class Rows:
    """The sweep's rows in the order they ran, looked up by (method, kernel, samples) and
    grouped into curves by (method, kernel)."""

    def __init__(self, rows=()):
        self._rows: list[ReportRow] = []
        self._by_key: dict[tuple, ReportRow] = {}
        self._curves: dict[tuple, list[ReportRow]] = {}
        for row in rows:
            self.add(row)

    def add(self, row: ReportRow) -> None:
        if row.key in self._by_key:
            raise ValueError(f"two rows for {row.key}")
        self._rows.append(row)
        self._by_key[row.key] = row
        curve = self._curves.setdefault((row.method, row.kernel), [])
        curve.append(row)
        curve.sort(key=lambda r: r.samples)

    def __iter__(self):
        return iter(self._rows)

    def __len__(self):
        return len(self._rows)

    def find(self, method, kernel, samples) -> ReportRow | None:
        """The row for `method` (with `kernel`) at `samples`, or None if the sweep has none."""
        return self._by_key.get((method, kernel, samples))

    def __getitem__(self, key) -> ReportRow:
        """rows["cache", "footprint", 16]: the row, or KeyError naming what is missing."""
        try:
            return self._by_key[tuple(key)]
        except KeyError:
            raise KeyError(f"the sweep has no row for {tuple(key)}") from None

    def curve(self, method, kernel) -> list[ReportRow]:
        """One method's (and kernel's) rows in sample order: a curve of the plot."""
        return list(self._curves.get((method, kernel), ()))

    def sample_counts(self, method) -> list[int]:
        """Every sample count `method` ran at (any kernel), ascending."""
        return sorted({r.samples for r in self._rows if r.method == method})

    def to_dicts(self) -> list[dict]:
        return [r.to_dict() for r in self._rows]

    @classmethod
    def from_dicts(cls, dicts) -> Rows:
        return cls(ReportRow.from_dict(d) for d in dicts)
