"""The ray engine against analytic geometry, at any scale and distance from the origin."""


import numpy as np
import pytest
import trimesh

from bake.render.trace import Tracer, offset_ray_origin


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
