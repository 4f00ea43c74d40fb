"""Need-driven bake: a cheap pre-trace tells which objects reflection rays reach and how
fine a cache they will ask for there, so the bake models only what the view needs.

From every `stride`-th pixel that sees a reflector, `samples` lobe samples are traced
against the reflected objects (the rays the final pass will trace, thinned). Each hit asks
for a filter radius r (the scene's kernel, for `target_samples` reflection samples: radii
shrink as samples grow, so the bake is fine enough for renders up to that count).

Where: the scene's bounding cube is cut into `grid`^3 cells, each keeping the smallest r
asked for inside it. A triangle is diced at
    rate = max(object's rate, min of r over the cells the triangle covers),
the cells found from points spread over the triangle at most half a cell apart (corners,
edges and inside: a wall's one big triangle spans many cells, and the rays may reach only
the middle of it), a triangle in cells no sample reached (back sides, undersides) at the
largest r the object was asked for, and an object no sample reached is not diced at all.
The brickmap's finest level follows the finest rate: no level is finer than the smallest
radius asked for.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from bake.render.geometry import Geometry, reflection_geometry
from bake.render.lobes import PreTrace, filter_radius


@dataclass
class Need:
    objects: list[int]  # indices of the objects to dice
    rates: dict[int, np.ndarray]  # object index -> dicing rate per triangle
    hits: dict[int, int] = field(default_factory=dict)  # object index -> pre-trace hits
    rays: int = 0
    seconds: float = 0.0

    def summary(self, scene):
        """JSON-able: per object the finest and the median triangle rate."""
        return {"objects": [scene.objects[i].name for i in self.objects],
                "rates": {scene.objects[i].name: {"min": float(np.min(r)),
                                                  "median": float(np.median(r))}
                          for i, r in self.rates.items()},
                "rays": self.rays, "seconds": self.seconds}


def estimate_need(scene, visible: Geometry | None = None, *, samples=4, target_samples=16,
                  stride=4, grid=32, seed=0) -> Need:
    t0 = time.perf_counter()
    visible = visible or Geometry(scene)
    reflected = reflection_geometry(scene, visible)
    pre = PreTrace(scene, visible, reflected, samples=samples, stride=stride,
                   seed=[seed, 0x4EED])
    rates, counts = {}, {}
    lo, hi = scene.bounds
    cell = max(float(np.max(hi - lo)), 1e-300) / grid
    hit = np.flatnonzero(pre.hits.hit)
    obj = pre.surface.obj
    hd = pre.hits.t[hit] * np.einsum("ij,ij->i", pre.d[hit], pre.axis[hit])
    r = filter_radius(scene.kernel, hd, pre.tan_theta[hit], target_samples)
    for i in np.unique(obj):
        sel = obj == i
        counts[int(i)] = int(sel.sum())
        rates[int(i)] = _face_rates(scene, int(i), pre.surface.P[sel], r[sel], lo, cell, grid)
    return Need(objects=sorted(rates), rates=rates, hits=counts, rays=pre.rays,
                seconds=time.perf_counter() - t0)


def _cells(P, lo, cell, grid):
    c = np.clip(np.floor((P - lo) / cell).astype(np.int64), 0, grid - 1)
    return (c[..., 0] * grid + c[..., 1]) * grid + c[..., 2]


def _spread_points(tri, spacing):
    """Points on each triangle (m, 3, 3) at most `spacing` apart: its corners, its centroid,
    and a barycentric grid of n steps per edge (n from its longest edge), as (m, p, 3) per
    group of triangles of one n; yields (indices of the triangles, their points)."""
    edge = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    steps = np.maximum(np.ceil(edge / spacing).astype(np.int64), 1)
    for n in np.unique(steps):
        idx = np.flatnonzero(steps == n)
        a, b = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = a + b <= n
        bary = np.stack([a[keep], b[keep], n - a[keep] - b[keep]], axis=1) / n  # (p, 3)
        bary = np.vstack([bary, np.full((1, 3), 1.0 / 3.0)])
        yield idx, np.einsum("pk,mkc->mpc", bary, tri[idx])


def _face_rates(scene, i, P, r, lo, cell, grid):
    """Per-triangle rates of object i from the radii r asked for at hit points P."""
    o = scene.objects[i]
    floor = o.rate or scene.rate
    asked = np.full(grid**3, np.inf)
    np.minimum.at(asked, _cells(P, lo, cell, grid), r)
    need = np.empty(len(o.faces))
    for idx, pts in _spread_points(o.vertices[o.faces], 0.5 * cell):
        need[idx] = asked[_cells(pts, lo, cell, grid)].min(axis=1)
    coarse = max(floor, float(np.max(r)))
    return np.where(np.isfinite(need), np.maximum(floor, need), coarse)


def need_for_bake(scene, need):
    """A need estimate (bake.need) in terms of bake objects: reflection rays hit a groom's
    coarse object, but the bake dices its full one (at the finest rate asked for)."""
    objects, rates = [], {}
    for i in need.objects:
        o = scene.objects[i]
        if "bake" in o.visibility:
            target, rate = i, need.rates[i]
        else:
            h = o.hair
            full = [j for j, p in enumerate(scene.objects) if "bake" in p.visibility and
                    p.hair is not None and h is not None and p.hair.name == h.name]
            if not full:
                continue
            target, rate = full[0], float(np.min(need.rates[i]))
        if target in rates:
            rate = min(float(np.min(rates[target])), float(np.min(rate)))
        objects.append(target)
        rates[target] = rate
    need.objects, need.rates = sorted(set(objects)), rates
    need.hits = {i: need.hits.get(i, 0) for i in need.objects}
    return need

