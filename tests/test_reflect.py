"""The ray-traced reference against analytic truth and invariants."""

import copy

import numpy as np
import pytest

from bake.scene.load import scene_from_dict
from bake.scene.textures import evaluate_texture
from preview.reflect import Context, render
from tests.conftest import ball_on_floor, transformed


def write_quad_obj(path, corners, uv):
    lines = [f"v {x} {y} {z}" for x, y, z in corners] + [f"vt {u} {v}" for u, v in uv]
    lines += ["f 1/1 2/2 3/3", "f 1/1 3/3 4/4"]
    path.write_text("\n".join(lines) + "\n")


def traced(d, path, samples, seed=0, **kw):
    scene = scene_from_dict(copy.deepcopy(d), path)
    return render(Context.build(scene), "traced", samples, seed=seed, **kw)


def test_white_sphere_under_constant_sky_is_the_sky(mesh_dir):
    """Furnace: albedo 1, unoccluded, constant environment L -> radiance exactly L."""
    d = ball_on_floor(mesh_dir)
    d["lights"] = []
    d["materials"]["ball"] = {"color": [1.0, 1.0, 1.0]}
    d["objects"] = d["objects"][1:]
    r = traced(d, mesh_dir / "s.toml", 4)
    sky = np.broadcast_to(d["environment"]["color"], (r.image.size // 3, 3))
    np.testing.assert_allclose(r.image.reshape(-1, 3), sky, rtol=1e-5)


def test_closed_emissive_box_reflects_its_emission(mesh_dir):
    """Furnace: inside a closed box of emission E (no diffuse), a mirror floor reads E."""
    import trimesh

    trimesh.creation.box(extents=[4.0, 4.0, 4.0]).export(mesh_dir / "room.obj")
    write_quad_obj(mesh_dir / "mirror.obj", [[-1, -1.5, 1], [1, -1.5, 1], [1, -1.5, -1],
                                             [-1, -1.5, -1]], [[0, 0], [1, 0], [1, 1], [0, 1]])
    E = [0.5, 0.7, 0.9]
    d = {"camera": {"position": [0, 0, 1.5], "look_at": [0, -1.5, 0], "fov": 60,
                    "resolution": [32, 24]},
         "lights": [{"type": "point", "position": [0, 1, 0], "intensity": 5.0}],
         "materials": {"wall": {"emission": E, "diffuse": 0.0},
                       "mirror": {"diffuse": 0.0, "reflectivity": 1.0, "cone": 30.0}},
         "objects": [{"mesh": "room.obj", "material": "wall"},
                     {"mesh": "mirror.obj", "material": "mirror"}]}
    r = traced(d, mesh_dir / "s.toml", 16)
    assert r.reflector.sum() > 50
    np.testing.assert_allclose(r.image.reshape(-1, 3), np.broadcast_to(E, (32 * 24, 3)),
                               rtol=1e-6)


def test_mirror_reproduces_a_known_texture(mesh_dir):
    """Cone 0: each mirror pixel shows the checker wall at the analytically mirrored ray."""
    write_quad_obj(mesh_dir / "floor.obj", [[-4, 0, 4], [4, 0, 4], [4, 0, -4], [-4, 0, -4]],
                   [[0, 0], [1, 0], [1, 1], [0, 1]])
    write_quad_obj(mesh_dir / "wall.obj", [[-2, 0, -2], [2, 0, -2], [2, 4, -2], [-2, 4, -2]],
                   [[0, 0], [1, 0], [1, 1], [0, 1]])
    checker = {"kind": "checker", "scale": 6.0}
    d = {"camera": {"position": [0, 1, 3], "look_at": [0, -0.3, 0], "fov": 50,
                    "resolution": [96, 64]},
         "lights": [{"type": "directional", "direction": [0, 0, -1], "intensity": 1.0}],
         "materials": {"mirror": {"diffuse": 0.0, "reflectivity": 1.0, "cone": 0.0},
                       "wall": {"texture": checker}},
         "objects": [{"mesh": "floor.obj", "material": "mirror"},
                     {"mesh": "wall.obj", "material": "wall"}]}
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    r = render(Context.build(scene), "traced", 1)
    from preview.reflect import camera_rays

    O, D = camera_rays(scene.camera, 96, 64)
    t_floor = -O[:, 1] / D[:, 1]
    P = O + t_floor[:, None] * D
    R = D * [1, -1, 1]
    t_wall = (-2 - P[:, 2]) / R[:, 2]
    W = P + t_wall[:, None] * R
    uv = np.column_stack([(W[:, 0] + 2) / 4, W[:, 1] / 4])
    on_wall = (t_floor > 0) & (t_wall > 0) & (np.abs(W[:, 0]) < 2) & (W[:, 1] > 0) & (W[:, 1] < 4)
    mask = r.reflector.reshape(-1) & on_wall
    expected = evaluate_texture("checker", {"scale": 6.0}, uv[mask], W[mask]) / np.pi
    got = r.image.reshape(-1, 3)[mask]
    assert mask.sum() > 1000
    close = np.all(np.abs(got - expected) < 1e-4, axis=1)
    assert close.mean() > 0.98, f"{close.mean():.3f} of mirror pixels match the wall"


def test_same_seed_same_image_and_other_seed_differs(ball_scene_dict, mesh_dir):
    a = traced(ball_scene_dict, mesh_dir / "s.toml", 4, seed=3)
    b = traced(ball_scene_dict, mesh_dir / "s.toml", 4, seed=3)
    c = traced(ball_scene_dict, mesh_dir / "s.toml", 4, seed=4)
    assert np.array_equal(a.image, b.image)
    assert not np.array_equal(a.image, c.image)


@pytest.mark.parametrize("scale,offset", [(1e-3, 0.0), (1e4, 0.0), (1.0, 1e5),
                                          (1e-3, 1e5)])
def test_traced_image_is_scale_and_translation_invariant(ball_scene_dict, mesh_dir, scale,
                                                         offset):
    """Area and directional lights and the sky are scale invariant, so the image must be."""
    ref = traced(ball_scene_dict, mesh_dir / "s.toml", 8)
    moved = traced(transformed(ball_scene_dict, scale, (offset, offset / 2, -offset)),
                   mesh_dir / "s.toml", 8)
    assert np.array_equal(ref.reflector, moved.reflector) or \
        np.mean(ref.reflector != moved.reflector) < 0.002
    rmse = np.sqrt(np.mean((ref.image - moved.image) ** 2))
    assert rmse < 0.01 * ref.image.mean(), rmse


def test_error_falls_at_least_like_inverse_sqrt_samples(ball_scene_dict, mesh_dir):
    path = mesh_dir / "s.toml"
    ref = traced(ball_scene_dict, path, 256, seed=99)
    mask = ref.reflector
    errs = []
    for s in (1, 4, 16):
        img = traced(ball_scene_dict, path, s, seed=1).image
        errs.append(np.sqrt(np.mean((img[mask] - ref.image[mask]) ** 2)))
    slope = np.polyfit(np.log([1, 4, 16]), np.log(errs), 1)[0]
    assert errs[0] > errs[1] > errs[2]
    assert slope < -0.4, (errs, slope)


def test_grazing_views_give_finite_images(ball_scene_dict, mesh_dir):
    d = copy.deepcopy(ball_scene_dict)
    d["camera"]["position"] = [0.0, 0.002, 4.0]  # almost in the floor's plane
    d["camera"]["look_at"] = [0.0, 0.0, 0.0]
    d["materials"]["floor"]["cone"] = 60.0
    r = traced(d, mesh_dir / "s.toml", 16)
    assert r.reflector.any() and np.all(np.isfinite(r.image))


def test_camera_pass_is_computed_once_per_scene_content(ball_scene_dict, mesh_dir):
    """Renders of one Context reuse its camera pass (same image as a fresh Context's, its cost
    still reported), and an edited material gets a new one."""
    scene = scene_from_dict(copy.deepcopy(ball_scene_dict), mesh_dir / "s.toml")
    ctx = Context.build(scene)
    first = render(ctx, "traced", 4, size=(32, 18), seed=3)
    again = render(ctx, "traced", 8, size=(32, 18), seed=4)
    assert not first.stats["camera_pass_reused"] and again.stats["camera_pass_reused"]
    assert again.stats["seconds_primary"] == first.stats["seconds_primary"] > 0
    assert again.seconds >= again.stats["seconds_primary"]
    fresh = render(Context.build(scene_from_dict(copy.deepcopy(ball_scene_dict),
                                                 mesh_dir / "s.toml")),
                   "traced", 8, size=(32, 18), seed=4)
    np.testing.assert_array_equal(again.image, fresh.image)
    assert again.rays == fresh.rays
    scene.objects[1].material.color = np.array([0.1, 0.9, 0.1])  # the ball, seen by the camera
    edited = render(ctx, "traced", 8, size=(32, 18), seed=4)
    assert not edited.stats["camera_pass_reused"]
    assert not np.array_equal(edited.image, again.image)


def test_components_split_the_image(ball_scene_dict, mesh_dir, tmp_path):
    """--component: the reflection term is 0 off the reflectors, own + reflected = all, and
    the reflected term of a floor of reflectivity k scales with k."""
    from preview.cli import main as preview_main
    from preview.images import read_exr

    r = traced(ball_scene_dict, mesh_dir / "s.toml", 4, size=(32, 18))
    refl = r.component("reflected")
    assert np.all(refl[~r.reflector] == 0) and refl[r.reflector].max() > 0
    np.testing.assert_allclose(r.component("own") + refl, r.image, atol=1e-6)
    d = copy.deepcopy(ball_scene_dict)
    d["materials"]["floor"]["reflectivity"] = 0.4
    half = traced(d, mesh_dir / "s.toml", 4, size=(32, 18))
    np.testing.assert_allclose(half.component("reflected"), refl * 0.5, rtol=1e-5, atol=1e-7)
    import tomli_w

    scene = mesh_dir / "scene.toml"
    scene.write_text(tomli_w.dumps(ball_scene_dict))
    out = tmp_path / "refl.exr"
    assert preview_main(["render", str(scene), "--method", "traced", "--samples", "4",
                         "--size", "32x18", "--component", "reflected", "-o", str(out)]) == 0
    np.testing.assert_allclose(read_exr(out), refl, atol=1e-6)
