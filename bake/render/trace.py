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
- embreex releases the GIL, so a batch is cut into chunks traced on a thread pool. Each
  chunk is made and consumed on its worker: origins spawned by a GIL-free numba kernel into
  that thread's reused buffers, then embree, then its hit records written into slices of
  the batch's outputs, so nothing per ray runs on the calling thread.
- The same pool runs whole stages of work (`Tracer.map_workers`: a shading chunk's samples,
  trace and sums). A pool thread is a *worker*: the batches it traces run on it alone, and
  the numba kernels it calls run on one thread (the pool is the parallelism), so work is
  never split twice and a worker never waits on the pool it belongs to. Embree's seconds
  are wall time: a call on the pool counts its wall clock, a call traced by one of the
  workers its wall clock over the pool's threads (summed over the workers, the same).
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np
from embreex import rtcore_scene as rtcs
from embreex.mesh_construction import TriangleMesh

from bake.kernel_cache import kernel_array
from bake.render.kernels import local_distances, spawn_local

# Rays per embree call: large enough to amortize the call, small enough to balance threads.
# 2^16 against 2^15, `python -m preview.bench.trace` (2 M rays, 2 threads, 3 runs of each,
# alternately): a plain one-thread loop's rate times 1.84x against 1.78-1.83x (intersect)
# and 1.83-1.84x against 1.77-1.81x (occluded); one thread and the kitchen's renders the same.
CHUNK = 1 << 16

# Wächter & Binder's constants, valid for coordinates of magnitude ~1 (our local frame).
_ORIGIN = 1.0 / 32.0
_FLOAT_SCALE = 1.0 / 65536.0
_INT_SCALE = 256.0

# Occlusion distances: capped where float32 ends, and a relative step short of the target.
_FLOAT32_MAX = np.float32(np.finfo(np.float32).max)
_SHORT_OF_TARGET = np.float32(1 - 1e-5)

# spawn_local reads an empty index as "ray i starts at origins[i]", and then vectorizes; an
# np.arange would cost an array and the gathers through it.
_NO_INDEX = np.empty(0, np.int64)


# Whether the calling thread is a tracer pool's worker (module docstring).
_WORKER = threading.local()


def _become_worker():
    """A pool thread's set-up: it traces what it is given itself, and the numba kernels it
    calls run on it alone (numba's thread count is per calling thread)."""
    _WORKER.active = True
    numba.set_num_threads(1)


def in_worker() -> bool:
    """True on a tracer pool's worker thread (any tracer's)."""
    return getattr(_WORKER, "active", False)


def concurrent_kernels_are_safe():
    """Whether numba's threading layer takes parallel kernels from two threads at once (omp,
    tbb; the workqueue fallback aborts the process). Unknown before the first parallel
    kernel has run: then no."""
    try:
        return numba.threading_layer() != "workqueue"
    except ValueError:
        return False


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


class _Rays:
    """One batch's rays as the spawn kernel reads them: contiguous float64, copied only where
    the caller's arrays are not already."""

    def __init__(self, origins, directions, normals, index):
        self.P = np.ascontiguousarray(origins, dtype=np.float64)
        self.d = np.ascontiguousarray(directions, dtype=np.float64)
        self.use_normals = normals is not None
        self.n = self.P if normals is None else np.ascontiguousarray(normals, dtype=np.float64)
        self.index = _NO_INDEX if index is None else np.ascontiguousarray(index, np.int64)

    def spawn(self, tracer, start, out, out_d=None):
        """Local float32 origins of rays start .. start + len(out) into `out`, and their
        float32 directions into `out_d` if given."""
        if out_d is None:
            out_d = np.empty(out.shape, np.float32)
        spawn_local(self.P, self.n, self.d, self.index, start, tracer.center, tracer.scale,
                    self.use_normals, out, out.view(np.int32), out_d)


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
        # embreex builds the BVH at a scene's first query: built here (an empty query), it
        # is the scene's preparation, not a cost of whichever pass traces first
        self._scene.run(np.empty((0, 3), np.float32), np.empty((0, 3), np.float32))
        self.threads = threads or os.cpu_count() or 1
        self._pool = (ThreadPoolExecutor(self.threads, initializer=_become_worker)
                      if self.threads > 1 else None)
        self._count_lock = threading.Lock()  # rays and seconds, added to from workers
        self._local = threading.local()  # per-thread chunk buffers (see _buffers)
        self.rays = 0  # rays traced so far, and wall seconds inside embree (for reports)
        self.seconds = 0.0

    # -- frames -------------------------------------------------------------------------
    def to_local(self, p: np.ndarray) -> np.ndarray:
        return ((np.asarray(p, dtype=np.float64) - self.center) / self.scale).astype(np.float32)

    def local_origins(self, origins, directions, normals=None, index=None):
        """All local float32 origins at once, offset as `intersect` and `occluded` spawn them
        (for a plain embree call over the same rays, as `preview.bench.trace` makes)."""
        out = np.empty((len(directions), 3), np.float32)
        _Rays(origins, directions, normals, index).spawn(self, 0, out)
        return out

    def _buffers(self, m):
        """The calling thread's chunk buffers, first m rows: local origins, float32
        directions, embree's distances. Made once per thread and reused by every chunk and
        call: fresh ones per chunk cost page faults and cache misses."""
        buf = getattr(self._local, "buffers", None)
        if buf is None:
            buf = self._local.buffers = (np.empty((CHUNK, 3), np.float32),
                                         np.empty((CHUNK, 3), np.float32),
                                         np.empty(CHUNK, np.float32))
        return buf[0][:m], buf[1][:m], buf[2][:m]

    def _map(self, rays, trace):
        """trace(s, e, origins, directions, dist) for consecutive chunks s..e of the batch,
        each on a worker: its rays spawned there into that thread's buffers (`_buffers`), its
        results written by `trace` into slices of the outputs. The calling thread only waits (a
        worker calling traces them itself, one after another).
        """
        k = len(rays.d)
        if k == 0:
            return
        # At most CHUNK rays a chunk, and as many chunks as a multiple of the threads, all
        # of one size, so the threads finish together (61 chunks of 32768 on 2 threads left
        # one chunk, 1.6% of the batch, on one thread alone).
        n = -(-k // CHUNK)
        if self._pool is not None and n > 1:
            n = -(-n // self.threads) * self.threads
        size = -(-k // n)

        def chunk(s):
            e = min(s + size, k)
            o, d, dist = self._buffers(e - s)
            rays.spawn(self, s, o, d)
            trace(s, e, o, d, dist)

        t0 = time.perf_counter()
        if n == 1:
            chunk(0)
        elif self._pool is None or in_worker():
            for s in range(0, k, size):
                chunk(s)
        else:
            list(self._pool.map(chunk, range(0, k, size)))
        dt = time.perf_counter() - t0
        with self._count_lock:
            self.seconds += dt / self.threads if in_worker() else dt

    def map_workers(self, fn, items, done=None) -> int:
        """fn(item) for every item, on this tracer's worker threads, which trace and run
        kernels alone (module docstring); serially, in order, on the caller where there is
        no pool, fewer items than threads, the caller is itself a worker, or numba's
        threading layer cannot take kernels from several threads. fn writes its results
        (disjoint rows of arrays); `done(i)` is called on the calling thread as item i's
        task ends, in order. Returns the threads they ran on (wall time is their summed time
        over it)."""
        items = list(items)
        # Fewer tasks than threads would leave workers idle (on 2 cores: one task; on 64, a
        # small render's few chunks): then the caller runs them, its kernels and traces on
        # every thread, as the pass did before it had workers. The images are the same.
        if self._pool is None or in_worker() or len(items) < self.threads \
                or not concurrent_kernels_are_safe():
            for i, item in enumerate(items):
                fn(item)
                if done is not None:
                    done(i)
            return 1
        for i, _ in enumerate(self._pool.map(fn, items)):
            if done is not None:
                done(i)
        return self.threads

    def _distances(self, tmax, k, stop_short):
        """A function (s, e, out) writing rays s..e's tmax as float32 local-frame distances
        into out (run per chunk on the workers); with `stop_short` (occlusion), capped at the
        float32 maximum and stopped just short of the target, so that a light sitting on a
        surface does not shadow itself. A scalar tmax is converted once: the same arithmetic
        on one element, then filled."""

        def convert(values, s, out):
            local_distances(values, s, self.scale, stop_short, _FLOAT32_MAX, _SHORT_OF_TARGET,
                            out)

        if np.ndim(tmax) == 0 and k:
            value = np.empty(1, np.float32)
            convert(np.full(1, tmax, np.float64), 0, value)
            return lambda s, e, out: out.fill(value[0])
        far = kernel_array(tmax, (k,))
        return lambda s, e, out: convert(far, s, out)

    # -- queries ------------------------------------------------------------------------
    def intersect(self, origins, directions, normals=None, tmax=None, index=None) -> Hits:
        """Closest hits. `directions` unit (k,3); `normals`: offset origins off that surface;
        `index`: ray i starts at origins[index[i]] (saves gathering per-sample copies)."""
        k = len(directions)
        with self._count_lock:
            self.rays += k
        rays = _Rays(origins, directions, normals, index)
        far = None if tmax is None else self._distances(tmax, k, stop_short=False)
        hit, prim, t = np.empty(k, bool), np.empty(k, np.int32), np.empty(k, np.float64)
        u, v = np.empty(k, np.float32), np.empty(k, np.float32)

        def trace(s, e, o, d, dist):
            if far is not None:
                far(s, e, dist)
            res = self._scene.run(o, d, dists=None if far is None else dist, output=1)
            prim[s:e], u[s:e], v[s:e] = res["primID"], res["u"], res["v"]
            np.greater_equal(res["primID"], 0, out=hit[s:e])
            np.multiply(res["tfar"], self.scale, out=t[s:e], dtype=np.float64)

        self._map(rays, trace)
        return Hits(hit=hit, t=t, prim=prim, u=u, v=v)

    def occluded(self, origins, directions, tmax, normals=None, index=None) -> np.ndarray:
        """True where something lies between each origin and `tmax` (world units) along its
        ray; `index` as for `intersect`."""
        k = len(directions)
        with self._count_lock:
            self.rays += k
        rays = _Rays(origins, directions, normals, index)
        far = self._distances(tmax, k, stop_short=True)
        blocked = np.empty(k, bool)

        def trace(s, e, o, d, dist):
            far(s, e, dist)
            np.greater_equal(self._scene.run(o, d, dists=dist, query="OCCLUDED"), 0,
                             out=blocked[s:e])

        self._map(rays, trace)
        return blocked
