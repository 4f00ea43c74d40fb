"""Cache mode while the camera moves: the brickmap read once at the vertices of a display
lattice on every scene triangle, then interpolated linearly inside each lattice cell by the
fragment shader (``shaders/cache_lattice.frag.glsl``).

The exact per-fragment read (``cache.frag.glsl``: hashed bricks, 8 taps per level, parent
fallback) costs ~160 ms a 1280x720 frame on llvmpipe; reading a stored value costs three
texel fetches a fragment, so orbiting stays interactive and a still frame shows the exact
read (`preview.viewer.renderer`). The lattice changes only with the read (level, radius),
never with the camera.

Reyes-style: a triangle whose longest edge is e gets n = ceil(e / spacing) steps along its
two edges (`bake.pipeline.dice.subdivisions`), lattice point (i, j) = A + i/n (B - A) + j/n (C - A)
for i + j <= n, stored row by row (row j holds n + 1 - j points). Spacing is half the voxel
of the finer level read, so the linear interpolation stays under the trilinear read's own
resolution, unless that would exceed `budget` points: then it is widened to fit the budget
(`Lattice.spacing_voxels` says by how much). Values are `bake.cache.brickmap.lookup` /
`lookup_level`: the CPU read the GLSL one is tested against (a radius read of a map with
normal bins weighs them by the lattice point's interpolated normal, as cache.frag.glsl does).
"""

from __future__ import annotations

import math

import numpy as np

from bake.cache.brickmap import lookup, lookup_level
from bake.cache.grid import continuous_level
from bake.pipeline.dice import longest_edges, subdivisions
from bake.render.trace import concurrent_kernels_are_safe

WIDTH = 4096  # 1 << LAT_SHIFT in cache_lattice.frag.glsl: texels a row of both textures
BUDGET = 6_000_000  # lattice points (8 bytes each on the GPU as RGBA16F)
F16_MAX = 65504.0


def lattice_counts(n):
    """Points of an n-step triangle lattice: (n + 1)(n + 2) / 2."""
    n = np.asarray(n, np.int64)
    return (n + 1) * (n + 2) // 2


def lattice_points(tri, n):
    """(sum lattice_counts(n), 3) lattice points of triangles tri (k, 3, 3) with steps n (k,),
    triangle by triangle, each row by row (j outer, i inner)."""
    out = np.empty((int(lattice_counts(n).sum()), 3), np.float64)
    offsets = np.r_[0, np.cumsum(lattice_counts(n))]
    for m in np.unique(n):
        faces = np.flatnonzero(n == m)
        m = int(m)
        j, i = np.divmod(np.arange((m + 1) ** 2), m + 1)
        keep = i + j <= m
        u, v = i[keep] / m, j[keep] / m  # (points,) in row order
        A, B, C = tri[faces, 0], tri[faces, 1], tri[faces, 2]
        P = (A[:, None] + u[None, :, None] * (B - A)[:, None]
             + v[None, :, None] * (C - A)[:, None])
        idx = offsets[faces][:, None] + np.arange(len(u))[None]
        out[idx.ravel()] = P.reshape(-1, 3)
    return out


def read_level(bm, level, radius):
    """The finer level a read touches: `level`, or the one radius r selects
    (voxel_size(L) = r, as `bake.cache.brickmap.lookup`)."""
    if level is not None:
        return int(level)
    if not radius > 0:
        return bm.depth
    if math.isinf(radius):
        return 0
    L = continuous_level(bm.size, radius)
    return int(min(bm.depth, max(0.0, math.ceil(L - 1e-9))))


class Lattice:
    """The scene's display lattice for one brickmap; `update(level, radius)` re-reads it."""

    def __init__(self, ctx, bm, triangles, normals=None, budget=BUDGET):
        """triangles: corner positions (3k, 3); normals: their shading normals, which a
        radius read of a map with normal bins weighs the bins by (as reflection reads do)."""
        self.ctx, self.bm, self.budget = ctx, bm, budget
        self.tri = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
        self.longest = longest_edges(self.tri)  # once: the spacing bisection asks often
        self.tri_normals = (None if normals is None
                            else np.asarray(normals, np.float64).reshape(-1, 3, 3))
        self.key = None
        self.header = self.values = None
        self.n_points = 0
        self.spacing = self.spacing_voxels = None
        self._pending = None  # (key, Future of `_read`) started by `prefetch`
        self._pool = None

    def steps(self, spacing):
        """Per-triangle lattice steps n for a spacing."""
        return subdivisions(self.tri, spacing, self.longest)

    def choose_spacing(self, voxel):
        """Half a voxel, widened (by bisection on the point count) to fit the budget. A
        triangle has at least its 3 corners: with more than budget / 3 triangles the spacing
        stops at the longest edge (every n = 1) and the lattice is 3 points a triangle."""
        spacing = 0.5 * voxel
        if int(lattice_counts(self.steps(spacing)).sum()) <= self.budget:
            return spacing
        coarsest = max(float(self.longest.max()), spacing)
        if 3 * len(self.tri) >= self.budget:
            return coarsest
        lo, hi = spacing, spacing
        while int(lattice_counts(self.steps(hi)).sum()) > self.budget and hi < coarsest:
            hi *= 2.0
        for _ in range(12):
            mid = 0.5 * (lo + hi)
            if int(lattice_counts(self.steps(mid)).sum()) > self.budget:
                lo = mid
            else:
                hi = mid
        return hi

    @staticmethod
    def read_key(level, radius):
        return (level, None if level is not None else float(radius))

    def _read(self, level, radius):
        """The CPU side of a read (no GL): (spacing, spacing in voxels, steps n, values)."""

        voxel = self.bm.voxel_size(read_level(self.bm, level, radius))
        spacing = self.choose_spacing(voxel)
        n = self.steps(spacing)
        P = lattice_points(self.tri, n)
        if level is None:
            binned = self.bm.bins and self.tri_normals is not None
            N = lattice_points(self.tri_normals, n) if binned else None
            rgb, cov = lookup(self.bm, P, radius, N=N)
        else:
            rgb, cov = lookup_level(self.bm, P, level)
        return spacing, spacing / voxel, n, np.c_[rgb[:, :3], cov]

    def _install(self, key, result):
        self.spacing, self.spacing_voxels, n, values = result
        self.load(n, values)
        self.key = key

    def prefetch(self, level, radius):
        """Start reading the lattice for (level, radius) in a worker thread, unless it is the
        one loaded or already on its way: the window asks while the camera is still, so a
        drag after a level or radius change finds it ready (the lookup releases the GIL)."""
        key = self.read_key(level, radius)
        if key == self.key or (self._pending is not None and self._pending[0] == key):
            return
        if not concurrent_kernels_are_safe():
            return  # then `update` reads it when it is needed, on the GL thread
        if self._pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="lattice")
        self._pending = (key, self._pool.submit(self._read, level, radius))

    def ready(self, level, radius):
        """Whether the lattice for (level, radius) is loaded, uploading a finished prefetch
        (on the calling, GL, thread) if there is one."""
        key = self.read_key(level, radius)
        if key == self.key:
            return True
        if self._pending is not None and self._pending[0] == key and self._pending[1].done():
            self._install(key, self._pending[1].result())
            self._pending = None
            return True
        return False

    def update(self, level, radius):
        """Read the lattice for a fixed level (or None) and radius now (waiting for a
        prefetch of the same read if one runs); a no-op if unchanged."""
        key = self.read_key(level, radius)
        if key == self.key:
            return False
        if self._pending is not None and self._pending[0] == key:
            result = self._pending[1].result()
            self._pending = None
        else:
            result = self._read(level, radius)
        self._install(key, result)
        return True

    def load(self, n, values):
        """Upload the lattice of steps n (per triangle) with values (points, 4): rgb, coverage."""
        offsets = np.r_[0, np.cumsum(lattice_counts(n))[:-1]]
        self._upload(np.c_[offsets, n].astype(np.uint32), values)
        self.n_points = len(values)

    def _texture(self, rows, components, dtype, np_dtype):
        h = max(1, -(-len(rows) // WIDTH))
        data = np.zeros((h * WIDTH, components), np_dtype)
        data[: len(rows)] = rows
        tex = self.ctx.texture((WIDTH, h), components, data.tobytes(), dtype=dtype)
        tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        return tex

    def _upload(self, header, values):
        self.release()
        self.header = self._texture(header, 2, "u4", np.uint32)
        # float16 storage: clamp at its largest finite value, so a very bright emitter reads
        # 65504 (far past white at any exposure the viewer offers) instead of inf and NaN.
        values = np.clip(np.nan_to_num(values, nan=0.0), -F16_MAX, F16_MAX)
        self.values = self._texture(values, 4, "f2", np.float16)

    def bind(self, prog, unit=0):
        self.header.use(unit)
        self.values.use(unit + 1)
        prog["lat_header"].value = unit
        prog["lat_values"].value = unit + 1

    @property
    def nbytes(self):
        return 0 if self.header is None else 8 * self.n_points + 8 * len(self.tri)

    def release(self):
        """The GPU textures (a prefetch's thread, if any, finishes on its own)."""
        for t in (self.header, self.values):
            if t is not None:
                t.release()
        self.header = self.values = None
