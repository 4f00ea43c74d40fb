"""The radiance camera: the direction each baked point's view-dependent terms are shaded for.

The seed paper's first known error: the cache holds one radiance per point, so view-dependent
shading (here Blinn-Phong specular, the only such term of `bake.shade`) is right for one
view only. Lighters placed the radiance camera by hand at the predominant reflection
direction. Modes ([radiance_camera] mode):

- ``explicit``: towards a given position; ``scene``: towards the scene camera;
- ``auto``: towards the predominant direction reflection rays arrive from, *per region*.
  A low-sample pre-trace from the reflectors (the pattern of `bake.need`: every `stride`-th
  pixel that sees a reflector, `samples` lobe samples) records, at each hit on a reflected
  object, -d (the direction back to the reflector). Hits are grouped by object, by the
  dominant axis of the hit's normal and by cell of a grid over the scene's bounds; a baked
  point shades for the normalized mean -d of its group at the finest grid that has one
  (``grids``, finest first), else of its object, else towards the scene camera (points no
  reflection ray reaches: their value is never read).

The mean of unit directions is not the mean of the specular lobe over them, but it is what
one radiance per point can do; per-region means keep the table's and the wall's views of the
potato apart where they see different sides of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bake.geometry import Geometry, reflection_geometry
from bake.lobes import PreTrace

GRIDS = (64, 16)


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
    dirs: list = field(default_factory=list)  # per grid: (g, 3) mean directions (unit)
    objects: dict = field(default_factory=dict)  # object index -> (3,) mean direction
    hits: int = 0

    def _key(self, P, N, obj, grid):
        c = np.clip(np.floor((P - self.lo) / (self.extent / grid)).astype(np.int64), 0,
                    grid - 1)
        cell = (c[:, 0] * grid + c[:, 1]) * grid + c[:, 2]
        return (obj.astype(np.int64) * 6 + _axis_bin(N)) * grid**3 + cell

    def directions(self, P, N, obj, fallback):
        """Unit view directions wo (n,3) for points P with normals N of objects obj;
        `fallback` (n,3) where no reflection ray arrived near them."""
        wo = np.array(fallback, dtype=np.float64, copy=True)
        done = np.zeros(len(P), bool)
        for grid, keys, dirs in zip(self.grids, self.keys, self.dirs, strict=True):
            if not len(keys):
                continue
            k = self._key(P, N, obj, grid)
            i = np.clip(np.searchsorted(keys, k), 0, len(keys) - 1)
            found = ~done & (keys[i] == k)
            wo[found] = dirs[i[found]]
            done |= found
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
    out.keys, out.dirs = empty
    if not pre.hits.hit.any():
        return out
    hs = pre.surface
    back = -pre.d[pre.hits.hit]
    finite = np.all(np.isfinite(hs.P), axis=1) & np.all(np.isfinite(back), axis=1)
    P, N, obj, back = hs.P[finite], hs.N[finite], hs.obj[finite], back[finite]
    out.hits = int(len(P))
    keys, dirs = [], []
    for grid in grids:
        kk = out._key(P, N, obj, grid)
        u, inv = np.unique(kk, return_inverse=True)
        s = np.zeros((len(u), 3))
        np.add.at(s, inv.ravel(), back)
        keys.append(u)
        dirs.append(_unit(s))
    out.keys, out.dirs = keys, dirs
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
