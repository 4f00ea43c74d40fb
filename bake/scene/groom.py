"""Grooms: strands grown on a mesh (or read from a file), as triangles embree can trace.

The seed paper's section 2.1: a groom has a *granularity* g, set independently for camera
and for reflection-ray visibility. Lowering it keeps a fraction g of the strands and thickens
them, so the coarse groom still looks like the full one to a ray; the radiance cache is baked
from the full groom (g = 1), so reflection rays trace coarse geometry but read the full
groom's texture and illumination.

Strands. A strand is a polyline of `segments + 1` points with a nominal diameter per point
(root_width to tip_width). Grown strands start at roots sampled by area on the `on` object
(seeded), lean a little off the surface normal, curl (a helix whose radius grows towards
the tip) and clump (each strand is pulled towards the nearest of count/16 guide strands,
by clump * s at arc parameter s). Everything is deterministic from the groom's seed.

Selection. Strand i is kept at granularity g when hash(seed, i) < g, with one fixed 64-bit
hash per strand: the strands of g = 0.1 are a subset of those of g = 0.2 (and of every
larger g), and g = 1 keeps them all.

Widening. `widen = "coverage"` (the default) multiplies the kept strands' widths by 1/g;
`widen = "volume"` by 1/sqrt(g) (the paper's wording: "thickened the curves to maintain the
original volume"). What a reflection ray sees is the *projected* coverage: a slab of fur of
n strands per unit area, each of projected width w, blocks 1 - exp(-n w l) of the rays that
cross it over a length l. Keeping n w constant needs 1/g; 1/sqrt(g) keeps n w^2 (the
volume) and lets sqrt(g) of the optical depth through (at g = 0.1 a thin fringe of fur
becomes ~3x more transparent). tests/test_hair.py measures both.

Triangles: crossed ribbons. Embree (through embreex) has no curve primitive. Each segment
is two quads through the strand's axis, perpendicular to each other (4 triangles, 4
vertices per ring). Seen from a direction perpendicular to the strand at roll angle phi,
the pair covers w * max(|cos phi|, |sin phi|): between w/sqrt(2) and w, mean
w * 2 sqrt(2) / pi. Each strand gets a random roll (from a second per-strand hash), and a
rotation-minimizing frame carries it along the strand, so over a groom the expected
coverage does not depend on the ray's direction; the ribbons are made 1 / (2 sqrt(2) / pi)
wider than the nominal diameter so that the expected projected width *is* the nominal one.
A closed three-sided tube varies less (0.87 w to w) but needs 6 triangles per segment
instead of 4; the extra variation of ribbons averages out over the many strands a soft
reflection's cone covers, so ribbons are the cheaper choice at equal coverage.

Per-vertex uv: u = strand id + 0.1 on one edge of a ribbon and + 0.9 on the other (so
floor(u) is the strand's id anywhere on it, and the fraction runs across it), v = arc
parameter along the strand (0 root, 1 tip). The shader reads the strand's tangent from
(floor(u), v) and the colour ramp from v; the tests find which strand a micropolygon is on.

Shading (used by `bake.render.shade.shade`, the one shading function): Kajiya-Kay. Diffuse
albedo/pi * sin(T, L), specular spec * (p + 2)/(2 pi) * max(0, sin(T,L) sin(T,V) -
(T.L)(T.V))^p, with T the strand tangent; the normal a hair point uses for ambient
occlusion and ray offsets is the skin normal at its root (view-independent, so bake and
reference agree; ribbons' own normals mean nothing for a strand).

File format (`file = "strands.npz"`): numpy .npz with `points` (n_strands, n_points, 3)
float, world space, root first; optional `widths`, nominal diameters, (n_strands, n_points)
or (n_strands,); optional `normals` (n_strands, 3), skin normals at the roots (default: the
first segment's direction). Without widths, root_width and tip_width give them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bake.scene.noise import splitmix64

ROLES = frozenset({"camera", "reflection", "bake"})
WIDEN = ("coverage", "volume")
MEAN_PROJECTED = 2.0 * math.sqrt(2.0) / math.pi  # crossed ribbons' mean projected width / w
_U_EDGE = (0.1, 0.9)  # fraction of u on a ribbon's two edges (floor(u) is the strand id)


# ---------------------------------------------------------------------------------------
# Strands and selection
# ---------------------------------------------------------------------------------------
@dataclass
class Strands:
    points: np.ndarray  # (n, k, 3) float64, root first
    widths: np.ndarray  # (n, k) nominal diameters
    normals: np.ndarray  # (n, 3) unit skin normals at the roots

    def __len__(self):
        return len(self.points)

    @property
    def segments(self):
        return self.points.shape[1] - 1


@dataclass
class Groom:
    """The hair record of one groom object (one granularity); `strands` is the full groom,
    shared by every granularity of the same groom."""

    name: str
    strands: Strands
    granularity: float
    seed: int
    kept: np.ndarray  # ids of the strands this object's triangles show
    root_color: np.ndarray | None = None
    tip_color: np.ndarray | None = None

    def strand_param(self, uv):
        ids = np.clip(np.floor(uv[:, 0]).astype(np.int64), 0, len(self.strands) - 1)
        return ids, np.clip(uv[:, 1], 0.0, 1.0)

    def tangent(self, uv):
        """Unit strand tangents (k,3) at uv points (root to tip)."""
        ids, v = self.strand_param(uv)
        seg = self.strands.segments
        j = np.clip(np.floor(v * seg).astype(np.int64), 0, seg - 1)
        pts = self.strands.points
        t = pts[ids, j + 1] - pts[ids, j]
        return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)

    def skin_normal(self, uv):
        return self.strands.normals[self.strand_param(uv)[0]]

    def albedo(self, uv, color):
        """The colour ramp by v when the groom has one, else `color` (material's)."""
        if self.root_color is None:
            return color
        v = self.strand_param(uv)[1][:, None]
        return (1.0 - v) * self.root_color + v * self.tip_color


def strand_hash(ids, seed, salt=0):
    """Uniform [0, 1) per strand id: splitmix64 of (seed, salt, id). Stable across runs."""
    key = np.uint64((seed * 0x9E3779B1 + salt * 0x85EBCA77 + 1) & 0xFFFFFFFFFFFFFFFF)
    with np.errstate(over="ignore"):
        x = splitmix64((np.asarray(ids, np.uint64).reshape(-1) + key)
                       * np.uint64(0x9E3779B97F4A7C15))
    return (x >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def select(n, g, seed):
    """Ids of the strands kept at granularity g (nested: select(n, a) within select(n, b)
    for a <= b)."""
    return np.flatnonzero(strand_hash(np.arange(n), seed) < g)


def widen_factor(g, widen="coverage"):
    return 1.0 / g if widen == "coverage" else 1.0 / math.sqrt(g)


# ---------------------------------------------------------------------------------------
# Growing
# ---------------------------------------------------------------------------------------
def _perpendicular(n):
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    b1 = np.cross(n, helper)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    return b1, np.cross(n, b1)


def grow(vertices, faces, normals, *, count, length, root_width, tip_width, curl=0.0,
         clump=0.0, segments=8, seed=0, lean=0.3) -> Strands:
    """`count` strands on the triangles (vertices, faces) with vertex normals `normals`."""
    rng = np.random.default_rng([seed, 0x4A17])
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    face = rng.choice(len(faces), size=count, p=area / area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s1 = np.sqrt(r1)
    b = np.stack([1 - s1, s1 * (1 - r2), s1 * r2], axis=1)
    root = np.einsum("kv,kvx->kx", b, tri[face])
    n = np.einsum("kv,kvx->kx", b, normals[faces[face]])
    fn = np.cross(tri[face, 1] - tri[face, 0], tri[face, 2] - tri[face, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(ln > 1e-12, n / np.maximum(ln, 1e-300),
                 fn / np.linalg.norm(fn, axis=1, keepdims=True))
    e1, e2 = _perpendicular(n)
    phi = rng.uniform(0, 2 * np.pi, count)
    tilt = lean * rng.random(count)
    d = n + tilt[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c1, c2 = _perpendicular(d)
    s = np.linspace(0.0, 1.0, segments + 1)
    lengths = length * (0.8 + 0.4 * rng.random(count))
    psi = rng.uniform(0, 2 * np.pi, count)
    turns = 2.0
    ang = 2 * np.pi * turns * s[None, :] + psi[:, None]  # (count, k)
    radius = curl * 0.15 * lengths[:, None] * s[None, :]
    pts = (root[:, None, :] + lengths[:, None, None] * s[None, :, None] * d[:, None, :]
           + radius[..., None] * (np.cos(ang)[..., None] * c1[:, None, :]
                                  + np.sin(ang)[..., None] * c2[:, None, :]))
    if clump > 0 and count > 1:
        guides = max(1, count // 16)
        nearest = np.empty(count, np.int64)
        for a in range(0, count, 4096):
            dist = np.linalg.norm(root[a:a + 4096, None, :] - root[None, :guides, :], axis=2)
            nearest[a:a + 4096] = np.argmin(dist, axis=1)
        w = clump * s[None, :, None]
        pts = (1 - w) * pts + w * pts[nearest]
    widths = root_width + (tip_width - root_width) * s
    return Strands(points=pts, widths=np.broadcast_to(widths, (count, segments + 1)).copy(),
                   normals=n)


# ---------------------------------------------------------------------------------------
# Triangles
# ---------------------------------------------------------------------------------------
def ribbons(strands: Strands, kept, scale, seed):
    """Crossed-ribbon triangles of strands `kept`, widths times `scale`.
    Returns vertices (m*k*4, 3), faces, vertex normals, uv."""
    kept = np.asarray(kept, np.int64)
    P = strands.points[kept]  # (m, k, 3)
    m, k = P.shape[:2]
    half = 0.5 * scale * strands.widths[kept] / MEAN_PROJECTED  # (m, k)
    T = np.empty_like(P)
    T[:, 1:-1] = P[:, 2:] - P[:, :-2]
    T[:, 0], T[:, -1] = P[:, 1] - P[:, 0], P[:, -1] - P[:, -2]
    T /= np.maximum(np.linalg.norm(T, axis=2, keepdims=True), 1e-300)
    e1, e2 = _perpendicular(T[:, 0])
    roll = 2 * np.pi * strand_hash(kept, seed, salt=1)
    B = np.empty_like(P)
    B[:, 0] = np.cos(roll)[:, None] * e1 + np.sin(roll)[:, None] * e2
    for j in range(1, k):  # rotation-minimizing frame: project the previous binormal
        b = B[:, j - 1] - np.einsum("ij,ij->i", B[:, j - 1], T[:, j])[:, None] * T[:, j]
        lb = np.linalg.norm(b, axis=1, keepdims=True)
        fallback = _perpendicular(T[:, j])[0]
        B[:, j] = np.where(lb > 1e-9, b / np.maximum(lb, 1e-300), fallback)
    C = np.cross(T, B)
    h = half[..., None]
    V = np.stack([P - h * B, P + h * B, P - h * C, P + h * C], axis=2)  # (m, k, 4, 3)
    VN = np.stack([-C, -C, B, B], axis=2)
    u = kept[:, None, None] + np.array([_U_EDGE[0], _U_EDGE[1], _U_EDGE[0], _U_EDGE[1]])
    v = np.broadcast_to(np.linspace(0.0, 1.0, k)[None, :, None], (m, k, 4))
    UV = np.stack([np.broadcast_to(u, (m, k, 4)), v], axis=-1)
    base = (np.arange(m)[:, None] * k + np.arange(k - 1)[None, :]) * 4  # ring j of strand
    nxt = base + 4
    f = []
    for c0, c1 in ((0, 1), (2, 3)):
        f.append(np.stack([base + c0, base + c1, nxt + c1], axis=-1))
        f.append(np.stack([base + c0, nxt + c1, nxt + c0], axis=-1))
    F = np.stack(f, axis=2).reshape(-1, 3).astype(np.int32)
    return V.reshape(-1, 3), F, VN.reshape(-1, 3), UV.reshape(-1, 2)


