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
    footprint: r = c h tan(theta) / sqrt(s)    (a length: scale invariant; the default;
                                               c = reflect_kernels.FILTER_SCALE)
    paper:     r = sqrt(h tan(theta) / s)      (the seed's formula, in sqrt(units))
For ggx, tan(theta) is the per-sample equivalent cone of the solid angle the sample stands
for, Omega = 1 / pdf(d), with pi tan^2 = Omega.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bake.render.geometry import Surface, take_rows
from bake.render.reflect_kernels import (
    KERNEL_CODES,
    facing_normals,
    filter_radii,
    lobe_samples,
    mirror_axes,
)
from bake.render.shade import with_detail
from bake.render.trace import Hits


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
    Ng, N = np.empty(surf.Ng.shape), np.empty(surf.N.shape)
    facing_normals(np.asarray(surf.Ng), np.asarray(surf.N), np.asarray(wo), Ng, N)
    return Surface(surf.P, Ng, N, surf.uv, surf.obj)


@dataclass(frozen=True)
class Lobe:
    """The reflection lobe of each of n reflector points."""

    R: np.ndarray  # (n,3) unit mirror direction (kept above the geometric surface)
    is_ggx: np.ndarray  # (n,) bool: GGX lobe, else a uniform cone
    theta: np.ndarray  # (n,) cone half-angle, radians
    alpha: np.ndarray  # (n,) GGX roughness
    reflectivity: np.ndarray  # (n,)

    def spread(self) -> np.ndarray:
        """(n,) the lobe's angular half-width as a tangent: the cone's, about 2 alpha for
        GGX (its reflected directions spread twice its half vectors')."""
        return np.where(self.is_ggx, 2.0 * self.alpha, np.tan(self.theta))

    def subset(self, rows) -> Lobe:
        return Lobe(*(take_rows(x, rows) for x in (self.R, self.is_ggx, self.theta,
                                                     self.alpha, self.reflectivity)))


def reflection_lobe(scene, surf: Surface, wo, cone_deg=None) -> Lobe:
    """The lobe of each reflector point (`cone_deg` overrides every cone half-angle)."""
    mats = [o.material for o in scene.objects]
    R = np.empty((len(surf), 3))
    mirror_axes(np.asarray(wo), np.asarray(surf.N), np.asarray(surf.Ng), R)
    # per object, then gathered by each point's object (one pass per field, not per point)
    is_ggx = np.array([m.lobe == "ggx" for m in mats], bool)[surf.obj]
    theta = np.radians(np.array([m.cone if cone_deg is None else cone_deg for m in mats],
                                np.float64))[surf.obj]
    alpha = np.array([m.roughness for m in mats], np.float64)[surf.obj]
    reflectivity = np.array([m.reflectivity for m in mats], np.float64)[surf.obj]
    return Lobe(np.ascontiguousarray(R), is_ggx, theta, alpha, reflectivity)


@dataclass
class LobeBuffers:
    """Preallocated outputs of `trace_lobe` for up to `points` points of `samples` samples
    (the reflection pass reuses one for every chunk): directions, tan_theta and the owner of
    each sample, rep = repeat(arange(points), samples), made once (any chunk's is a prefix)."""

    d: np.ndarray
    tan_theta: np.ndarray
    rep: np.ndarray

    @classmethod
    def empty(cls, points, samples):
        n = points * samples
        return cls(np.empty((n, 3)), np.empty(n), np.repeat(np.arange(points), samples))


@dataclass
class LobeSamples:
    """s lobe samples of each of k points, traced against the reflected geometry. Sample q
    of point j is row j*s + q."""

    samples: int  # s
    rep: np.ndarray  # (k*s,) the point each sample belongs to
    d: np.ndarray  # (k*s, 3) directions
    tan_theta: np.ndarray  # (k*s,) per-sample equivalent cone (see the module docstring)
    hits: Hits  # the traced rays


def sample_lobe(surf, wo, lobe: Lobe, samples: int, shifts, d=None, tan_theta=None):
    """Directions d (k*s, 3) of `samples` samples of each of k points (a rank-1 lattice per
    point, rotated by its `shifts` row (k,2) in [0,1)^2, mapped onto its lobe and kept above
    its geometric surface), and tan of each sample's equivalent cone half-angle (see the
    module docstring): for a GGX lobe that of the cone with the solid angle 1/pdf of the
    whole lobe; the kernel divides by sqrt(s) (footprint) or s (paper) to share it among the
    samples. One fused kernel (`bake.render.reflect_kernels.lobe_samples`) writes them into
    `d` and `tan_theta` when given (at least k*s rows; views of their first k*s return)."""
    k, s = len(surf), int(samples)
    n = k * s
    d = np.empty((n, 3)) if d is None else d[:n]
    tan_theta = np.empty(n) if tan_theta is None else tan_theta[:n]

    def f64(a):
        return np.ascontiguousarray(a, np.float64)

    lobe_samples(s, f64(shifts), f64(lobe.R), np.cos(lobe.theta), np.tan(lobe.theta),
                 f64(surf.N), f64(surf.Ng), f64(wo), f64(lobe.alpha),
                 np.ascontiguousarray(lobe.is_ggx, np.bool_), d, tan_theta)
    return d, tan_theta


def trace_lobe(reflected, surf: Surface, wo, lobe: Lobe, samples: int, shifts,
               buffers: LobeBuffers | None = None) -> LobeSamples:
    """The reflection samples of k points (`sample_lobe`), traced from the surface against
    `reflected` (a `Geometry`). The reflection pass, the pre-trace and the viewer's probe all
    draw their samples here. `buffers`: where to write them (see `LobeBuffers`)."""
    k, s = len(surf), int(samples)
    if buffers is None:
        d, tan_theta = sample_lobe(surf, wo, lobe, s, shifts)
        rep = np.repeat(np.arange(k), s)
    else:
        d, tan_theta = sample_lobe(surf, wo, lobe, s, shifts, buffers.d, buffers.tan_theta)
        rep = buffers.rep[: k * s]
    hits = reflected.tracer.intersect(surf.P, d, normals=surf.Ng, index=rep)
    return LobeSamples(s, rep, d, tan_theta, hits)


def filter_radius(kernel, h, tan_theta, s):
    """The cache read's filter radius for hit distances h projected on the lobe axis
    (`bake.render.reflect_kernels.radius`, the one definition, applied elementwise)."""
    if kernel not in KERNEL_CODES:
        raise ValueError(f"unknown kernel {kernel!r}")
    h, tan_theta = np.broadcast_arrays(np.asarray(h, np.float64),
                                       np.asarray(tan_theta, np.float64))
    out = np.empty(h.shape)
    filter_radii(KERNEL_CODES[kernel], np.ascontiguousarray(h).ravel(),
                 np.ascontiguousarray(tan_theta).ravel(), int(s), out.reshape(-1))
    return out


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
        is_refl = scene.reflector_mask()[surf.obj]
        rwo = wo[is_refl]
        rs = face_forward(surf.subset(is_refl), rwo)
        lobe = reflection_lobe(scene, rs, rwo)
        rng = np.random.default_rng(seed)
        ls = trace_lobe(reflected, rs, rwo, lobe, samples, rng.random((len(rs), 2)))
        self.d, self.tan_theta, self.hits = ls.d, ls.tan_theta, ls.hits
        self.axis = lobe.R[ls.rep]
        self.surface = reflected.hits_surface(self.hits)
        self.rays = (visible.tracer.rays + (reflected.tracer.rays if reflected is not visible
                                            else 0)) - rays0
