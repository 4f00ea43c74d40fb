"""Need-driven bake: only what reflection rays reach, no finer than they ask for."""

import copy
from types import SimpleNamespace

import numpy as np

from bake.pipeline.bakery import bake_scene
from bake.pipeline.need import _face_rates, estimate_need
from bake.scene.load import scene_from_dict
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


def test_point_size_keeps_coarse_points_out_of_fine_levels():
    from bake.cache.brickmap import build_brickmap, lookup

    rng = np.random.default_rng(0)
    n = 20000
    P = np.column_stack([rng.uniform(0, 1, n), np.zeros(n), rng.uniform(0, 1, n)])
    area = np.full(n, 1.0 / n)
    coarse = P[:, 0] > 0.5  # the right half was diced coarsely
    size = np.where(coarse, 0.05, 0.005)
    rad = np.where(coarse[:, None], [0.2, 0.4, 0.6], [0.9, 0.1, 0.3]).astype(np.float32)
    bm = build_brickmap(P, area, rad, 0.005, point_size=size)
    plain = build_brickmap(P, area, rad, 0.005)
    assert sum(bm.brick_counts()) < sum(plain.brick_counts())
    for lvl, level in enumerate(bm.levels):
        in_level = ~coarse | (bm.voxel_size(lvl) >= 0.05 * (1 - 1e-9))
        np.testing.assert_allclose(level.data[..., 3].sum(), area[in_level].sum(), rtol=1e-5)
    # a fine read in the coarse half falls back to the coarse levels: still its exact colour
    q = np.column_stack([rng.uniform(0.6, 0.95, 500), np.zeros(500), rng.uniform(0.05, 0.95, 500)])
    rgb, cov = lookup(bm, q, np.full(500, 0.001))
    np.testing.assert_allclose(rgb, np.broadcast_to([0.2, 0.4, 0.6], (500, 3)), rtol=1e-5)
    assert np.all(cov > 0.99)


def test_a_big_triangle_reached_only_inside_gets_the_rate_asked_there():
    """Regression: a triangle took the finest radius asked for in the cells of its corners
    and centroid only, so a wall of a few big triangles whose middle alone the rays reach
    (the kitchen's backsplash behind the cup, seen in the counter) was diced at the coarsest
    rate, its fine levels empty: reads there fell back to a blurred parent (+10% radiance)."""
    tri = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    obj = SimpleNamespace(rate=None, vertices=tri, faces=np.array([[0, 1, 2]]))
    scene = SimpleNamespace(rate=0.002, objects=[obj])
    grid, lo = 20, np.zeros(3)
    cell = 1.0 / grid
    # asked for at two points inside, in cells no corner nor the centroid (1/3, 0, 1/3) is in,
    # and coarser elsewhere (a far corner's cell)
    P = np.array([[0.2, 0.0, 0.52], [0.55, 0.0, 0.3], [0.97, 0.0, 0.01]])
    r = np.array([0.007, 0.006, 0.03])
    np.testing.assert_allclose(_face_rates(scene, 0, P, r, lo, cell, grid), [0.006])
    # never finer than the object's own rate; reached nowhere: the coarsest asked
    scene.rate = 0.01
    np.testing.assert_allclose(_face_rates(scene, 0, P, r, lo, cell, grid), [0.01])
    far = np.array([[5.0, 5.0, 5.0]])
    obj2 = SimpleNamespace(rate=None, vertices=tri + 0.5, faces=np.array([[0, 1, 2]]))
    scene2 = SimpleNamespace(rate=0.002, objects=[obj2])
    np.testing.assert_allclose(_face_rates(scene2, 0, far, np.array([0.004]), lo, cell, grid),
                               [0.004])
