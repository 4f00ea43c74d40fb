"""Reflections: the ray-traced reference and the cached pass, over the same reflection rays.

For every pixel whose primary hit is a reflector:
    L = L_own + reflectivity * (1/s) sum_j L_j,
L_own shaded with `bake.shade` (identical in both methods: same seed), and L_j the radiance
arriving along the j-th of `s` directions drawn from the lobe:
- cone: uniform over the solid angle of the cone of half-angle theta around the mirror
  direction R of the (dented, scratched) shading normal;
- ggx: half vectors importance-sampled from D(h)(n.h); the lobe is the sampling density
  itself (no Fresnel or masking), so the estimator is a plain mean as for the cone.
Samples are a per-pixel rotated rank-1 lattice (stratified), seeded: same seed, same image.

Samples below the surface. Near grazing, a direction from the lobe can point under the
geometric surface. Such a sample is mirrored through the geometric tangent plane
(d - 2 (d.Ng) Ng): it keeps its weight and its angle to the surface, the sample count stays
s, and nothing divides by a vanishing cosine, so no NaN. (Dropping such samples would darken
grazing reflections; clamping to the plane would trace along the surface.)

L_j, traced: shade the hit with `bake.shade` (one light and one AO sample per hit,
stratified across the pixel's s samples). L_j, cached: read the brickmap at the hit with a
filter radius r from the kernel (h = hit distance projected on R):
    footprint: r = h tan(theta) / sqrt(s)      (a length: scale invariant; the default)
    paper:     r = sqrt(h tan(theta) / s)      (the seed's formula, in sqrt(units))
For ggx, tan(theta) is the per-sample equivalent cone of the solid angle the sample stands
for, Omega = 1 / pdf(d), with pi tan^2 = Omega.
Reflection rays see only `reflected` objects (what the cache holds); misses see the
environment.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from bake.geometry import Geometry, Surface
from bake.kernels import cone_directions, keep_above, lattice_points
from bake.sampling import ggx_half_vector, ggx_reflect_pdf, reflect
from bake.shade import environment_radiance, shade, with_detail

RAYS_PER_BATCH = 1 << 18
OWN_LIGHT_SAMPLES = 8  # samples for the reflectors' own (non-reflected) shading
OWN_AO_SAMPLES = 8


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


@dataclass
class Context:
    """What both methods share for one scene: the camera-visible geometry (also the
    occluders for shading) and the reflection rays' geometry (the `reflected` objects)."""

    scene: object
    visible: Geometry
    reflected: Geometry

    @classmethod
    def build(cls, scene, threads=None):
        visible = Geometry(scene, threads=threads)
        ids = [i for i, o in enumerate(scene.objects) if o.reflected]
        if not ids:
            reflected = visible
        elif len(ids) == len(scene.objects):
            reflected = visible
        else:
            reflected = Geometry(scene, ids, threads=threads)
        return cls(scene, visible, reflected)

    def rays(self):
        n = self.visible.tracer.rays
        return n + (self.reflected.tracer.rays if self.reflected is not self.visible else 0)


@dataclass
class Render:
    image: np.ndarray  # (H, W, 3) float32 linear
    reflector: np.ndarray  # (H, W) bool: pixels that show a reflection
    seconds: float
    rays: int
    stats: dict = field(default_factory=dict)


def camera_rays(camera, width=None, height=None):
    """Origins and unit directions through pixel centres, row-major from the top-left."""
    w, h = width or camera.width, height or camera.height
    right, up, back = camera.basis()
    tan_half = np.tan(np.radians(camera.fov) / 2.0)
    x = (2.0 * (np.arange(w) + 0.5) / w - 1.0) * tan_half * (w / h)
    y = (1.0 - 2.0 * (np.arange(h) + 0.5) / h) * tan_half
    X, Y = np.meshgrid(x, y)
    d = X.reshape(-1, 1) * right + Y.reshape(-1, 1) * up - back
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.broadcast_to(camera.position, d.shape).copy(), d


def face_forward(surf: Surface, wo) -> Surface:
    """The surface with both normals flipped to the side `wo` leaves from (back faces)."""
    flip = np.where(_dot(surf.Ng, wo) < 0, -1.0, 1.0)[:, None]
    return Surface(surf.P, surf.Ng * flip, surf.N * flip, surf.uv, surf.obj)


def reflection_lobe(scene, surf: Surface, wo, cone_deg=None):
    """Per-point mirror direction R, lobe kind and width for reflector points."""
    mats = [scene.objects[i].material for i in range(len(scene.objects))]
    R = reflect(-wo, surf.N)
    below = _dot(R, surf.Ng) <= 0
    R[below] = reflect(R[below], surf.Ng[below])
    R /= np.linalg.norm(R, axis=1, keepdims=True)
    is_ggx = np.array([mats[i].lobe == "ggx" for i in surf.obj], bool)
    theta = np.radians(np.array([mats[i].cone if cone_deg is None else cone_deg
                                 for i in surf.obj], np.float64))
    alpha = np.array([mats[i].roughness for i in surf.obj], np.float64)
    reflectivity = np.array([mats[i].reflectivity for i in surf.obj], np.float64)
    return R, is_ggx, theta, alpha, reflectivity


def sample_lobe(surf, wo, R, is_ggx, theta, alpha, xi, rep):
    """Directions d (n,3) for the samples of points rep (n,) with lattice points xi (n,2),
    and tan of the per-sample equivalent cone half-angle (see the module docstring)."""
    d = np.empty((len(rep), 3))
    cone_directions(R, np.cos(theta), rep, xi, d)
    tan_theta = np.tan(theta)[rep]
    g = np.flatnonzero(is_ggx[rep])
    if len(g):
        pts = rep[g]
        h = ggx_half_vector(surf.N[pts], alpha[pts], xi[g])
        dg = reflect(-wo[pts], h)
        d[g] = dg
        # tan of the cone with the solid angle of the whole lobe, 1/pdf; the kernel divides
        # by sqrt(s) (footprint) or s (paper) to share it among the samples.
        pdf = ggx_reflect_pdf(surf.N[pts], wo[pts], dg, alpha[pts])
        tan_theta[g] = np.sqrt(1.0 / (np.pi * np.maximum(pdf, 1e-12)))
    keep_above(d, np.ascontiguousarray(surf.Ng), rep)
    return d, tan_theta


def filter_radius(kernel, h, tan_theta, s):
    """The cache read's filter radius for hit distances h projected on the lobe axis."""
    h = np.maximum(h, 0.0)
    if kernel == "footprint":
        return h * tan_theta / np.sqrt(s)
    if kernel == "paper":
        return np.sqrt(h * tan_theta / s)
    raise ValueError(f"unknown kernel {kernel!r}")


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
    start, rays0 = time.perf_counter(), ctx.rays()
    O, D = camera_rays(scene.camera, w, h)
    hits = ctx.visible.tracer.intersect(O, D)
    image = np.zeros((w * h, 3))
    image[~hits.hit] = environment_radiance(scene.environment, D[~hits.hit])
    pix = np.flatnonzero(hits.hit)
    surf = with_detail(scene, ctx.visible.hits_surface(hits))
    wo = -D[pix]
    # Own shading is seeded apart from the reflection samples: identical for both methods.
    own_rng = np.random.default_rng([scene.seed, 0x5EED])
    image[pix] = shade(scene, ctx.visible, surf, wo, own_rng,
                       light_samples=OWN_LIGHT_SAMPLES, ao_samples=OWN_AO_SAMPLES)
    refl_obj = np.array([o.reflector and o.material.reflectivity > 0 for o in scene.objects])
    is_refl = refl_obj[surf.obj]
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
                                       rwo[sl], [x[sl] for x in lobe], rng)
        if progress:
            progress(b + 1, len(batches))
    image[rpix] += lobe[4][:, None] * reflected
    mask = np.zeros(w * h, bool)
    mask[rpix] = True
    seconds = time.perf_counter() - start
    return Render(image=image.reshape(h, w, 3).astype(np.float32), reflector=mask.reshape(h, w),
                  seconds=seconds, rays=ctx.rays() - rays0,
                  stats={"method": method, "samples": samples, "kernel": kernel,
                         "reflector_pixels": int(len(rpix))})


def _reflect_batch(ctx, method, s, brickmap, kernel, surf, wo, lobe, rng):
    """Mean incoming radiance over s lobe samples for each point of a batch."""
    R, is_ggx, theta, alpha, _ = lobe
    k = len(surf)
    rep = np.repeat(np.arange(k), s)
    index = np.tile(np.arange(s, dtype=np.float64), k)
    shift = np.repeat(rng.random((k, 2)), s, axis=0)
    xi = np.empty((k * s, 2))
    lattice_points(index, np.full(k * s, float(s)), shift, xi)
    d, tan_theta = sample_lobe(surf, wo, np.ascontiguousarray(R), is_ggx, theta, alpha, xi, rep)
    hits = ctx.reflected.tracer.intersect(surf.P, d, normals=surf.Ng, index=rep)
    L = np.zeros((k * s, 3))
    miss = ~hits.hit
    L[miss] = environment_radiance(ctx.scene.environment, d[miss])
    hs = ctx.reflected.hits_surface(hits)
    hit = np.flatnonzero(hits.hit)
    if method == "traced":
        L[hit] = shade(ctx.scene, ctx.visible, hs, -d[hit], rng, strata=(
            index[hit], s, shift[hit]))
    else:
        from bake.brickmap import lookup

        h = hits.t[hit] * np.einsum("ij,ij->i", d[hit], R[rep[hit]])
        r = filter_radius(kernel, h, tan_theta[hit], s)
        rgb, _coverage = lookup(brickmap, hs.P, r)
        L[hit] = rgb
    return L.reshape(k, s, 3).mean(axis=1)
