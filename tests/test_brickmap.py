"""Brickmap build and lookup against analytic truth and a dense pure-numpy reference."""

import itertools

import numpy as np
import pytest

from bake.cache.brickmap import BrickLevel, Brickmap, build_brickmap, lookup, lookup_level
from bake.cache.cachefile import load_brickmap, save_brickmap

UNIT = (np.zeros(3), np.ones(3))  # bounds giving the root cube [0, 1]^3 exactly
H = 1 / 256  # dicing step: divides every voxel size below, so dicing is symmetric per voxel
Z0 = 0.5 + 0.37 / 64  # plane height, off every voxel centre and boundary
DEPTH = 3  # finest voxel 1/64


def plane_points(step=H, z=Z0, lo=0.0, hi=1.0):
    g = np.arange(lo + step / 2, hi, step)
    x, y = np.meshgrid(g, g, indexing="ij")
    P = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)
    return P, np.full(x.size, step * step)


def sphere_points(n, centre=(0.5, 0.5, 0.5), radius=0.3):
    """Fibonacci sphere: near-uniform points with equal areas."""
    k = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * k / n)
    theta = np.pi * (1 + 5**0.5) * k
    d = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)
    return np.asarray(centre) + radius * d, np.full(n, 4 * np.pi * radius**2 / n)


def ramp(P):
    """Linear radiance, a different slope per channel (slope along x at most 0.6)."""
    x, y = P[:, 0], P[:, 1]
    return np.stack([0.2 + 0.6 * x, 0.9 - 0.5 * x + 0.1 * y, 0.3 + 0.4 * y], 1).astype(np.float32)


def random_plane_queries(rng, n, lo=0.25, hi=0.75):
    Q = np.empty((n, 3))
    Q[:, :2] = rng.uniform(lo, hi, (n, 2))
    Q[:, 2] = Z0
    return Q


# --------------------------------------------------------------------------------------
# Dense reference: same definitions, no bricks, no hashing, plain numpy.


def ref_grids(P, area, rad, origin, size, depth):
    """Per level a dense (n, n, n, C+1) [z, y, x, ch] grid, tent splat, border clamp."""
    C = rad.shape[1]
    grids = []
    for lvl in range(depth + 1):
        n = 8 * 2**lvl
        u = (P - origin) * (n / size) - 0.5
        i0 = np.floor(u)
        f = u - i0
        i0 = i0.astype(np.int64)
        G = np.zeros((n**3, C + 1))
        for corner in itertools.product((0, 1), repeat=3):
            w = area.astype(np.float64).copy()
            idx = []
            for ax, c in enumerate(corner):
                idx.append(np.clip(i0[:, ax] + c, 0, n - 1))
                w *= f[:, ax] if c else 1 - f[:, ax]
            flat = (idx[2] * n + idx[1]) * n + idx[0]
            for ch in range(C):
                G[:, ch] += np.bincount(flat, w * rad[:, ch], n**3)
            G[:, C] += np.bincount(flat, w, n**3)
        grids.append(G.reshape(n, n, n, C + 1))
    return grids


def ref_read_level(G, origin, size, Q):
    n = G.shape[0]
    C = G.shape[3] - 1
    u = (Q - origin) * (n / size) - 0.5
    i0 = np.floor(u)
    f = u - i0
    i0 = i0.astype(np.int64)
    S, W, cov = np.zeros((len(Q), C)), np.zeros(len(Q)), np.zeros(len(Q))
    for corner in itertools.product((0, 1), repeat=3):
        t = np.ones(len(Q))
        idx = []
        for ax, c in enumerate(corner):
            idx.append(np.clip(i0[:, ax] + c, 0, n - 1))
            t *= f[:, ax] if c else 1 - f[:, ax]
        v = G[idx[2], idx[1], idx[0]]
        S += t[:, None] * v[:, :C]
        W += t * v[:, C]
        cov += t * (v[:, C] > 0)
    rgb = np.divide(S, W[:, None], out=np.zeros_like(S), where=W[:, None] > 0)
    return rgb, cov, W > 0


def ref_lookup(grids, origin, size, Q, r, level=None):
    depth = len(grids) - 1
    # resolved[l]: level l's reading, or its nearest non-empty ancestor's.
    resolved = []
    for lvl, G in enumerate(grids):
        rgb, cov, ok = ref_read_level(G, origin, size, Q)
        if lvl:
            prgb, pcov = resolved[-1]
            rgb, cov = np.where(ok[:, None], rgb, prgb), np.where(ok, cov, pcov)
        else:
            rgb, cov = rgb * ok[:, None], cov * ok
        resolved.append((rgb, cov))
    if level is not None:
        L = np.full(len(Q), float(level))
    else:
        r = np.broadcast_to(np.asarray(r, float), (len(Q),))
        with np.errstate(divide="ignore", invalid="ignore"):
            L = np.where(r > 0, np.log2(size / (8 * r)), depth)
        L = np.clip(np.nan_to_num(L, nan=depth, neginf=0.0), 0, depth)
    l0 = np.minimum(np.floor(L).astype(int), depth)
    fr = L - l0
    l1 = np.minimum(l0 + 1, depth)
    m = np.arange(len(Q))
    R = np.stack([x[0] for x in resolved])
    V = np.stack([x[1] for x in resolved])
    rgb = (1 - fr)[:, None] * R[l0, m] + fr[:, None] * R[l1, m]
    cov = (1 - fr) * V[l0, m] + fr * V[l1, m]
    inside = np.all((Q >= origin) & (Q <= origin + size), axis=1)
    return rgb * inside[:, None], cov * inside


def to_dense(bm, lvl):
    n = 8 * 2**lvl
    lv = bm.levels[lvl]
    G = np.zeros((n, n, n, lv.data.shape[4]))
    k = lv.keys
    bx, by, bz = k & 0x1FFFFF, (k >> 21) & 0x1FFFFF, k >> 42
    for b in range(len(k)):
        G[8 * bz[b] : 8 * bz[b] + 8, 8 * by[b] : 8 * by[b] + 8, 8 * bx[b] : 8 * bx[b] + 8] = \
            lv.data[b]
    return G


# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ramp_plane():
    P, area = plane_points()
    return build_brickmap(P, area, ramp(P), 1 / 64, bounds=UNIT)


def test_geometry_of_bounds_and_depth(ramp_plane):
    bm = ramp_plane
    assert np.array_equal(bm.origin, [0, 0, 0]) and bm.size == 1.0
    assert bm.depth == DEPTH and bm.voxel_size(DEPTH) == 1 / 64
    assert bm.brick_counts()[0] == 1 and len(bm.levels[0].keys) == 1


@pytest.mark.parametrize("fv, depth", [(1 / 64, 3), (1 / 64 * (1 + 1e-12), 2),
                                       (1 / 64 * (1 - 1e-12), 3), (0.2, 0), (5.0, 0),
                                       (1e-9, 21)])
def test_depth_respects_finest_voxel(fv, depth):
    P = np.array([[0.3, 0.4, 0.5]])
    bm = build_brickmap(P, np.ones(1), np.ones((1, 3)), fv, bounds=UNIT)
    assert bm.depth == depth
    assert bm.voxel_size(depth) >= fv or depth == 0
    assert depth == 21 or bm.voxel_size(depth + 1) < fv


def test_automatic_root_cube_contains_points_off_its_faces():
    P, area = sphere_points(2000, centre=(3.0, -2.0, 7.0), radius=2.0)
    bm = build_brickmap(P, area, np.ones((len(P), 3)), 0.1)
    assert np.all(P > bm.origin) and np.all(P < bm.origin + bm.size)
    assert bm.size < 4.01  # a bounding cube, barely padded
    assert bm.voxel_size(bm.depth) >= 0.1 > bm.voxel_size(bm.depth + 1)


@pytest.mark.parametrize("surface", ["plane", "sphere"])
def test_constant_radiance_reads_back_exactly(surface):
    rng = np.random.default_rng(1)
    c = np.array([0.25, 0.5, 2.0], dtype=np.float32)
    if surface == "plane":
        P, area = plane_points(step=1 / 128)
        Q = random_plane_queries(rng, 3000, 0.0, 1.0)
    else:
        P, area = sphere_points(60000)
        Q, _ = sphere_points(3001)  # other points on the same sphere
    bm = build_brickmap(P, area, np.tile(c, (len(P), 1)), 1 / 64, bounds=UNIT)
    assert bm.depth == DEPTH
    for lvl in range(bm.depth + 1):
        rgb, cov = lookup_level(bm, Q, lvl)
        np.testing.assert_allclose(rgb, np.tile(c, (len(Q), 1)), rtol=1e-5)
        # The sphere's voxels straddle the surface: a query's far corner can miss weight
        # by a hair of tent weight.
        np.testing.assert_allclose(cov, 1.0, atol=1e-6 if surface == "plane" else 2e-3)
    for r in [0.0, 1e-4, 1 / 100, 1 / 64, 0.02, 0.05, 1 / 16, 0.1, 0.3, 1.0, 1e6, np.inf]:
        rgb, cov = lookup(bm, Q, r)
        np.testing.assert_allclose(rgb, np.tile(c, (len(Q), 1)), rtol=1e-5)
        assert cov.min() > 0.99
    rgb, cov = lookup(bm, Q, rng.uniform(0, 0.2, len(Q)))
    np.testing.assert_allclose(rgb, np.tile(c, (len(Q), 1)), rtol=1e-5)


def brick_border_queries():
    """In-plane points on and around brick borders of every level (x = k / 2**l)."""
    xs = np.array([0.25, 0.375, 0.5, 0.625, 0.75, 0.3125, 0.5625])
    xs = np.concatenate([xs, xs - 1e-9, xs + 1e-9, xs + 1 / 128, xs - 1 / 256])
    x, y = np.meshgrid(xs, xs[::-1], indexing="ij")
    return np.stack([x.ravel(), y.ravel(), np.full(x.size, Z0)], 1)


def test_linear_ramp_reads_back_linearly(ramp_plane):
    rng = np.random.default_rng(2)
    Q = np.concatenate([random_plane_queries(rng, 4000), brick_border_queries()])
    truth = ramp(Q)
    for lvl in range(DEPTH + 1):
        rgb, cov = lookup_level(ramp_plane, Q, lvl)
        np.testing.assert_allclose(rgb, truth, atol=2e-6)
        np.testing.assert_allclose(cov, 1.0, atol=1e-6)
    rgb, _ = lookup(ramp_plane, Q, rng.uniform(0, 0.2, len(Q)))
    np.testing.assert_allclose(rgb, truth, atol=2e-6)


def test_lookups_are_continuous_along_a_line(ramp_plane):
    # x from 0.2 to 0.8 crosses brick borders of every level; slope along x <= 0.6.
    step = 1e-4
    x = np.arange(0.2, 0.8, step)
    Q = np.stack([x, np.full_like(x, 0.4321), np.full_like(x, Z0)], 1)
    bound = 0.6 * step + 1e-5
    for lvl in range(DEPTH + 1):
        rgb, _ = lookup_level(ramp_plane, Q, lvl)
        assert np.abs(np.diff(rgb, axis=0)).max() <= bound
    # r sweeping through level boundaries as the point moves.
    r = np.geomspace(1 / 128, 1 / 4, len(x))
    rgb, _ = lookup(ramp_plane, Q, r)
    assert np.abs(np.diff(rgb, axis=0)).max() <= bound


def test_lookup_is_continuous_in_r_across_levels():
    P, area = plane_points(step=1 / 128)
    wavy = (0.5 + 0.4 * np.sin(P[:, :1] * 40) * np.cos(P[:, 1:2] * 25)).astype(np.float32)
    bm = build_brickmap(P, area, wavy, 1 / 64, bounds=UNIT)
    Q = random_plane_queries(np.random.default_rng(3), 40)
    r = np.geomspace(1 / 200, 1, 3000)  # passes r = voxel_size(l) for l = 3, 2, 1, 0
    dL = np.log2(r[1] / r[0])
    levels = np.stack([lookup_level(bm, Q, lvl)[0] for lvl in range(bm.depth + 1)])
    spread = np.abs(np.diff(levels, axis=0)).max()  # |level l+1 - level l| bounds d rgb/dL
    assert spread > 0.01  # the levels really differ, so the check below has teeth
    # One call: every query point at every r, as (len(r), len(Q)).
    rgb, _ = lookup(bm, np.broadcast_to(Q, (len(r), *Q.shape)), r[:, None] + 0 * Q[:, 0])
    assert np.abs(np.diff(rgb, axis=0)).max() <= spread * dL * 1.001 + 1e-6
    # At r = voxel_size(l) exactly the lookup is level l alone.
    for lvl in range(bm.depth + 1):
        np.testing.assert_allclose(lookup(bm, Q, bm.voxel_size(lvl))[0], levels[lvl], atol=1e-6)


def test_coverage_zero_in_empty_space_and_outside(ramp_plane):
    rng = np.random.default_rng(4)
    empty = np.column_stack([rng.uniform(0, 1, (500, 2)), rng.uniform(0.0, 0.3, 500)])
    outside = np.concatenate([rng.uniform(1.0 + 1e-9, 3, (200, 3)),
                              rng.uniform(-3, -1e-9, (200, 3)),
                              [[0.5, 0.5, 1.0 + 1e-12], [-1e-300, 0.5, Z0]]])
    for Q in (empty, outside):
        for r in (0.0, 0.01, 0.1, np.inf):
            rgb, cov = lookup(ramp_plane, Q, r)
            assert np.all(cov == 0) and np.all(rgb == 0)
        for lvl in range(DEPTH + 1):
            rgb, cov = lookup_level(ramp_plane, Q, lvl)
            assert np.all(cov == 0) and np.all(rgb == 0)


def test_conservation_per_level():
    rng = np.random.default_rng(5)
    P = np.concatenate([rng.uniform(0, 1, (60000, 3)), sphere_points(40000)[0]])
    area = rng.uniform(0, 1e-4, len(P))
    bm = build_brickmap(P, area, rng.uniform(0, 1, (len(P), 3)), 1 / 128, bounds=UNIT)
    assert bm.depth == 4
    for lv in bm.levels:
        np.testing.assert_allclose(lv.data[..., 3].sum(dtype=np.float64), area.sum(), rtol=1e-6)


def test_bricks_only_where_weight_lands():
    P, area = sphere_points(5000, radius=0.2)
    P = np.concatenate([P, [[0.9, 0.1, 0.1]]])  # an isolated point: one brick per level
    area = np.concatenate([area, [1e-3]])
    rad = np.ones((len(P), 3), np.float32)
    bm = build_brickmap(P, area, rad, 1 / 128, bounds=UNIT)
    grids = ref_grids(P, area, rad, bm.origin, bm.size, bm.depth)
    for lvl, (lv, G) in enumerate(zip(bm.levels, grids, strict=True)):
        n = 2**lvl
        occupied = (G[..., 3] > 0).reshape(n, 8, n, 8, n, 8).any(axis=(1, 3, 5))  # [bz,by,bx]
        bz, by, bx = np.nonzero(occupied)
        expect = np.sort(bx | (by << 21) | (bz << 42))
        assert np.array_equal(lv.keys, expect)
        assert np.all((lv.data[..., 3] > 0).any(axis=(1, 2, 3)))
    assert bm.brick_counts()[-1] < 0.2 * 16**3  # sparse at the finest level


def test_matches_dense_numpy_reference():
    rng = np.random.default_rng(6)
    S, Sa = sphere_points(20000, radius=0.35)
    Pl, Pa = plane_points(step=1 / 100, z=0.1 + 1e-3)
    P = np.concatenate([S, Pl, rng.uniform(0.6, 0.99, (300, 3))])
    area = np.concatenate([Sa, Pa, rng.uniform(0, 1e-3, 300)])
    rad = rng.uniform(0, 1, (len(P), 3)).astype(np.float32)
    bm = build_brickmap(P, area, rad, 1 / 64, bounds=(np.full(3, -0.01), np.full(3, 1.01)))
    grids = ref_grids(P, area, rad, bm.origin, bm.size, bm.depth)
    for lvl in range(bm.depth + 1):
        np.testing.assert_allclose(to_dense(bm, lvl), grids[lvl], rtol=1e-5, atol=1e-9)
    Q = np.concatenate([S + rng.normal(0, 0.02, S.shape), rng.uniform(-0.05, 1.05, (8000, 3)),
                        Pl[::7] + rng.normal(0, 0.01, Pl[::7].shape)])
    r = np.exp(rng.uniform(np.log(1e-3), np.log(0.5), len(Q)))
    r[::50] = 0.0
    rgb, cov = lookup(bm, Q, r)
    erg, ecov = ref_lookup(grids, bm.origin, bm.size, Q, r)
    np.testing.assert_allclose(rgb, erg, atol=2e-5)
    np.testing.assert_allclose(cov, ecov, atol=1e-5)
    assert 0.05 < np.mean(cov > 0) < 0.95  # both covered and empty queries are exercised
    for lvl in range(bm.depth + 1):
        rgb, cov = lookup_level(bm, Q, lvl)
        erg, ecov = ref_lookup(grids, bm.origin, bm.size, Q, None, level=lvl)
        np.testing.assert_allclose(rgb, erg, atol=2e-5)
        np.testing.assert_allclose(cov, ecov, atol=1e-5)


def without_bricks(bm, lvl, drop):
    levels = list(bm.levels)
    keep = ~np.isin(levels[lvl].keys, drop)
    levels[lvl] = BrickLevel(levels[lvl].keys[keep], levels[lvl].data[keep])
    return Brickmap(bm.origin, bm.size, levels, bm.meta)


def test_parent_fallback_for_removed_bricks():
    P, area = plane_points(step=1 / 128)
    rad = (0.5 + 0.4 * np.sin(P[:, :2] * 30)).astype(np.float32)[:, [0, 1, 0]]
    bm = build_brickmap(P, area, rad, 1 / 64, bounds=UNIT)
    # Level 3 bricks are 1/8 wide; queries well inside column (3, 3) read its bricks at
    # z = 3 and 4 (the plane sits just above z = 1/2).
    xy = np.random.default_rng(7).uniform(3 / 8 + 0.02, 4 / 8 - 0.02, (200, 2))
    Q = np.column_stack([xy, np.full(200, Z0)])
    holed = without_bricks(bm, 3, [3 | (3 << 21) | (z << 42) for z in (3, 4)])
    for a, b in zip(lookup_level(holed, Q, 3), lookup_level(bm, Q, 2), strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.abs(lookup_level(bm, Q, 3)[0] - lookup_level(bm, Q, 2)[0]).max() > 1e-3
    # Two levels missing: falls back twice. Level 2 bricks are 1/4 wide: column (1, 1).
    holed2 = without_bricks(holed, 2, [1 | (1 << 21) | (z << 42) for z in (1, 2)])
    for a, b in zip(lookup_level(holed2, Q, 3), lookup_level(bm, Q, 1), strict=True):
        np.testing.assert_array_equal(a, b)
    # The blended lookup uses the fallback for each of its two levels.
    r = holed.voxel_size(2.5)
    np.testing.assert_allclose(lookup(holed, Q, r)[0], lookup_level(bm, Q, 2)[0], atol=1e-6)


def test_parent_fallback_in_a_hole_of_the_surface():
    P, area = plane_points(step=1 / 128)
    hole = np.hypot(P[:, 0] - 0.5, P[:, 1] - 0.5) < 0.06
    P, area = P[~hole], area[~hole]
    rad = (0.2 + 0.5 * P[:, :1] ** 2 + 0.3 * P[:, 1:2]).astype(np.float32)
    bm = build_brickmap(P, area, rad, 1 / 64, bounds=UNIT)
    Q = np.array([[0.5, 0.5, Z0], [0.51, 0.49, Z0]])
    rgb3, cov3 = lookup_level(bm, Q, 3)
    rgb2, cov2 = lookup_level(bm, Q, 2)
    grids = ref_grids(P, area, rad, bm.origin, 1.0, 3)
    assert not ref_read_level(grids[3], bm.origin, 1.0, Q)[2].any()  # level 3: a hole
    assert ref_read_level(grids[2], bm.origin, 1.0, Q)[2].all()  # level 2 sees across it
    np.testing.assert_array_equal(rgb3, rgb2)
    np.testing.assert_array_equal(cov3, cov2)


def test_never_nan_on_boundaries_and_degenerate_inputs():
    rng = np.random.default_rng(8)
    P, area = plane_points(step=1 / 64, z=0.5)  # exactly on brick and level boundaries
    area = area * np.where(np.arange(len(P)) % 3 == 0, 1e-35, 1.0)  # some denormal weights
    rad = rng.uniform(0, 1, (len(P), 3)).astype(np.float32)
    bm = build_brickmap(P, area, rad, 1 / 64, bounds=UNIT)
    g = np.arange(0, 65) / 64  # every voxel face of the finest level, cube faces included
    grid = np.stack(np.meshgrid(g, g[::8], [0.0, 0.5, 1.0], indexing="ij"), -1).reshape(-1, 3)
    centres = (np.arange(64) + 0.5) / 64
    Q = np.concatenate([grid, np.column_stack([centres, centres, np.full(64, 0.5)]),
                        [[np.nan, 0.5, 0.5], [0.5, np.inf, 0.5], [-np.inf, 0, 0]]])
    for r in [0.0, -1.0, 1e-300, 5e-324, 1 / 64, 1 / 8, 1e300, np.inf, np.nan]:
        rgb, cov = lookup(bm, Q, r)
        assert np.all(np.isfinite(rgb)) and np.all(np.isfinite(cov))
        assert cov.min() >= 0 and cov.max() <= 1 + 1e-6
        assert rgb.min() >= 0 and rgb.max() <= 1 + 1e-5  # an average of radiances
        assert np.all(cov[-3:] == 0)  # non-finite P
    rgb, cov = lookup(bm, Q, rng.uniform(-1, 1, len(Q)))
    assert np.all(np.isfinite(rgb)) and np.all(np.isfinite(cov))
    tiny = build_brickmap(P[:5], np.full(5, 1e-44), rad[:5], 1 / 64, bounds=UNIT)
    rgb, cov = lookup(tiny, P[:5], 0.0)
    assert np.all(np.isfinite(rgb)) and np.all(np.isfinite(cov))


def test_shapes_channels_and_argument_errors(ramp_plane):
    Q = random_plane_queries(np.random.default_rng(9), 12).reshape(3, 4, 3)
    rgb, cov = lookup(ramp_plane, Q, np.full((3, 4), 0.02))
    assert rgb.shape == (3, 4, 3) and cov.shape == (3, 4)
    assert rgb.dtype == np.float32 and cov.dtype == np.float32
    np.testing.assert_allclose(rgb.reshape(-1, 3), ramp(Q.reshape(-1, 3)), atol=2e-6)
    rgb32, _ = lookup(ramp_plane, Q.astype(np.float32), 0.02)
    np.testing.assert_allclose(rgb32, rgb, atol=1e-5)
    one = build_brickmap(np.array([[0.5, 0.5, 0.5]]), [1.0], [[3.0]], 0.1, bounds=UNIT)
    assert one.channels == 1 and lookup(one, [[0.5, 0.5, 0.5]], 0.1)[0].shape == (1, 1)
    assert ramp_plane.nbytes == sum(lv.keys.nbytes + lv.data.nbytes for lv in ramp_plane.levels)
    with pytest.raises(ValueError):
        lookup_level(ramp_plane, Q, DEPTH + 1)
    with pytest.raises(ValueError):
        build_brickmap(np.zeros((2, 3)), [1.0, -1.0], np.ones((2, 3)), 0.1)
    with pytest.raises(ValueError):
        build_brickmap(np.array([[np.nan, 0, 0]]), [1.0], np.ones((1, 3)), 0.1)
    with pytest.raises(ValueError):
        build_brickmap(np.zeros((1, 3)), [1.0], np.ones((1, 3)), 0.0)


def test_points_outside_explicit_bounds_are_ignored():
    P = np.array([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5]])
    bm = build_brickmap(P, [1.0, 5.0], [[1, 1, 1], [9, 9, 9]], 0.1, bounds=UNIT)
    assert bm.levels[0].data[..., 3].sum() == pytest.approx(1.0)
    np.testing.assert_allclose(lookup(bm, P[:1], 0.1)[0], [[1, 1, 1]])


def test_level_data_share_one_array(ramp_plane):
    # The kernels read one flat array; the levels must be views of it, not copies.
    for lv in ramp_plane.levels:
        assert np.shares_memory(lv.data, ramp_plane._data)


def test_sorted_candidate_path_and_point_order_agree(monkeypatch):
    # Deep levels find their bricks by sorting candidate keys instead of a dense grid.
    from bake.cache import brickmap

    rng = np.random.default_rng(10)
    P, area = sphere_points(3000)
    rad = rng.uniform(0, 1, (len(P), 3))
    dense = build_brickmap(P, area, rad, 1 / 128, bounds=UNIT)
    monkeypatch.setattr(brickmap, "_DENSE_MARK_LEVELS", -1)
    perm = rng.permutation(len(P))
    sorted_path = build_brickmap(P[perm], area[perm], rad[perm], 1 / 128, bounds=UNIT)
    for a, b in zip(dense.levels, sorted_path.levels, strict=True):
        assert np.array_equal(a.keys, b.keys)
        np.testing.assert_allclose(a.data, b.data, rtol=1e-5, atol=1e-12)


def test_repr_summarizes(ramp_plane):
    text = repr(ramp_plane)
    assert "bricks=[1, " in text and "depth=3" in text and len(text) < 300
    assert repr(ramp_plane.levels[0]) == "BrickLevel(1 bricks, 3 channels)"


def test_grid_keys_and_levels_are_one_definition():
    """bake.cache.grid: keys round-trip at the 21-bit limits, in z-major order, the same in
    numpy and compiled into the kernels; read_level inverts voxel_size and clamps as documented."""
    from numba import njit

    from bake.cache import grid

    top = (1 << grid.KEY_BITS) - 1
    c = np.array([[0, 0, 0], [1, 2, 3], [top, 5, top], [top, top, top]], np.int64)
    keys = grid.pack_keys(c[:, 0], c[:, 1], c[:, 2])
    assert np.array_equal(grid.unpack_keys(keys), c)
    assert np.array_equal(keys, c[:, 0] + c[:, 1] * 2**21 + c[:, 2] * 2**42)  # independent
    compiled = njit(lambda a, b, d: grid.pack_keys(a, b, d))
    assert [compiled(*row) for row in c] == list(keys)
    # z-major: sorting keys sorts by (z, y, x)
    rng = np.random.default_rng(0)
    cc = rng.integers(0, 64, (500, 3))
    order = np.argsort(grid.pack_keys(cc[:, 0], cc[:, 1], cc[:, 2]), kind="stable")
    assert np.array_equal(order, np.lexsort((cc[:, 0], cc[:, 1], cc[:, 2])))
    bm = build_brickmap(rng.random((2000, 3)), np.full(2000, 1e-4), np.ones((2000, 3)), 0.01)
    for lvl in range(bm.depth + 1):
        assert grid.read_level(bm.size, bm.depth, bm.voxel_size(lvl)) == pytest.approx(lvl)
    assert grid.read_level(bm.size, bm.depth, 0.0) == bm.depth
    assert grid.read_level(bm.size, bm.depth, float("nan")) == bm.depth
    assert grid.read_level(bm.size, bm.depth, float("inf")) == 0.0
    assert grid.read_level(bm.size, bm.depth, 1e-9) == bm.depth


def test_levels_already_in_one_array_are_read_without_a_copy(ramp_plane, tmp_path):
    """The kernels' flat array is the one the levels already view, wherever in it they start
    (a cache file reads the plain map and its normal bins into one array); levels that are
    not consecutive in it are copied into a new one and read the same."""
    save_brickmap(tmp_path / "m.rcb", ramp_plane)
    back = load_brickmap(tmp_path / "m.rcb")
    for lv in back.levels:
        assert lv.data.base is back._data.base
    rng = np.random.default_rng(12)
    Q, r = rng.random((500, 3)), rng.uniform(0, 0.2, 500)
    want = lookup(ramp_plane, Q, r)
    datas = [lv.data for lv in ramp_plane.levels]
    nbs = [d.shape[0] for d in datas]
    for order, pad in (([0, 1, 2, 3], 3), ([3, 2, 1, 0], 0)):
        big = np.zeros((pad + sum(nbs), *datas[0].shape[1:]), np.float32)
        at = dict(zip(order, np.cumsum([pad] + [nbs[i] for i in order])[:-1], strict=True))
        views = []
        for i, d in enumerate(datas):
            big[at[i] : at[i] + nbs[i]] = d
            views.append(big[at[i] : at[i] + nbs[i]])
        bm = Brickmap(ramp_plane.origin, ramp_plane.size,
                      [BrickLevel(lv.keys, v) for lv, v in zip(ramp_plane.levels, views,
                                                              strict=True)])
        assert np.shares_memory(bm._data, big) == (order == [0, 1, 2, 3])
        for a, b in zip(lookup(bm, Q, r), want, strict=True):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("bins", [0, 6])
def test_replace_points_equals_a_fresh_build(bins):
    """Swapping some points' radiance in place reads back as building with the new radiance
    (sums are linear; the weights stay), plain and binned, at every filter radius."""
    from bake.cache.brickmap import replace_points

    rng = np.random.default_rng(0)
    n = 20000
    P, A = rng.random((n, 3)), np.full(n, 1e-4)
    N = rng.normal(size=(n, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    old = rng.random((n, 3))
    new, sel = old.copy(), P[:, 0] < 0.3
    new[sel] = rng.random((sel.sum(), 3))
    ps = np.full(n, 0.01)
    a = build_brickmap(P, A, old, 0.01, point_size=ps, normals=N, normal_bins=bins)
    b = build_brickmap(P, A, new, 0.01, point_size=ps, normals=N, normal_bins=bins)
    replace_points(a, P[sel], A[sel], old[sel], new[sel], point_size=ps[sel], normals=N[sel])
    Q, NQ = rng.random((5000, 3)), rng.normal(size=(5000, 3))
    for r in (0.0, 0.02, 0.1, np.inf):
        (x, cx), (y, cy) = lookup(a, Q, r, N=NQ), lookup(b, Q, r, N=NQ)
        np.testing.assert_allclose(x, y, atol=2e-6)
        np.testing.assert_array_equal(cx, cy)


def test_stochastic_level_selection_reads_one_level_and_averages_to_the_blend():
    """With a level seed, each read is exactly one of the two single-level reads its radius
    falls between (the finer as often as the blend weighs it), reads a constant back
    exactly, and averages over seeds to the blended read."""
    P, area = plane_points()
    wavy = np.stack([np.sin(40 * P[:, 0]), np.cos(30 * P[:, 1]), P[:, 0] * P[:, 1]], 1) + 1
    bm = build_brickmap(P, area, wavy, 1 / 64, bounds=UNIT)  # levels differ: not linear
    rng = np.random.default_rng(11)
    Q = random_plane_queries(rng, 4000)
    r = np.full(len(Q), bm.voxel_size(1) * 2 ** -0.3)  # between levels 1 and 2: fr = 0.3
    coarse, fine = lookup_level(bm, Q, 1)[0], lookup_level(bm, Q, 2)[0]
    one, _ = lookup(bm, Q, r, level_seed=5)
    is_fine = np.all(one == fine, axis=1)
    assert np.all(is_fine | np.all(one == coarse, axis=1))
    differ = np.any(coarse != fine, axis=1)
    assert abs(is_fine[differ].mean() - 0.3) < 0.03  # 3 sigma of 4000 draws: 0.022
    assert not np.array_equal(one, lookup(bm, Q, r, level_seed=6)[0])
    np.testing.assert_array_equal(one, lookup(bm, Q, r, level_seed=5)[0])
    blend, _ = lookup(bm, Q, r)
    mean = np.mean([lookup(bm, Q[:200], r[:200], level_seed=s)[0] for s in range(400)], axis=0)
    spread = np.abs(fine[:200] - coarse[:200]).max()
    assert spread > 0.01  # the two levels differ: the test can fail
    np.testing.assert_allclose(mean, blend[:200], atol=0.1 * spread)
    # a constant reads back exactly, whichever level
    P, area = plane_points(step=1 / 128)
    c = np.array([0.25, 0.5, 2.0], np.float32)
    flat = build_brickmap(P, area, np.tile(c, (len(P), 1)), 1 / 64, bounds=UNIT)
    rgb, _ = lookup(flat, Q, rng.uniform(0, 0.2, len(Q)), level_seed=9)
    np.testing.assert_allclose(rgb, np.tile(c, (len(Q), 1)), rtol=1e-5)


def test_voxels_without_weight_are_never_read(ramp_plane):
    """A read sums only the corners whose voxels hold weight: with NaN stored in every
    weightless voxel's sums, every read (both levels' blend, each level alone, near the
    plane and in empty space around it) is the same to the bit (the level read's branch-free
    sum gives a left-out corner an included corner's row and weight 0, never its own row:
    0 * NaN would poison the sum)."""
    bm = ramp_plane
    levels = []
    for lv in bm.levels:
        data = lv.data.copy()
        empty = data[..., -1] == 0
        assert empty.any() and (~empty).any()
        data[..., :-1][empty] = np.nan
        levels.append(BrickLevel(lv.keys, data))
    poisoned = Brickmap(bm.origin, bm.size, levels, bm.meta)
    rng = np.random.default_rng(4)
    Q = random_plane_queries(rng, 4000, 0.0, 1.0)
    Q[::2, 2] += rng.normal(0.0, 0.03, len(Q[::2]))  # off the plane: partly covered corners
    r = np.exp(rng.uniform(np.log(1e-3), np.log(0.3), len(Q)))
    for args in ((r,), (r, None, 3)):
        want, got = lookup(bm, Q, *args), lookup(poisoned, Q, *args)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
        assert 0 < np.mean(want[1] > 0.999) < np.mean(want[1] > 0)  # partial corners read
    for lvl in range(bm.depth + 1):
        np.testing.assert_array_equal(lookup_level(poisoned, Q, lvl)[0],
                                      lookup_level(bm, Q, lvl)[0])


def test_a_map_without_bricks_reads_nothing():
    """A map whose levels hold no brick (nothing was baked into its cube) reads rgb 0 and
    coverage 0 everywhere, both levels' blend, stochastic and one level: the read never
    touches a voxel that does not exist (there is none to touch)."""
    levels = [BrickLevel(np.empty(0, np.int64), np.zeros((0, 8, 8, 8, 4), np.float32))
              for _ in range(3)]
    bm = Brickmap(np.zeros(3), 1.0, levels, {})
    Q = np.random.default_rng(2).uniform(0.0, 1.0, (500, 3))
    for args in ((0.05,), (0.05, None, 7)):
        rgb, cov = lookup(bm, Q, *args)
        assert not rgb.any() and not cov.any()
    assert not lookup_level(bm, Q, 2)[1].any()
