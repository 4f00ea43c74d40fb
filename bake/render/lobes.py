"""Reflection lobes: camera rays, lobe sampling and the cache read's filter radius.

Shared by the bake's need estimate (`bake.pipeline.need`) and the reflection passes
(`preview.reflect`), so both ask the same questions of the same rays.

Lobes. cone: uniform over the solid angle of the cone of half-angle theta around the
mirror direction R of the (dented, scratched) shading normal. ggx: half vectors
importance-sampled from D(h)(n.h); the lobe is the sampling density itself.

Samples below the surface. Near grazing, a direction from the lobe can point under the
geometric surface. Such a sample is mirrored through the geometric tangent plane
(d - 2 (d.Ng) Ng): it keeps its weight and its angle to the surface, the sample count stays
s, and nothing divides by a vanishing cosine, so no NaN. (Dropping such samples would darken
grazing reflections; clamping to the plane would trace along the surface.)

L_j, traced: shade the hit with `bake.render.shade` (one light and one AO sample per hit,
stratified across the pixel's s samples). L_j, cached: read the brickmap at the hit with a
filter radius r from the kernel (h = hit distance projected on R):
    footprint: r = h tan(theta) / sqrt(s)      (a length: scale invariant; the default)
    paper:     r = sqrt(h tan(theta) / s)      (the seed's formula, in sqrt(units))
For ggx, tan(theta) is the per-sample equivalent cone of the solid angle the sample stands
for, Omega = 1 / pdf(d), with pi tan^2 = Omega.
"""

from __future__ import annotations

import numpy as np

from bake.render.geometry import Surface
from bake.render.kernels import keep_above, lattice_points, lobe_directions
from bake.render.sampling import reflect
from bake.render.shade import with_detail


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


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
    and tan of the per-sample equivalent cone half-angle (see the module docstring): for a
    GGX lobe that of the cone with the solid angle 1/pdf of the whole lobe; the kernel
    divides by sqrt(s) (footprint) or s (paper) to share it among the samples."""
    n = len(rep)
    d, tan_theta = np.empty((n, 3)), np.empty(n)
    lobe_directions(np.ascontiguousarray(R, np.float64), np.cos(theta), np.tan(theta),
                    np.ascontiguousarray(surf.N, np.float64), np.ascontiguousarray(wo, np.float64),
                    np.asarray(alpha, np.float64), np.asarray(is_ggx, np.bool_),
                    np.asarray(rep, np.int64), xi, d, tan_theta)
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


class PreTrace:
    """A thinned copy of the reflection pass: from every `stride`-th pixel that sees a
    reflector, `samples` lobe samples traced against the reflected objects. The need-driven
    bake (which radii are asked for where) and the auto radiance camera (from where rays
    arrive) both read it.

    Fields: `d` (n,3) sample directions, `tan_theta` (n,), `axis` (n,3) the lobe axis of each
    sample, `hits` (`bake.render.trace.Hits`), `surface` (the hit points, a `Surface`), and `rays`.
    Empty (n = 0) when no pixel sees a reflector.
    """

    def __init__(self, scene, visible, reflected, *, samples, stride, seed):
        rays0 = visible.tracer.rays + (reflected.tracer.rays if reflected is not visible else 0)
        cam = scene.camera
        O, D = camera_rays(cam, max(1, cam.width // stride), max(1, cam.height // stride))
        hits = visible.tracer.intersect(O, D)

        surf = with_detail(scene, visible.hits_surface(hits))
        wo = -D[hits.hit]
        is_refl = np.array([o.reflector and o.material.reflectivity > 0
                            for o in scene.objects])[surf.obj]
        rwo = wo[is_refl]
        rs = face_forward(surf.subset(is_refl), rwo)
        R, is_ggx, theta, alpha, _ = reflection_lobe(scene, rs, rwo)
        k = len(rs)
        rep = np.repeat(np.arange(k), samples)
        rng = np.random.default_rng(seed)
        xi = np.empty((k * samples, 2))
        lattice_points(np.tile(np.arange(samples, dtype=np.float64), k),
                       np.full(k * samples, float(samples)),
                       np.repeat(rng.random((k, 2)), samples, axis=0), xi)
        self.d, self.tan_theta = sample_lobe(rs, rwo, np.ascontiguousarray(R), is_ggx, theta,
                                             alpha, xi, rep)
        self.axis = R[rep]
        self.hits = reflected.tracer.intersect(rs.P, self.d, normals=rs.Ng, index=rep)
        self.surface = reflected.hits_surface(self.hits)
        self.rays = (visible.tracer.rays + (reflected.tracer.rays if reflected is not visible
                                            else 0)) - rays0
