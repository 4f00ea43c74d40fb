"""Reflections: the ray-traced reference and the cached pass, over the same reflection rays.

For every pixel whose primary hit is a reflector:
    L = L_own + reflectivity * (1/s) sum_j L_j,
L_own shaded with `bake.render.shade` (identical in both methods: same seed), and L_j the radiance
arriving along the j-th of `s` directions drawn from the lobe:
- cone: uniform over the solid angle of the cone of half-angle theta around the mirror
  direction R of the (dented, scratched) shading normal;
- ggx: half vectors importance-sampled from D(h)(n.h); the lobe is the sampling density
  itself (no Fresnel or masking), so the estimator is a plain mean as for the cone.
Samples are a per-pixel rotated rank-1 lattice (stratified), seeded: same seed, same image.

L_j, traced: shade the hit with `bake.render.shade` (one light and one AO sample per hit,
stratified across the pixel's s samples). L_j, cached: read the brickmap at the hit with the
kernel's filter radius. How lobes are sampled (and samples under the surface mirrored) and
the kernels are written once, in `bake.render.lobes`.
Reflection rays see only `reflected` objects (what the cache holds); misses see the
environment.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from bake.cache.brickmap import lookup
from bake.digest import digest
from bake.render.geometry import Geometry, Surface, reflection_geometry
from bake.render.hit_lighting import at_hit, cache_rung
from bake.render.lobes import (
    Lobe,
    camera_rays,
    face_forward,
    filter_radius,
    reflection_lobe,
    trace_lobe,
)
from bake.render.shade import environment_radiance, shade, with_detail
from bake.scene.types import Scene

RAYS_PER_BATCH = 1 << 18
OWN_LIGHT_SAMPLES = 8  # samples for the reflectors' own (non-reflected) shading
OWN_AO_SAMPLES = 8


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


@dataclass
class CameraPass:
    """The camera pass of one view: primary hits and every pixel's own shading (the
    environment where nothing is hit). The same for both methods, every sample count and
    every reflection seed, so a `Context` computes it once per scene content and size and
    every later render reuses it; its cost is recorded to be reported with each render."""

    image: np.ndarray  # (w*h, 3) float64: own shading, environment on misses
    pix: np.ndarray  # pixels with a primary hit
    surf: Surface  # their surface points (dents and scratches applied)
    wo: np.ndarray  # their directions towards the camera
    seconds: float  # what computing it cost (wall)
    rays: int
    seconds_in_embree: float


@dataclass
class Context:
    """What both methods share for one scene: the camera-visible geometry (also the
    occluders for shading), the reflection rays' geometry (the `reflected` objects), and the
    camera passes computed so far (keyed by the scene's content and the image size)."""

    scene: Scene
    visible: Geometry
    reflected: Geometry
    camera_passes: dict = field(default_factory=dict, repr=False)

    @classmethod
    def build(cls, scene, threads=None):
        visible = Geometry(scene, threads=threads)
        return cls(scene, visible, reflection_geometry(scene, visible, threads))

    def rays(self):
        n = self.visible.tracer.rays
        return n + (self.reflected.tracer.rays if self.reflected is not self.visible else 0)

    def embree_seconds(self):
        """Wall seconds spent inside embree calls so far (both visibility sets)."""
        t = self.visible.tracer.seconds
        return t + (self.reflected.tracer.seconds if self.reflected is not self.visible else 0)

    def camera_pass(self, w, h) -> tuple[CameraPass, bool]:
        """The camera pass at w x h, and whether it was reused (computed by an earlier
        render of the same scene content). An edited scene (a material, a light) has another
        digest, so it is never served a stale pass."""
        key = (digest(self.scene), w, h)
        if key in self.camera_passes:
            return self.camera_passes[key], True
        scene = self.scene
        start, rays0, embree0 = time.perf_counter(), self.rays(), self.embree_seconds()
        O, D = camera_rays(scene.camera, w, h)
        hits = self.visible.tracer.intersect(O, D)
        image = np.zeros((w * h, 3))
        image[~hits.hit] = environment_radiance(scene.environment, D[~hits.hit])
        pix = np.flatnonzero(hits.hit)
        surf = with_detail(scene, self.visible.hits_surface(hits))
        wo = -D[pix]
        # Own shading is seeded apart from the reflection samples: identical for both methods.
        own_rng = np.random.default_rng([scene.seed, 0x5EED])
        image[pix] = shade(scene, self.visible, surf, wo, own_rng,
                           light_samples=OWN_LIGHT_SAMPLES, ao_samples=OWN_AO_SAMPLES)
        cp = CameraPass(image, pix, surf, wo, time.perf_counter() - start,
                        self.rays() - rays0, self.embree_seconds() - embree0)
        self.camera_passes = {k: v for k, v in self.camera_passes.items() if k[0] == key[0]}
        self.camera_passes[key] = cp
        return cp, False


@dataclass
class Render:
    image: np.ndarray  # (H, W, 3) float32 linear
    reflector: np.ndarray  # (H, W) bool: pixels that show a reflection
    seconds: float
    rays: int
    stats: dict = field(default_factory=dict)


def render(ctx: Context, method: str, samples: int, *, brickmap=None, cone_deg=None,
           kernel=None, size=None, seed=0, progress=None) -> Render:
    """Render the scene's camera view with reflections traced ('traced') or cached ('cache')."""
    if method not in ("traced", "cache"):
        raise ValueError(f"method must be 'traced' or 'cache', got {method!r}")
    if samples < 1:
        raise ValueError(f"samples must be positive, got {samples}")
    if method == "cache" and brickmap is None:
        raise ValueError("the cache method needs a brickmap")
    scene = ctx.scene
    kernel = kernel or scene.kernel
    w, h = size or (scene.camera.width, scene.camera.height)
    if w < 1 or h < 1:
        raise ValueError(f"image size must be positive, got {w}x{h}")
    cp, reused = ctx.camera_pass(w, h)
    clock = {"lookup": 0.0}
    start, rays0, embree0 = time.perf_counter(), ctx.rays(), ctx.embree_seconds()
    image, pix, surf, wo = cp.image.copy(), cp.pix, cp.surf, cp.wo
    is_refl = scene.reflector_mask()[surf.obj]
    rpix = pix[is_refl]
    rwo = wo[is_refl]
    rs = face_forward(surf.subset(is_refl), rwo)
    lobe = reflection_lobe(scene, rs, rwo, cone_deg)
    reflected = np.zeros((len(rpix), 3))
    per_batch = max(1, RAYS_PER_BATCH // samples)
    batches = list(range(0, len(rpix), per_batch))
    for b, first in enumerate(batches):
        sl = slice(first, min(first + per_batch, len(rpix)))
        rng = np.random.default_rng([seed, b])
        reflected[sl] = _reflect_batch(ctx, method, samples, brickmap, kernel, rs.subset(sl),
                                       rwo[sl], lobe.subset(sl), rng, clock)
        if progress:
            progress(b + 1, len(batches))
    image[rpix] += lobe.reflectivity[:, None] * reflected
    mask = np.zeros(w * h, bool)
    mask[rpix] = True
    reflect_seconds = time.perf_counter() - start
    # What a single render costs: the camera pass as it cost when computed (reused or not:
    # `camera_pass_reused` says which), plus this render's reflection pass.
    return Render(image=image.reshape(h, w, 3).astype(np.float32), reflector=mask.reshape(h, w),
                  seconds=cp.seconds + reflect_seconds, rays=cp.rays + ctx.rays() - rays0,
                  stats={"method": method, "samples": samples, "kernel": kernel,
                         "hit_lighting": cache_rung(brickmap) if method == "cache" else None,
                         "reflector_pixels": int(len(rpix)),
                         # the camera pass (primary rays and every pixel's own shading) is
                         # the same work for both methods; the reflection pass is what differs
                         "seconds_primary": cp.seconds, "camera_pass_reused": reused,
                         "seconds_reflect": reflect_seconds,
                         # Wall seconds inside embree calls (their worker threads run in
                         # parallel: a call's wall time is their summed time over the threads)
                         # and in turning hits into radiance (the cache read and the rung's
                         # at-hit evaluation; for traced, the shading, its shadow and AO rays
                         # included, so it overlaps the embree figure).
                         "seconds_primary_in_embree": cp.seconds_in_embree,
                         "seconds_reflect_in_embree": ctx.embree_seconds() - embree0,
                         "seconds_reflect_in_lookup": clock["lookup"],
                         "seconds_in_embree": cp.seconds_in_embree + ctx.embree_seconds()
                         - embree0})


def _reflect_batch(ctx, method, s, brickmap, kernel, surf, wo, lobe: Lobe, rng, clock):
    """Mean incoming radiance over s lobe samples for each point of a batch. `clock` sums the
    wall seconds spent turning hits into radiance (`clock["lookup"]`)."""
    k = len(surf)
    ls = trace_lobe(ctx.reflected, surf, wo, lobe, s, rng.random((k, 2)))
    rep, index, d, tan_theta, hits = ls.rep, ls.index, ls.d, ls.tan_theta, ls.hits
    L = np.zeros((k * s, 3))
    miss = ~hits.hit
    L[miss] = environment_radiance(ctx.scene.environment, d[miss])
    hs = ctx.reflected.hits_surface(hits)
    hit = np.flatnonzero(hits.hit)
    t0 = time.perf_counter()
    if method == "traced":
        # shaded as the bake shades its micropolygons: dents and scratches included
        L[hit] = shade(ctx.scene, ctx.visible, with_detail(ctx.scene, hs), -d[hit], rng,
                       strata=(index[hit], s, rep[hit], k))
    else:

        # Sharp lobes (narrower than the reflector's trace_below) are traced and shaded, as
        # the traced method does (same strata, same rng draws); the rest read the cache.
        below = np.array([o.material.trace_below for o in ctx.scene.objects])[surf.obj]
        sharp = np.degrees(np.arctan(tan_theta[hit])) < below[rep[hit]]
        if sharp.any():
            hit_s = hit[sharp]
            L[hit_s] = shade(ctx.scene, ctx.visible, with_detail(ctx.scene, hs.subset(sharp)),
                             -d[hit_s], rng, strata=(index[hit_s], s, rep[hit_s], k))
        soft = ~sharp
        h = hits.t[hit[soft]] * np.einsum("ij,ij->i", d[hit[soft]], lobe.R[rep[hit[soft]]])
        r = filter_radius(kernel, h, tan_theta[hit[soft]], s)
        values, _coverage = lookup(brickmap, hs.P[soft], r, N=hs.N[soft])
        if cache_rung(brickmap) == "material":  # the hit's material, for this ray's direction
            # the ray stands for a cone of directions, as wide (r / h) as the read's filter
            tan_view = r / np.maximum(h, 1e-300)
            values = at_hit(ctx.scene, with_detail(ctx.scene, hs.subset(soft)), -d[hit[soft]],
                            values, tan_view=tan_view)
        L[hit[soft]] = values[:, :3]
    clock["lookup"] += time.perf_counter() - t0
    return L.reshape(k, s, 3).mean(axis=1)
