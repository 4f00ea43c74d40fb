"""Samplers against their densities: uniform cones, cosine hemispheres, GGX."""

import numpy as np
import pytest

from bake.render.sampling import (
    cone,
    cosine_hemisphere,
    frame,
    ggx_half_vector,
    ggx_reflect_pdf,
    lattice,
    reflect,
)

RNG = np.random.default_rng(7)


def axes(k):
    a = RNG.normal(size=(k, 3))
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def test_frame_is_orthonormal_including_poles():
    n = np.vstack([axes(1000), [[0, 0, 1], [0, 0, -1], [1, 0, 0]]])
    t, b = frame(n)
    for x, y in ((t, b), (t, n), (b, n)):
        np.testing.assert_allclose(np.einsum("ij,ij->i", x, y), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(np.cross(t, b), n, atol=1e-12)


@pytest.mark.parametrize("half_deg", [0.0, 1e-4, 5.0, 30.0, 89.0])
def test_cone_is_uniform_over_its_solid_angle(half_deg):
    k = 200_000
    ax = axes(k)
    theta = np.radians(half_deg)
    d = cone(ax, theta, RNG.random((k, 2)))
    c = np.einsum("ij,ij->i", d, ax)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-12)
    assert np.all(c >= np.cos(theta) - 1e-12)
    if half_deg > 1:
        # uniform in solid angle <=> cos is uniform on [cos(theta), 1]: first two moments
        lo = np.cos(theta)
        u = (c - lo) / (1 - lo)
        assert abs(u.mean() - 0.5) < 0.005 and abs((u**2).mean() - 1 / 3) < 0.005
        # azimuth uniform: the mean direction's tangential part vanishes
        t, b = frame(ax)
        assert abs(np.einsum("ij,ij->i", d, t).mean()) < 0.01 * np.sin(theta) + 1e-3


def test_cosine_hemisphere_moments():
    k = 200_000
    n = axes(k)
    d = cosine_hemisphere(n, RNG.random((k, 2)))
    c = np.einsum("ij,ij->i", d, n)
    assert c.min() >= 0
    # pdf cos/pi => E[cos] = 2/3, E[cos^2] = 1/2
    assert abs(c.mean() - 2 / 3) < 0.004 and abs((c**2).mean() - 0.5) < 0.004


@pytest.mark.parametrize("alpha", [0.05, 0.3, 0.8])
def test_ggx_reflection_density_matches_pdf(alpha):
    """Histogram of reflected directions (in cos to n) against the integrated pdf."""
    k = 400_000
    n = np.tile([0.0, 0.0, 1.0], (k, 1))
    wo = np.tile([np.sin(0.5), 0.0, np.cos(0.5)], (k, 1))
    h = ggx_half_vector(n, alpha, RNG.random((k, 2)))
    d = reflect(-wo, h)
    # Monte Carlo check of normalization: E_uniform-sphere[pdf] * 4pi = 1 (directions with
    # wo.h <= 0 cannot be produced by reflection and carry no density).
    u = axes(2_000_000)
    total = ggx_reflect_pdf(n[:1].repeat(len(u), 0), wo[:1].repeat(len(u), 0), u, alpha)
    assert abs(total.mean() * 4 * np.pi - 1) < 0.05
    # and the histogram of sampled d matches pdf integrated over bins of cos(d, n)
    bins = np.linspace(-1, 1, 21)
    hist = np.histogram(d[:, 2], bins)[0] / k
    ref = np.array([
        (total * ((u[:, 2] >= a) & (u[:, 2] < b))).mean() * 4 * np.pi for a, b in
        zip(bins[:-1], bins[1:], strict=True)])
    # Above the surface only: a sampled microfacet facing away from wo (wo.h < 0) reflects
    # below the surface, outside the pdf's support; the renderer mirrors those samples.
    big = (ref > 0.01) & (bins[:-1] >= 0)
    np.testing.assert_allclose(hist[big], ref[big], rtol=0.15, atol=0.003)


def test_lattice_is_stratified():
    for s in (1, 4, 16, 64):
        xy = lattice(np.arange(s), s, RNG.random(2))
        # one point per 1/s slab in x
        assert sorted(np.floor(xy[:, 0] * s).astype(int)) == list(range(s))
        assert np.all((xy >= 0) & (xy < 1))
