"""The report's rows: one timed, measured render per (method, kernel, hit lighting, samples).

A row is a typed record (`ReportRow`) rather than a dict, so a misspelt field is an error
where it is written, not a `KeyError` (or a silent `None`) where it is read; and the sweep's
rows live in a `Rows` collection indexed by their key, so "the row for cache@16" is one
lookup, not a scan repeated wherever a figure needs it. ``report.json`` is a documented
output: it still holds each row as a plain object with exactly the record's fields, in the
record's order (`ReportRow.to_dict`), and `Rows.from_dicts` reads them back, so the text and
the plots can be made again from a saved report.

A cache row says which hit-lighting rung its map held (`bake.render.hit_lighting`: what a
cached read returns at a reflection hit); the rung is part of the key because the same
kernel at the same sample count is a different render, with its own bake, on each rung.
Traced rows shade at the hit with rays and hold no rung (None), as they hold no kernel.
Cone-traced rows (`"method": "vct"`, `preview.vct`) march the cache's map: no kernel (None),
the rung their map holds, `samples` the sub-cones per lobe, no rays past the camera pass's,
and their time with the bake as the cache's, since they read the same bake.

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

    method: str  # "cache", "traced" or "vct"
    kernel: str | None  # the cache's filter kernel; None for traced and vct
    # the rung of the map read (bake.scene.types.HIT_LIGHTING): cache and vct; None for traced
    hit_lighting: str | None
    samples: int  # lobe samples; vct: sub-cones per lobe
    seconds: float  # median wall time of the whole render
    seconds_runs: list[float]  # every run's wall time
    # the reflection pass alone: the camera pass (primary rays, every pixel's own shading) is
    # the same work in both methods and not what the cache speeds up
    seconds_reflect: float
    # cache and vct: the time with its own rung's bake; traced: `seconds`
    seconds_with_bake: float
    rays: int  # every ray cast, the camera pass's included (vct: those alone)
    rmse: float  # of linear radiance
    flip: float  # of the sRGB image
    reflector_pixels: int
    # neighbours whose samples each pixel reused (`preview.reuse`); 0 for traced rows
    reuse_neighbours: int = 0
    # a-trous levels of lobe-guided smoothing (`preview.smoothing`); 0 for traced rows
    smoothing_levels: int = 0
    # of the reflection pass (medians over the runs, wall seconds as `render --json` has
    # them): inside embree, turning hits into radiance (the cache read and the rung's at-hit
    # evaluation; traced: the shading, its shadow and AO rays included, so it overlaps the
    # embree figure), the spatial reuse and the smoothing; 0 where a method does not
    # report them (vct)
    seconds_reflect_in_embree: float = 0.0
    seconds_reflect_in_lookup: float = 0.0
    seconds_reflect_in_reuse: float = 0.0
    seconds_reflect_in_smoothing: float = 0.0
    # reflection rays per reflector pixel on average (`preview.allocate`: the cache rows
    # take fewer where a pilot finds a reflector quiet; 0 where unknown, vct)
    samples_mean: float = 0.0

    @property
    def curve_key(self) -> tuple[str, str | None, str | None]:
        """(method, kernel, hit_lighting): the curve of the plot this row is a point of."""
        return (self.method, self.kernel, self.hit_lighting)

    @property
    def key(self) -> tuple[str, str | None, str | None, int]:
        return (*self.curve_key, self.samples)

    def reflect_shares(self) -> tuple[float, float, float, float] | None:
        """(embree, lookup, reuse, smoothing) as fractions of the reflection pass; None if
        unknown."""
        parts = (self.seconds_reflect_in_embree, self.seconds_reflect_in_lookup,
                 self.seconds_reflect_in_reuse, self.seconds_reflect_in_smoothing)
        if self.seconds_reflect <= 0 or not any(parts):
            return None
        return tuple(p / self.seconds_reflect for p in parts)

    @property
    def uses_bake(self) -> bool:
        """Whether the row reads a bake (cache, vct): its time with the bake is its own."""
        return self.method != "traced"

    def to_dict(self) -> dict:
        """The row as report.json holds it."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> ReportRow:
        # (reports written before a field existed read it at its default)
        return cls(**{name: d[name] for name in ROW_FIELDS if name in d})


# Every row of report["rows"] (and of report.json) has exactly these keys, in this order.
ROW_FIELDS = tuple(f.name for f in fields(ReportRow))


class Rows:
    """The sweep's rows in the order they ran, looked up by (method, kernel, hit_lighting,
    samples) and grouped into curves by (method, kernel, hit_lighting)."""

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
        curve = self._curves.setdefault(row.curve_key, [])
        curve.append(row)
        curve.sort(key=lambda r: r.samples)

    def __iter__(self):
        return iter(self._rows)

    def __len__(self):
        return len(self._rows)

    def find(self, method, kernel, hit_lighting, samples) -> ReportRow | None:
        """The row for `method` (with `kernel`, on rung `hit_lighting`) at `samples`, or None
        if the sweep has none."""
        return self._by_key.get((method, kernel, hit_lighting, samples))

    def __getitem__(self, key) -> ReportRow:
        """rows["cache", "footprint", "radiance", 16]: the row, or KeyError naming what is
        missing."""
        try:
            return self._by_key[tuple(key)]
        except KeyError:
            raise KeyError(f"the sweep has no row for {tuple(key)}") from None

    def curve(self, method, kernel, hit_lighting) -> list[ReportRow]:
        """One method's (and kernel's, and rung's) rows in sample order: a curve of the plot."""
        return list(self._curves.get((method, kernel, hit_lighting), ()))

    def curve_keys(self) -> list[tuple]:
        """Every (method, kernel, hit_lighting) with rows, in the order the sweep first ran it."""
        return list(self._curves)

    def rungs(self) -> list[str]:
        """The hit-lighting rungs the cache rows hold, in the order the sweep first ran them."""
        return list(dict.fromkeys(r.hit_lighting for r in self._rows if r.method == "cache"))

    def sample_counts(self, method) -> list[int]:
        """Every sample count `method` ran at (any kernel or rung), ascending."""
        return sorted({r.samples for r in self._rows if r.method == method})

    def to_dicts(self) -> list[dict]:
        return [r.to_dict() for r in self._rows]

    @classmethod
    def from_dicts(cls, dicts) -> Rows:
        return cls(ReportRow.from_dict(d) for d in dicts)
