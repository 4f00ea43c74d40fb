"""The ray engine: embreex scenes over the scene's triangles, batched and threaded.

Conventions (written once, here):
- World positions are float64. Embree works in float32, so every tracer maps the world into
  a *local frame* centred on its bounding box and divided by its extent: local coordinates
  lie in [-1, 1] whatever the scene's scale or distance from the origin. That makes the
  float32 precision (and the ray-origin offsets below) relative to the scene, so a kitchen
  at 1e-4 scale or 1e6 from the origin traces like one at the origin in metres.
- Ray origins leaving a surface are pushed off it with Wächter and Binder's integer-ULP
  offset ("A Fast and Robust Method for Avoiding Self-Intersection", Ray Tracing Gems ch. 6),
  applied in the local frame along the geometric normal on the side the ray leaves by; no
  fixed epsilon anywhere.
- embreex releases the GIL, so a batch is cut into chunks traced on a thread pool.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from bake.render.kernels import spawn_local

# Rays per embree call: large enough to amortize the call, small enough to balance threads.
CHUNK = 1 << 15

# Wächter & Binder's constants, valid for coordinates of magnitude ~1 (our local frame).
_ORIGIN = 1.0 / 32.0
_FLOAT_SCALE = 1.0 / 65536.0
_INT_SCALE = 256.0


def offset_ray_origin(p: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Push float32 points `p` off their surface along unit normals `n` (both (k,3), local frame).

    The offset is a fixed number of float32 ULPs of each coordinate, so it grows with the
    coordinate's magnitude exactly as rounding error does; near zero, where ULPs vanish, a
    small absolute step (relative to the unit local frame) is used instead.
    """
    p = np.ascontiguousarray(p, dtype=np.float32)
    n = np.asarray(n, dtype=np.float32)
    of_i = (_INT_SCALE * n).astype(np.int32)
    bits = p.view(np.int32)
    moved = np.where(p < 0, bits - of_i, bits + of_i).astype(np.int32).view(np.float32)
    near_zero = np.abs(p) < _ORIGIN
    return np.where(near_zero, p + np.float32(_FLOAT_SCALE) * n, moved).astype(np.float32)


@dataclass
class Hits:
    """Closest hits of a batch of rays; entries where `hit` is False are meaningless."""

    hit: np.ndarray  # (k,) bool
    t: np.ndarray  # (k,) float64 world distance along the (unit) ray direction
    prim: np.ndarray  # (k,) int32 triangle index into the tracer's triangle arrays
    u: np.ndarray  # (k,) float32 barycentric of vertex 1
    v: np.ndarray  # (k,) float32 barycentric of vertex 2


class Tracer:
    """One embree scene over a set of world-space triangles (a visibility set)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, threads: int | None = None):
        vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int32)
        if len(self.faces) == 0:
            raise ValueError("a tracer needs at least one triangle")
        lo, hi = vertices.min(0), vertices.max(0)
        self.center = (lo + hi) / 2.0
        self.scale = float(max(np.max(hi - lo) / 2.0, np.finfo(np.float64).tiny))
        local = ((vertices - self.center) / self.scale).astype(np.float32)
        self._scene = rtcs.EmbreeScene()
        self._mesh = TriangleMesh(self._scene, local, self.faces)
        self.threads = threads or os.cpu_count() or 1
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self.rays = 0  # rays traced so far, and wall seconds inside embree (for reports)
        self.seconds = 0.0

    # -- frames -------------------------------------------------------------------------
    def to_local(self, p: np.ndarray) -> np.ndarray:
        return ((np.asarray(p, dtype=np.float64) - self.center) / self.scale).astype(np.float32)

    def _spawner(self, origins, directions, normals, index):
        """A function (start, stop) -> local float32 origins of those rays (see
        kernels.spawn_local), to be called per chunk on the tracer's threads."""

        origins = np.ascontiguousarray(origins, dtype=np.float64)
        d = np.ascontiguousarray(directions, dtype=np.float64)
        index = np.arange(len(d)) if index is None else np.ascontiguousarray(index, np.int64)
        n = origins if normals is None else np.ascontiguousarray(normals, dtype=np.float64)

        def spawn(start, stop):
            out = np.empty((stop - start, 3), np.float32)
            spawn_local(origins, n, d, index, start, self.center, self.scale,
                        normals is not None, out, out.view(np.int32))
            return out

        return spawn

    def local_origins(self, origins, directions, normals=None, index=None):
        """All local float32 origins at once, offset as `intersect` and `occluded` spawn them
        (for a plain embree call over the same rays, as `preview.bench.trace` makes)."""
        return self._spawner(origins, directions, normals, index)(0, len(directions))

    def _map(self, fn, k):
        t0 = time.perf_counter()
        starts = range(0, k, CHUNK)
        if self._pool is None or k <= CHUNK:
            for s in starts:
                fn(s)
        else:
            list(self._pool.map(fn, starts))
        self.seconds += time.perf_counter() - t0

    # -- queries ------------------------------------------------------------------------
    def intersect(self, origins, directions, normals=None, tmax=None, index=None) -> Hits:
        """Closest hits. `directions` unit (k,3); `normals`: offset origins off that surface;
        `index`: ray i starts at origins[index[i]] (saves gathering per-sample copies)."""
        k = len(directions)
        self.rays += k
        d = np.ascontiguousarray(directions, dtype=np.float32)
        spawn = self._spawner(origins, directions, normals, index)
        far = None if tmax is None else (np.broadcast_to(tmax, (k,)) / self.scale).astype(
            np.float32)
        prim, t = np.empty(k, np.int32), np.empty(k, np.float64)
        u, v = np.empty(k, np.float32), np.empty(k, np.float32)

        def run(s):
            e = min(s + CHUNK, k)
            dist = None if far is None else np.ascontiguousarray(far[s:e])
            res = self._scene.run(spawn(s, e), d[s:e], dists=dist, output=1)
            prim[s:e], t[s:e], u[s:e], v[s:e] = res["primID"], res["tfar"], res["u"], res["v"]

        self._map(run, k)
        t *= self.scale
        return Hits(hit=prim >= 0, t=t, prim=prim, u=u, v=v)

    def occluded(self, origins, directions, tmax, normals=None, index=None) -> np.ndarray:
        """True where something lies between each origin and `tmax` (world units) along its
        ray; `index` as for `intersect`."""
        k = len(directions)
        self.rays += k
        d = np.ascontiguousarray(directions, dtype=np.float32)
        spawn = self._spawner(origins, directions, normals, index)
        far = (np.broadcast_to(tmax, (k,)) / self.scale).astype(np.float32)
        # Stop just short of the target so a light sitting on a surface does not shadow itself.
        far = np.minimum(far, np.float32(np.finfo(np.float32).max)) * np.float32(1 - 1e-5)
        blocked = np.empty(k, bool)

        def run(s):
            e = min(s + CHUNK, k)
            blocked[s:e] = self._scene.run(spawn(s, e), d[s:e],
                                           dists=np.ascontiguousarray(far[s:e]),
                                           query="OCCLUDED") >= 0

        self._map(run, k)
        return blocked
