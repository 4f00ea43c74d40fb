"""Lobe-guided smoothing of the cached reflection term (`preview.smoothing`): against the
a-trous cascade computed independently where every weight is 1, exactness on constants and
per object, the tests that stop it (mirror direction, footprint, eligibility), and that it
lowers a 16-sample cached render's error against the traced reference without moving its
mean."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import convolve

from bake.render.geometry import Surface
from bake.render.lobes import Lobe
from preview.metrics import rmse
from preview.reflect import render
from preview.smoothing import KR, LEVELS, smooth

W, H = 40, 30
B3 = np.array([1, 4, 6, 4, 1]) / 16.0


def _plane(width=W, height=H, obj=None, R=None, theta_deg=12.0):
    """Every pixel of a width x height image on the plane y = 0 (1 mm apart), facing up,
    with a cone lobe of `theta_deg` around R (default straight up)."""
    n = width * height
    ys, xs = np.divmod(np.arange(n), width)
    P = np.stack([1e-3 * xs, np.zeros(n), 1e-3 * ys], axis=1)
    up = np.tile([0.0, 1.0, 0.0], (n, 1))
    obj = np.zeros(n, np.int32) if obj is None else np.asarray(obj, np.int32)
    surf = Surface(P, up.copy(), up.copy(), np.zeros((n, 2)), obj)
    R = up.copy() if R is None else np.asarray(R, np.float64)
    lobe = Lobe(R, np.zeros(n, bool), np.full(n, np.radians(theta_deg)), np.zeros(n),
                np.ones(n))
    return np.arange(n), surf, lobe


def _cascade(image, levels):
    """The a-trous cascade with every weight 1: B3 with holes of 1, 2, 4.. pixels, each pass
    normalised over the taps that fall inside the image (as the filter normalises)."""
    out = image.copy()
    inside = np.ones(image.shape[:2])
    for level in range(levels):
        step = 1 << level
        k1 = np.zeros(4 * step + 1)
        k1[::step] = B3
        k2 = np.outer(k1, k1)
        den = convolve(inside, k2, mode="constant")
        out = np.stack([convolve(out[..., c], k2, mode="constant") / den for c in range(3)],
                       axis=-1)
    return out


def test_with_every_weight_one_it_is_the_a_trous_cascade():
    """All misses (no footprint limit) and one mirror direction: every weight is 1, so the
    filter is the plain B3 cascade, computed here with scipy."""
    rng = np.random.default_rng(1)
    rpix, surf, lobe = _plane()
    values = rng.random((len(rpix), 3))
    out = smooth(values, rpix, W, H, surf, lobe, np.full(len(rpix), np.inf))
    expect = _cascade(values.reshape(H, W, 3), LEVELS).reshape(-1, 3)
    # float32 planes: 3.3e-7 here; a weight off by one tap would be 1e-2
    np.testing.assert_allclose(out, expect, rtol=1e-5, atol=1e-6)


def test_noise_falls_by_the_cascades_sum_of_squares_and_the_mean_stays():
    rng = np.random.default_rng(2)
    rpix, surf, lobe = _plane(80, 80)
    values = 0.5 + 0.1 * rng.standard_normal((len(rpix), 3))
    out = smooth(values, rpix, 80, 80, surf, lobe, np.full(len(rpix), np.inf))
    impulse = np.zeros((80, 80, 3))
    impulse[40, 40] = 1.0
    factor = (_cascade(impulse, LEVELS) ** 2).sum() / 3  # the variance a pixel keeps
    inner = out.reshape(80, 80, 3)[15:65, 15:65]
    assert abs(inner.mean() - 0.5) < 0.005
    assert inner.var() == pytest.approx(0.01 * factor, rel=0.5)
    assert inner.var() < 0.05 * values.var()


def test_a_constant_reads_back_exactly_and_objects_do_not_mix():
    """Two objects, each of one radiance, mirror directions and footprints of every kind: the
    weights are normalised and never cross an object."""
    rng = np.random.default_rng(3)
    obj = (np.arange(W * H) % W >= W // 2).astype(np.int32)
    R = rng.normal([0.0, 1.0, 0.0], 0.05, (W * H, 3))
    R /= np.linalg.norm(R, axis=1, keepdims=True)
    rpix, surf, lobe = _plane(obj=obj, R=R)
    values = np.where(obj[:, None] == 0, [0.2, 0.3, 0.4], [5.0, 6.0, 7.0])
    nearest = rng.uniform(0.01, 1.0, len(rpix))
    out = smooth(values, rpix, W, H, surf, lobe, nearest)
    np.testing.assert_allclose(out, values, rtol=1e-5)  # float32 sums: 4.4e-7 here


def test_mirror_directions_apart_by_much_more_than_the_tolerance_do_not_mix():
    """Left half straight up, right half 10 KR lobe widths away: each half keeps its own
    value, as if the other were not there; the same tilt at a tenth of the tolerance mixes
    them."""
    t = np.tan(np.radians(12.0))
    right = np.arange(W * H) % W >= W // 2
    values = np.where(right[:, None], 1.0, 0.0) * np.ones(3)
    for tilt, mixes in ((10 * KR * t, False), (0.1 * KR * t, True)):
        R = np.tile([0.0, 1.0, 0.0], (W * H, 1))
        R[right] = [np.sin(tilt), np.cos(tilt), 0.0]
        rpix, surf, lobe = _plane(R=R)
        out = smooth(values, rpix, W, H, surf, lobe, np.full(len(rpix), np.inf))
        moved = np.abs(out - values).max()
        assert (moved > 0.1) == mixes, (tilt, moved)


def test_footprint_and_tolerance_must_be_positive():
    rpix, surf, lobe = _plane()
    values = np.ones((len(rpix), 3))
    for bad in ({"footprint": 0.0}, {"kr": 0.0}, {"footprint": float("nan")}):
        with pytest.raises(ValueError, match="must be positive"):
            smooth(values, rpix, W, H, surf, lobe, np.full(len(rpix), np.inf), **bad)


def test_a_footprint_under_a_pixel_keeps_every_value():
    """The nearest hit so close that the lobe's footprint there is far under the 1 mm between
    pixels (a contact): nothing is averaged."""
    rng = np.random.default_rng(4)
    rpix, surf, lobe = _plane()
    values = rng.random((len(rpix), 3))
    out = smooth(values, rpix, W, H, surf, lobe, np.full(len(rpix), 1e-5))
    np.testing.assert_allclose(out, values, rtol=1e-6)


def test_pixels_that_do_not_take_part_keep_their_value_and_lend_nothing():
    rng = np.random.default_rng(5)
    rpix, surf, lobe = _plane()
    lobe.theta[::7] = 0.0  # mirror lobes: t = 0
    eligible = np.ones(len(rpix), bool)
    eligible[3::11] = False
    values = rng.random((len(rpix), 3))
    values[::7] = 1e6  # would show in every neighbour if they lent anything
    values[3::11] = -1e6
    out = smooth(values, rpix, W, H, surf, lobe, np.full(len(rpix), np.inf),
                 eligible=eligible)
    still = (lobe.theta == 0) | ~eligible
    assert np.array_equal(out[still], values[still])
    assert np.abs(out[~still]).max() < 1.0


def test_pixels_in_any_order_and_no_levels():
    rng = np.random.default_rng(6)
    rpix, surf, lobe = _plane()
    values = rng.random((len(rpix), 3))
    nearest = np.full(len(rpix), np.inf)
    order = rng.permutation(len(rpix))
    a = smooth(values, rpix, W, H, surf, lobe, nearest)
    b = smooth(values[order], rpix[order], W, H, surf.subset(order), lobe.subset(order),
               nearest[order])
    np.testing.assert_allclose(b, a[order], rtol=1e-6)
    assert np.array_equal(smooth(values, rpix, W, H, surf, lobe, nearest, levels=0), values)


def test_smoothing_lowers_the_error_and_keeps_the_mean(ball):
    """A ball on a glossy floor (contacts, silhouettes, misses) at 128x72 (at the fixture's
    64x36 a pixel is wider than most footprints), 16 samples against the traced reference at
    256: the smoothed render's RMSE is lower, its mean over seeds stays within the noise of
    where the unsmoothed one is, and the traced method does not smooth."""
    ctx, bm, _ = ball
    size = (128, 72)
    ref = render(ctx, "traced", 256, size=size, seed=99)
    m = ref.reflector
    plain = [render(ctx, "cache", 16, brickmap=bm, size=size, seed=s, smoothing=0)
             for s in range(4)]
    smoothed = [render(ctx, "cache", 16, brickmap=bm, size=size, seed=s) for s in range(4)]
    assert smoothed[0].stats["smoothing_levels"] == LEVELS
    assert smoothed[0].stats["seconds_reflect_in_smoothing"] > 0
    e_plain = np.mean([rmse(ref.image, r.image, m) for r in plain])
    e_smooth = np.mean([rmse(ref.image, r.image, m) for r in smoothed])
    assert e_smooth < 0.95 * e_plain, (e_smooth, e_plain)  # measured: 0.00250 -> 0.00228
    noise = np.sqrt(np.var([r.image for r in plain], axis=0, ddof=1)[m].mean())
    assert rmse(np.mean([r.image for r in plain], axis=0),
                np.mean([r.image for r in smoothed], axis=0), m) < 0.5 * noise
    traced = render(ctx, "traced", 2, size=size, seed=0)
    assert traced.stats["smoothing_levels"] == 0


def test_smooth_option_refuses_a_negative_count(capsys):
    from preview.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["render", "assets/potato.toml", "--method", "cache", "--samples", "4",
              "--smooth", "-1", "-o", "never.png"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.strip().splitlines()[-1].endswith(
        "argument --smooth: must be 0 or more, got -1")
