"""The fused reflection pass (`preview.reflect`, `bake.render.reflect_kernels`) against the
implementation it replaced, kept here as the reference: per chunk, numpy arrays of owners,
lattice indices and repeated shifts fed to `kernels.lattice_points`, `lobe_directions` and
`keep_above`; `Surface.subset` copies of the hits; h, r and tan_view as numpy passes; a
(k*s, 3) radiance array averaged per pixel. Same seeds, so the images must agree to float
rounding (the summation order of a pixel's samples differs), for both methods, every
bucket (misses, reads, shaded hits: all sharp cones, per-sample GGX) and several chunks.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh

import preview.reflect as reflect_module
from bake.cache.brickmap import lookup
from bake.pipeline.bakery import bake_scene
from bake.render import kernels, reflect_kernels
from bake.render.curvature import Footprints
from bake.render.geometry import Surface
from bake.render.hit_lighting import at_hit, cache_rung, pattern_seed
from bake.render.lobes import Lobe, face_forward, filter_radius, sample_lobe
from bake.render.sampling import reflect
from bake.render.shade import environment_radiance, filtered_detail, shade, with_detail
from bake.scene.load import scene_from_dict
from preview.reflect import Context, level_seed, render
from tests.conftest import ball_on_floor

RNG = np.random.default_rng(7)


# ---------------------------------------------------------------------------------------
# The reference: the reflection pass as it was before the fused kernels
# ---------------------------------------------------------------------------------------
def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def ref_reflection_lobe(scene, surf, wo, cone_deg=None):
    mats = [o.material for o in scene.objects]
    R = reflect(-wo, surf.N)
    below = _dot(R, surf.Ng) <= 0
    R[below] = reflect(R[below], surf.Ng[below])
    R /= np.linalg.norm(R, axis=1, keepdims=True)
    is_ggx = np.array([mats[i].lobe == "ggx" for i in surf.obj], bool)
    theta = np.radians(np.array([mats[i].cone if cone_deg is None else cone_deg
                                 for i in surf.obj], np.float64))
    alpha = np.array([mats[i].roughness for i in surf.obj], np.float64)
    reflectivity = np.array([mats[i].reflectivity for i in surf.obj], np.float64)
    return Lobe(np.ascontiguousarray(R), is_ggx, theta, alpha, reflectivity)


def ref_sample_lobe(surf, wo, lobe, xi, rep):
    n = len(rep)
    d, tan_theta = np.empty((n, 3)), np.empty(n)
    kernels.lobe_directions(np.ascontiguousarray(lobe.R, np.float64), np.cos(lobe.theta),
                            np.tan(lobe.theta), np.ascontiguousarray(surf.N, np.float64),
                            np.ascontiguousarray(wo, np.float64),
                            np.asarray(lobe.alpha, np.float64),
                            np.asarray(lobe.is_ggx, np.bool_), np.asarray(rep, np.int64), xi,
                            d, tan_theta)
    kernels.keep_above(d, np.ascontiguousarray(surf.Ng), rep)
    return d, tan_theta


def ref_lattice(k, s, shifts):
    rep = np.repeat(np.arange(k), s)
    index = np.tile(np.arange(s, dtype=np.float64), k)
    xi = np.empty((k * s, 2))
    kernels.lattice_points(index, np.full(k * s, float(s)), np.repeat(shifts, s, axis=0), xi)
    return rep, index, xi


def ref_filter_radius(kernel, h, tan_theta, s):
    h = np.maximum(h, 0.0)
    if kernel == "footprint":
        return reflect_kernels.FILTER_SCALE * h * tan_theta / np.sqrt(s)
    return np.sqrt(h * tan_theta / s)


def ref_reflect_batch(ctx, method, s, brickmap, kernel, surf, wo, lobe, rng, clock, seed):
    k = len(surf)
    rep, index, xi = ref_lattice(k, s, rng.random((k, 2)))
    d, tan_theta = ref_sample_lobe(surf, wo, lobe, xi, rep)
    hits = ctx.reflected.tracer.intersect(surf.P, d, normals=surf.Ng, index=rep)
    L = np.zeros((k * s, 3))
    miss = ~hits.hit
    L[miss] = environment_radiance(ctx.scene.environment, d[miss])
    hs = ctx.reflected.hits_surface(hits)
    hit = np.flatnonzero(hits.hit)
    t0 = time.perf_counter()
    if method == "traced":
        L[hit] = shade(ctx.scene, ctx.visible, with_detail(ctx.scene, hs), -d[hit], rng,
                       strata=(index[hit], s, rep[hit], k))
    else:
        below = np.array([o.material.trace_below for o in ctx.scene.objects])[surf.obj]
        sharp = np.degrees(np.arctan(tan_theta[hit])) < below[rep[hit]]
        # the near field (Scene.near_field): hits whose radius is under it are shaded too
        h_all = hits.t[hit] * np.einsum("ij,ij->i", d[hit], lobe.R[rep[hit]])
        near = ctx.scene.near_field * brickmap.voxel_size(len(brickmap.levels) - 1)
        sharp |= h_all * tan_theta[hit] < near
        if sharp.any():
            hit_s = hit[sharp]
            L[hit_s] = shade(ctx.scene, ctx.visible, with_detail(ctx.scene, hs.subset(sharp)),
                             -d[hit_s], rng, strata=(index[hit_s], s, rep[hit_s], k))
        soft = ~sharp
        h = hits.t[hit[soft]] * np.einsum("ij,ij->i", d[hit[soft]], lobe.R[rep[hit[soft]]])
        r = ref_filter_radius(kernel, h, tan_theta[hit[soft]], s)
        values, _coverage = lookup(brickmap, hs.P[soft], r, N=hs.N[soft],
                                   level_seed=level_seed(seed))
        if cache_rung(brickmap) == "material":
            tan_view = r / np.maximum(h, 1e-300)
            detailed = filtered_detail(ctx.scene, hs.subset(soft), r)
            footprints = Footprints(ctx.reflected.shape_operators, hits.prim[hit[soft]], r)
            values = at_hit(ctx.scene, detailed.surface, -d[hit[soft]], values,
                            tan_view=tan_view, slope_var=detailed.slope_var,
                            footprints=footprints, seed=seed)
        L[hit[soft]] = values[:, :3]
    clock["lookup"] += time.perf_counter() - t0
    return L.reshape(k, s, 3).mean(axis=1), int(np.count_nonzero(~hits.hit)), \
        0 if method == "traced" else int(np.count_nonzero(sharp))


def reference_render(ctx, method, samples, *, brickmap=None, kernel=None, size, seed=0,
                     clock=None):
    """The image (h, w, 3) float32 and the misses and shaded hits of the cached method.
    `clock["lookup"]` sums the seconds the old pass counted as its lookup."""
    clock = {"lookup": 0.0} if clock is None else clock
    scene = ctx.scene
    kernel = kernel or scene.kernel
    w, h = size
    cp, _ = ctx.camera_pass(w, h)
    image, pix, surf, wo = cp.image.copy(), cp.pix, cp.surf, cp.wo
    is_refl = scene.reflector_mask()[surf.obj]
    rpix, rwo = pix[is_refl], wo[is_refl]
    rs = face_forward(surf.subset(is_refl), rwo)
    lobe = ref_reflection_lobe(scene, rs, rwo)
    reflected = np.zeros((len(rpix), 3))
    per_batch = max(1, reflect_module.RAYS_PER_BATCH // samples)
    misses = shaded = 0
    for b, first in enumerate(range(0, len(rpix), per_batch)):
        sl = slice(first, min(first + per_batch, len(rpix)))
        rng = np.random.default_rng([seed, b])
        reflected[sl], m, c = ref_reflect_batch(ctx, method, samples, brickmap, kernel,
                                                rs.subset(sl), rwo[sl], lobe.subset(sl), rng,
                                                clock, pattern_seed(seed, b))
        misses, shaded = misses + m, shaded + c
    image[rpix] += lobe.reflectivity[:, None] * reflected
    return image.reshape(h, w, 3).astype(np.float32), misses, shaded


# ---------------------------------------------------------------------------------------
# A small scene with every bucket: a dented, scratched cone floor (reads; misses towards
# the sky), a GGX ball sharper than its trace_below in part of its lobe (shaded per
# sample), and a near-mirror wall below the default trace_below (every hit shaded).
# ---------------------------------------------------------------------------------------
def every_bucket_scene(mesh_dir, rung, bins):
    trimesh.creation.box(extents=[0.05, 1.0, 1.5]).export(mesh_dir / "wall.obj")
    d = ball_on_floor(mesh_dir)
    d["camera"]["resolution"] = [48, 27]
    d["scene"].update(hit_lighting=rung, normal_bins=bins)
    d["materials"]["floor"].update(
        specular=0.4, shininess=30.0, dents={"amplitude": 0.002, "scale": 0.2, "seed": 1},
        scratches={"depth": 0.2, "density": 40.0, "seed": 2})
    d["materials"]["ball"].update(reflectivity=0.5, lobe="ggx", roughness=0.2,
                                  trace_below=25.0)
    d["materials"]["mirror"] = {"color": [0.1, 0.1, 0.1], "reflectivity": 0.8, "cone": 1.5,
                                "specular": 0.2}
    d["objects"].append({"name": "wall", "mesh": "wall.obj", "material": "mirror",
                         "transform": {"translate": [-0.9, 0.45, -0.3],
                                       "rotate": [0.0, 20.0, 0.0]}})
    return scene_from_dict(d, mesh_dir / "s.toml")


@pytest.mark.parametrize("rung,bins", [("material", 6), ("radiance", 0)])
def test_fused_pass_equals_the_reference(mesh_dir, monkeypatch, rung, bins):
    scene = every_bucket_scene(mesh_dir, rung, bins)
    ctx = Context.build(scene)
    bm = bake_scene(scene, rate=0.1, geometry=ctx.visible).brickmap
    assert cache_rung(bm) == rung and bool(bm.bins) == bool(bins)
    size = (48, 27)
    # small chunks: several per image, the last one short (the buffers' prefixes are used)
    monkeypatch.setattr(reflect_module, "RAYS_PER_BATCH", 1000)
    for method, s, kernel in (("cache", 16, "footprint"), ("cache", 5, "paper"),
                              ("traced", 16, None), ("traced", 3, None)):
        # the pass before spatial reuse and smoothing (`preview.reuse`, `preview.smoothing`,
        # tested on their own)
        new = render(ctx, method, s, brickmap=bm, kernel=kernel, size=size, seed=3,
                     reuse_neighbours=0, smoothing=0)
        old, misses, shaded = reference_render(ctx, method, s, brickmap=bm, kernel=kernel,
                                               size=size, seed=3)
        n_refl = int(new.reflector.sum())
        per_chunk = 1000 // s
        assert n_refl > per_chunk and n_refl % per_chunk  # two chunks or more, one short
        assert misses > 0
        if method == "cache":
            assert 0 < shaded < n_refl * s - misses  # both reads and shaded hits
        np.testing.assert_allclose(new.image, old, rtol=1e-6, atol=1e-7)


def test_sampling_kernel_equals_the_kernels_it_fuses():
    """`reflect_kernels.lobe_samples` gives `lattice_points` + `lobe_directions` +
    `keep_above`'s directions and cones to the bit: cones and GGX, grazing views (samples
    mirrored above the surface), tangent samples."""
    k, s = 3000, 7
    N = RNG.normal(size=(k, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    Ng = N + 0.4 * RNG.normal(size=(k, 3))
    Ng /= np.linalg.norm(Ng, axis=1, keepdims=True)
    wo = N + RNG.normal(size=(k, 3)) * np.where(RNG.random(k) < 0.3, 3.0, 0.5)[:, None]
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    surf = Surface(RNG.normal(size=(k, 3)), Ng, N, RNG.random((k, 2)),
                   np.zeros(k, np.int32))
    R = reflect(-wo, N)
    lobe = Lobe(np.ascontiguousarray(R), RNG.random(k) < 0.5, RNG.uniform(0, 1.5, k),
                RNG.choice([0.0, 1e-4, 0.05, 0.3, 1.0], k), np.ones(k))
    shifts = RNG.random((k, 2))
    shifts[:10] = 0.0  # lattice points at 0
    rep, _index, xi = ref_lattice(k, s, shifts)
    want_d, want_tan = ref_sample_lobe(surf, wo, lobe, xi, rep)
    got_d, got_tan = sample_lobe(surf, wo, lobe, s, shifts)
    assert np.array_equal(got_d, want_d) and np.array_equal(got_tan, want_tan)


@pytest.mark.parametrize("kernel", ["footprint", "paper"])
def test_filter_radius_equals_its_numpy_formula(kernel):
    h = np.concatenate([RNG.exponential(size=1000), [0.0, -1.0, 1e-300, 1e30, np.nan]])
    tan = np.concatenate([RNG.uniform(0, 2, 1000), [0.1, 0.1, 0.1, 0.1, 0.1]])
    for s in (1, 3, 16):
        np.testing.assert_allclose(filter_radius(kernel, h, tan, s),
                                   ref_filter_radius(kernel, h, tan, s), rtol=1e-15,
                                   equal_nan=True)
    with pytest.raises(ValueError):
        filter_radius("box", h, tan, 4)


@pytest.mark.parametrize("near", [0.0, 0.05])
def test_split_hits_buckets_rows_in_order(near):
    """Each ray lands in exactly one bucket, in ray order within its pixel, and a read
    carries its hit's radius and footprint as the numpy definitions give them; a hit whose
    lobe footprint h tan(theta) is under `near` (the near field) is shaded, and a hit on a
    coarse stand-in (a groom's reflection strands) is always read."""
    k, s = 200, 6
    n = k * s
    prim = np.where(RNG.random(n) < 0.2, -1, RNG.integers(0, 50, n)).astype(np.int32)
    u, v = RNG.random(n).astype(np.float32), RNG.random(n).astype(np.float32)
    t = RNG.exponential(size=n)
    d = RNG.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    R = RNG.normal(size=(k, 3))
    R /= np.linalg.norm(R, axis=1, keepdims=True)
    tan = RNG.uniform(0, 0.5, n)
    sharp = RNG.integers(0, 3, k).astype(np.int8)
    below = RNG.uniform(0, 20, k)
    stand_in = RNG.random(50) < 0.2  # per triangle
    buf = reflect_module._Buffers.empty(k, s)
    moff, roff, soff = buf.moff, buf.roff, buf.soff
    reflect_kernels.split_hits(s, prim, u, v, t, d, R, tan, sharp, below, 0, near, stand_in,
                               buf.bucket, moff, roff, soff, buf.miss_d, buf.read_prim,
                               buf.read_u, buf.read_v, buf.read_r, buf.read_tan_view,
                               buf.read_wo, buf.shade_rows)
    rep = np.repeat(np.arange(k), s)
    hit = prim >= 0
    by_sample = np.degrees(np.arctan(tan)) < below[rep]
    footprint = t * np.einsum("ij,ij->i", d, R[rep]) * tan
    on_stand_in = hit & stand_in[np.maximum(prim, 0)]
    shaded = hit & ~on_stand_in & ((sharp[rep] == reflect_kernels.ALWAYS)
                                   | ((sharp[rep] == reflect_kernels.BY_SAMPLE) & by_sample)
                                   | ((footprint < near) & (near > 0)))
    assert not near or (footprint[hit] < near).any()
    assert (on_stand_in & (sharp[rep] == reflect_kernels.ALWAYS)).any()  # read all the same
    read = hit & ~shaded
    assert (moff[k], roff[k], soff[k]) == (n - hit.sum(), read.sum(), shaded.sum())
    assert np.array_equal(moff, np.concatenate([[0], np.cumsum(np.bincount(rep[~hit],
                                                                         minlength=k))]))
    assert np.array_equal(buf.miss_d[:moff[k]], d[~hit])
    assert np.array_equal(buf.shade_rows[:soff[k]], np.flatnonzero(shaded))
    nr = roff[k]
    assert np.array_equal(buf.read_prim[:nr], prim[read])
    assert np.array_equal(buf.read_u[:nr], u[read]) and np.array_equal(buf.read_v[:nr], v[read])
    h = t[read] * np.einsum("ij,ij->i", d[read], R[rep[read]])
    r = ref_filter_radius("footprint", h, tan[read], s)
    np.testing.assert_allclose(buf.read_r[:nr], r, rtol=1e-12)
    np.testing.assert_allclose(buf.read_tan_view[:nr], r / np.maximum(h, 1e-300), rtol=1e-12)
    assert np.array_equal(buf.read_wo[:nr], -d[read])



@pytest.mark.parametrize("allocation", ["uniform", "objects"])
def test_chunks_on_workers_equal_one_thread(mesh_dir, monkeypatch, allocation):
    """The pass's chunks run on the tracer's two workers (`Tracer.map_workers`), each with
    its own buffers and random stream: the image is the same to the bit as on a one-thread
    context, for both methods, with several chunks, of several sample counts where the
    pilot's allocation gives each object its own (4, 8, 16 here), and `progress` hears of
    every chunk, in order, on the calling thread."""
    import threading

    from preview.allocate import Allocation

    def by_object(obj, s, *_):
        return Allocation(np.array([4, 8, 16])[np.asarray(obj) % 3], 3, 0.0, 0.5)

    monkeypatch.setattr(reflect_module, "allocate", by_object)
    scene = every_bucket_scene(mesh_dir, "material", 6)
    two, one = Context.build(scene), Context.build(scene, threads=1)
    assert two.reflected.tracer.threads == 2 and one.reflected.tracer.threads == 1
    bm = bake_scene(scene, rate=0.1, geometry=two.visible).brickmap
    monkeypatch.setattr(reflect_module, "RAYS_PER_BATCH", 1000)
    for method in ("cache", "traced"):
        calls = []
        a = render(two, method, 16, brickmap=bm, size=(48, 27), seed=3, reuse_neighbours=0,
                   allocation=allocation,
                   progress=lambda i, n, calls=calls: calls.append(
                       (i, n, threading.current_thread())))
        b = render(one, method, 16, brickmap=bm, size=(48, 27), seed=3, reuse_neighbours=0,
                   allocation=allocation)
        assert np.array_equal(a.image, b.image) and a.reflected.any()
        assert a.stats["samples_mean"] == b.stats["samples_mean"]
        assert (a.stats["samples_mean"] < 16) == (allocation == "objects")
        n = calls[0][1]
        assert n > 2 and [c[:2] for c in calls] == [(i + 1, n) for i in range(n)]
        assert all(c[2] is threading.main_thread() for c in calls)
        assert a.stats["hits_read"] == b.stats["hits_read"]
        assert a.stats["hits_shaded"] == b.stats["hits_shaded"]


def test_a_render_cancelled_from_progress_leaves_the_next_one_whole(mesh_dir, monkeypatch):
    """The viewer cancels a render by raising from its `progress` (called on the calling
    thread as each chunk ends): the exception reaches the caller, the chunks still queued on
    the workers are dropped, and the next render on the same context is the same image as
    on a fresh one."""
    scene = every_bucket_scene(mesh_dir, "material", 6)
    ctx = Context.build(scene)
    bm = bake_scene(scene, rate=0.1, geometry=ctx.visible).brickmap
    monkeypatch.setattr(reflect_module, "RAYS_PER_BATCH", 500)
    size = (96, 54)  # about 80 chunks

    class Stop(Exception):
        pass

    def stop(i, n):
        assert n > 4
        if i == 1:
            raise Stop

    chunks, total = [], []
    batch = reflect_module._reflect_batch
    monkeypatch.setattr(reflect_module, "_reflect_batch",
                        lambda *a, **k: (chunks.append(1), batch(*a, **k)))
    with pytest.raises(Stop):
        render(ctx, "cache", 16, brickmap=bm, size=size, seed=3,
               progress=lambda i, n: (total.append(n), stop(i, n)))
    time.sleep(0.5)  # the chunks already running finish; none queued starts
    # (not a fixed bound: the workers may finish a few more before the caller, waiting for
    # the GIL, hears of the second)
    assert len(chunks) < total[0]
    monkeypatch.setattr(reflect_module, "_reflect_batch", batch)
    after = render(ctx, "cache", 16, brickmap=bm, size=size, seed=3)
    fresh = render(Context.build(scene), "cache", 16, brickmap=bm, size=size, seed=3)
    # (to float rounding: the reuse's vectorised sums follow its arrays' alignment)
    np.testing.assert_allclose(after.image, fresh.image, rtol=1e-6, atol=1e-7)
    assert after.stats["hits_read"] == fresh.stats["hits_read"]
