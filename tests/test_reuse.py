"""Spatial reuse of reflection samples (`preview.reuse`): the estimator's formula on
hand-made samples, exactness on a constant-radiance scene, the kept samples, and that reuse
lowers the error of a 16-sample cached render against the traced reference without moving
its mean (a ball touching a glossy floor: contacts, silhouettes and misses)."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numba import njit

import preview.reflect as reflect_module
from bake.pipeline.bakery import bake_scene
from bake.render.geometry import Surface
from bake.render.lobes import Lobe
from bake.render.sampling import ggx_reflect_pdf
from bake.scene.load import scene_from_dict
from preview.metrics import rmse
from preview.reflect import Context, render
from preview.reuse import (
    _SL,
    _SSRC,
    SharedSamples,
    _drawn,
    _pdf,
    _row,
    _seen_from,
    canonical_count,
    disk_offsets,
    point_records,
    reuse,
)
from tests.conftest import BALL_SIZE, ball_on_floor

SIZE = BALL_SIZE


def _plane_pixels(n, obj=None):
    """n pixels in a row on the plane y = 0, 1 cm apart, seen from above, each with a 20 deg
    cone around +y."""
    P = np.zeros((n, 3))
    P[:, 0] = 0.01 * np.arange(n)
    up = np.tile([0.0, 1.0, 0.0], (n, 1))
    surf = Surface(P, up.copy(), up.copy(), np.zeros((n, 2)),
                   np.zeros(n, np.int32) if obj is None else np.asarray(obj, np.int32))
    lobe = Lobe(up.copy(), np.zeros(n, bool), np.full(n, np.radians(20.0)), np.zeros(n),
                np.ones(n))
    return surf, up.copy(), lobe


def _two_pixels_kept(first):
    """Two pixels' kept samples, all misses: pixel 0's `first` (of radiance 1, inside both
    cones), pixel 1's four (2, 3, 4 inside, 100 outside both), pixel after pixel in the
    rows (`SharedSamples.rows`). Returns (kept, each pixel's own mean)."""
    kept = SharedSamples(2, samples=np.array([first, 4]), shared=4)
    assert len(kept.miss) == first + 4  # no unused rows between the pixels
    kept.miss[:] = True
    inside = np.array([0.1, 1.0, 0.0]) / np.linalg.norm([0.1, 1.0, 0.0])
    kept.X[:] = inside
    own, other = kept.rows(0, 1), kept.rows(1, 2)
    kept.X[other.stop - 1] = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    kept.L[own] = [1.0, 0, 0]
    kept.L[other] = [[2.0, 0, 0], [3.0, 0, 0], [4.0, 0, 0], [100.0, 0, 0]]
    return kept, np.array([[1.0, 0, 0], [109.0 / 4, 0, 0]])


def test_estimator_on_hand_made_samples():
    """Two pixels 1 cm apart of a 2x1 image, s = 4 samples each, all kept, all misses.
    Pixel 0's own samples (radiance 1) and three of pixel 1's (2, 3, 4) lie inside both
    cones (equal densities p), pixel 1's last (100) outside both. Pairwise MIS with K = 1:
    a shared direction weighs n p / (n p + n p) = 1/2 for each technique, so
        L_0 = [1 - (1/4) sum_own (1/2) 1 + (2 + 3 + 4) / 8] / [1 - 4/8 + 3/8] = 13/7,
    normalised by the weights' sum; pixel 1's own outside sample is not in its lobe (kept
    whole) and pixel 0's reuse of it weighs 0."""
    surf, wo, lobe = _plane_pixels(2)
    kept, mean = _two_pixels_kept(4)
    out = reuse(mean, kept, 4, np.array([0, 1]), 2, 1, surf, wo, lobe, neighbours=4,
                radius=1.0)
    assert out[0, 0] == pytest.approx(13.0 / 7.0, rel=1e-12)
    assert out[1, 0] == pytest.approx((109.0 / 4 - 9.0 / 8 + 4.0 / 8) / (1 - 3 / 8 + 4 / 8),
                                      rel=1e-12)


def test_estimator_on_hand_made_samples_of_two_counts():
    """As above with pixel 0 at s = 2 (both kept) and pixel 1 at s = 4: each technique
    counts its own kept samples. Pixel 0: its own weigh 2 / (4 + 2) = 1/3 against pixel 1,
    each of pixel 1's inside samples 1 / (4 + 2), so L_0 = (1/3 + 9/6) / (1/3 + 3/6) = 11/5.
    Pixel 1: its inside own weigh 4 / (2 + 4), its outside one 1 (w_bar 3/4), pixel 0's two
    1 / 6 each: L_1 = (3/4 109/4 + (1/4)(-(1/12) 9 + (1/4) 100) + 2/6) / (3/4 + 2/6)."""
    surf, wo, lobe = _plane_pixels(2)
    kept, mean = _two_pixels_kept(2)
    assert kept.slots == 4 and kept.kept.tolist() == [2, 4]
    out = reuse(mean, kept, np.array([2, 4]), np.array([0, 1]), 2, 1, surf, wo, lobe,
                neighbours=4, radius=1.0)
    assert out[0, 0] == pytest.approx(11.0 / 5.0, rel=1e-6)
    own = 0.75 * 109.0 / 4 + 0.25 * (-9.0 / 12 + 0.25 * 100.0)
    assert out[1, 0] == pytest.approx((own + 2.0 / 6) / (0.75 + 2.0 / 6), rel=1e-6)


def test_one_count_per_pixel_is_the_one_count():
    """Per-pixel counts all equal to s give the scalar count's estimate, to the bit."""
    w, h, s = 7, 5, 8
    surf, wo, lobe, kept, mean = _radiant_plane(w, h, s, 11)
    args = (kept, s, np.arange(w * h), w, h, surf, wo, lobe)
    one = reuse(mean, *args)
    per = reuse(mean, kept, np.full(w * h, s), *args[2:])
    np.testing.assert_array_equal(one, per)


def test_constant_radiance_reads_back_exactly_with_mixed_counts():
    """Pixels of 4, 8 and 16 samples reusing each other: the same radiance everywhere still
    reads back to rounding (the weights stay a partition of unity)."""
    w, h = 12, 9
    k = w * h
    counts = np.array([4, 8, 16])[np.arange(k) % 3]
    rng = np.random.default_rng(3)
    surf, wo, lobe, _ = _jittered_plane(w, h, 16, rng)
    kept = SharedSamples(k, samples=counts)
    n = len(kept.miss)  # each pixel's own count of rows
    d = np.array([0.0, 1.0, 0.0]) + 0.2 * rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    kept.miss[:] = rng.random(n) < 0.3
    dist = rng.uniform(0.5, 2.0, n)[:, None]
    kept.X[:] = np.where(kept.miss[:, None], d,
                         np.repeat(surf.P, kept.kept, axis=0) + dist * d)
    c = np.array([0.3, 0.5, 0.7])
    kept.L[:] = c
    out = reuse(np.tile(c, (k, 1)), kept, counts, np.arange(k), w, h, surf, wo, lobe)
    np.testing.assert_allclose(out, np.tile(c, (k, 1)), rtol=1e-6)


def _jittered_plane(w, h, s, rng):
    """A w x h image of plane pixels 1 cm apart with jittered normals, half GGX and half
    cone lobes, and s kept samples each: hits at random distances and 30% misses."""
    k = w * h
    surf, wo, lobe = _plane_pixels(k)
    surf.P[:, 0], surf.P[:, 2] = 0.01 * (np.arange(k) % w), 0.01 * (np.arange(k) // w)
    N = surf.N + 0.05 * rng.normal(size=(k, 3))
    surf = Surface(surf.P, surf.Ng, N / np.linalg.norm(N, axis=1, keepdims=True), surf.uv,
                   surf.obj)
    wo = np.array([0.0, 0.8, 0.6])[None].repeat(k, 0)
    lobe = Lobe(lobe.R, rng.random(k) < 0.5, lobe.theta, np.full(k, 0.3), lobe.reflectivity)
    kept = SharedSamples(k, samples=s)
    d = np.array([0.0, 1.0, 0.0]) + 0.2 * rng.normal(size=(k * s, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    kept.miss[:] = rng.random(k * s) < 0.3
    dist = rng.uniform(0.5, 2.0, k * s)[:, None]
    kept.X[:] = np.where(kept.miss[:, None], d, np.repeat(surf.P, s, axis=0) + dist * d)
    return surf, wo, lobe, kept


def _radiant_plane(w, h, s, seed):
    """`_jittered_plane` with random kept radiance and pixel means: (surf, wo, lobe, kept,
    mean)."""
    rng = np.random.default_rng(seed)
    surf, wo, lobe, kept = _jittered_plane(w, h, s, rng)
    kept.L[:] = rng.uniform(0.0, 2.0, (w * h * s, 3))
    return surf, wo, lobe, kept, rng.uniform(0.0, 2.0, (w * h, 3))


def test_constant_radiance_reads_back_exactly():
    """Whatever the weights (jittered normals, GGX and cone lobes, hits at random distances,
    misses), samples that all carry the same radiance give it back to rounding."""
    w, h, s = 12, 9, 8
    k = w * h
    surf, wo, lobe, kept = _jittered_plane(w, h, s, np.random.default_rng(7))
    c = np.array([0.3, 0.5, 0.7])
    kept.L[:] = c
    out = reuse(np.tile(c, (k, 1)), kept, s, np.arange(k), w, h, surf, wo, lobe)
    np.testing.assert_allclose(out, np.tile(c, (k, 1)), rtol=1e-6)


def test_no_reuse_across_objects_or_without_neighbours():
    surf, wo, lobe = _plane_pixels(2, obj=[0, 1])
    kept = SharedSamples(2, samples=4, shared=4)
    kept.miss[:] = True
    kept.X[:] = [0.0, 1.0, 0.0]
    kept.L[:] = 7.0
    mean = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    out = reuse(mean, kept, 4, np.array([0, 1]), 2, 1, surf, wo, lobe, neighbours=4)
    np.testing.assert_array_equal(out, mean)
    out = reuse(mean, kept, 4, np.array([0, 1]), 2, 1, surf, wo, lobe, neighbours=0)
    np.testing.assert_array_equal(out, mean)


def test_disk_offsets_are_the_disks_pixels():
    off = disk_offsets(3.0)
    r2 = (off ** 2).sum(axis=1)
    assert (r2 > 0).all() and (r2 <= 9).all()
    assert len(off) == 28 == len(np.unique(off, axis=0))  # the 29 pixels of r <= 3, less 0
    assert sorted(map(tuple, disk_offsets(1.0))) == [(-1, 0), (0, -1), (0, 1), (1, 0)]
    assert len(disk_offsets(4.0)) == 48
    with pytest.raises(ValueError, match="at most 63"):  # a pixel's links are an int64's bits
        disk_offsets(4.5)


def test_environment_alone_reads_back_exactly(mesh_dir):
    """A glossy floor under a constant sky and nothing else: every ray misses into the same
    radiance, with reuse or without."""
    d = ball_on_floor(mesh_dir)
    d["objects"] = d["objects"][:1]
    d["camera"]["resolution"] = list(SIZE)
    scene = scene_from_dict(d, mesh_dir / "sky.toml")
    ctx = Context.build(scene)
    bm = bake_scene(scene, rate=0.1, geometry=ctx.visible).brickmap
    reused = render(ctx, "cache", 16, brickmap=bm, size=SIZE)
    assert reused.stats["reuse_neighbours"] > 0
    m = reused.reflector
    expect = 0.8 * np.array([0.3, 0.35, 0.4], np.float32)  # reflectivity x the sky
    np.testing.assert_allclose(reused.reflected[m], np.broadcast_to(expect, (m.sum(), 3)),
                               rtol=1e-5)


def test_kept_samples_are_the_pixels_samples(ball, monkeypatch):
    """With every sample kept (s = SHARED), the kept radiance averages to each pixel's own
    mean, and the kept hits lie on the reflected geometry (the ball, or the floor)."""
    ctx, bm, _ = ball
    seen = {}

    def capture(mean, kept, *args, **kw):
        seen.update(mean=mean.copy(), kept=kept)
        return mean

    monkeypatch.setattr(reflect_module, "reuse", capture)
    render(ctx, "cache", 16, brickmap=bm, size=SIZE, seed=4)
    kept, mean = seen["kept"], seen["mean"]
    assert kept.slots == 16
    np.testing.assert_allclose(kept.L.reshape(-1, 16, 3).mean(axis=1), mean, rtol=1e-5,
                               atol=1e-6)
    hit = ~kept.miss
    assert hit.any() and kept.miss.any()
    X = kept.X[hit] + kept.origin  # kept relative to the reflectors' centre
    assert np.abs(kept.origin).max() > 0.01
    on_ball = np.abs(np.linalg.norm(X - [0.0, 0.5, 0.0], axis=1) - 0.5) < 0.01
    on_floor = np.abs(X[:, 1]) < 1e-3
    assert (on_ball | on_floor).all()
    # unit directions, as float32 keeps them (the pair kernels compute in float32)
    np.testing.assert_allclose(np.linalg.norm(kept.X[kept.miss], axis=1), 1.0, rtol=1e-6)


def test_reuse_lowers_the_error_and_keeps_the_mean(ball):
    """Against the traced reference (256 samples): reuse lowers the RMSE of the 16-sample
    cached render, and averaged over seeds it stays where the plain cache is (its bias is
    small next to the noise it removes)."""
    ctx, bm, ref = ball
    m = ref.reflector
    seeds = range(4)
    # smoothing (`preview.smoothing`) off in both: the reuse alone
    plain = [render(ctx, "cache", 16, brickmap=bm, size=SIZE, seed=s, reuse_neighbours=0,
                    smoothing=0) for s in seeds]
    reused = [render(ctx, "cache", 16, brickmap=bm, size=SIZE, seed=s, smoothing=0)
              for s in seeds]
    e_plain = np.mean([rmse(ref.image, r.image, m) for r in plain])
    e_reused = np.mean([rmse(ref.image, r.image, m) for r in reused])
    assert e_reused < 0.8 * e_plain, (e_reused, e_plain)
    mean_plain = np.mean([r.image for r in plain], axis=0)
    mean_reused = np.mean([r.image for r in reused], axis=0)
    noise = np.sqrt(np.var([r.image for r in plain], axis=0, ddof=1)[m].mean())
    assert rmse(mean_plain, mean_reused, m) < 0.5 * noise


def test_same_seed_same_image(ball):
    ctx, bm, _ = ball
    a = render(ctx, "cache", 8, brickmap=bm, size=SIZE, seed=5)
    b = render(ctx, "cache", 8, brickmap=bm, size=SIZE, seed=5)
    c = render(ctx, "cache", 8, brickmap=bm, size=SIZE, seed=6)
    np.testing.assert_array_equal(a.image, b.image)
    assert not np.array_equal(a.image, c.image)


def test_reuse_option_refuses_a_negative_count(capsys):
    from preview.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["render", "assets/potato.toml", "--method", "cache", "--samples", "4",
              "--reuse", "-1", "-o", "never.png"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].endswith("argument --reuse: must be 0 or more, got -1")


def test_densities_are_the_samplers_own():
    """The reuse's pdf, written on unnormalised directions without a square root, is the
    sampler's: `sampling.ggx_reflect_pdf` and the cone's 1 / (2 pi (1 - cos theta)), for
    directions of any length (it is homogeneous of degree 0), inside and outside the lobe."""
    @njit
    def densities(G, U, lengths):
        out = np.empty(len(U))
        for i in range(len(U)):
            g = _row(G, i)
            u = U[i] * lengths[i]
            out[i] = _pdf(g, u[0], u[1], u[2], lengths[i])
        return out

    rng = np.random.default_rng(7)
    n = 4000
    N = rng.normal(size=(n, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    wo = N + 0.8 * rng.normal(size=(n, 3))
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    wo[np.einsum("ij,ij->i", wo, N) < 0] *= -1
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    alpha = rng.uniform(0.02, 0.6, n)
    lengths = rng.uniform(0.01, 50.0, n)
    G = np.zeros((n, 19))
    G[:, 6:9], G[:, 12:15], G[:, 17], G[:, 18] = N, wo, alpha ** 2, 1.0
    want = ggx_reflect_pdf(N, wo, d, alpha)
    # in float64, as exact as the sampler; in float32 (the kernels' records) within 1e-4: GGX's
    # denominator cancels where h is near n and alpha small (4e-5 seen at alpha = 0.02)
    np.testing.assert_allclose(densities(G, d, lengths), want, rtol=1e-7, atol=1e-12)
    for scale in (1.0, 1e-5):  # 1e-5: a contact's hit 0.1 um to 0.5 mm away
        np.testing.assert_allclose(densities(G.astype(np.float32), d.astype(np.float32),
                                             (scale * lengths).astype(np.float32)), want,
                                   rtol=1e-4)
    # cones around R of half-angle theta: 1 / solid angle inside, 0 outside
    theta = rng.uniform(0.05, 1.0, n)
    G = np.zeros((n, 19))
    G[:, 9:12], G[:, 15], G[:, 16] = N, np.cos(theta), 1 / (2 * np.pi * (1 - np.cos(theta)))
    inside = np.einsum("ij,ij->i", d, N) >= np.cos(theta)
    np.testing.assert_allclose(densities(G, d, lengths), np.where(inside, G[:, 16], 0.0),
                               rtol=1e-12)
    assert 0 < inside.sum() < n


def _per_pixel_estimate(mean, kept, s, width, height, G, radius, rpix=None, obj=None):
    """The estimator of `preview.reuse`'s docstring written per pixel, in plain Python: each
    reflector pixel p (rpix[p], row-major; default every pixel) with every reflector pixel
    of its disk on its object (obj; default all one) as a neighbour (all linked here), its
    neighbours' samples summed and its own weights made against each of them, one pixel at
    a time; s is one count or one per pixel, each pixel's own count of kept rows."""
    k = len(mean)
    rpix = np.arange(k) if rpix is None else np.asarray(rpix)
    obj = np.zeros(k, np.int64) if obj is None else np.asarray(obj)
    s = np.broadcast_to(s, (k,))
    at = {int(x): j for j, x in enumerate(rpix)}
    S, m, rows = kept.S, kept.kept, [range(*kept.rows(j, j + 1).indices(len(kept.miss)))
                                     for j in range(k)]
    out = mean.copy()
    for p in range(k):
        px, py = rpix[p] % width, rpix[p] // width
        qs = [at[qy * width + qx] for qy in range(height) for qx in range(width)
              if 0 < (qx - px) ** 2 + (qy - py) ** 2 <= radius * radius
              and qy * width + qx in at and obj[at[qy * width + qx]] == obj[p]]
        if not qs:
            continue
        K, gp = len(qs), _row(G, p)
        nc = canonical_count(s[p]) / K
        acc, wsum, w = np.zeros(3), 0.0, np.zeros(m[p])
        for q in qs:
            gq = _row(G, q)
            for i in rows[q]:  # q's samples, seen from p
                d0, d1, d2, lu, jac = _seen_from(gp, S, i)
                pc, src = _pdf(gp, d0, d1, d2, lu), S[_SSRC, i]
                if src > 0 and jac > 0:
                    f = pc / (K * (m[q] * src * jac + nc * pc))
                    acc, wsum = acc + f * S[_SL:_SL + 3, i], wsum + f
            for t, i in enumerate(rows[p]):  # p's own samples, seen from q
                d0, d1, d2, lu, jac = _seen_from(gq, S, i)
                pq = _pdf(gq, d0, d1, d2, lu) / jac if jac > 0 else 0.0
                if S[_SSRC, i] > 0:
                    w[t] += nc * S[_SSRC, i] / (m[q] * pq + nc * S[_SSRC, i])
        own = S[_SSRC, rows[p]]
        w = np.where(own > 0, w / K, 1.0)
        wbar = w.mean()
        acc = acc + wbar * mean[p] + ((w - wbar) / m[p]) @ S[_SL:_SL + 3, rows[p]].T
        out[p] = acc / (wsum + wbar)
    return out


def test_each_pair_once_is_the_per_pixel_estimator():
    """The kernel evaluates each linked pair once for both pixels (`_pair_sums`); on a
    5x4 image with every disk pair drawn and linked, each pixel's estimate is the per-pixel
    formula's, neighbours' sums and own weights alike; and it does not depend on the thread
    count (the stripes' order is fixed)."""
    w, h, s = 5, 4, 8
    k = w * h
    surf, wo, lobe, kept, mean = _radiant_plane(w, h, s, 3)
    args = (mean, kept, s, np.arange(k), w, h, surf, wo, lobe)
    out = reuse(*args, neighbours=100, radius=1.5)  # more than the disk's 8: all drawn
    want = _per_pixel_estimate(mean, kept, s, w, h, point_records(surf, wo, lobe), 1.5)
    np.testing.assert_allclose(out, want, rtol=1e-5)  # the kernels' float32 sums
    assert np.abs(out - mean).max() > 0.05  # the neighbours did count
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = reuse(*args, neighbours=100, radius=1.5)
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(one, out)


def test_pairs_are_drawn_for_both_pixels_with_the_asked_chance():
    """A pair is drawn (`_drawn`) for both of its pixels alike, with the asked probability."""
    rng = np.random.default_rng(5)
    a, b = rng.integers(0, 1 << 20, 20000), rng.integers(0, 1 << 20, 20000)
    drawn = np.array([_drawn(x, y, 9, 0.3) for x, y in zip(a, b, strict=True)])
    back = [_drawn(y, x, 9, 0.3) for x, y in zip(a[:500], b[:500], strict=True)]
    np.testing.assert_array_equal(back, drawn[:500])
    assert abs(drawn.mean() - 0.3) < 0.015


def test_reuse_does_not_depend_on_where_the_scene_is():
    """Float32 records keep positions relative to `SharedSamples.origin`: the same pixels
    and samples 10 km from the world's origin give the same estimate (at world positions
    in float32, a millimetre's rounding there would scramble every reconnection)."""
    w, h, s = 6, 5, 8
    k = w * h
    surf, wo, lobe, kept, mean = _radiant_plane(w, h, s, 5)
    here = reuse(mean, kept, s, np.arange(k), w, h, surf, wo, lobe, neighbours=100, radius=1.5)
    shift = np.array([1.0e4, 20.0, -1.0e4])
    far = SharedSamples(k, samples=s, origin=shift)
    far.S[:], far.miss[:] = kept.S, kept.miss  # the hits, relative to the origin, as before
    moved = Surface(surf.P + shift, surf.Ng, surf.N, surf.uv, surf.obj)
    there = reuse(mean, far, s, np.arange(k), w, h, moved, wo, lobe, neighbours=100, radius=1.5)
    np.testing.assert_allclose(there, here, rtol=1e-4)
    assert np.abs(here - mean).max() > 0.05  # the neighbours did count
    # positions in float32 at the far place: the estimate would not survive it
    P32 = (surf.P + shift).astype(np.float32).astype(np.float64) - shift
    assert np.abs(P32 - surf.P).max() > 1e-4


def test_runs_of_neighbours_are_the_per_pixel_estimator():
    """The pair pass reads linked neighbours of consecutive indices as one run of columns
    (`_pair_sums`); runs break at non-reflector pixels, at an object's border and at the
    pixel itself. On a 9x7 image with holes, two objects in bands and a count per object
    (8 and 4 samples), each pixel's estimate is the per-pixel formula's."""
    w, h = 9, 7
    rng = np.random.default_rng(12)
    full = w * h
    holes = np.array([5, 13, 14, 30, 47, 61])
    rpix = np.setdiff1d(np.arange(full), holes)
    k = len(rpix)
    obj = ((rpix % w) // 3 == 1).astype(np.int32)  # a band three pixels wide
    counts = np.where(obj == 1, 4, 8)
    surf, wo, lobe, _ = _jittered_plane(w, h, 8, rng)
    surf = surf.subset(rpix)
    surf = Surface(surf.P, surf.Ng, surf.N, surf.uv, obj)
    wo, lobe = wo[rpix], lobe.subset(rpix)
    kept = SharedSamples(k, samples=counts)
    n = len(kept.miss)
    d = np.array([0.0, 1.0, 0.0]) + 0.2 * rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    kept.miss[:] = rng.random(n) < 0.3
    dist = rng.uniform(0.5, 2.0, n)[:, None]
    kept.X[:] = np.where(kept.miss[:, None], d, np.repeat(surf.P, kept.kept, axis=0) + dist * d)
    kept.L[:] = rng.uniform(0.0, 2.0, (n, 3))
    mean = rng.uniform(0.0, 2.0, (k, 3))
    out = reuse(mean, kept, counts, rpix, w, h, surf, wo, lobe, neighbours=100, radius=2.0)
    want = _per_pixel_estimate(mean, kept, counts, w, h, point_records(surf, wo, lobe), 2.0,
                               rpix, obj)
    np.testing.assert_allclose(out, want, rtol=2e-5)
    assert np.abs(out - mean).max() > 0.05  # the neighbours did count
