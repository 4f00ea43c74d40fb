"""Sample generation: stratified 2D points, directions in cones, hemispheres and GGX lobes.

Every sampler maps points of [0,1)^2 to directions so that stratification of the input
carries over to the output; the random source is always an explicit `numpy.random.Generator`.
"""

from __future__ import annotations

import numpy as np

_GOLDEN = (np.sqrt(5.0) - 1.0) / 2.0


def lattice(index, count, shift):
    """Point `index` of a `count`-point rank-1 (Fibonacci-like) lattice, Cranley-Patterson
    rotated by `shift` (k,2): stratified in both dimensions for any count."""
    index = np.asarray(index, np.float64)
    count = np.asarray(count, np.float64)
    xy = np.stack([(index + 0.5) / count, index * _GOLDEN], axis=-1)
    return np.mod(xy + shift, 1.0)


def frame(n):
    """Orthonormal tangents (t, b) for unit vectors n (k,3) (Duff et al. 2017, branchless)."""
    sign = np.where(n[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    bt = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, bt


def _to_world(n, cos_t, phi):
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    t, b = frame(n)
    return ((sin_t * np.cos(phi))[:, None] * t + (sin_t * np.sin(phi))[:, None] * b
            + cos_t[:, None] * n)


def cone(axis, half_angle, xi):
    """Directions uniform over the solid angle of cones around unit `axis` (k,3).

    half_angle: radians, scalar or (k,); xi (k,2) in [0,1). pdf = 1 / (2 pi (1 - cos theta)).
    """
    cos_max = np.cos(np.broadcast_to(half_angle, (len(axis),)))
    cos_t = 1.0 - xi[:, 0] * (1.0 - cos_max)
    return _to_world(axis, cos_t, 2.0 * np.pi * xi[:, 1])


def cosine_hemisphere(n, xi):
    """Cosine-weighted directions around `n`; pdf = cos / pi."""
    return _to_world(n, np.sqrt(1.0 - xi[:, 0]), 2.0 * np.pi * xi[:, 1])


def ggx_half_vector(n, alpha, xi):
    """Half vectors distributed as D(h) (n.h) for GGX roughness alpha (Walter et al. 2007)."""
    alpha = np.maximum(np.broadcast_to(alpha, (len(n),)), 1e-4)
    tan2 = alpha**2 * xi[:, 0] / np.maximum(1.0 - xi[:, 0], 1e-12)
    cos_t = 1.0 / np.sqrt(1.0 + tan2)
    return _to_world(n, cos_t, 2.0 * np.pi * xi[:, 1])


def ggx_d(cos_h, alpha):
    """GGX normal distribution D(h) for cos(n, h)."""
    a2 = np.maximum(alpha, 1e-4) ** 2
    c2 = cos_h * cos_h
    return a2 / (np.pi * (c2 * (a2 - 1.0) + 1.0) ** 2)


def ggx_reflect_pdf(n, wo, d, alpha):
    """Solid-angle pdf of reflected direction d when h ~ D(h)(n.h): D (n.h) / (4 (wo.h))."""
    h = wo + d
    h = h / np.linalg.norm(h, axis=1, keepdims=True)
    cos_h = np.einsum("ij,ij->i", n, h)
    wo_h = np.maximum(np.einsum("ij,ij->i", wo, h), 1e-12)
    return ggx_d(cos_h, alpha) * np.maximum(cos_h, 0.0) / (4.0 * wo_h)


def ggx_sample_tan(n, wo, h, alpha):
    """tan of the cone whose solid angle is 1/pdf of a GGX sample with half vector h:
    pdf = D(h) (n.h) / (4 |wo.h|), capped at 4 alpha (see kernels.lobe_directions)."""
    a = np.maximum(alpha, 1e-4)
    cos_h = np.einsum("ij,ij->i", n, h)
    pdf = ggx_d(cos_h, a) * cos_h / (4.0 * np.maximum(np.abs(np.einsum("ij,ij->i", wo, h)),
                                                    1e-12))
    return np.minimum(np.sqrt(1.0 / (np.pi * np.maximum(pdf, 1e-12))), 4.0 * a)


def reflect(d, n):
    """Mirror d about the plane with unit normal n (d need not face n)."""
    return d - 2.0 * np.einsum("ij,ij->i", d, n)[:, None] * n
