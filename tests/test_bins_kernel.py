"""The one-pass binned read (`bake.cache.kernels.lookup_bins_kernel`, reached through
`lookup(bm, P, r, N=...)`) against the definition it replaced: a Python loop reading each
normal bin with the plain filtered read and weighting it in numpy (kept here, as it was, as
the reference). Also the bin weights against their former numpy definition, and how the
bins are packed (once, one array, no duplicate bricks)."""

from __future__ import annotations

import numpy as np
import pytest

from bake.cache.brickmap import build_brickmap, lookup
from bake.cache.cachefile import load_brickmap, save_brickmap
from bake.cache.normal_bins import AXES, READ_FLOOR, bin_weights, normal_weights, read_weights


# ---------------------------------------------------------------------------------------
# The reference: the numpy/Python binned read as it was before the kernel
# ---------------------------------------------------------------------------------------
def reference_bin_weights(N):
    """(n, 6) bin weights: max(0, N . a_k)^2 normalised; 1/6 each where that fails."""
    N = np.asarray(N, dtype=np.float64).reshape(-1, 3)
    with np.errstate(invalid="ignore", over="ignore"):  # NaN or inf components: 1/6 each
        w = np.maximum(N @ AXES.T, 0.0) ** 2
    total = w.sum(axis=1, keepdims=True)
    good = np.isfinite(total) & (total > 0)
    return np.where(good, w / np.where(good, total, 1.0), 1.0 / 6.0)


def reference_read_weights(N):
    """(n, 6) the read's weights: the bin weights less READ_FLOOR, clamped, renormalised."""
    v = np.maximum(reference_bin_weights(N) - READ_FLOOR, 0.0)
    return v / v.sum(axis=1, keepdims=True)


def reference_lookup_bins(bm, P, r, N):
    """Each bin read on its own by the plain read, weighted by v_k(N) * coverage_k."""
    bins = bm.bins
    P = np.asarray(P, dtype=np.float64)
    lead = P.shape[:-1]
    flat = P.reshape(-1, 3)
    n = flat.shape[0]
    r = np.asarray(r, dtype=np.float64)
    r = np.broadcast_to(r.reshape(1) if r.size == 1 else r.reshape(-1), (n,))
    w = reference_read_weights(np.broadcast_to(np.asarray(N, np.float64).reshape(-1, 3), (n, 3)))
    C = bins[0].channels
    num = np.zeros((n, C))
    den = np.zeros(n)
    for k, m in enumerate(bins):
        sel = np.flatnonzero(w[:, k] > 0)
        if not len(sel) or not any(m.brick_counts()):
            continue
        rgb, cov = lookup(m, flat[sel], np.ascontiguousarray(r[sel]))  # a bin has no bins
        wk = w[sel, k] * cov
        num[sel] += wk[:, None] * rgb
        den[sel] += wk
    rgb = np.where(den[:, None] > 0, num / np.where(den > 0, den, 1.0)[:, None], 0.0)
    return (rgb.astype(np.float32).reshape(*lead, C),
            np.minimum(den, 1.0).astype(np.float32).reshape(lead))


# ---------------------------------------------------------------------------------------
# Maps and queries
# ---------------------------------------------------------------------------------------
def scene_points(n, rng, channels=3):
    """A sphere (normals in every direction) and the three walls of a corner (facing +X, +Y
    and +Z), with a radiance that varies along x; returns P, N, radiance."""
    k = n // 4
    u = rng.normal(size=(k, 3))
    N_s = u / np.linalg.norm(u, axis=1, keepdims=True)
    parts, normals = [0.3 * N_s], [N_s]
    for axis in range(3):
        p = rng.uniform(-0.8, 0.8, (k, 3))
        p[:, axis] = -0.8
        parts.append(p)
        normals.append(np.tile(np.eye(3)[axis], (k, 1)))
    P, N = np.concatenate(parts), np.concatenate(normals)
    rad = 0.5 + 0.5 * np.sin(P[:, :1] * np.arange(7, 7 + 4 * channels, 4)[None, :channels])
    return P, N, rad


@pytest.fixture(scope="module")
def binned():
    rng = np.random.default_rng(3)
    P, N, rad = scene_points(40000, rng)
    # Coarser dicing on half the points: their finer reads fall back to parent levels.
    size = np.where(P[:, 0] > 0, 0.08, 0.02)
    return build_brickmap(P, np.full(len(P), 2e-5), rad, 0.02, normals=N, normal_bins=6,
                          point_size=size), P, N


def queries(bm, P, N, n, rng):
    """Points on and off the surfaces, outside the cube and NaN; radii from 0 and below the
    finest voxel to inf and NaN; normals of every kind (the surfaces', random, tilted,
    zero, NaN, inf, tiny)."""
    pick = rng.integers(0, len(P), n)
    Q = P[pick] + rng.normal(0, 0.01, (n, 3))
    Q[: n // 10] = bm.origin + rng.uniform(-0.2, 1.2, (n // 10, 3)) * bm.size  # some outside
    Q[n // 10 : n // 10 + 5] = np.nan
    Q[n // 10 + 5 : n // 10 + 10] = bm.origin  # the cube's corners and faces
    Q[n // 10 + 10 : n // 10 + 15] = bm.origin + bm.size
    r = np.exp(rng.uniform(np.log(bm.voxel_size(bm.depth) / 4), np.log(bm.size), n))
    r[:40] = [0.0, np.inf, np.nan, -1.0, 1e-300, 1e300, bm.voxel_size(1), bm.voxel_size(0)] * 5
    rng.shuffle(r)
    M = N[pick] + rng.normal(0, 0.3, (n, 3)) * (rng.random((n, 1)) < 0.5)
    bad = rng.choice(n, 60, replace=False)
    M[bad[:10]] = 0.0
    M[bad[10:20]] = [np.nan, 0.0, 1.0]
    M[bad[20:30]] = [np.inf, 0.0, 0.0]
    M[bad[30:40]] = [0.0, -np.inf, np.nan]
    M[bad[40:50]] = [1e-30, -2e-30, -1e-25]
    M[bad[50:60]] = [1e200, 1e200, 0.0]  # squares overflow: 1/6 each, as before
    return Q, r, M


def assert_float32_equal(a, b):
    """Equal to float32 rounding: within one unit in the last place."""
    assert a.shape == b.shape and a.dtype == b.dtype == np.float32
    np.testing.assert_array_max_ulp(a, b, maxulp=1)


# ---------------------------------------------------------------------------------------
# Tests
# ---------------------------------------------------------------------------------------
def test_bin_weights_equal_their_numpy_definition():
    rng = np.random.default_rng(0)
    N = np.concatenate([
        rng.normal(size=(2000, 3)),
        rng.normal(size=(200, 3)) * 1e-160,  # squares underflow to a zero sum: 1/6 each
        rng.normal(size=(200, 3)) * 1e160,  # ...or overflow: 1/6 each
        np.eye(3), -np.eye(3), AXES,
        [[0, 0, 0], [-0.0, 0, 0], [np.nan, 0, 1], [np.inf, 0, 0], [-np.inf, 1, 0],
         [np.nan, np.nan, np.nan], [1e-30, -2e-30, -1e-25], [0, 0, 1e-25], [5e-324, 0, 0]]])
    w = bin_weights(N)
    np.testing.assert_array_equal(w, reference_bin_weights(N))
    # The register_jitable function runs as plain Python too, with the same numbers.
    for row in N[::97]:
        assert normal_weights(*map(float, row)) == tuple(bin_weights(row)[0])
    # ...and its bins are AXES's, in order.
    for k, a in enumerate(AXES):
        assert normal_weights(*a) == tuple(np.eye(6)[k])


def test_read_weights_skip_the_bins_barely_leant_into_and_stay_continuous():
    """The read's weights (`read_weights`): their numpy definition; a nearly axis-aligned
    normal reads one bin (the splat's weights touch three); and they are continuous in N:
    along a fine path of normals through every octant no weight jumps."""
    rng = np.random.default_rng(4)
    N = np.concatenate([rng.normal(size=(2000, 3)), [[0, 0, 0], [np.nan, 0, 1], [-1e-5, 1, 1e-4]]])
    v = np.array([read_weights(*map(float, row)) for row in N])
    np.testing.assert_allclose(v, reference_read_weights(N), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(v.sum(axis=1), 1.0, rtol=1e-12)
    assert (bin_weights(N[-1:]) > 0).sum() == 3 and (v[-1] > 0).sum() == 1
    t = np.linspace(0.0, 4 * np.pi, 200001)[:, None]
    path = np.hstack([np.cos(t), np.sin(1.3 * t), np.cos(0.7 * t + 0.4)])
    w = np.array([read_weights(*row) for row in path[::10]])
    assert np.abs(np.diff(w, axis=0)).max() < 0.02  # steps of 0.0006 rad: no jumps


def test_binned_read_equals_the_per_bin_python_read(binned):
    bm, P, N = binned
    assert bm.bins
    rng = np.random.default_rng(1)
    Q, r, M = queries(bm, P, N, 30000, rng)
    rgb, cov = lookup(bm, Q, r, N=M)
    ref_rgb, ref_cov = reference_lookup_bins(bm, Q, r, M)
    assert_float32_equal(rgb, ref_rgb)
    assert_float32_equal(cov, ref_cov)
    # The queries reach every case: covered and not, outside, a blend of bins.
    assert (cov > 0.99).mean() > 0.3 and (cov == 0).mean() > 0.05
    assert ((bin_weights(M) > 0).sum(axis=1) >= 2).mean() > 0.3
    plain, _ = lookup(bm, Q, r)
    assert np.abs(plain - rgb).max() > 0.05  # the bins change the answer here


def test_binned_read_shares_r_and_n_and_keeps_the_lead_shape(binned):
    bm, P, N = binned
    rng = np.random.default_rng(2)
    Q, r, M = queries(bm, P, N, 600, rng)
    Q = Q.reshape(20, 30, 3)
    for rr, MM in ((r.reshape(20, 30), M.reshape(20, 30, 3)), (0.05, [0.0, 1.0, 0.0]),
                   (np.float32(0.01), np.array([[0.3, -0.2, 0.9]])), (r.reshape(20, 30), M)):
        rgb, cov = lookup(bm, Q, rr, N=MM)
        assert rgb.shape == (20, 30, 3) and cov.shape == (20, 30)
        ref_rgb, ref_cov = reference_lookup_bins(bm, Q, rr, MM)
        assert_float32_equal(rgb, ref_rgb)
        assert_float32_equal(cov, ref_cov)
    assert lookup(bm, np.zeros((0, 3)), 0.1, N=np.zeros((0, 3)))[0].shape == (0, 3)
    with pytest.raises(ValueError):
        lookup(bm, Q, 0.1, N=np.ones((7, 3)))


@pytest.mark.parametrize("channels", [1, 4])
def test_binned_read_other_channel_counts_and_an_empty_bin(channels):
    rng = np.random.default_rng(4)
    P, N, rad = scene_points(8000, rng, channels)
    keep = N[:, 2] >= 0  # nothing faces -Z: that bin stores no brick
    bm = build_brickmap(P[keep], np.full(keep.sum(), 1e-4), rad[keep], 0.03,
                        normals=N[keep], normal_bins=6)
    assert sum(bm.bins[5].brick_counts()) == 0
    Q, r, M = queries(bm, P, N, 5000, rng)
    rgb, cov = lookup(bm, Q, r, N=M)
    ref_rgb, ref_cov = reference_lookup_bins(bm, Q, r, M)
    assert rgb.shape == (5000, channels)
    assert_float32_equal(rgb, ref_rgb)
    assert_float32_equal(cov, ref_cov)


def test_bins_are_packed_once_into_one_array(binned, tmp_path):
    """Built: the bins' bricks are copied into one array and each bin's levels are views of
    it (no brick held twice). Loaded: the file's one array is used as it is, for the plain
    map and the bins alike."""
    bm, P, N = binned
    packed = bm._bins.data
    assert packed.shape[0] == sum(sum(m.brick_counts()) for m in bm.bins) * 512
    for m in bm.bins:
        assert np.shares_memory(m._data, packed)
        for lv in m.levels:
            assert lv.data.base is packed.base
    save_brickmap(tmp_path / "b.rcb", bm)
    back = load_brickmap(tmp_path / "b.rcb")
    file_array = back._data.base
    assert back._bins.data.base is file_array
    for m in back.bins:
        assert m._data.base is file_array
    Q, r, M = queries(bm, P, N, 3000, np.random.default_rng(5))
    for a, b in zip(lookup(bm, Q, r, N=M), lookup(back, Q, r, N=M), strict=True):
        assert np.array_equal(a, b)


def test_attaching_bins_checks_and_packs_them(binned):
    bm, P, N = binned
    m = build_brickmap(P[:500], np.full(500, 1e-4), np.ones((500, 3)), 0.05,
                       cube=(bm.origin, bm.size))
    other = build_brickmap(P[:500], np.full(500, 1e-4), np.ones((500, 3)), 0.05)
    two = build_brickmap(P[:500], np.full(500, 1e-4), np.ones((500, 2)), 0.05,
                         cube=(bm.origin, bm.size))
    for bad in ([m] * 5, [m] * 5 + [other], [m] * 5 + [two], [m] * 5 + ["x"]):
        with pytest.raises(ValueError):
            m.bins = bad
        assert m.bins is None and m._bins is None  # unchanged by a refused attach
    m.bins = [build_brickmap(P[:500], np.full(500, 1e-4), np.ones((500, 3)), 0.05,
                             cube=(bm.origin, bm.size)) for _ in range(6)]
    q = P[:50]
    np.testing.assert_allclose(lookup(m, q, 0.1, N=N[:50])[0], 1.0, rtol=1e-5)
    m.bins = None
    assert m._bins is None


def test_a_binned_maps_plain_map_is_the_plain_build_of_its_points(binned):
    """A binned build's plain map is its bins' sum (`brickmap.plain_of_bins`), not a
    seventh splat: voxel for voxel it holds what a build of the same points without bins
    holds (the bins split each point's area by weights summing to one), to float32
    rounding of the summation order, with the same bricks at every level; so do its reads."""
    bm, P, N = binned
    rng = np.random.default_rng(3)
    P2, N2, rad = scene_points(40000, rng)  # the fixture's points again
    assert np.array_equal(P2, P)
    size = np.where(P[:, 0] > 0, 0.08, 0.02)
    plain = build_brickmap(P, np.full(len(P), 2e-5), rad, 0.02, point_size=size)
    assert np.array_equal(plain.origin, bm.origin) and plain.size == bm.size
    assert plain.depth == bm.depth
    for a, b in zip(plain.levels, bm.levels, strict=True):
        assert np.array_equal(a.keys, b.keys)
        scale = float(np.abs(a.data).max())
        np.testing.assert_allclose(b.data, a.data, rtol=1e-5, atol=1e-6 * scale)
    Q, r, _ = queries(bm, P, N, 4000, rng)
    want, want_cov = lookup(plain, Q, r)
    got, got_cov = lookup(bm, Q, r)  # no normals: the plain map's read
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(got_cov, want_cov, rtol=1e-5, atol=1e-6)


def test_binned_read_with_a_level_seed_averages_to_the_blend(binned):
    """Stochastic level selection in the binned read (`lookup(..., level_seed=)`): the same
    seed gives the same reads, and over seeds they average to the blended read."""
    bm, P, N = binned
    rng = np.random.default_rng(8)
    Q, r, M = queries(bm, P, N, 300, rng)
    ok = np.isfinite(Q).all(axis=1) & np.isfinite(r) & (r > 0)
    Q, r, M = Q[ok], r[ok], M[ok]
    blend, cov = lookup(bm, Q, r, N=M)
    a = lookup(bm, Q, r, N=M, level_seed=3)[0]
    np.testing.assert_array_equal(a, lookup(bm, Q, r, N=M, level_seed=3)[0])
    assert not np.array_equal(a, blend)
    mean = np.mean([lookup(bm, Q, r, N=M, level_seed=s)[0] for s in range(300)], axis=0)
    scale = np.abs(blend).max()
    np.testing.assert_allclose(mean, blend, atol=0.05 * scale)
