"""Curvature at reflection hits (`bake.render.curvature`), and the at-hit lobe averaged over
a footprint's normals (`bake.render.specular_kernels`).

Truth here: analytic shape operators (a sphere's is I / R on its tangent plane, an open
tube's 1 / R around its axis and 0 along it, a plane's and a box's creased faces' 0), and
for the kernel its own definition computed again in numpy: the lobe with no footprint
(the flat kernel) at the normals n + a c1 + b c2 over a dense grid of (a, b), with c1, c2
written out for a sphere. The kernel's footprint points, over many rotations, must
average to it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from bake.render.curvature import (
    HALF_WIDTH,
    MAX_STRETCH,
    footprint_normals,
    ring_averaged,
    triangle_shape_operators,
)
from bake.render.specular_kernels import specular_from_moments

SMOOTH_COS = math.cos(math.radians(40.0))
RNG = np.random.default_rng(5)


def _matrices(S):
    """(F, 3, 3) from the (F, 6) rows (xx, yy, zz, xy, xz, yz)."""
    M = np.zeros((len(S), 3, 3))
    M[:, 0, 0], M[:, 1, 1], M[:, 2, 2] = S[:, 0], S[:, 1], S[:, 2]
    M[:, 0, 1] = M[:, 1, 0] = S[:, 3]
    M[:, 0, 2] = M[:, 2, 0] = S[:, 4]
    M[:, 1, 2] = M[:, 2, 1] = S[:, 5]
    return M


def _operators(V, F, VN):
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    FN = fn / np.linalg.norm(fn, axis=1, keepdims=True)
    return triangle_shape_operators(V, F, VN, FN, SMOOTH_COS)


def _tube(R, sections=64, rings=9, length=2.0):
    """An open tube along z with its exact (radial) vertex normals."""
    th = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    z = np.linspace(-length / 2, length / 2, rings)
    V = np.array([[R * np.cos(t), R * np.sin(t), h] for h in z for t in th])
    VN = V * [1, 1, 0] / R
    F = []
    for i in range(rings - 1):
        for j in range(sections):
            a, b = i * sections + j, i * sections + (j + 1) % sections
            F += [[a, b, b + sections], [a, b + sections, a + sections]]
    return V, np.array(F), VN


def test_a_spheres_shape_operator_is_identity_over_its_radius():
    R = 0.5
    m = trimesh.creation.icosphere(4, radius=R)
    ev = np.linalg.eigvalsh(_matrices(_operators(m.vertices, m.faces, m.vertex_normals)))
    assert np.abs(ev[:, 0]).max() < 1e-9 / R  # none along the normal
    assert np.all(np.abs(ev[:, 1:] * R - 1) < 0.1)
    assert abs(np.median(ev[:, 1:]) * R - 1) < 0.01


@pytest.mark.parametrize("scale", [1.0, 3.0])
def test_a_tubes_normal_turns_around_its_axis_only(scale):
    R = 0.04 * scale
    V, F, VN = _tube(R)
    V = V * [1, 1, scale]
    w, vec = np.linalg.eigh(_matrices(_operators(V, F, VN)))
    assert np.allclose(w[:, 2], 1 / R, rtol=1e-9)  # scale invariance: S ~ 1 / length
    assert np.abs(w[:, :2]).max() < 1e-9 / R
    assert np.abs(vec[:, 2, 2]).max() < 1e-9  # the turning axis is across the tube's


def test_planes_and_creased_boxes_do_not_turn():
    plane = trimesh.creation.box(extents=[1, 1, 1]).subdivide().subdivide()
    S = _operators(plane.vertices, plane.faces, plane.vertex_normals)  # corner normals: creased
    assert np.all(S == 0)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])
    F = np.array([[0, 1, 2], [1, 3, 2]])
    assert np.all(_operators(V, F, np.tile([0, 0, 1.0], (4, 1))) == 0)


def _sphere_shape(R, n):
    """A sphere's shape operator at unit normal n, as the (6,) row."""
    S = (np.eye(3) - np.outer(n, n)) / R
    return np.array([S[0, 0], S[1, 1], S[2, 2], S[0, 1], S[0, 2], S[1, 2]])


def test_the_ring_average_keeps_smooth_shapes_and_evens_out_lumps():
    """Averaging over one-rings (`ring_averaged`) leaves a sphere's I / R and a tube's 1 / R
    around its axis, keeps creased and flat triangles at 0, and evens out a lumpy sphere's
    face-to-face scatter while keeping its mean curvature."""
    R = 0.5
    m = trimesh.creation.icosphere(4, radius=R)
    S = ring_averaged(_operators(m.vertices, m.faces, m.vertex_normals), m.vertices, m.faces)
    ev = np.linalg.eigvalsh(_matrices(S))
    assert np.all(np.abs(ev[:, 1:] * R - 1) < 0.1) and abs(np.median(ev[:, 1:]) * R - 1) < 0.01
    tube_R = 0.04
    V, F, VN = _tube(tube_R)
    w = np.linalg.eigvalsh(_matrices(ring_averaged(_operators(V, F, VN), V, F)))
    # its neighbours' axes turn by 2 pi / 64 around the tube: cos^2 of it is 0.99
    assert np.allclose(w[:, 2] * tube_R, 1, atol=0.02) and np.abs(w[:, :2]).max() < 0.02 / tube_R
    box = trimesh.creation.box(extents=[1, 1, 1]).subdivide().subdivide()
    flat = ring_averaged(_operators(box.vertices, box.faces, box.vertex_normals), box.vertices,
                         box.faces)
    assert not flat.any()
    lumpy = trimesh.creation.icosphere(3, radius=R)
    lumpy.vertices *= 1 + 0.01 * RNG.standard_normal((len(lumpy.vertices), 1))
    raw = _operators(lumpy.vertices, lumpy.faces, lumpy.vertex_normals)
    even = ring_averaged(raw, lumpy.vertices, lumpy.faces)
    assert raw.any(axis=1).all()  # lumps, not creases: every triangle is curved
    # the trace is the mean curvature's 2 H = 2 / R: measured scattered by 0.21 / R over
    # the triangles (0.57 / R from each triangle alone), the means equal to 0.01%
    trace_raw, trace_even = raw[:, :3].sum(axis=1), even[:, :3].sum(axis=1)
    assert trace_even.std() < 0.5 * trace_raw.std()
    assert abs(trace_even.mean() / trace_raw.mean() - 1) < 0.01
    assert abs(trace_even.mean() * R / 2 - 1) < 0.02


@pytest.mark.parametrize("theta", [0.0, 60.0, 85.0])
def test_footprint_normals_on_a_sphere(theta):
    R, r = 0.04, 0.01
    n = np.array([0, 0, 1.0])
    t = math.radians(theta)
    w = np.array([math.sin(t), 0, math.cos(t)])
    c = np.array(footprint_normals(_sphere_shape(R, n), *n, *w, r))
    c1, c2 = c[:3], c[3:]
    stretch = min(1 / math.cos(t), MAX_STRETCH)
    assert np.allclose(np.linalg.norm(c1), HALF_WIDTH * r / R * stretch)
    assert np.allclose(np.linalg.norm(c2), HALF_WIDTH * r / R)
    assert abs(c1 @ c2) < 1e-12 and abs(c1 @ n) < 1e-12 and abs(c2 @ n) < 1e-12
    if theta:
        assert abs(c1[1]) < 1e-12 and abs(c2[0]) < 1e-12  # along the view's projection, across


def _kernel(N, wo, light, n, shape, prim, radius, seed=3, area_samples=8):
    """Hits' specular from one tight moment light (rho ~ 1) along `light` (k, 3)."""
    k = len(N)
    V = np.zeros((k, 7), np.float32)
    V[:, 3], V[:, 4:] = 1.0, light * (1 - 1e-6)
    out = np.zeros((k, 3))
    specular_from_moments(out, np.arange(k), np.zeros(k, np.bool_), np.ones(k), np.full(k, n),
                          N, N, np.zeros((k, 3)), wo, V, np.ones((1, 3)), True, np.zeros(k),
                          np.zeros(k), shape, prim, radius, np.zeros((k, 3)),
                          np.zeros(1, np.bool_), *np.zeros((4, 1, 3)), area_samples, seed)
    return out[:, 0]


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _hits(k=48):
    """Hits on a sphere of radius 4 cm (n = +z there) under 5 mm footprints, seen from
    glancing to steep, each lit from near its mirror direction (on and off the highlight)."""
    N = np.tile([0, 0, 1.0], (k, 1))
    t = np.radians(RNG.uniform(0, 75, k))
    p = RNG.uniform(0, 2 * np.pi, k)
    wo = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=1)
    mirror = 2 * wo[:, 2:3] * N - wo
    light = _unit(mirror + RNG.normal(scale=0.12, size=(k, 3)))
    return N, wo, light, 0.04, 0.005


def test_the_footprints_lobe_averages_to_its_definition():
    """The kernel's 8 footprint points a hit, over 512 rotations (rows of their own), against
    the lobe at each normal of a 64 x 64 grid of the footprint (the flat kernel's): the
    footprint's mean highlight, which the hit's own normal alone misses by far."""
    N, wo, light, R, r = _hits()
    k, reps, n = len(N), 512, 200.0
    shape = _sphere_shape(R, N[0])[None]  # every hit on one triangle
    rows = np.repeat(np.arange(k), reps)
    got = _kernel(N[rows], wo[rows], light[rows], n, shape, np.zeros(k * reps, np.int64),
                  np.full(k * reps, r)).reshape(k, reps).mean(axis=1)
    # the definition: c1 along the view's projection d (stretched), c2 = n x d, at
    # HALF_WIDTH r / R; the sphere's S maps a tangent e to e / R
    d = _unit(wo - wo[:, 2:3] * N)
    stretch = np.minimum(1 / wo[:, 2], MAX_STRETCH)[:, None]
    c1 = d * HALF_WIDTH * r / R * stretch
    c2 = np.cross(N, d) * HALF_WIDTH * r / R
    a = (np.arange(64) + 0.5) / 32 - 1
    A, B = (x.ravel() for x in np.meshgrid(a, a))
    Np = _unit(N[:, None] + A[None, :, None] * c1[:, None] + B[None, :, None] * c2[:, None])
    m = Np.shape[1]
    flat = _kernel(Np.reshape(-1, 3), np.repeat(wo, m, axis=0), np.repeat(light, m, axis=0),
                   n, np.zeros((0, 6)), np.zeros(0, np.int64), np.zeros(0))
    truth = flat.reshape(k, m).mean(axis=1)
    own = _kernel(N, wo, light, n, np.zeros((0, 6)), np.zeros(0, np.int64), np.zeros(0))
    scale = truth.max()
    assert np.abs(got - truth).max() < 0.02 * scale
    assert np.abs(own - truth).max() > 0.5 * scale  # the footprint matters here


def test_flat_footprints_change_nothing():
    N, wo, light, _, r = _hits()
    k = len(N)
    shape = np.zeros((1, 6))
    flat = _kernel(N, wo, light, 200.0, shape, np.zeros(k, np.int64), np.full(k, r))
    none = _kernel(N, wo, light, 200.0, np.zeros((0, 6)), np.zeros(0, np.int64), np.zeros(0))
    assert np.allclose(flat, none, rtol=1e-6, atol=0)


def test_flat_hits_among_curved_ones_keep_their_own_normal():
    """Flat and curved hits interleaved (one block): the flat ones give what they give with
    no footprint at all, the curved ones something finite and their own."""
    N, wo, light, R, r = _hits()
    k = len(N)
    shape = np.stack([np.zeros(6), _sphere_shape(R, N[0])])
    prim = np.arange(k) % 2  # every other hit on the curved triangle
    got = _kernel(N, wo, light, 200.0, shape, prim, np.full(k, r))
    none = _kernel(N, wo, light, 200.0, np.zeros((0, 6)), np.zeros(0, np.int64), np.zeros(0))
    assert np.all(np.isfinite(got))
    assert np.allclose(got[prim == 0], none[prim == 0], rtol=1e-6, atol=0)
    assert not np.allclose(got[prim == 1], none[prim == 1], rtol=0.05)
