"""A probe: the reflection rays of one reflector pixel, where they hit and the cache read
each hit makes (h, r and the level), computed on the CPU with `preview.reflect`'s own
functions (same camera rays, lobe, sampler, kernel) for the spheres mode."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bake.cache.grid import read_level
from bake.render.lobes import camera_rays, filter_radius, reflection_lobe, trace_lobe
from bake.render.shade import with_detail


@dataclass
class Probe:
    pixel: tuple
    hit_surface: bool  # the pixel sees a reflector
    origin: np.ndarray  # (3,) the reflector point
    direction: np.ndarray  # (s,3) reflection ray directions
    hit: np.ndarray  # (s,) bool
    hit_point: np.ndarray  # (s,3)
    h: np.ndarray  # (s,) hit distance projected on the lobe axis
    radius: np.ndarray  # (s,) filter radius r
    level: np.ndarray  # (s,) continuous level read, clamped to [0, depth]

    def hit_points_or_ends(self, miss_length=None):
        """Segment ends: the hit, or a fixed length along a missing ray."""
        length = miss_length or (np.nanmax(self.h[self.hit]) if self.hit.any() else 1.0)
        ends = self.origin + self.direction * length
        ends[self.hit] = self.hit_point[self.hit]
        return ends

    def table(self):
        rows = []
        for j in range(len(self.hit)):
            if self.hit[j]:
                rows.append({"ray": j, "h": float(self.h[j]), "r": float(self.radius[j]),
                             "level": float(self.level[j]),
                             "hit": [float(x) for x in self.hit_point[j]]})
            else:
                rows.append({"ray": j, "miss": True})
        return rows


def pixel_ray(camera, x, y, width, height):
    O, D = camera_rays(camera, width, height)
    i = int(y) * width + int(x)
    return O[i], D[i]


def probe_pixel(ctx, pixel, size, samples, *, brickmap=None, cone_deg=None, kernel=None,
                seed=0):
    """Trace pixel (x, y) of a (w, h) image of the scene camera and its s reflection rays."""
    scene = ctx.scene
    w, h = size
    x, y = pixel
    if not (0 <= x < w and 0 <= y < h):
        raise ValueError(f"probe pixel {pixel} outside the {w}x{h} image")
    O, D = pixel_ray(scene.camera, x, y, w, h)
    hits = ctx.visible.tracer.intersect(O[None], D[None])
    empty = np.zeros((0, 3))
    none = Probe(tuple(pixel), False, O, empty, np.zeros(0, bool), empty, np.zeros(0),
                 np.zeros(0), np.zeros(0))
    if not hits.hit[0]:
        return none
    surf = with_detail(scene, ctx.visible.hits_surface(hits))
    o = scene.objects[int(surf.obj[0])]
    if not o.shows_reflections:
        none.origin = surf.P[0]
        return none
    wo = -D[None]
    lobe = reflection_lobe(scene, surf, wo, cone_deg)
    s = int(samples)
    rng = np.random.default_rng([seed, int(y) * w + int(x)])
    ls = trace_lobe(ctx.reflected, surf, wo, lobe, s, rng.random((1, 2)))
    d, rh = ls.d, ls.hits
    hp = np.full((s, 3), np.nan)
    hp[rh.hit] = ctx.reflected.hits_surface(rh).P
    hdist = np.where(rh.hit, rh.t * (d @ lobe.R[0]), np.nan)
    r = filter_radius(kernel or scene.kernel, np.nan_to_num(hdist), ls.tan_theta, s)
    r = np.where(rh.hit, r, np.nan)
    if brickmap is not None:  # the level each read selects (NaN where the ray missed)
        lev = np.array([read_level(brickmap.size, brickmap.depth, x) for x in r])
        lev[~rh.hit] = np.nan
    else:
        lev = np.full(s, np.nan)
    return Probe(tuple(pixel), True, surf.P[0], d, rh.hit.copy(), hp, hdist, r, lev)


def auto_probe(ctx, size):
    """A reflector pixel to probe when none is given: the reflector pixel nearest the
    centroid of the reflector pixels (deterministic)."""

    w, h = size
    O, D = camera_rays(ctx.scene.camera, w, h)
    hits = ctx.visible.tracer.intersect(O, D)
    refl = ctx.scene.reflector_mask()
    mask = np.zeros(w * h, bool)
    obj = ctx.visible.tri_obj[hits.prim[hits.hit]]
    mask[np.flatnonzero(hits.hit)[refl[obj]]] = True
    if not mask.any():
        return None
    ys, xs = np.divmod(np.flatnonzero(mask), w)
    cy, cx = ys.mean(), xs.mean()
    i = int(np.argmin((ys - cy) ** 2 + (xs - cx) ** 2))
    return int(xs[i]), int(ys[i])
