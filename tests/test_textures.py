"""Noise, surface detail and textures: ranges, continuity, determinism, known values."""

import numpy as np
import pytest
from PIL import Image

from bake.errors import SceneError
from bake.scene import detail, noise
from bake.scene.textures import TEXTURES, evaluate_texture, texture_defaults

RNG = np.random.default_rng(1234)
P3 = RNG.uniform(-40, 40, (20000, 3))
P2 = P3[:, :2].copy()
LUMA = np.array([0.2126, 0.7152, 0.0722])


def fd_gradient(f, p, eps=1e-5):
    return np.stack([(f(p + eps * e) - f(p - eps * e)) / (2 * eps) for e in np.eye(p.shape[1])],
                    -1)


def highpass_contrast(rgb, cut):
    """Std of luminance above `cut` cycles per scan, relative to the mean luminance."""
    lum = rgb @ LUMA
    spec = np.fft.rfft(lum - lum.mean())
    spec[:cut] = 0
    return np.fft.irfft(spec, len(lum)).std() / lum.mean()


# ---- noise -------------------------------------------------------------------------

@pytest.mark.parametrize("fn,p", [(noise.noise2, P2), (noise.noise3, P3),
                                  (noise.fbm2, P2), (noise.fbm3, P3)])
def test_noise_range_spread_and_lattice_zeros(fn, p):
    v = fn(p, seed=5)
    assert v.dtype == np.float64 and v.shape == (len(p),)
    assert np.abs(v).max() <= 1.0 and v.std() > 0.1
    if fn in (noise.noise2, noise.noise3):
        np.testing.assert_allclose(fn(np.round(p[:100]), seed=5), 0.0, atol=1e-12)


@pytest.mark.parametrize("fn,p", [(noise.noise2, P2), (noise.noise3, P3), (noise.fbm3, P3)])
def test_noise_is_continuous(fn, p):
    step = 1e-4 * RNG.normal(size=p.shape)
    diff = np.abs(fn(p + step) - fn(p))
    # Lipschitz with a modest constant (a few per lattice unit per octave)
    assert (diff <= 20 * np.linalg.norm(step, axis=1)).all()


def test_noise_deterministic_and_seeded():
    np.testing.assert_array_equal(noise.fbm3(P3, seed=1), noise.fbm3(P3, seed=1))
    assert np.abs(noise.noise3(P3, seed=1) - noise.noise3(P3, seed=2)).mean() > 0.05
    # batching does not change values
    np.testing.assert_array_equal(noise.noise3(P3[:7], seed=1), noise.noise3(P3, seed=1)[:7])
    # shape is kept
    assert noise.noise3(P3.reshape(100, 200, 3)).shape == (100, 200)


def test_analytic_gradients_match_finite_differences():
    p = P3[:500]
    v, g = noise.noise3_grad(p, seed=9)
    np.testing.assert_array_equal(v, noise.noise3(p, seed=9))
    np.testing.assert_allclose(g, fd_gradient(lambda x: noise.noise3(x, seed=9), p), atol=1e-6)
    v, g = noise.fbm3_grad(p, octaves=4, seed=9)
    np.testing.assert_allclose(v, noise.fbm3(p, octaves=4, seed=9))
    fd = fd_gradient(lambda x: noise.fbm3(x, octaves=4, seed=9), p)
    np.testing.assert_allclose(g, fd, atol=1e-5)


@pytest.mark.parametrize("fn,p", [(noise.worley2, P2), (noise.worley3, P3)])
def test_worley_is_a_distance_field(fn, p):
    f1, f2, rnd = fn(p, seed=3)
    assert (f1 >= 0).all() and (f2 >= f1).all() and f1.max() < np.sqrt(p.shape[1])
    assert (rnd >= 0).all() and (rnd < 1).all() and abs(rnd.mean() - 0.5) < 0.02
    # distance to the nearest of a point set is 1-Lipschitz
    step = 1e-3 * RNG.normal(size=p.shape)
    g1, _, _ = fn(p + step, seed=3)
    assert (np.abs(g1 - f1) <= np.linalg.norm(step, axis=1) + 1e-12).all()
    assert np.abs(fn(p, seed=4)[0] - f1).mean() > 0.05


def test_cell_random_uniform_and_independent_channels():
    cells = np.stack(np.meshgrid(np.arange(-50, 50), np.arange(-50, 50)), -1).reshape(-1, 2)
    a, b = noise.cell_random(cells, 0, 0), noise.cell_random(cells, 0, 1)
    assert abs(a.mean() - 0.5) < 0.01 and abs(a.std() - np.sqrt(1 / 12)) < 0.01
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.03


# ---- surface detail ----------------------------------------------------------------

def _surface(n=4000):
    N = RNG.normal(size=(n, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    P = RNG.uniform(-0.5, 0.5, (n, 3))
    return P, N


def test_perturb_normal_identity_without_detail():
    P, N = _surface()
    N32 = N.astype(np.float32)
    out = detail.perturb_normal(P, N32, None, None)
    assert out.dtype == np.float32 and out is not N32
    np.testing.assert_array_equal(out, N32)


@pytest.mark.parametrize("dents,scratches", [
    ({}, None), (None, {}), ({}, {}),
    (dict(amplitude=0.05, scale=0.01), dict(depth=50.0)),  # absurd: must be clamped
    (None, dict(direction=[0.0, 0.0, 1.0], density=2000.0)),
])
def test_perturb_normal_unit_finite_in_hemisphere(dents, scratches):
    P, N = _surface()
    N[:10] = [0.0, 0.0, 1.0]  # direction parallel to N for the z-scratch case
    out = detail.perturb_normal(P, N, dents, scratches)
    assert np.isfinite(out).all()
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-6)
    cos = np.einsum("ij,ij->i", out, N)
    assert cos.min() >= np.cos(np.radians(detail.MAX_TILT_DEG)) - 1e-6
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).mean() > 0.5  # it does tilt
    np.testing.assert_array_equal(out, detail.perturb_normal(P, N, dents, scratches))


def test_scratches_tilt_across_their_direction():
    n = 20000
    P = np.c_[RNG.uniform(-1, 1, n), np.zeros(n), RNG.uniform(-1, 1, n)]
    N = np.tile([0.0, 1.0, 0.0], (n, 1))
    out = detail.perturb_normal(P, N, None, dict(direction=[1.0, 0.0, 0.0]))
    # grooves run along X, so normals lean in Z far more than in X
    assert np.abs(out[:, 2]).mean() > 5 * np.abs(out[:, 0]).mean()
    tilt = np.degrees(np.arccos(out[:, 1]))
    assert 2.0 < tilt.mean() < 20.0  # documented default: ~8.5 degrees RMS


def test_dent_height_bounds_and_gradient():
    P, _ = _surface(2000)
    h = detail.dent_height(P, **detail.DENT_DEFAULTS)
    assert h.shape == (2000,) and np.abs(h).max() <= detail.DENT_DEFAULTS["amplitude"]
    assert h.std() > 1e-4
    g = detail.dent_gradient(P, **detail.DENT_DEFAULTS)
    fd = fd_gradient(lambda x: detail.dent_height(x, **detail.DENT_DEFAULTS), P, eps=1e-6)
    np.testing.assert_allclose(g, fd, atol=1e-6)
    assert not np.allclose(h, detail.dent_height(P, 0.002, 0.05, seed=1))


def test_perturb_normal_rejects_unknown_keys():
    P, N = _surface(10)
    with pytest.raises(ValueError, match="amplitud"):
        detail.perturb_normal(P, N, dict(amplitud=0.1), None)


# ---- textures ----------------------------------------------------------------------

def _samples(n=5000):
    return RNG.uniform(0, 1, (n, 2)), RNG.uniform(-0.3, 0.3, (n, 3))


@pytest.mark.parametrize("kind", [k for k in TEXTURES if k != "image"])
def test_texture_defaults_are_finite_bounded_deterministic(kind):
    uv, P = _samples()
    rgb = evaluate_texture(kind, {}, uv, P)
    assert rgb.dtype == np.float32 and rgb.shape == (len(uv), 3)
    assert np.isfinite(rgb).all() and rgb.min() >= 0.0 and rgb.max() <= 2.0
    np.testing.assert_array_equal(rgb, evaluate_texture(kind, {}, uv, P))
    if "seed" in texture_defaults(kind):
        assert not np.array_equal(rgb, evaluate_texture(kind, {"seed": 1}, uv, P))


def test_texture_defaults_and_errors():
    d = texture_defaults("tiles")
    d["color"][0] = 99.0
    assert texture_defaults("tiles")["color"][0] != 99.0  # a copy
    assert set(texture_defaults("image")) == {"file", "scale", "srgb"}
    uv, P = _samples(4)
    with pytest.raises(SceneError, match="marble"):
        evaluate_texture("marble", {}, uv, P)
    with pytest.raises(SceneError, match="colour"):
        evaluate_texture("constant", {"colour": [1, 0, 0]}, uv, P)


def test_constant_and_checker_values():
    uv = np.array([[0.01, 0.01], [0.13, 0.01], [0.13, 0.13], [0.26, 0.01]])
    np.testing.assert_allclose(evaluate_texture("constant", {"color": [1, 0.5, 0]}, uv,
                                                np.zeros((4, 3))), [[1, 0.5, 0]] * 4)
    c = evaluate_texture("checker", dict(scale=8.0, color_a=[1, 1, 1], color_b=[0, 0, 0]), uv,
                         np.zeros((4, 3)))
    np.testing.assert_allclose(c[:, 0], [1, 0, 1, 1])


def test_tiles_grout_at_borders_tile_inside():
    p = dict(tile_size=0.1, grout_width=0.01, color=[0.8, 0.8, 0.8], color_variation=0.1,
             grout_color=[0.2, 0.2, 0.2], seed=0)
    k = np.arange(1, 9)
    border = np.c_[k * 0.1, (k + 0.5) * 0.1]  # on vertical grout lines, mid-tile in v
    centre = np.c_[(k + 0.5) * 0.1, (k + 0.5) * 0.1]
    g = evaluate_texture("tiles", p, border, np.zeros((8, 3))) @ LUMA
    t = evaluate_texture("tiles", p, centre, np.zeros((8, 3))) @ LUMA
    assert (np.abs(g - 0.2) < 0.1).all() and (np.abs(t - 0.8) < 0.3).all()
    assert t.std() > 0.01  # per-tile colour jitter


def test_tiles_and_spots_have_high_frequency_detail():
    n = 2048
    # inside one tile (no grout): content above 10 cycles per tile
    u = np.linspace(0.11, 0.19, n)
    tiles = evaluate_texture("tiles", {}, np.c_[u, np.full(n, 0.155)], np.zeros((n, 3)))
    assert highpass_contrast(tiles, cut=8) > 0.02
    # potato skin along 5 cm: content above 400 cycles per metre (features < 2.5 mm)
    x = np.linspace(0.0, 0.05, n)
    P = np.c_[x, np.full(n, 0.003), np.full(n, 0.007)]
    spots = evaluate_texture("spots", {}, np.zeros((n, 2)), P)
    assert highpass_contrast(spots, cut=20) > 0.02
    flat = evaluate_texture("constant", {}, np.zeros((n, 2)), P)
    assert highpass_contrast(flat, cut=20) < 1e-6


def _srgb_decode(c):
    c = np.asarray(c, float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def test_image_texture_bilinear_wrap_and_orientation(tmp_path):
    px = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [128, 128, 128]],
                   [[10, 20, 30], [200, 100, 50], [0, 0, 0], [255, 255, 255]],
                   [[60, 60, 60], [90, 0, 90], [0, 90, 90], [30, 200, 250]]], np.uint8)
    Image.fromarray(px).save(tmp_path / "t.png")
    h, w = px.shape[:2]
    lin = _srgb_decode(px)
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    # pixel centres; v = 0 is the bottom row of the image
    uv = np.c_[(cols.ravel() + 0.5) / w, 1.0 - (rows.ravel() + 0.5) / h]
    P = np.zeros((len(uv), 3))
    got = evaluate_texture("image", {"file": "t.png"}, uv, P, base_dir=tmp_path)
    np.testing.assert_allclose(got, lin.reshape(-1, 3), atol=1e-6)
    # halfway between two horizontal neighbours -> the mean of their linear values
    mid = evaluate_texture("image", {"file": "t.png"}, [[1.0 / w, 1 - 0.5 / h]], P[:1],
                           base_dir=tmp_path)
    np.testing.assert_allclose(mid[0], 0.5 * (lin[0, 0] + lin[0, 1]), atol=1e-6)
    # wrap: u = 0 mixes the first and last column; whole-number shifts change nothing
    edge = evaluate_texture("image", {"file": "t.png"}, [[0.0, 1 - 0.5 / h]], P[:1],
                            base_dir=tmp_path)
    np.testing.assert_allclose(edge[0], 0.5 * (lin[0, 0] + lin[0, -1]), atol=1e-6)
    shifted = evaluate_texture("image", {"file": "t.png"}, uv + [2.0, -3.0], P,
                               base_dir=tmp_path)
    np.testing.assert_allclose(shifted, got, atol=1e-5)
    raw = evaluate_texture("image", {"file": "t.png", "srgb": False}, uv, P, base_dir=tmp_path)
    np.testing.assert_allclose(raw, px.reshape(-1, 3) / 255.0, atol=1e-6)
    with pytest.raises(SceneError, match="not found"):
        evaluate_texture("image", {"file": "missing.png"}, uv, P, base_dir=tmp_path)
