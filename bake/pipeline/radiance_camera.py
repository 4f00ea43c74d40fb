"""The radiance camera: the direction each baked point's view-dependent terms are shaded for.

The seed paper's first known error: the cache holds one radiance per point, so view-dependent
shading (here Blinn-Phong specular, the only such term of `bake.render.shade`) is right for one
view only. Lighters placed the radiance camera by hand at the predominant reflection
direction. Modes ([radiance_camera] mode):

- ``explicit``: towards a given position; ``scene``: towards the scene camera;
- ``auto``: towards the predominant direction reflection rays arrive from, *per region*.
  A low-sample pre-trace from the reflectors (the pattern of `bake.pipeline.need`: every `stride`-th
  pixel that sees a reflector, `samples` lobe samples) records, at each hit on a reflected
  object, -d (the direction back to the reflector). Hits are grouped by object, by the
  dominant axis of the hit's normal and by cell of a grid over the scene's bounds; a baked
  point shades for the normalized sum of -d over the 8 groups whose cell centres surround
  it, trilinearly weighted (continuous across cell borders), the finest grid's dominating
  and the coarser ones' filling in where it has none (``grids``), else of its object, else
  towards the scene camera (points no reflection ray reaches: their value is never read).

The mean of unit directions is not the mean of the specular lobe over them, but it is what
one radiance per point can do; per-region means keep the table's and the wall's views of the
potato apart where they see different sides of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bake.render.geometry import Geometry, reflection_geometry
from bake.render.kernels import arrival_blend
from bake.render.lobes import PreTrace

GRIDS = (64, 16)
COARSE_WEIGHT = 0.1  # a coarser grid's sums, per unit of cell area, against the finest's


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _axis_bin(N):
    a = np.argmax(np.abs(N), axis=1)
    return 2 * a + (np.take_along_axis(N, a[:, None], 1)[:, 0] < 0)


@dataclass
class Arrivals:
    """Mean arrival directions of reflection rays, by (object, normal axis, cell) per grid."""

    lo: np.ndarray
    extent: float
    grids: tuple
    keys: list = field(default_factory=list)  # per grid: sorted int64 group keys
    sums: list = field(default_factory=list)  # per grid: (g, 3) sums of arrival directions
    objects: dict = field(default_factory=dict)  # object index -> (3,) mean direction
    hits: int = 0

    def _key(self, P, N, obj, grid, cell=None):
        """Group keys of points: object, normal axis, and cell (P's own, or given (n,3))."""
        if cell is None:
            cell = np.floor((P - self.lo) / (self.extent / grid)).astype(np.int64)
        c = np.clip(cell, 0, grid - 1)
        flat = (c[:, 0] * grid + c[:, 1]) * grid + c[:, 2]
        return (obj.astype(np.int64) * 6 + _axis_bin(N)) * grid**3 + flat

    def _blend(self, P, N, obj, grid, keys, sums):
        """(numpy definition of `bake.render.kernels.arrival_blend`, which `directions` runs.)
        Sum of the 8 nearest cells' arrival sums (same object and normal axis), trilinear
        weights on the cell centres: continuous in P, so the baked specular has no seams at
        cell borders (the nearest cell's mean alone left cell-sized blocks on glossy
        surfaces)."""
        u = (P - self.lo) / (self.extent / grid) - 0.5
        c0 = np.floor(u).astype(np.int64)
        f = u - c0
        acc = np.zeros((len(P), 3))
        for d in np.ndindex(2, 2, 2):
            c = c0 + np.array(d)
            w = np.prod(np.where(np.array(d) == 1, f, 1.0 - f), axis=1)
            inside = np.all((c >= 0) & (c < grid), axis=1)
            k = self._key(P, N, obj, grid, cell=c)
            i = np.clip(np.searchsorted(keys, k), 0, len(keys) - 1)
            w = np.where(inside & (keys[i] == k), w, 0.0)
            acc += w[:, None] * sums[i]
        return acc

    def directions(self, P, N, obj, fallback):
        """Unit view directions wo (n,3) for points P with normals N of objects obj;
        `fallback` (n,3) where no reflection ray arrived near them.

        The grids' blends are summed, a coarser grid's scaled by COARSE_WEIGHT times the
        ratio of cell areas (hits lie on surfaces, so a cell's count grows with its area):
        where the finest grid has data it decides, and where its data ends the coarser grid
        takes over continuously instead of with a jump."""
        wo = np.array(fallback, dtype=np.float64, copy=True)
        acc = np.zeros((len(P), 3))
        finest = max(self.grids) if self.grids else 1
        group = obj.astype(np.int64) * 6 + _axis_bin(N)
        P = np.ascontiguousarray(P, np.float64)
        for grid, keys, sums in zip(self.grids, self.keys, self.sums, strict=True):
            if len(keys):
                scale = 1.0 if grid == finest else COARSE_WEIGHT * (grid / finest) ** 2
                arrival_blend(P, group, self.lo, self.extent / grid, grid, keys, sums,
                              scale, acc)
        norm = np.linalg.norm(acc, axis=1)
        done = norm > 0
        wo[done] = acc[done] / norm[done, None]
        for o, d in self.objects.items():
            sel = ~done & (obj == o)
            wo[sel] = d
        return wo


def estimate_arrivals(scene, visible: Geometry | None = None, *, samples=8, stride=2,
                      grids=GRIDS, seed=0) -> Arrivals:
    """The pre-trace: where reflection rays hit the reflected objects, and from where."""
    visible = visible or Geometry(scene)
    reflected = reflection_geometry(scene, visible)
    lo, hi = scene.bounds
    extent = max(float(np.max(hi - lo)), 1e-300) * (1 + 1e-9)
    out = Arrivals(lo=np.asarray(lo, np.float64), extent=extent, grids=tuple(grids))
    pre = PreTrace(scene, visible, reflected, samples=samples, stride=stride,
                   seed=[seed, 0xCA3E])
    empty = [np.zeros(0, np.int64) for _ in grids], [np.zeros((0, 3)) for _ in grids]
    out.keys, out.sums = empty
    if not pre.hits.hit.any():
        return out
    hs = pre.surface
    back = -pre.d[pre.hits.hit]
    finite = np.all(np.isfinite(hs.P), axis=1) & np.all(np.isfinite(back), axis=1)
    P, N, obj, back = hs.P[finite], hs.N[finite], hs.obj[finite], back[finite]
    out.hits = int(len(P))
    keys, sums = [], []
    for grid in grids:
        kk = out._key(P, N, obj, grid)
        u, inv = np.unique(kk, return_inverse=True)
        s = np.zeros((len(u), 3))
        np.add.at(s, inv.ravel(), back)
        keys.append(u)
        sums.append(s)
    out.keys, out.sums = keys, sums
    for o in np.unique(obj):
        out.objects[int(o)] = _unit(back[obj == o].sum(axis=0))
    return out


def view_directions(scene, P, N, obj, arrivals: Arrivals | None = None):
    """Unit directions (n,3) towards which the bake shades points P (normals N, objects obj)."""
    rc = scene.radiance_camera
    eye = rc.position if rc.mode == "explicit" else scene.camera.position
    towards_eye = _unit(np.asarray(eye, np.float64) - P)
    if rc.mode != "auto" or arrivals is None:
        return towards_eye
    return arrivals.directions(P, N, obj, towards_eye)
