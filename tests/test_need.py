"""Need-driven bake: only what reflection rays reach, no finer than they ask for."""

import copy

import numpy as np

from bake.bakery import bake_scene
from bake.need import estimate_need
from bake.scene import scene_from_dict
from preview.reflect import Context, render


def scene_with_hidden_ball(ball_scene_dict, mesh_dir):
    d = copy.deepcopy(ball_scene_dict)
    # a second ball far behind the camera: reflected, but no reflection ray can reach it
    d["objects"].append({"name": "hidden", "mesh": "ball.obj", "material": "ball",
                         "transform": {"translate": [0.0, 0.5, 9.0]}})
    d["scene"]["rate"] = 0.02
    return scene_from_dict(d, mesh_dir / "s.toml")


def test_unreached_objects_are_not_baked_and_fewer_points(ball_scene_dict, mesh_dir):
    scene = scene_with_hidden_ball(ball_scene_dict, mesh_dir)
    need = estimate_need(scene)
    names = [scene.objects[i].name for i in need.objects]
    assert "hidden" not in names and "ball" in names
    for i, r in need.rates.items():
        assert len(r) == len(scene.objects[i].faces)
        assert np.all(r >= scene.rate) and np.all(np.isfinite(r))
    uniform = bake_scene(scene)
    needed = bake_scene(scene, need=need)
    assert needed.points < 0.7 * uniform.points


def test_need_driven_error_close_to_uniform(ball_scene_dict, mesh_dir):
    scene = scene_with_hidden_ball(ball_scene_dict, mesh_dir)
    ctx = Context.build(scene)
    ref = render(ctx, "traced", 128, seed=3)
    m = ref.reflector
    errs = {}
    for name, need in (("uniform", None), ("need", "auto")):
        bm = bake_scene(scene, need=need).brickmap
        img = render(ctx, "cache", 16, brickmap=bm).image
        errs[name] = np.sqrt(np.mean((img[m] - ref.image[m]) ** 2))
    assert errs["need"] <= 1.25 * errs["uniform"] + 1e-4, errs
