"""The ray engine against analytic geometry, at any scale and distance from the origin."""


import threading

import numba
import numpy as np
import pytest
import trimesh

import bake.render.trace as trace_module
from bake.render.trace import CHUNK, Tracer, in_worker, offset_ray_origin


def plane(size=2.0, y=0.0):
    v = np.array([[-size, y, -size], [size, y, -size], [size, y, size], [-size, y, size]])
    return v, np.array([[0, 2, 1], [0, 3, 2]])


@pytest.mark.parametrize("scale,offset", [(1.0, 0.0), (1e-4, 0.0), (1e5, 0.0), (1.0, 1e6),
                                          (1e-3, 1e5)])
def test_plane_distance_exact_at_any_scale(scale, offset):
    v, f = plane(1.0, 0.25)
    tracer = Tracer(v * scale + offset, f)
    rng = np.random.default_rng(0)
    o = np.column_stack([rng.uniform(-0.5, 0.5, 1000), rng.uniform(0.5, 2, 1000),
                         rng.uniform(-0.5, 0.5, 1000)])
    d = np.tile([0.0, -1.0, 0.0], (1000, 1))
    hits = tracer.intersect(o * scale + offset, d)
    assert hits.hit.all()
    expected = (o[:, 1] - 0.25) * scale
    np.testing.assert_allclose(hits.t, expected, rtol=1e-5, atol=1e-6 * scale)


def test_sphere_hit_normal_is_radial():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    tracer = Tracer(sphere.vertices, sphere.faces)
    rng = np.random.default_rng(1)
    d = rng.normal(size=(2000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = -3.0 * d
    hits = tracer.intersect(o, d)
    assert hits.hit.all()
    p = o + hits.t[:, None] * d
    fn = sphere.face_normals[hits.prim]
    # the hit point lies on the tessellated sphere and the face normal is radial within facets
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=2e-3)
    assert np.min(np.einsum("ij,ij->i", fn, p / np.linalg.norm(p, axis=1)[:, None])) > 0.999


@pytest.mark.parametrize("scale,offset", [(1.0, 0.0), (1e-4, 0.0), (1e5, 0.0), (1e-2, 1e6)])
def test_rays_leaving_a_surface_do_not_hit_it_again(scale, offset):
    """Spawned rays off a sphere (outwards, tangent-ish) never self-intersect."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    tracer = Tracer(sphere.vertices * scale + offset, sphere.faces)
    rng = np.random.default_rng(2)
    face = rng.integers(0, len(sphere.faces), 5000)
    b = rng.dirichlet([1, 1, 1], 5000)
    p = np.einsum("kv,kvx->kx", b, sphere.vertices[sphere.faces[face]])
    n = sphere.face_normals[face]
    d = n + rng.normal(size=n.shape) * 0.5
    d -= np.minimum(np.einsum("ij,ij->i", d, n), 0)[:, None] * n * 1.01  # keep outwards
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hits = tracer.intersect(p * scale + offset, d, normals=n)
    assert not hits.hit.any()
    # and inwards they do hit the far side, not the start point
    hits = tracer.intersect(p * scale + offset, -n, normals=n)
    assert hits.hit.all() and np.min(hits.t) > 1e-3 * scale


def test_offset_is_ulp_relative():
    p = np.array([[1e4, -1e4, 0.0]], np.float32)
    n = np.array([[1.0, 0.0, 0.0]], np.float32)
    q = offset_ray_origin(p, n)
    assert q[0, 0] > p[0, 0] and q[0, 1] == p[0, 1]
    assert q[0, 0] - p[0, 0] < 1e4 * 1e-3  # a few hundred ULPs, not a fixed epsilon


def test_occlusion_respects_distance():
    v, f = plane(1.0, 0.0)
    tracer = Tracer(v, f)
    o = np.array([[0.0, 1.0, 0.0]] * 3)
    d = np.array([[0.0, -1.0, 0.0]] * 3)
    blocked = tracer.occluded(o, d, np.array([0.5, 0.999, 2.0]))
    assert blocked.tolist() == [False, False, True]


def test_the_bvh_is_built_with_the_tracer():
    """Regression: embreex builds a scene's BVH at its first query, so the build was timed
    as part of whichever pass traced first (the camera pass, or the reflection pass for the
    reflection geometry). A tracer is committed when made, and its first query still hits."""
    mesh = trimesh.creation.icosphere(subdivisions=2)
    tracer = Tracer(mesh.vertices, mesh.faces)
    assert tracer._scene.is_committed
    assert tracer.seconds == 0.0 and tracer.rays == 0
    hits = tracer.intersect(np.array([[0.0, 0.0, 3.0]]), np.array([[0.0, 0.0, -1.0]]))
    assert hits.hit[0] and abs(hits.t[0] - 2.0) < 0.05


def test_threaded_batches_match_single_thread_and_count_rays():
    sphere = trimesh.creation.icosphere(subdivisions=4)
    rng = np.random.default_rng(3)
    d = rng.normal(size=(200_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = rng.uniform(-0.2, 0.2, d.shape)
    one, many = Tracer(sphere.vertices, sphere.faces, 1), Tracer(sphere.vertices, sphere.faces, 2)
    a, b = one.intersect(o, d), many.intersect(o, d)
    assert np.array_equal(a.prim, b.prim) and np.array_equal(a.t, b.t)
    assert one.rays == many.rays == len(d)


def test_workers_trace_themselves_and_count_every_ray():
    """`map_workers` runs tasks on the pool; a worker's own traces (more than a chunk of
    rays) and nested `map_workers` run on it, so no worker waits on its own pool (this
    would hang if they were queued), its numba kernels run on one thread, and the ray
    count is exact however the workers interleave (the counter is locked)."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    tracer = Tracer(sphere.vertices, sphere.faces, 2)
    rng = np.random.default_rng(4)
    n = CHUNK + 1000
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = rng.uniform(-0.8, 0.8, d.shape)
    want = tracer.occluded(o, d, 0.5)
    tasks = 8
    got, seen = [None] * tasks, [None] * tasks

    def task(i):
        inner = []
        tracer.map_workers(inner.append, range(3))  # nested: inline, in order
        seen[i] = (in_worker(), numba.get_num_threads(), inner)
        got[i] = tracer.occluded(o, d, 0.5)

    rays0 = tracer.rays
    tracer.map_workers(task, range(tasks))
    assert all(s == (True, 1, [0, 1, 2]) for s in seen)
    assert all(np.array_equal(g, want) for g in got) and want.any() and not want.all()
    assert tracer.rays - rays0 == tasks * n
    assert not in_worker() and numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS


def test_tasks_stay_on_the_caller_where_workers_cannot_run_kernels(monkeypatch):
    """numba's workqueue threading layer aborts the process when two threads launch
    parallel kernels: then (and for fewer tasks than threads, which would leave workers
    idle) `map_workers` runs every task on the calling thread, in order, and says it used
    one thread."""
    sphere = trimesh.creation.icosphere(subdivisions=1)
    tracer = Tracer(sphere.vertices, sphere.faces, 2)
    ran = []

    def task(i):
        ran.append((i, threading.current_thread()))

    assert tracer.map_workers(task, [7]) == 1 and ran == [(7, threading.current_thread())]
    assert tracer.map_workers(task, range(4)) == 2
    wide = Tracer(sphere.vertices, sphere.faces, 8)
    ran.clear()
    assert wide.map_workers(task, range(7)) == 1  # 7 tasks, 8 threads: on the caller
    assert ran == [(i, threading.current_thread()) for i in range(7)]
    assert wide.map_workers(task, range(8)) == 8
    monkeypatch.setattr(trace_module, "concurrent_kernels_are_safe", lambda: False)
    ran.clear()
    done = []
    assert tracer.map_workers(task, range(4), done=done.append) == 1
    assert ran == [(i, threading.current_thread()) for i in range(4)] and done == [0, 1, 2, 3]



def reference_rays(tracer, origins, d, normals=None, index=None):
    """The rays the tracer traces, by the definitions (the code path before the spawn kernel
    and per-thread buffers): origins mapped to the local frame in numpy and offset by
    `offset_ray_origin` along the normal on the side each ray leaves by; float32 directions."""
    index = np.arange(len(d)) if index is None else index
    p = tracer.to_local(origins[index])
    if normals is not None:
        n, d64 = normals[index], d.astype(np.float64)
        dn = n[:, 0] * d64[:, 0] + n[:, 1] * d64[:, 1] + n[:, 2] * d64[:, 2]
        p = offset_ray_origin(p, np.where(dn < 0, -1.0, 1.0)[:, None] * n)
    return p, d.astype(np.float32)


def reference_intersect(tracer, origins, d, normals=None, tmax=None, index=None):
    """(t, prim, u, v) from one embree call over all the reference rays."""
    p, d32 = reference_rays(tracer, origins, d, normals, index)
    far = None if tmax is None else (np.broadcast_to(tmax, (len(d),)) / tracer.scale).astype(
        np.float32)
    res = tracer._scene.run(p, d32, dists=far, output=1)
    return res["tfar"].astype(np.float64) * tracer.scale, res["primID"], res["u"], res["v"]


def reference_occluded(tracer, origins, d, tmax, normals=None, index=None):
    p, d32 = reference_rays(tracer, origins, d, normals, index)
    far = (np.broadcast_to(tmax, (len(d),)) / tracer.scale).astype(np.float32)
    far = np.minimum(far, np.float32(np.finfo(np.float32).max)) * np.float32(1 - 1e-5)
    return tracer._scene.run(p, d32, dists=far, query="OCCLUDED") >= 0


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("scale,offset", [(1.0, 0.0), (1e3, 1e5)])
def test_hits_bit_for_bit_the_reference_path(threads, scale, offset):
    """intersect and occluded give the reference's t, prim, u, v and blocked bit for bit, on
    random rays leaving a sphere and a plane through the scene's centre (local coordinates
    near zero take the other offset), with and without normals, index, tmax, in batches of
    several chunks with a ragged last one and smaller than one."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    pv, pf = plane(2.0, 0.0)
    V = np.concatenate([sphere.vertices, pv]) * scale + offset
    F = np.concatenate([sphere.faces, pf + len(sphere.vertices)])
    FN = np.concatenate([sphere.face_normals, np.tile([0.0, 1.0, 0.0], (len(pf), 1))])
    tracer = Tracer(V, F, threads)
    rng = np.random.default_rng(4)
    k = 2 * CHUNK + 123
    face = rng.integers(0, len(F), k)
    P = np.einsum("kv,kvx->kx", rng.dirichlet([1, 1, 1], k), V[F[face]])
    N = FN[face]
    d = rng.normal(size=(k, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tmax = rng.uniform(0.0, 3.0, k) * scale
    index = rng.integers(0, k, k)
    for kw in ({}, {"normals": N}, {"normals": N, "index": index}, {"index": index},
               {"normals": N, "tmax": tmax}, {"normals": N, "tmax": 1.5 * scale}):
        for m in (k, 1000):
            args = (P, d[:m]) if "index" in kw else (P[:m], d[:m])
            kw_m = {key: (val[:m] if key == "index" or (key == "tmax" and np.ndim(val)) else
                          val) for key, val in kw.items()}
            hits = tracer.intersect(*args, **kw_m)
            t, prim, u, v = reference_intersect(tracer, *args, **kw_m)
            assert np.array_equal(hits.prim, prim) and np.array_equal(hits.hit, prim >= 0)
            assert np.array_equal(hits.t, t), kw  # misses too: the unhit distance, scaled
            h = hits.hit
            assert 0 < h.sum() < m  # both hits and misses were compared
            assert np.array_equal(hits.u[h], u[h]) and np.array_equal(hits.v[h], v[h])
            far = kw_m.pop("tmax", np.inf)
            blocked = tracer.occluded(*args, far, **kw_m)
            assert np.array_equal(blocked, reference_occluded(tracer, *args, far, **kw_m))
    # to the hit itself (a light on a surface): the stop just short of the target decides
    hits = tracer.intersect(P, d, normals=N)
    to_hit = np.where(hits.hit, hits.t, scale)
    assert np.array_equal(tracer.occluded(P, d, to_hit, normals=N),
                          reference_occluded(tracer, P, d, to_hit, normals=N))
    # a float32 tmax divides in float32, a scalar one as its broadcast array would
    for far in (np.float32(1.5 * scale), np.full(k, 1.5 * scale, np.float32)):
        t, prim, _, _ = reference_intersect(tracer, P, d, N, tmax=far)
        hits = tracer.intersect(P, d, normals=N, tmax=far)
        assert np.array_equal(hits.t, t) and np.array_equal(hits.prim, prim)
        assert np.array_equal(tracer.occluded(P, d, far, normals=N),
                              reference_occluded(tracer, P, d, far, normals=N))
    # float32 and strided inputs are read as the float64 arrays they equal
    hits = tracer.intersect(P[::2], d[::2].astype(np.float32), normals=N[::2])
    t, prim, _, _ = reference_intersect(tracer, P[::2], d[::2].astype(np.float32), N[::2])
    assert np.array_equal(hits.t, t) and np.array_equal(hits.prim, prim)
    empty = tracer.intersect(P[:0], d[:0], normals=N[:0])
    assert len(empty.t) == len(empty.prim) == 0 and len(tracer.occluded(P[:0], d[:0], 1.0)) == 0
