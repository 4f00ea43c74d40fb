"""Relief filtered by a footprint (bake.scene.detail.filtered_normal; the cache reads' hits).

Truth here: with no footprint the relief is applied whole (the same bits as
`perturb_normal`); each dent band's stated slope variance is its sampled one; the variance
left out plus the variance kept is the dents' whole; the filtered specular is the mean of
the whole relief's specular over the points its footprint stands for (Toksvig's argument,
through the vMF widening of `hit_lighting.specular_from_moments`); scratches stay whole.
"""

from __future__ import annotations

import numpy as np
import pytest

from bake.render.specular_kernels import specular_from_moments
from bake.scene import detail

RNG = np.random.default_rng(12)
DENTS = dict(amplitude=0.0008, scale=0.02, seed=3)
SCRATCHES = dict(depth=0.3, density=300.0, direction=[1.0, 0.0, 0.2], seed=2)


def _plane(k, size=0.5):
    P = np.c_[RNG.uniform(-size, size, k), np.zeros(k), RNG.uniform(-size, size, k)]
    return P, np.tile([0.0, 1.0, 0.0], (k, 1))


def _tangential_var(N_bumped):
    """Per-axis variance of the slopes that tilt +y normals to N_bumped."""
    slope = -N_bumped[:, [0, 2]] / N_bumped[:, 1:2]
    return float((slope**2).mean())


def test_no_footprint_is_the_whole_relief():
    P, N = _plane(5000)
    f = detail.filtered_normal(P, N, DENTS, SCRATCHES, np.zeros(len(P)))
    np.testing.assert_array_equal(f.N, detail.perturb_normal(P, N, DENTS, SCRATCHES))
    assert np.all(f.slope_var == 0)


def test_each_dent_bands_variance_is_its_sampled_variance():
    P, _N = _plane(100_000)
    bands = detail.dent_bands(**DENTS)
    for b in range(len(bands.wavelength)):
        one = np.zeros((len(P), len(bands.wavelength)))
        one[:, b] = 1.0
        g = detail.dent_gradient(P, **DENTS, weights=one)
        sampled = float((g[:, [0, 2]] ** 2).mean())  # per tangent axis (the plane is y = 0)
        assert sampled == pytest.approx(bands.slope_var[b], rel=0.12), b


def test_kept_and_left_out_variance_add_up_to_the_whole():
    P, N = _plane(100_000)
    whole = _tangential_var(detail.perturb_normal(P, N, DENTS, None))
    for r in (1e-4, 2e-3, 8e-3, 1.0):
        f = detail.filtered_normal(P, N, DENTS, None, np.full(len(P), r))
        total = _tangential_var(f.N) + float(f.slope_var.mean())
        assert total == pytest.approx(whole, rel=0.15), r
    # a footprint wider than every band: no relief left, all of it a variance
    assert np.allclose(f.N, N) and np.all(f.slope_var > 0)


def _specular(N, wo, slope_var, n=400.0):
    """One light's Blinn-Phong specular at +y-facing points (a tight light: rho ~ 1)."""
    k = len(N)
    light = np.array([0.3, 1.0, 0.1]) / np.linalg.norm([0.3, 1.0, 0.1])
    V = np.zeros((k, 7), np.float32)  # D, the light's E and M, as a read gives them
    V[:, 3], V[:, 4:] = 1.0, light * (1 - 1e-6)
    out = np.zeros((k, 3))
    specular_from_moments(out, np.arange(k), np.zeros(k, np.bool_), np.ones(k), np.full(k, n),
                          np.ascontiguousarray(N, np.float64),
                          np.ascontiguousarray(N, np.float64), np.zeros((k, 3)),
                          np.ascontiguousarray(np.broadcast_to(wo, (k, 3))), V,
                          np.ones((1, 3)), True, np.zeros(k), slope_var, np.zeros((0, 6)),
                          np.zeros(0, np.int64), np.zeros(0), np.zeros((k, 3)),
                          np.zeros(1, np.bool_), *np.zeros((4, 1, 3)), 0, 0)
    return out[:, 0]


@pytest.mark.parametrize("amplitude", [0.0008, 0.0016])
def test_filtered_specular_is_the_footprints_mean_of_the_whole_relief(amplitude):
    """Seen at the light's mirror direction a sharp lobe (n = 400) on a dented plane: the
    mean over the plane of the whole relief's specular is below the smooth plane's; the
    filtered dents (the bands under the footprint left out as a slope variance) give that
    mean, where leaving them out without the variance would not."""
    dents = {**DENTS, "amplitude": amplitude}
    P, N = _plane(100_000)
    wo = np.array([-0.3, 1.0, -0.1]) / np.linalg.norm([-0.3, 1.0, -0.1])
    none = np.zeros(len(P))
    smooth = _specular(N, wo, none).mean()
    whole = _specular(detail.perturb_normal(P, N, dents, None), wo, none).mean()
    assert whole < 0.85 * smooth  # the relief matters here
    for r, every_band in ((0.05, True), (2.5e-3, False)):
        f = detail.filtered_normal(P, N, dents, None, np.full(len(P), r))
        assert np.allclose(f.N, N) == every_band
        assert _specular(f.N, wo, f.slope_var).mean() == pytest.approx(whole, rel=0.06), r
        if every_band:  # the variance is what makes it so
            assert _specular(f.N, wo, none).mean() != pytest.approx(whole, rel=0.06)


def test_scratches_stay_whole_under_any_footprint():
    """Their slopes are not Gaussian (flat between grooves): filtering them is wrong."""
    P, N = _plane(5000)
    f = detail.filtered_normal(P, N, None, SCRATCHES, np.full(len(P), 1.0))
    np.testing.assert_array_equal(f.N, detail.perturb_normal(P, N, None, SCRATCHES))
    assert np.all(f.slope_var == 0)


@pytest.mark.parametrize("which", ["dents", "scratches", "both", "both filtered"])
def test_the_relief_kernel_is_the_numpy_definition(which):
    """`relief_kernel` (one compiled pass) against `detail._bumped_numpy`, normals tilted
    every way, some parallel to the scratches' direction (the tangent's fallback)."""
    k = 20000
    P = np.c_[RNG.uniform(-0.5, 0.5, k), RNG.normal(0, 0.01, k), RNG.uniform(-0.5, 0.5, k)]
    N = np.tile([0.0, 1.0, 0.0], (k, 1)) + 0.4 * RNG.normal(size=(k, 3))
    N[:200] = SCRATCHES["direction"]
    dents = DENTS if which != "scratches" else None
    scratches = SCRATCHES if which != "dents" else None
    footprint = RNG.uniform(0, 0.02, k) if which == "both filtered" else None
    fast = detail._bumped(P, N, dents, scratches, footprint)
    ref = detail._bumped_numpy(P, N, dents, scratches, footprint)
    np.testing.assert_allclose(fast.N, ref.N, rtol=0, atol=1e-10)
    # the variance left out, summed band by band (numpy's matmul sums in its own order)
    np.testing.assert_allclose(fast.slope_var, ref.slope_var, rtol=1e-14, atol=0)
    N32 = N.astype(np.float32)  # float32 normals come back float32, as the definition's
    f32 = detail.perturb_normal(P, N32, dents, scratches)
    ref32 = detail._bumped_numpy(P, N32, dents, scratches, None).N
    assert f32.dtype == ref32.dtype == np.float32
    np.testing.assert_allclose(f32, ref32, rtol=0, atol=1e-6)


def test_bumping_rows_in_place_is_the_gathered_bump():
    """`detail.bump_rows` (one material's rows of a shading call's arrays, read and written
    in place) gives those rows what `filtered_normal` of them gathered gives, footprint
    and all, and leaves every other row as it was."""
    k = 5000
    P = np.c_[RNG.uniform(-0.5, 0.5, k), RNG.normal(0, 0.01, k), RNG.uniform(-0.5, 0.5, k)]
    N = np.tile([0.0, 1.0, 0.0], (k, 1)) + 0.3 * RNG.normal(size=(k, 3))
    footprint = RNG.uniform(0, 0.02, k)
    rows = np.flatnonzero(RNG.random(k) < 0.4)
    N_out, var_out = np.full((k, 3), 7.0), np.full(k, 7.0)
    detail.bump_rows(P, N, rows, DENTS, SCRATCHES, footprint, N_out, var_out)
    want = detail.filtered_normal(P[rows], N[rows], DENTS, SCRATCHES, footprint[rows])
    np.testing.assert_array_equal(N_out[rows], want.N)
    np.testing.assert_array_equal(var_out[rows], want.slope_var)
    others = np.setdiff1d(np.arange(k), rows)
    assert np.all(N_out[others] == 7.0) and np.all(var_out[others] == 7.0)
    assert (var_out[rows] > 0).mean() > 0.9  # the footprint filtered something out
