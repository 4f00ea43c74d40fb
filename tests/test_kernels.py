"""The numba kernels equal the numpy definitions they replace on hot paths."""

import numpy as np

from bake.render import kernels, sampling
from bake.render.geometry import take_rows
from bake.render.reflect_kernels import facing_normals, mirror_axes
from bake.render.trace import offset_ray_origin

RNG = np.random.default_rng(11)


def unit(k):
    a = RNG.normal(size=(k, 3))
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def test_spawn_equals_wachter_binder_offset():
    k = 20000
    P = np.concatenate([RNG.normal(size=(k // 2, 3)) * 1e3, RNG.normal(size=(k // 2, 3)) * 1e-3])
    n, d = unit(k), unit(k)
    center, scale = np.array([1.0, -2.0, 3.0]), 7.5
    out, out_d = np.empty((k, 3), np.float32), np.empty((k, 3), np.float32)
    kernels.spawn_local(P, n, d, np.arange(k), 0, center, scale, True, out, out.view(np.int32),
                        out_d)
    side = np.where(np.einsum("ij,ij->i", n, d) < 0, -1.0, 1.0)[:, None]
    ref = offset_ray_origin(((P - center) / scale).astype(np.float32), n * side)
    assert np.array_equal(out, ref)
    assert np.array_equal(out_d, d.astype(np.float32))


def test_lattice_cone_cosine_equal_numpy():
    k = 5000
    index = RNG.integers(0, 64, k).astype(float)
    shift = RNG.random((k, 2))
    xi = np.empty((k, 2))
    kernels.lattice_points(index, np.full(k, 64.0), shift, xi)
    np.testing.assert_allclose(xi, sampling.lattice(index, 64, shift), atol=1e-12)
    axis, theta = unit(k), RNG.uniform(0, 1.5, k)
    d = np.empty((k, 3))
    kernels.cone_directions(axis, np.cos(theta), np.arange(k), xi, d)
    np.testing.assert_allclose(d, sampling.cone(axis, theta, xi), atol=1e-12)
    N = unit(k)
    Ng = N + 0.3 * unit(k)
    Ng /= np.linalg.norm(Ng, axis=1, keepdims=True)
    kernels.cosine_directions_above(N, Ng, np.arange(k), xi, d)
    ref = sampling.cosine_hemisphere(N, xi)
    under = np.einsum("ij,ij->i", ref, Ng) < 0
    ref[under] = sampling.reflect(ref[under], Ng[under])
    np.testing.assert_allclose(d, ref, atol=1e-12)
    assert np.all(np.einsum("ij,ij->i", d, Ng) >= -1e-12)


def test_permuted_lattice_points_are_numpys_argsort_padding():
    """Each point takes stratum index[i] of its pixel's strata permuted by argsort of the
    pixel's keys (numpy's definition, sorting every pixel); pixels without a point (most,
    in the near field) change nothing."""
    pixels, of, k = 300, 16, 2000
    keys, shift = RNG.random((pixels, of)), RNG.random((pixels, 2))
    pixel = RNG.choice(pixels // 3, k) * 3  # a third of the pixels have points
    index = RNG.integers(0, of, k)
    out = np.empty((k, 2))
    kernels.permuted_lattice_points(keys, shift, pixel, index, out)
    perm = np.argsort(keys, axis=1)[pixel, index].astype(float)
    assert np.array_equal(out, sampling.lattice(perm, of, shift[pixel]))
    # over one pixel's `of` points, its strata are all used once
    one = np.full(of, 7)
    kernels.permuted_lattice_points(keys, shift, one, np.arange(of), out[:of])
    cells = np.floor((out[:of, 0] - shift[7, 0]) % 1.0 * of).astype(int)
    assert sorted(cells) == list(range(of))


def test_keep_above_mirrors_and_normalizes():
    k = 1000
    d, Ng = unit(k), unit(k)
    ref = d.copy()
    under = np.einsum("ij,ij->i", ref, Ng) < 0
    ref[under] = sampling.reflect(ref[under], Ng[under])
    kernels.keep_above(d, Ng, np.arange(k))
    np.testing.assert_allclose(d, ref, atol=1e-9)
    tangent = np.cross(Ng, unit(k))
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    kernels.keep_above(tangent, Ng, np.arange(k))
    assert np.all(np.einsum("ij,ij->i", tangent, Ng) > 0)
    np.testing.assert_allclose(np.linalg.norm(tangent, axis=1), 1.0)


def test_gradient_noise_kernel_equals_numpy_definition():
    from bake.scene import noise

    for d in (2, 3):
        p = RNG.normal(size=(20000, d)) * 40  # negative cells too
        for want_grad in (False, True):
            fast = noise._gradient_noise(p, 7, want_grad)
            ref = noise._gradient_noise_numpy(p, 7, want_grad)
            for a, b in zip(fast, ref, strict=True):
                np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_noise_kernels_written_out_for_3d_give_the_general_kernels_bits():
    """The d = 3 kernels (`_gradient_kernel3`, `_worley_kernel3`) are the general ones
    unrolled: caches and images must not change by a bit."""
    from bake.scene import noise

    p = RNG.normal(size=(20000, 3)) * 40
    s, primes = np.uint64(noise._mix_py(7)), np.array(noise._P, dtype=np.uint64)
    for want_grad in (False, True):
        out = [(np.empty(len(p)), np.empty((len(p) if want_grad else 0, 3))) for _ in range(2)]
        noise._gradient_kernel(p, s, noise._G3, primes, want_grad, *out[0])
        noise._gradient_kernel3(p, s, noise._G3, primes, want_grad, *out[1])
        for a, b in zip(*out, strict=True):
            np.testing.assert_array_equal(a, b)
    p2 = np.ascontiguousarray(p[:, :2])
    out = [np.empty(len(p)) for _ in range(2)]
    noise._gradient_kernel(p2, s, noise._G2, primes, False, out[0], np.empty((0, 2)))
    noise._gradient_kernel2(p2, s, out[1])  # and d = 2, values only (the tile texture's)
    np.testing.assert_array_equal(*out)
    for jitter in (1.0, 0.5):
        out = [[np.empty(len(p)) for _ in range(3)] for _ in range(2)]
        for kernel, o in zip((noise._worley_kernel, noise._worley_kernel3), out, strict=True):
            kernel(p, s, primes, jitter, np.uint64(noise._mix_py(1)), *o)
        for a, b in zip(*out, strict=True):
            np.testing.assert_array_equal(a, b)


def test_fbm_in_one_pass_is_the_sum_of_its_octaves():
    """fbm2 and fbm3 (every octave in one kernel, `noise.fbm2_at`) against their definition:
    octave o of the numpy noise at p * lacunarity^o with seed sub_seed(seed, o), weighted by
    gain^o, over the sum of the weights."""
    from bake.scene import noise

    for d, fbm in ((2, noise.fbm2), (3, noise.fbm3)):
        p = RNG.normal(size=(5000, d)) * 20
        for octaves, lacunarity, gain in ((1, 2.0, 0.5), (4, 2.0, 0.5), (3, 1.9, 0.6)):
            ref, amp, freq, total = np.zeros(len(p)), 1.0, 1.0, 0.0
            for o in range(octaves):
                value = noise._gradient_noise_numpy(p * freq, noise.sub_seed(9, o), False)[0]
                ref, total = ref + amp * value, total + amp
                amp, freq = amp * gain, freq * lacunarity
            got = fbm(p, octaves=octaves, lacunarity=lacunarity, gain=gain, seed=9)
            np.testing.assert_allclose(got, ref / total, rtol=0, atol=1e-12)


def test_lobe_directions_equal_numpy_cone_and_ggx():
    k = 4000
    N, R = unit(k), unit(k)
    wo = N + 0.8 * unit(k)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    theta, alpha = RNG.uniform(0, 1.2, k), RNG.uniform(0.02, 0.9, k)
    is_ggx = RNG.random(k) < 0.5
    xi = RNG.random((k, 2))
    d, tan = np.empty((k, 3)), np.empty(k)
    kernels.lobe_directions(R, np.cos(theta), np.tan(theta), N, wo, alpha, is_ggx,
                            np.arange(k), xi, d, tan)
    c = ~is_ggx
    np.testing.assert_allclose(d[c], sampling.cone(R[c], theta[c], xi[c]), atol=1e-12)
    np.testing.assert_allclose(tan[c], np.tan(theta[c]))
    g = is_ggx
    h = sampling.ggx_half_vector(N[g], alpha[g], xi[g])
    dg = sampling.reflect(-wo[g], h)
    np.testing.assert_allclose(d[g], dg, atol=1e-12)
    np.testing.assert_allclose(tan[g], sampling.ggx_sample_tan(N[g], wo[g], h, alpha[g]),
                               rtol=1e-9)


def test_ggx_radius_stays_bounded_at_grazing_views():
    """Regression: a sampled microfacet facing away from wo got pdf 0 from normalize(wo + d)
    and a filter radius 5.6e5 times the lobe's: reads of the whole scene's average."""
    k = 20000
    N = np.tile([0.0, 0.0, 1.0], (k, 1))
    wo = np.tile([np.sin(np.radians(88)), 0.0, np.cos(np.radians(88))], (k, 1))
    alpha = np.full(k, 0.5)
    xi = RNG.random((k, 2))
    d, tan = np.empty((k, 3)), np.empty(k)
    kernels.lobe_directions(N, np.ones(k), np.zeros(k), N, wo, alpha, np.ones(k, bool),
                            np.arange(k), xi, d, tan)
    assert np.all(np.isfinite(tan)) and tan.max() <= 4 * 0.5 + 1e-12
    # where the pdf is not tiny the radius is the plain 1/pdf one (no cap hit)
    assert np.median(tan) < 2.0


def test_worley_kernel_equals_numpy_definition():
    from bake.scene import noise

    for d in (2, 3):
        p = RNG.normal(size=(20000, d)) * 30
        for jitter in (1.0, 0.5):
            fast = noise._worley(p, 5, jitter)
            ref = noise._worley_numpy(p, 5, jitter)
            for a, b in zip(fast, ref, strict=True):
                np.testing.assert_array_equal(a, b)


def test_reference_light_samples_are_independent_of_the_reflection_sample():
    """Regression (found in review): the reference's light and AO samples reused the
    reflection sample's lattice point plus one constant shift, so each light sample was a
    function of its reflection direction and pixel means converged to a biased value
    (a toy product integrand: 0.21 instead of 0.25 at s = 4096)."""
    from bake.render.shade import _Draws

    pixels, s = 2000, 64
    rng = np.random.default_rng(3)
    pixel = np.repeat(np.arange(pixels), s)
    index = np.tile(np.arange(s, dtype=float), pixels)
    shift = np.repeat(rng.random((pixels, 2)), s, axis=0)
    refl = sampling.lattice(index, s, shift)
    strata = (index.astype(np.int64), s, pixel, pixels)
    light = _Draws.draw(len(index), rng, strata).points(1, strata, 0, len(index))
    for c in range(2):
        assert abs(np.mean(refl[:, c] * light[:, c]) - 0.25) < 0.004
        assert abs(np.mean(refl[:, c] * light[:, 1 - c]) - 0.25) < 0.004
    # and each pixel's light samples are still stratified: one per 1/s slab in x
    slabs = np.floor(light[:, 0] * s).astype(int).reshape(pixels, s)
    assert np.all(np.sort(slabs, axis=1) == np.arange(s))


def _arrivals(rng, grids=(8, 2)):
    """Arrivals of random hits on one object (directions biased per region)."""
    from bake.pipeline.radiance_camera import Arrivals, _unit

    a = Arrivals(lo=np.zeros(3), extent=1.0, grids=grids)
    P = rng.random((400, 3))
    N = _unit(rng.normal(size=(400, 3)))
    back = _unit(np.c_[P[:, 0] - 0.5, np.ones(400), P[:, 2]] + 0.3 * rng.normal(size=(400, 3)))
    obj = np.zeros(400, np.int64)
    for g in grids:
        k = a._key(P, N, obj, g)
        u, inv = np.unique(k, return_inverse=True)
        s = np.zeros((len(u), 3))
        np.add.at(s, inv.ravel(), back)
        a.keys.append(u)
        a.sums.append(s)
    return a


def test_arrival_blend_kernel_equals_numpy_definition():
    from bake.pipeline.radiance_camera import _axis_bin, _unit
    from bake.render.kernels import arrival_blend

    rng = np.random.default_rng(11)
    a = _arrivals(rng)
    Q = rng.random((3000, 3)) * 1.2 - 0.1  # some outside the grid
    NQ = _unit(rng.normal(size=(3000, 3)))
    oq = np.zeros(3000, np.int64)
    for grid, keys, sums in zip(a.grids, a.keys, a.sums, strict=True):
        want = 0.7 * a._blend(Q, NQ, oq, grid, keys, sums)
        got = np.zeros((3000, 3))
        arrival_blend(Q, oq * 6 + _axis_bin(NQ), a.lo, a.extent / grid, grid, keys, sums,
                      0.7, got)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_auto_view_directions_are_continuous_across_cell_borders():
    """Regression: a baked point took its own cell's mean arrival direction, so the baked
    specular jumped at every cell border (cell-sized blocks on the kitchen's counter)."""
    from bake.pipeline.radiance_camera import _unit

    rng = np.random.default_rng(5)
    a = _arrivals(rng)
    t = np.linspace(0.05, 0.95, 20001)  # along x through many cell borders, step 4.5e-5
    P = np.c_[t, np.full_like(t, 0.43), np.full_like(t, 0.61)]
    N = np.tile([0.0, 0.0, 1.0], (len(t), 1))
    wo = a.directions(P, N, np.zeros(len(t), np.int64), _unit(np.ones((len(t), 3))))
    assert np.allclose(np.linalg.norm(wo, axis=1), 1.0)
    step = np.linalg.norm(np.diff(wo, axis=0), axis=1)
    assert step.max() < 5e-3, f"direction jumps by {step.max():.3g} between neighbours"
    assert np.linalg.norm(wo[0] - wo[-1]) > 0.1  # ...while still following the arrivals


def test_take_rows_is_indexing_by_slice_mask_or_rows():
    """`take_rows` (what `Surface.subset` and `Lobe.subset` gather with) is a[rows] for a
    slice (a view), a mask and integer rows (copies), on (n, 3) and (n,) arrays."""
    rng = np.random.default_rng(2)
    for a in (rng.random((50, 3)), rng.integers(0, 9, 50)):
        mask = rng.random(50) < 0.4
        rows = rng.permutation(50)[:17]
        for sel in (mask, rows, rows.astype(np.int32), slice(3, 40, 2)):
            assert np.array_equal(take_rows(a, sel), a[sel])
        assert np.shares_memory(take_rows(a, slice(3, 9)), a)
        assert not np.shares_memory(take_rows(a, rows), a)


def test_lobe_axes_and_facing_normals_equal_numpy_definitions():
    """`reflect_kernels.mirror_axes` is -wo mirrored about N (`sampling.reflect`), mirrored
    again about Ng where that left it under the geometric surface, normalised; and
    `facing_normals` flips both normals to wo's side (to the bit); grazing views and normals
    that tilt the mirror under the surface included."""
    k = 4000
    Ng = unit(k)
    N = Ng + 0.6 * RNG.normal(size=(k, 3))  # tilted shading normals: some mirrors go under
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    wo = unit(k)
    wo[: k // 2] *= np.sign(np.einsum("ij,ij->i", wo[: k // 2], Ng[: k // 2]))[:, None]
    R = sampling.reflect(-wo, N)
    below = np.einsum("ij,ij->i", R, Ng) <= 0
    assert 0.05 < below.mean() < 0.95
    R[below] = sampling.reflect(R[below], Ng[below])
    R /= np.linalg.norm(R, axis=1, keepdims=True)
    got = np.empty((k, 3))
    mirror_axes(wo, N, Ng, got)
    np.testing.assert_allclose(got, R, rtol=1e-12, atol=1e-15)  # numpy's dot: another order
    flip = np.where(np.einsum("ij,ij->i", Ng, wo) < 0, -1.0, 1.0)[:, None]
    assert (flip < 0).any() and (flip > 0).any()
    Ng_out, N_out = np.empty((k, 3)), np.empty((k, 3))
    facing_normals(Ng, N, wo, Ng_out, N_out)
    np.testing.assert_array_equal(Ng_out, Ng * flip)
    np.testing.assert_array_equal(N_out, N * flip)
