"""Grooms (bake.hair): coverage of the widened coarse groom, nested strand selection, the bake
covering every strand, the cached reflection of a coarse groom against the full one, hair
shading and bad input."""

from __future__ import annotations

import copy
import time

import numpy as np
import pytest

from bake.errors import SceneError
from bake.pipeline.bakery import bake_scene
from bake.pipeline.dice import dice_scene
from bake.render.geometry import Geometry
from bake.render.kajiya_kay import strand_of
from bake.render.trace import Tracer
from bake.scene.groom import select
from bake.scene.load import scene_from_dict
from preview.metrics import rmse
from preview.reflect import Context, render

SLAB = {
    "camera": {"position": [0.0, 1.0, 1.0], "look_at": [0.0, 0.0, 0.0]},
    "materials": {"fur": {"color": [0.5, 0.4, 0.3]}},
    "objects": [{"name": "patch", "generator": "plane",
                 "params": {"width": 0.2, "depth": 0.2, "subdivisions": 4}}],
    "grooms": [{"name": "fur", "on": "patch", "count": 10000, "length": 0.01,
                "root_width": 0.0004, "tip_width": 0.0004, "curl": 0.3, "clump": 0.3,
                "segments": 4, "seed": 1, "material": "fur"}],
}


def slab(g, **groom):
    d = copy.deepcopy(SLAB)
    d["grooms"][0].update(reflection_granularity=g, **groom)
    return scene_from_dict(d, "slab.toml")


def groom_object(scene, role):
    return next(o for o in scene.objects if o.hair is not None and role in o.visibility)


def _rays(n=20000):
    """Targets on the patch's interior (3 cm from its edges: no ray leaves the fur sideways)
    and three ray families: random directions 30-90 deg above the patch, one parallel
    direction 40 deg above it, straight down."""
    rng = np.random.default_rng(0)
    targets = np.c_[rng.uniform(-0.07, 0.07, n), np.zeros(n), rng.uniform(-0.07, 0.07, n)]
    el, az = np.radians(rng.uniform(30, 90, n)), rng.uniform(0, 2 * np.pi, n)
    random = np.c_[np.cos(el) * np.cos(az), -np.sin(el), np.cos(el) * np.sin(az)]
    e = np.radians(40.0)
    parallel = np.broadcast_to([np.cos(e), -np.sin(e), 0.0], (n, 3)).copy()
    down = np.broadcast_to([0.0, -1.0, 0.0], (n, 3)).copy()
    return targets, (random, parallel, down)


def blocked_fractions(scene):
    """Fraction of rays through the fur (from 3 cm above it down to the patch) that hit a
    strand, for each ray family."""
    o = groom_object(scene, "reflection")
    tracer = Tracer(o.vertices, o.faces)
    targets, families = _rays()
    out = []
    for d in families:
        dist = 0.03 / -d[:, 1]
        h = tracer.intersect(targets - d * dist[:, None], d)
        out.append(float((h.hit & (h.t < dist)).mean()))
    return np.array(out)


# Tolerance, absolute on the blocked fraction: the g = 0.1 groom has ~500 strands over the
# targets' area, whose placement noise is ~0.015 (1 sigma); clumping adds a bias (full-groom
# strands overlap more near the tips than the sparse coarse ones): measured +0.01..+0.03 at
# g = 0.1 over two seeds. 0.05 covers both; the paper's 1/sqrt(g) ("volume") misses by ~0.25.
COVERAGE_TOL = 0.05


def test_widened_coarse_groom_blocks_the_same_fraction_of_rays():
    full = blocked_fractions(slab(1.0))
    assert np.all(full > 0.1) and np.all(full < 0.8)  # a thin, partly transparent slab
    for g in (0.5, 0.2, 0.1):
        coarse = blocked_fractions(slab(g))
        assert np.all(np.abs(coarse - full) < COVERAGE_TOL), (g, coarse, full)


def test_volume_widening_lets_light_through_a_thin_slab():
    """Why the default widens by 1/g: 1/sqrt(g) keeps the volume, not the optical depth."""
    full = blocked_fractions(slab(1.0))
    volume = blocked_fractions(slab(0.1, widen="volume"))
    assert np.all(volume < full - 2 * COVERAGE_TOL), (volume, full)


def test_strand_selection_is_nested_and_the_right_size():
    n, seed = 20000, 5
    previous = None
    for g in (0.05, 0.1, 0.2, 0.5, 1.0):
        kept = set(select(n, g, seed).tolist())
        assert abs(len(kept) - g * n) < 4 * np.sqrt(n * g * (1 - g)) + 1
        if previous is not None:
            assert previous <= kept
        previous = kept
    assert previous == set(range(n))
    s = slab(0.1)
    assert set(groom_object(s, "reflection").hair.kept) <= set(groom_object(s, "camera").hair.kept)
    # Another seed picks other strands.
    assert set(select(n, 0.1, seed + 1).tolist()) != set(select(n, 0.1, seed).tolist())


def test_visibility_sets_and_the_bake_covers_every_strand():
    d = copy.deepcopy(SLAB)
    d["grooms"][0].update(count=300, reflection_granularity=0.2, camera_granularity=0.5)
    d["scene"] = {"rate": 0.004}
    scene = scene_from_dict(d, "slab.toml")
    by_role = {r: groom_object(scene, r) for r in ("camera", "reflection", "bake")}
    assert [by_role[r].hair.granularity for r in ("camera", "reflection", "bake")] == [
        0.5, 0.2, 1.0]
    ctx = Context.build(scene)
    ids = {r: scene.objects.index(o) for r, o in by_role.items()}
    assert ids["camera"] in ctx.visible.object_ids and ids["bake"] not in ctx.visible.object_ids
    assert ctx.reflected.object_ids == [0, ids["reflection"]]
    mp = dice_scene(scene)
    assert set(np.unique(mp.surface.obj)) == {0, ids["bake"]}
    on = mp.surface.obj == ids["bake"]
    strand = strand_of(mp.surface.uv[on])
    seg = np.clip(np.floor(mp.surface.uv[on, 1] * 4), 0, 3).astype(int)
    covered = np.zeros((300, 4), bool)
    covered[strand, seg] = True
    assert covered.all()  # micropolygons along every segment of every strand


def test_file_groom_round_trip(tmp_path):
    n, k = 50, 5
    s = np.linspace(0, 1, k)
    roots = np.c_[np.linspace(-0.05, 0.05, n), np.zeros(n), np.zeros(n)]
    pts = roots[:, None, :] + 0.01 * s[None, :, None] * np.array([0.0, 1.0, 0.0])
    np.savez(tmp_path / "strands.npz", points=pts, widths=np.full(n, 0.001))
    d = copy.deepcopy(SLAB)
    d["grooms"] = [{"name": "brush", "file": "strands.npz", "reflection_granularity": 0.5}]
    scene = scene_from_dict(d, tmp_path / "scene.toml")
    full = groom_object(scene, "bake")
    np.testing.assert_allclose(full.hair.strands.points, pts)
    np.testing.assert_allclose(full.hair.tangent(np.array([[3.5, 0.5]])), [[0.0, 1.0, 0.0]])
    assert len(full.faces) == n * (k - 1) * 4


def test_hair_shading_is_view_independent_in_normal_and_follows_the_tangent():
    """Kajiya-Kay: the bake (outward side) and the reference (side facing the ray) shade a
    strand alike; a strand across the light is lit more than one along it."""
    from bake.render.shade import shade

    d = copy.deepcopy(SLAB)
    d["lights"] = [{"type": "directional", "direction": [0.0, -1.0, 0.0], "intensity": 2.0}]
    d["grooms"][0].update(count=200, curl=0.0, clump=0.0)
    scene = scene_from_dict(d, "slab.toml")
    i = scene.objects.index(groom_object(scene, "bake"))
    geo = Geometry(scene, [i])
    mp = dice_scene(scene, object_ids=[i])
    surf = mp.surface
    wo = np.broadcast_to([0.0, 0.6, 0.8], (len(surf), 3)).copy()
    a = shade(scene, geo, surf, wo, np.random.default_rng(0), face_forward=False)
    flipped = type(surf)(surf.P, -surf.Ng, -surf.N, surf.uv, surf.obj)
    b = shade(scene, geo, flipped, wo, np.random.default_rng(0), face_forward=True)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
    # Grown strands stand up (+Y, leaning at most ~17 deg): light from above is nearly along
    # them, so they are lit far less than a Lambertian floor facing that light would be.
    T = scene.objects[i].hair.tangent(surf.uv)
    lit = a[:, 1] > 0
    sin_tl = np.sqrt(1 - T[lit, 1] ** 2)
    expect = 0.4 / np.pi * 2.0 * sin_tl  # albedo (green) / pi * E * sin(T, L)
    np.testing.assert_allclose(a[lit, 1], expect, rtol=1e-3)


FUR_BALL = {
    "scene": {"rate": 0.004, "ao_samples": 4, "seed": 3, "normal_bins": 0},  # (as calibrated)
    "camera": {"position": [0.0, 0.1, 0.3], "look_at": [0.0, 0.02, 0.0], "fov": 40.0,
               "resolution": [80, 48]},
    "radiance_camera": {"mode": "scene"},
    "environment": {"color": [0.1, 0.1, 0.1]},
    "lights": [{"type": "area", "position": [-0.1, 0.4, -0.05], "u": [0.2, 0.0, 0.0],
                "v": [0.0, 0.0, 0.15], "intensity": 12.0, "samples": 4}],
    "materials": {"floor": {"color": [0.1, 0.1, 0.1], "reflectivity": 0.7, "cone": 8.0},
                  "skin": {"color": [0.3, 0.2, 0.1]},
                  "fur": {"color": [0.8, 0.6, 0.4], "specular": 0.2, "shininess": 20.0}},
    "objects": [
        {"name": "floor", "generator": "plane", "params": {"width": 0.6, "depth": 0.6},
         "material": "floor"},
        {"name": "ball", "generator": "sphere", "params": {"radius": 0.03, "subdivisions": 12},
         "transform": {"translate": [0.0, 0.045, 0.0]}, "material": "skin"}],
    "grooms": [{"name": "fur", "on": "ball", "count": 2000, "length": 0.015,
                "root_width": 0.0006, "tip_width": 0.0002, "curl": 0.3, "clump": 0.3,
                "segments": 4, "seed": 2, "material": "fur",
                "root_color": [0.3, 0.15, 0.08], "tip_color": [0.9, 0.7, 0.45]}],
}

# Relative RMSE (over the reflector pixels whose reflection shows fur) of the cached
# reflection traced against the g = 0.1 groom, against the same traced against g = 1: same
# cache, same seed, 16 samples. Measured 0.075; for scale, the same g = 1 render with
# another seed differs by 0.082 (the 16-sample noise) and removing the fur from the
# reflection rays errs 0.18. (At 64 samples: 0.049 for g = 0.1, 0.033 for g = 0.5.) Those
# figures are the radiance hit-lighting rung's; the material rung (the default) evaluates the
# strands' Kajiya-Kay highlight along each ray at the coarse strands' tangents: 0.111 at 16
# samples, with a seed-to-seed noise of 0.104 and 0.187 without the fur, so there the coarse
# groom is held to the noise alone.
REFLECTION_TOL = 0.10


def _ctx(g, rung="radiance"):
    d = copy.deepcopy(FUR_BALL)
    d["grooms"][0]["reflection_granularity"] = g
    d["scene"]["hit_lighting"] = rung
    d["scene"]["near_field"] = 0.0  # every hit read: the coarse groom's reads are compared
    return Context.build(scene_from_dict(d, "fur_ball.toml"))


@pytest.mark.parametrize("rung", ["radiance", "material"])
def test_cached_reflection_of_a_coarse_groom_matches_the_full_one(rung):
    full = _ctx(1.0, rung)
    bm = bake_scene(full.scene, geometry=full.visible).brickmap
    # unsmoothed (`preview.smoothing`): the yardstick is the 16-sample noise of the pass
    ref = render(full, "cache", 16, brickmap=bm, smoothing=0)
    coarse = _ctx(0.1, rung)
    assert len(coarse.reflected.F) < 0.2 * len(full.reflected.F)
    t0 = time.perf_counter()
    img = render(coarse, "cache", 16, brickmap=bm, smoothing=0)
    t_coarse = time.perf_counter() - t0
    bare = Context(coarse.scene, coarse.visible, Geometry(coarse.scene, [0, 1]))  # no fur
    no_fur = render(bare, "cache", 16, brickmap=bm, smoothing=0).image
    # The pixels whose reflection shows fur: where removing the fur changes them.
    mask = ref.reflector & (np.abs(no_fur - ref.image).max(axis=2) > 1e-3)
    assert mask.sum() > 50
    scale = float(ref.image[mask].mean())
    err = rmse(ref.image, img.image, mask) / scale
    err_bare = rmse(ref.image, no_fur, mask) / scale
    print(f"relative RMSE g=0.1 vs g=1 on {int(mask.sum())} fur pixels: {err:.4f} (no fur: "
          f"{err_bare:.4f}); render {t_coarse:.2f} s vs {ref.seconds:.2f} s; trace (embree) "
          f"{coarse.reflected.tracer.seconds:.3f} s vs {full.reflected.tracer.seconds:.3f} s")
    err_seed = rmse(ref.image, render(full, "cache", 16, brickmap=bm, seed=1,
                                      smoothing=0).image,
                    mask) / scale
    print(f"  16-sample noise (another seed, g=1): {err_seed:.4f}")
    assert err < 1.25 * err_seed  # coarse geometry costs no more than the sampling noise
    if rung == "radiance":
        assert err < REFLECTION_TOL
        assert err < 0.5 * err_bare


def test_the_traced_reference_sees_every_strand_and_stand_in_hits_are_read():
    """Regression: the traced method traced reflection rays against the groom's coarse
    stand-in (g = 0.1, widened) and shaded its hits, which made the fur in a reflection
    2.8x brighter than with every strand (the kitchen's fur ball in the counter). Now the
    traced reference traces the full groom, so its image does not depend on the stand-in's
    granularity at all; and the cache method reads a hit on the stand-in even where it
    would shade (the near field), since the stand-in's look is the cache's."""
    size = (48, 32)
    coarse, full = _ctx(0.1), _ctx(1.0)
    assert coarse.reflected_full is not coarse.reflected and full.reflected_full is full.reflected
    a = render(coarse, "traced", 4, size=size, seed=3)
    b = render(full, "traced", 4, size=size, seed=3)
    np.testing.assert_array_equal(a.image, b.image)
    d = copy.deepcopy(FUR_BALL)
    d["scene"]["near_field"] = 1e6  # every hit in the near field
    ctx = Context.build(scene_from_dict(d, "fur_ball.toml"))
    bm = bake_scene(ctx.scene, geometry=ctx.visible).brickmap
    r = render(ctx, "cache", 4, brickmap=bm, size=size, seed=3)
    stand_in = [i for i, o in enumerate(ctx.scene.objects) if o.stand_in]
    assert stand_in and all(ctx.scene.objects[i].hair is not None for i in stand_in)
    assert r.stats["hits_read"] > 0 and r.stats["hits_shaded"] > 0


def _groom_error(tmp_path, change, drop=()):
    d = copy.deepcopy(SLAB)
    g = d["grooms"][0]
    for k in drop:
        g.pop(k)
    g.update(change)
    path = tmp_path / "bad.toml"
    with pytest.raises(SceneError) as e:
        scene_from_dict(d, path)
    assert str(path) in str(e.value)
    return e.value.key


@pytest.mark.parametrize("change, drop, key", [
    ({"on": "nothing"}, (), "grooms[0].on"),
    ({}, ("on",), "grooms[0].on"),
    ({"count": 0}, (), "grooms[0].count"),
    ({"count": 1.5}, (), "grooms[0].count"),
    ({"length": -1.0}, (), "grooms[0].length"),
    ({"reflection_granularity": 0.0}, (), "grooms[0].reflection_granularity"),
    ({"camera_granularity": 1.5}, (), "grooms[0].camera_granularity"),
    ({"clump": 2.0}, (), "grooms[0].clump"),
    ({"widen": "area"}, (), "grooms[0].widen"),
    ({"root_color": [1.0, 0.0, 0.0]}, (), "grooms[0].tip_color"),
    ({"material": "nope"}, (), "grooms[0].material"),
    ({"colour": 1}, (), "grooms[0].colour"),
    ({"file": "missing.npz"}, ("on", "count", "length", "curl", "clump", "segments"),
     "grooms[0].file"),
    ({"file": "x.npz"}, (), "grooms[0].on"),
])
def test_bad_groom_input_names_file_and_key(tmp_path, change, drop, key):
    assert _groom_error(tmp_path, change, drop) == key


def test_bad_strand_file_names_file_and_key(tmp_path):
    np.savez(tmp_path / "bad.npz", points=np.zeros((4, 3)))
    d = copy.deepcopy(SLAB)
    d["grooms"] = [{"name": "b", "file": "bad.npz"}]
    with pytest.raises(SceneError) as e:
        scene_from_dict(d, tmp_path / "s.toml")
    assert e.value.key == "grooms[0].file" and "points" in e.value.problem
    d["grooms"] = {"name": "b"}
    with pytest.raises(SceneError) as e:
        scene_from_dict(d, tmp_path / "s.toml")
    assert e.value.key == "grooms"


@pytest.mark.parametrize("strata", [False, True])
def test_shading_in_chunks_changes_no_bit(monkeypatch, strata):
    """`shade` traces its points in chunks of about SAMPLE_ROWS sample rows, every random
    number drawn first: the result (radiance and the material rung's light moments) is the
    same to the bit for any chunk size, here with chunk edges inside the groom's points, an
    area light and, with strata, the reference's per-pixel permutations; and the same
    whether the chunks run on the tracer's two workers or one after another on the caller
    (a one-thread tracer, its kernels on numba's threads)."""
    from bake.render import shade as shading
    from bake.render.hit_lighting import LightMoments

    ctx = _ctx(1.0, "material")
    cp, _ = ctx.camera_pass(80, 48)
    assert ctx.scene.objects[2].hair is not None and np.any(cp.surf.obj == 2)
    k, of = len(cp.surf), 4
    layout = None
    if strata:
        rng = np.random.default_rng(5)
        layout = (rng.integers(0, of, k), of, rng.integers(0, k // 3, k), k // 3)
    assert ctx.visible.tracer.threads == 2
    serial = Geometry(ctx.scene, threads=1)
    runs = []
    for rows, geometry in ((1 << 30, ctx.visible), (37, ctx.visible), (37, serial)):
        monkeypatch.setattr(shading, "SAMPLE_ROWS", rows)
        moments = LightMoments.zeros(k, len(ctx.scene.lights))
        out = shading.shade(ctx.scene, geometry, cp.surf, cp.wo, np.random.default_rng(9),
                            light_samples=4, ao_samples=4, strata=layout, moments=moments)
        runs.append((out, moments.E, moments.M))
    for run in runs[1:]:
        for a, b in zip(runs[0], run, strict=True):
            assert np.array_equal(a, b)
    assert runs[0][0].any() and runs[0][1].any()
