"""Dicing: area conservation, micropolygon size, nothing culled."""

import copy

import numpy as np
import pytest

from bake.pipeline.dice import _template, dice_scene, subdivisions
from bake.scene.load import scene_from_dict


def mesh_area(o):
    tri = o.vertices[o.faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                axis=1).sum()


@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_template_tiles_the_triangle(n):
    t = _template(n)
    assert t.shape == (n * n, 3, 3)
    np.testing.assert_allclose(t.sum(axis=2), 1.0)
    # in the unit right triangle the sub-triangle areas sum to its area, each equal
    e1, e2 = t[:, 1, 1:] - t[:, 0, 1:], t[:, 2, 1:] - t[:, 0, 1:]
    a = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    np.testing.assert_allclose(a, 0.5 / n**2)


@pytest.mark.parametrize("rate", [0.2, 0.05, 0.013])
def test_areas_sum_to_mesh_area_and_edges_respect_the_rate(ball_scene, rate):
    mp = dice_scene(ball_scene, rate)
    for i, o in enumerate(ball_scene.objects):
        np.testing.assert_allclose(mp.area[mp.surface.obj == i].sum(), mesh_area(o), rtol=1e-9)
    # micropolygon edges: area of an equilateral triangle of edge `rate` bounds every one
    assert mp.area.max() <= np.sqrt(3) / 4 * rate**2 * (1 + 1e-9)
    assert len(mp) >= sum(mesh_area(o) for o in ball_scene.objects) / (np.sqrt(3) / 4 * rate**2)


def test_subdivisions_bound_every_sub_edge():
    rng = np.random.default_rng(0)
    tri = rng.normal(size=(500, 3, 3))
    rate = 0.1
    n = subdivisions(tri, rate)
    edges = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2)
    assert np.all(edges / n[:, None] <= rate * (1 + 1e-9))
    assert np.all(edges.max(axis=1) / np.maximum(n - 1, 1e-9) > rate * (1 - 1e-9))


def test_back_faces_and_hidden_faces_are_diced(ball_scene):
    """The floor box's underside faces away from the camera and is never seen: diced."""
    mp = dice_scene(ball_scene, 0.1)
    floor = mp.surface.obj == 0
    down = mp.surface.Ng[floor][:, 1] < -0.99
    np.testing.assert_allclose(mp.area[floor][down].sum(), 16.0, rtol=1e-9)  # 4 x 4 underside
    cam = ball_scene.camera.position
    facing_away = np.einsum("ij,ij->i", mp.surface.Ng, cam - mp.surface.P) < 0
    assert facing_away.sum() > 0.3 * len(mp)


def test_only_reflected_objects_are_diced_and_per_object_rate(ball_scene_dict, mesh_dir):
    d = copy.deepcopy(ball_scene_dict)
    d["objects"][0]["reflected"] = False
    d["objects"][1]["rate"] = 0.02
    s = scene_from_dict(d, mesh_dir / "s.toml")
    mp = dice_scene(s, 0.2)
    assert set(np.unique(mp.surface.obj)) == {1}
    assert mp.area.max() <= np.sqrt(3) / 4 * 0.02**2 * (1 + 1e-9)


def test_dents_displace_within_amplitude(ball_scene_dict, mesh_dir):
    d = copy.deepcopy(ball_scene_dict)
    d["materials"]["ball"]["dents"] = {"amplitude": 0.01, "scale": 0.1}
    s = scene_from_dict(d, mesh_dir / "s.toml")
    plain = dice_scene(scene_from_dict(ball_scene_dict, mesh_dir / "s.toml"), 0.05)
    dented = dice_scene(s, 0.05)
    ball = plain.surface.obj == 1
    moved = np.linalg.norm(dented.surface.P[ball] - plain.surface.P[ball], axis=1)
    assert moved.max() <= 0.01 * (1 + 1e-6) and moved.max() > 0.002
    assert np.all(np.isfinite(dented.surface.N))
