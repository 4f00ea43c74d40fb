"""The streaming bake (bake.pipeline.bakery, module docstring) against the in-process one.

Both find the same root cube before dicing and shade every triangle range from its own stream,
so with a chunk budget small enough to cut each object into several pieces the streaming
cache must hold the in-process cache's bricks exactly and its sums up to summation order (and
the float64 levels' one rounding per chunk), and a read on a chunk boundary must agree: a
seam would show there first."""

from __future__ import annotations

import re

import numpy as np
import pytest

from bake.cache import streaming
from bake.cache.brickmap import lookup
from bake.errors import BakeError
from bake.pipeline import bakery, dice
from bake.pipeline.bakery import bake_scene
from bake.pipeline.dice import chunk_blocks, object_rates, stream_blocks
from bake.pipeline.need import Need
from bake.render.geometry import Geometry
from bake.scene.load import scene_from_dict
from tests.conftest import ball_on_floor

BLOCK = 700  # micropolygons per shading stream: a few dozen ranges on this scene
CHUNK = 6000  # micropolygons a streaming chunk holds: several chunks per object


def _scene(mesh_dir, rung="material", bins=6):
    d = ball_on_floor(mesh_dir)
    d["scene"].update(rate=0.1, hit_lighting=rung, normal_bins=bins)
    d["materials"]["ball"]["dents"] = {"amplitude": 0.01, "scale": 0.2}
    return scene_from_dict(d, mesh_dir / "s.toml")


@pytest.fixture
def small_chunks(monkeypatch):
    monkeypatch.setattr(dice, "STREAM_BLOCK", BLOCK)
    monkeypatch.setattr(bakery, "CHUNK_POINTS", CHUNK)
    monkeypatch.setattr(bakery, "STREAM_ABOVE", CHUNK)
    splats = []

    class Counting(bakery.StreamingBuild):
        def splat(self, *args, **kwargs):
            splats.append(len(args[0]))
            return super().splat(*args, **kwargs)

    monkeypatch.setattr(bakery, "StreamingBuild", Counting)
    return splats


def _same_map(a, b):
    np.testing.assert_array_equal(a.origin, b.origin)
    assert a.size == b.size and a.depth == b.depth and a.channels == b.channels
    scale = max(float(np.abs(lv.data).max()) for lv in a.levels)
    for la, lb in zip(a.levels, b.levels, strict=True):
        np.testing.assert_array_equal(la.keys, lb.keys)
        np.testing.assert_allclose(la.data, lb.data, rtol=2e-5, atol=2e-6 * scale)


def _mixed_need(scene):
    """A need of per-triangle rates (what `estimate_need` gives), finer than this scene's:
    points of several sizes, some entering fewer levels."""
    rates = {i: np.where(np.arange(len(o.faces)) % 3 == 0, 0.05, 0.12)
             for i, o in enumerate(scene.objects)}
    return Need(objects=list(rates), rates=rates)


@pytest.mark.parametrize("rung, bins, need", [("material", 6, None), ("radiance", 0, None),
                                              ("material", 6, "rates")])
def test_streaming_equals_in_process(mesh_dir, small_chunks, rung, bins, need):
    scene = _scene(mesh_dir, rung, bins)
    geo = Geometry(scene)
    need = _mixed_need(scene) if need else None
    one = bake_scene(scene, geometry=geo, need=need, keep_points=True)  # in process
    assert not small_chunks
    streamed = bake_scene(scene, geometry=geo, need=need)
    assert streamed.baked is None and streamed.points == one.points > 4 * CHUNK
    assert len(small_chunks) >= 4 and sum(small_chunks) == one.points  # it did stream

    # the chunks cut objects into pieces (a chunk starting inside an object)
    rates = object_rates(scene, None, one.need.objects if one.need else None,
                         one.need.rates if one.need else None)
    chunks = chunk_blocks(stream_blocks(scene, rates), CHUNK)
    inside = [c[0] for c in chunks if c[0].start > 0]
    assert len(inside) >= 2, chunks

    _same_map(one.brickmap, streamed.brickmap)
    assert bool(one.brickmap.bins) == bool(bins)
    for a, b in zip(one.brickmap.bins or (), streamed.brickmap.bins or (), strict=True):
        _same_map(a, b)
    assert one.brickmap.meta == streamed.brickmap.meta

    # no seams: reads at the first micropolygons of chunks that start inside an object
    mp = one.baked.micropolygons
    rows = np.concatenate([np.flatnonzero((mp.surface.obj == r.obj) & (mp.stream == r.start))[:20]
                           for r in inside])
    P, N = mp.surface.P[rows], mp.surface.N[rows]
    for r in (0.0, 2 * one.brickmap.voxel_size(one.brickmap.depth)):
        ra, ca = lookup(one.brickmap, P, r, N=N)
        rb, cb = lookup(streamed.brickmap, P, r, N=N)
        assert np.all(ca > 0)
        np.testing.assert_allclose(rb, ra, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(cb, ca, rtol=1e-5, atol=1e-6)


def test_streams_do_not_depend_on_chunking(mesh_dir, monkeypatch):
    """Different chunk budgets, the same cache: the streams follow the triangle ranges."""
    monkeypatch.setattr(dice, "STREAM_BLOCK", BLOCK)
    scene = _scene(mesh_dir)
    geo = Geometry(scene)
    maps = []
    for chunk in (3000, 9000):
        monkeypatch.setattr(bakery, "CHUNK_POINTS", chunk)
        monkeypatch.setattr(bakery, "STREAM_ABOVE", chunk)
        maps.append(bake_scene(scene, geometry=geo).brickmap)
    _same_map(*maps)


def test_budget_refused_before_any_work(mesh_dir, monkeypatch):
    monkeypatch.setattr(bakery, "CHUNK_POINTS", CHUNK)
    monkeypatch.setattr(bakery, "STREAM_ABOVE", CHUNK)

    def boom(*args, **kwargs):
        raise AssertionError("diced or built before the budget check")

    monkeypatch.setattr(bakery, "dice_blocks", boom)
    monkeypatch.setattr(bakery, "StreamingBuild", boom)
    monkeypatch.setattr(bakery, "Geometry", boom)
    with pytest.raises(BakeError, match="over the budget of 1000 points"):
        bake_scene(_scene(mesh_dir), max_points=1000)


def test_streaming_budget_is_the_cache_not_the_points(mesh_dir, small_chunks, monkeypatch):
    """A streaming bake is held to the budget's bytes by its cache (`check_budget`), not by
    BYTES_PER_POINT times its micropolygons: fewer points than it dices pass where the cache
    fits, which refuses the in-process bake; a budget below the triangles' estimate of the
    cache is refused before the cover, one below the covered bricks after the cover, both
    before anything is diced."""
    monkeypatch.setattr(bakery, "STREAM_PROCESS_BYTES", 0)  # the cache alone, on this scale
    monkeypatch.setattr(bakery, "STREAM_CHUNK_BYTES_PER_POINT", 0)
    scene = _scene(mesh_dir)
    plan = bakery.plan_bake(scene, max_points=1 << 40, streamed=True)
    estimate = bakery.estimate_cache_bytes(scene, plan.rates, plan.cube, plan.channels)
    covered = bakery.covered_build(plan).candidate_bytes(plan.channels)
    assert 0 < estimate <= covered  # an estimate of the cache, below the bricks it is given
    per_point = bakery.BYTES_PER_POINT
    fits = -(-covered // per_point)  # the fewest points whose bytes hold the covered bricks
    assert fits < plan.points
    per_points = re.escape(f"{plan.points:.3g} micropolygons") + ".*400 bytes each"
    with pytest.raises(BakeError, match=per_points):
        bake_scene(scene, max_points=fits, keep_points=True)  # in process: the points count
    assert bake_scene(scene, max_points=fits).points == plan.points  # streamed: it fits

    def boom(*args, **kwargs):
        raise AssertionError("diced before the budget check")

    monkeypatch.setattr(bakery, "dice_blocks", boom)
    covers, cover = [], bakery.StreamingBuild.cover

    def counted(self, *args, **kwargs):
        covers.append(1)
        return cover(self, *args, **kwargs)

    monkeypatch.setattr(bakery.StreamingBuild, "cover", counted)
    with pytest.raises(BakeError, match="streamed, the bake holds its cache and one chunk"):
        bake_scene(scene, max_points=int(estimate // per_point) - 1)
    assert not covers  # refused from the triangles alone
    with pytest.raises(BakeError, match="over the budget of .* points"):
        bake_scene(scene, max_points=int((estimate + covered) / 2 // per_point))
    assert covers  # refused once the cover had found its bricks, not diced



def test_dicing_in_parts_writes_the_same_micropolygons(mesh_dir, monkeypatch):
    """`dice_blocks` writes its parts into arrays of the blocks' count as they are made: parts
    of a few triangles (a small CHUNK_MICROPOLYGONS) give the one-part dicing's arrays to the
    bit, in order, and a miscounted block is an error, not a short or overrun array."""
    monkeypatch.setattr(dice, "STREAM_BLOCK", BLOCK)
    scene = _scene(mesh_dir)
    rates = object_rates(scene)
    blocks = stream_blocks(scene, rates)
    whole = dice.dice_blocks(scene, rates, blocks)
    monkeypatch.setattr(dice, "CHUNK_MICROPOLYGONS", 50)
    parts = dice.dice_blocks(scene, rates, blocks)
    for a, b in zip(dice._fields(whole), dice._fields(parts), strict=True):
        np.testing.assert_array_equal(a, b)
    wrong = [dice.TriangleRange(b.obj, b.start, b.stop, b.count + 1) for b in blocks[:2]]
    with pytest.raises(ValueError, match="counted"):
        dice.dice_blocks(scene, rates, wrong)


def test_triangle_box_test_never_misses_an_overlap():
    """The cover's separating-axis test against points sampled on the triangle: a triangle
    with a point inside the cube must be found overlapping it (a miss would drop that brick's
    weight); one whose every point is far from the cube must not."""
    rng = np.random.default_rng(3)
    uv = rng.random((4000, 2))
    uv = np.where(uv.sum(axis=1, keepdims=True) > 1, 1 - uv, uv)
    hits = misses = 0
    for _ in range(3000):
        v = rng.normal(size=(3, 3)) * rng.choice([0.05, 0.5, 2.0])
        c, h = rng.normal(size=3) * 0.5, float(rng.choice([0.05, 0.3, 1.0]))
        pts = v[0] + uv[:, :1] * (v[1] - v[0]) + uv[:, 1:] * (v[2] - v[0])
        inside = np.all(np.abs(pts - c) <= h, axis=1).any()
        found = streaming._tri_box(v, c[0], c[1], c[2], h)
        if inside:
            assert found, (v, c, h)
            hits += 1
        # (points on the triangle at most ~2% of its size apart: 4000 samples)
        gap = np.max(np.abs(pts - c), axis=1).min() - h
        if gap > 0.05 * np.ptp(v, axis=0).max():
            assert not found, (v, c, h, gap)
            misses += 1
    assert hits > 300 and misses > 300, (hits, misses)
