"""RMSE and FLIP on synthetic image pairs: hand-computed values and properties."""

from __future__ import annotations

import numpy as np
import pytest

from preview.metrics import errors, flip, flip_map, rmse


def gray(h, w, value):
    return np.full((h, w, 3), value, np.float32)


def test_rmse_hand_computed():
    ref = np.zeros((2, 2, 3))
    test = np.zeros((2, 2, 3))
    test[0, 0] = [1.0, 2.0, 2.0]  # squared errors 1 + 4 + 4 = 9 over 12 values
    assert rmse(ref, test) == pytest.approx(np.sqrt(9 / 12), abs=1e-12)
    mask = np.array([[True, False], [False, False]])
    assert rmse(ref, test, mask) == pytest.approx(np.sqrt(9 / 3), abs=1e-12)
    # A constant offset of c gives exactly c.
    assert rmse(gray(4, 5, 0.25), gray(4, 5, 0.75)) == pytest.approx(0.5, abs=1e-7)


def test_rmse_ignores_masked_out_pixels():
    ref, test = gray(8, 8, 0.5), gray(8, 8, 0.5)
    test[:, :4] = 100.0
    mask = np.zeros((8, 8), bool)
    mask[:, 4:] = True
    assert rmse(ref, test, mask) == 0.0
    assert rmse(ref, test) > 0


def test_rmse_symmetric():
    rng = np.random.default_rng(3)
    a, b = rng.random((6, 7, 3)), rng.random((6, 7, 3))
    assert rmse(a, b) == pytest.approx(rmse(b, a), rel=1e-12)


@pytest.fixture
def textured():
    rng = np.random.default_rng(7)
    return (0.1 + 0.6 * rng.random((40, 48, 3))).astype(np.float32)


def test_flip_identical_is_zero(textured):
    assert flip(textured, textured) == 0.0
    assert flip(textured, textured.copy(), np.ones(textured.shape[:2], bool)) == 0.0


def test_flip_grows_with_the_difference(textured):
    small = flip(textured, textured + 0.02)
    medium = flip(textured, textured + 0.1)
    large = flip(textured, textured + 0.3)
    assert 0 < small < medium < large <= 1
    # black against white: close to the largest error FLIP gives
    assert flip(gray(32, 32, 0.0), gray(32, 32, 1.0)) > 0.8


def test_flip_roughly_symmetric(textured):
    other = textured * 0.7
    a, b = flip(textured, other), flip(other, textured)
    assert a > 0 and b > 0
    assert abs(a - b) / max(a, b) < 0.25


def test_flip_ignores_masked_out_pixels(textured):
    test = textured.copy()
    test[:, :24] = 1.0 - test[:, :24]  # a large change, all of it outside the mask
    mask = np.zeros(textured.shape[:2], bool)
    mask[:, 30:] = True  # a gap wider than FLIP's filters would not matter either way
    assert flip(textured, test, mask) == 0.0
    mask[:, 20:] = True  # now the change is partly inside
    assert flip(textured, test, mask) > 0.1


def test_flip_map_shape_and_range(textured):
    m = flip_map(textured, textured + 0.1)
    assert m.shape == textured.shape[:2]
    assert m.min() >= 0 and m.max() <= 1


def test_flip_is_on_srgb_clipped_images():
    # Above 1 the sRGB encoding clips: these two HDR values look the same.
    assert flip(gray(16, 16, 2.0), gray(16, 16, 5.0)) == 0.0
    assert rmse(gray(16, 16, 2.0), gray(16, 16, 5.0)) == pytest.approx(3.0)


def test_errors_and_bad_input(textured):
    e = errors(textured, textured)
    assert e == {"rmse": 0.0, "flip": 0.0}
    with pytest.raises(ValueError):
        rmse(textured, textured[:-1])
    with pytest.raises(ValueError):
        rmse(textured, textured, np.zeros(textured.shape[:2], bool))
    with pytest.raises(ValueError):
        flip(textured, textured, np.ones((3, 3), bool))
