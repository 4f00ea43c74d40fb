"""The near field (`Scene.near_field`): reflection hits whose filter radius is under that
many of the cache's finest voxels are shaded as the traced method shades them, not read.

Truth here: a near field wider than every read makes the cached render the traced one, bit
for bit (same strata and draws); none reads every hit; the shaded hits are the close ones
(a ball's contact with the floor); a bad value is a scene error.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest

from bake.errors import SceneError
from bake.pipeline.bakery import bake_scene
from bake.scene.load import scene_from_dict
from preview.reflect import Context, render

SIZE = (48, 27)


def _scene(d, mesh_dir, near_field):
    d = copy.deepcopy(d)
    d["scene"]["near_field"] = near_field
    return scene_from_dict(d, mesh_dir / "s.toml")


@pytest.fixture
def baked(ball_scene_dict, mesh_dir):
    scene = _scene(ball_scene_dict, mesh_dir, 0.0)
    ctx = Context.build(scene)
    return ctx, bake_scene(scene, rate=0.1, geometry=ctx.visible).brickmap


def _cached(ctx, bm, d, mesh_dir, near_field):
    scene = _scene(d, mesh_dir, near_field)
    return render(Context(scene, ctx.visible, ctx.reflected), "cache", 8, brickmap=bm,
                  size=SIZE, seed=3, reuse_neighbours=0, smoothing=0)


def test_a_near_field_wider_than_every_read_is_the_traced_render(baked, ball_scene_dict,
                                                                 mesh_dir):
    ctx, bm = baked
    all_shaded = _cached(ctx, bm, ball_scene_dict, mesh_dir, 1e9)
    traced = render(ctx, "traced", 8, size=SIZE, seed=3)
    assert all_shaded.stats["hits_read"] == 0 and all_shaded.stats["hits_shaded"] > 0
    assert np.array_equal(all_shaded.image, traced.image)


def test_no_near_field_reads_every_hit_and_the_default_shades_the_close_ones(
        baked, ball_scene_dict, mesh_dir):
    ctx, bm = baked
    none = _cached(ctx, bm, ball_scene_dict, mesh_dir, 0.0)
    assert none.stats["hits_shaded"] == 0 and none.stats["hits_read"] > 0
    near = _cached(ctx, bm, ball_scene_dict, mesh_dir, 1.0)
    total = near.stats["hits_shaded"] + near.stats["hits_read"]
    assert total == none.stats["hits_read"]
    assert 0 < near.stats["hits_shaded"] < total
    # what changed is where the floor meets the ball: pixels whose reflection rays are short
    changed = np.abs(near.image - none.image).max(axis=2) > 0
    assert changed.any() and not changed[near.reflector].all()


def test_a_negative_near_field_is_a_scene_error(ball_scene_dict, mesh_dir):
    with pytest.raises(SceneError, match="near_field"):
        _scene(ball_scene_dict, mesh_dir, -1.0)
