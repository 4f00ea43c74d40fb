"""How much a surface's normal turns across a ray's footprint: the shape operator of each
triangle, and the normals of a footprint's points.

A reflection sample stands for a cone of rays (`tan_view`), whose hits cover a footprint of
radius r, the cache read's filter radius, on the surface they reach. On a flat surface the
mirror directions within it turn as the view directions do, and the at-hit lobe is widened
for that alone (`specular_kernels`). On a curved one the normal turns too, by S dp for an
offset dp in the footprint, where S = dN/dp is the surface's shape operator. A bottle of
radius 4 cm under a footprint of 1 cm turns its normal by a quarter of a radian, wider than
a lobe of n = 200 (the mirror direction's spread 2 / sqrt(n) = 0.14). Left out, a
highlight is a point that one sample of a pixel finds and the next misses: most of the
variance of a cached render's reflections (README).

The turn is anisotropic (a cylinder's normal turns around its axis, not along it), and the
footprint can be as wide as the curvature's radius. So the at-hit lobe is not widened by a
Gaussian of the normal's spread. It is averaged over points of the footprint, each with its
own normal, the exact lobe at each (`specular_kernels._footprint_normal`). An isotropic
widening by the curvature blurred a highlight along the axis too and took its peak down
(kitchen: bias^2 5.1e-6 -> 17.1e-6). An anisotropic Gaussian convolution of the lobe kept
too little of a widened highlight, where Blinn-Phong's tails are not Gaussian
(13.5e-6 uncapped, README).

Conventions, written once here:

- **The shape operator** of a triangle is the symmetric 3x3 matrix S with
  S e = n(p + e) - n(p) for the triangle's edges e, from its three unit vertex normals and
  taken in its plane. It is stored as six numbers (xx, yy, zz, xy, xz, yz), one row per
  triangle (`triangle_shape_operators`). It is 0 on a triangle shaded flat: one whose
  vertex normals stray from its face normal by more than the smooth-shading cosine. Such a
  triangle's normal does not turn.
- **What a hit reads** is that estimate averaged over the triangle's one-ring
  (`ring_averaged`): each vertex takes the area-weighted mean of its curved triangles'
  operators (Rusinkiewicz 2004's per-vertex tensors, without the rotation into the vertex's
  plane: the footprint applies S to tangent vectors only), and a triangle the mean of its
  three vertices'. One triangle's operator, from three normals, is a noisy estimate on a
  coarse, lumpy mesh: the potato's lumps took its cached MSE from 0.836e-6 (no curvature)
  to 0.901e-6; averaged, 0.858e-6 (shiny 207.9e-6 -> 209.8e-6, the kitchen 51.6e-6 ->
  51.4e-6; interpolating the vertices' operators at the hit instead gave the same to 1%).
- **The footprint** is a disk of radius r across the ray, laid on the tangent plane: there
  it is stretched by 1 / cos theta along the view's projection (at most `MAX_STRETCH`, at
  grazing angles). It is sampled as the rectangle of the same covariance (half-widths
  sqrt(3) r / 2 across, times the stretch along): a point a e1 + b e2, (a, b) uniform on
  [-1, 1]^2, has the normal n + a c1 + b c2 normalised, c = S e (`footprint_normals`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from bake.render.kernels import _frame_dir

MAX_STRETCH = 4.0  # the footprint's stretch along the ray, 1 / cos theta, at most
HALF_WIDTH = math.sqrt(3.0) / 2  # a square's half-width of a unit disk's covariance, 1/4
SHAPE_FIELDS = 6  # xx, yy, zz, xy, xz, yz


@dataclass(frozen=True)
class Footprints:
    """Hits' footprints on a geometry: its triangles' shape operators `shape` (F, 6)
    (`Geometry.shape_operators`), each hit's triangle `prim` (k,) and footprint radius
    `radius` (k,), the filter radius its cache read has."""

    shape: np.ndarray
    prim: np.ndarray
    radius: np.ndarray


def triangle_shape_operators(V, F, VN, FN, smooth_cos) -> np.ndarray:
    """(len(F), 6) each triangle's shape operator S (module docstring) from vertices V,
    faces F, unit vertex normals VN and unit face normals FN: the linear map W in the
    triangle's plane (frame t, b) with W (p_k - p_0) = n_k - n_0 (k = 1, 2) by the normals'
    tangential parts, symmetrised, so S = W_tt t t^T + W_tb (t b^T + b t^T) + W_bb b b^T.
    Zero where the triangle shades flat (a vertex normal's cosine with FN under smooth_cos)
    or has no area."""
    def dot(x, y):
        return np.einsum("ij,ij->i", x, y)

    p0 = V[F[:, 0]]
    n0, n1, n2 = (VN[F[:, k]] for k in range(3))
    e1, e2 = V[F[:, 1]] - p0, V[F[:, 2]] - p0
    length = np.linalg.norm(e1, axis=1)
    t = e1 / np.where(length > 0, length, 1.0)[:, None]
    b = np.cross(FN, t)
    # edges and normal differences in the frame: E = [[e1.t, e2.t], [e1.b, e2.b]], D alike
    e1t, e2t, e1b, e2b = dot(e1, t), dot(e2, t), dot(e1, b), dot(e2, b)
    d1, d2 = n1 - n0, n2 - n0
    d1t, d2t, d1b, d2b = dot(d1, t), dot(d2, t), dot(d1, b), dot(d2, b)
    det = e1t * e2b - e2t * e1b
    ok = np.abs(det) > 1e-30
    for n in (n0, n1, n2):
        ok &= dot(n, FN) >= smooth_cos
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    # W = D E^-1, E^-1 = [[e2b, -e2t], [-e1b, e1t]] / det; then its symmetric part
    w_tt = (d1t * e2b - d2t * e1b) * inv
    w_bb = (-d1b * e2t + d2b * e1t) * inv
    w_tb = 0.5 * ((-d1t * e2t + d2t * e1t) + (d1b * e2b - d2b * e1b)) * inv
    out = np.empty((len(F), SHAPE_FIELDS))
    for k, (x, y) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
        out[:, k] = (w_tt * t[:, x] * t[:, y] + w_bb * b[:, x] * b[:, y]
                     + w_tb * (t[:, x] * b[:, y] + b[:, x] * t[:, y]))
    return out


def ring_averaged(S, V, F) -> np.ndarray:
    """Triangles' shape operators S (len(F), 6) averaged over each one's one-ring (module
    docstring): per vertex the area-weighted mean of the curved (nonzero) operators around
    it, per triangle the mean of its vertices'; flat triangles stay 0."""
    curved = np.any(S != 0.0, axis=1)
    area = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    w = np.where(curved, area, 0.0)
    corners, weights = F.reshape(-1), np.repeat(w, 3)
    total = np.bincount(corners, weights, minlength=len(V))
    per_vertex = np.stack([np.bincount(corners, weights * np.repeat(S[:, c], 3),
                                       minlength=len(V)) for c in range(SHAPE_FIELDS)], axis=1)
    per_vertex /= np.where(total > 0.0, total, 1.0)[:, None]
    out = per_vertex[F].mean(axis=1)
    out[~curved] = 0.0
    return out


@njit(cache=True, inline="always")
def _apply(s, x, y, z):
    """S (x, y, z) for S stored as s (xx, yy, zz, xy, xz, yz)."""
    return (s[0] * x + s[3] * y + s[4] * z, s[3] * x + s[1] * y + s[5] * z,
            s[4] * x + s[5] * y + s[2] * z)


@njit(cache=True, inline="always")
def _dot(ax, ay, az, bx, by, bz):
    return ax * bx + ay * by + az * bz


@njit(cache=True, inline="always")
def turns(s, r):
    """Whether a surface of shape operator s (6,) turns its normal across a footprint of
    radius r."""
    return r > 0 and (s[0] != 0 or s[1] != 0 or s[2] != 0 or s[3] != 0 or s[4] != 0
                      or s[5] != 0)


@njit(cache=True, inline="always")
def footprint_normals(s, nx, ny, nz, wx, wy, wz, r):
    """The normal's turn across a footprint of radius r (module docstring) at a hit of unit
    faced normal n seen from unit w on a surface of shape operator s (6,):
    (c1x, c1y, c1z, c2x, c2y, c2z), the turns S e1, S e2 at the footprint's half-axes e1
    (along the view's projection on the tangent plane, stretched) and e2 (across it). The
    footprint is taken as a rectangle of the disk's covariance (half-widths sqrt(3) r / 2
    across, times the stretch along), so its offsets are a e1 + b e2 with (a, b) uniform on
    [-1, 1]^2 and the normal there n + a c1 + b c2 (to be normalised). Zeros where the
    normal does not turn, or r is 0."""
    c = _dot(nx, ny, nz, wx, wy, wz)
    dx, dy, dz = wx - c * nx, wy - c * ny, wz - c * nz
    dl = math.sqrt(_dot(dx, dy, dz, dx, dy, dz))
    if dl > 1e-9:
        dx, dy, dz = dx / dl, dy / dl, dz / dl
    else:  # seen along the normal: any tangent, the kernels' frame's first (theta = 90)
        dx, dy, dz = _frame_dir(nx, ny, nz, 0.0, 0.0)
    ex, ey, ez = ny * dz - nz * dy, nz * dx - nx * dz, nx * dy - ny * dx  # n x d
    half = HALF_WIDTH * r
    along = half * min(1.0 / max(abs(c), 1e-12), MAX_STRETCH)
    ax, ay, az = _apply(s, dx, dy, dz)
    bx, by, bz = _apply(s, ex, ey, ez)
    return ax * along, ay * along, az * along, bx * half, by * half, bz * half
