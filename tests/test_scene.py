"""Scene files: what loads, and every kind of bad input as a clear SceneError."""

import copy

import numpy as np
import pytest

from bake.errors import SceneError
from bake.scene.load import load_scene, scene_from_dict
from preview.cli import main as preview_main


def write_toml(path, text):
    path.write_text(text)
    return path


def test_loads_objects_materials_lights(ball_scene):
    s = ball_scene
    assert [o.name for o in s.objects] == ["floor", "ball"]
    assert s.objects[0].reflector and not s.objects[1].reflector
    assert [light.type for light in s.lights] == ["area", "directional"]
    # transform applied: the ball's lowest point touches y = 0
    assert abs(s.objects[1].vertices[:, 1].min()) < 1e-6
    np.testing.assert_allclose(np.linalg.norm(s.objects[1].normals, axis=1), 1.0)


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="no such file"):
        load_scene(tmp_path / "nope.toml")


def test_not_toml(tmp_path):
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(write_toml(tmp_path / "a.toml", "[camera\nposition = 1"))


def test_unknown_key_names_file_and_key(ball_scene_dict, mesh_dir):
    d = copy.deepcopy(ball_scene_dict)
    d["camera"]["fob"] = 40
    with pytest.raises(SceneError) as e:
        scene_from_dict(d, mesh_dir / "k.toml")
    assert "k.toml" in str(e.value) and "camera.fob" in str(e.value)
    assert "unknown key" in str(e.value)


@pytest.mark.parametrize("where,key,value,match", [
    ("camera", "fov", "wide", "expected a number"),
    ("camera", "position", [0, 1], "list of 3 numbers"),
    ("camera", "resolution", [0, 10], "positive integers"),
    ("camera", "resolution", [640], "width, height"),
    ("scene", "rate", -1.0, "must be positive"),
    ("scene", "kernel", "gauss", "must be one of"),
    ("scene", "ao_samples", 2.5, "expected an integer"),
])
def test_wrong_types_and_values(ball_scene_dict, mesh_dir, where, key, value, match):
    d = copy.deepcopy(ball_scene_dict)
    d[where][key] = value
    with pytest.raises(SceneError, match=match) as e:
        scene_from_dict(d, mesh_dir / "s.toml")
    assert f"{where}.{key}" in str(e.value)


def test_material_errors(ball_scene_dict, mesh_dir):
    for patch, match in [({"cone": 95.0}, r"\[0, 90\)"), ({"lobe": "phong"}, "one of"),
                         ({"texture": {"kind": "plaid"}}, "unknown texture kind"),
                         ({"texture": {"kind": "checker", "size": 3}}, "unknown parameter"),
                         ({"reflectivity": -0.5}, "negative")]:
        d = copy.deepcopy(ball_scene_dict)
        d["materials"]["floor"].update(patch)
        with pytest.raises(SceneError, match=match):
            scene_from_dict(d, mesh_dir / "s.toml")
    d = copy.deepcopy(ball_scene_dict)
    d["objects"][0]["material"] = "marble"
    with pytest.raises(SceneError, match="no material named 'marble'"):
        scene_from_dict(d, mesh_dir / "s.toml")


def test_nan_vertex_is_an_error(ball_scene_dict, mesh_dir):
    (mesh_dir / "bad.obj").write_text("v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n")
    d = copy.deepcopy(ball_scene_dict)
    d["objects"][1]["mesh"] = "bad.obj"
    with pytest.raises(SceneError, match="NaN or infinite"):
        scene_from_dict(d, mesh_dir / "s.toml")


def test_degenerate_triangles_dropped_and_all_degenerate_is_an_error(ball_scene_dict, mesh_dir,
                                                                     caplog):
    (mesh_dir / "mixed.obj").write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 2 0 0\nf 1 2 3\nf 1 2 4\nf 1 1 2\n")
    d = copy.deepcopy(ball_scene_dict)
    d["objects"][1]["mesh"] = "mixed.obj"
    with caplog.at_level("INFO"):
        s = scene_from_dict(d, mesh_dir / "s.toml")
    assert len(s.objects[1].faces) == 1
    assert "dropped 2 degenerate" in caplog.text
    (mesh_dir / "flat.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    d["objects"][1]["mesh"] = "flat.obj"
    with pytest.raises(SceneError, match="degenerate"):
        scene_from_dict(d, mesh_dir / "s.toml")


def test_missing_mesh_and_empty_scene(ball_scene_dict, mesh_dir):
    d = copy.deepcopy(ball_scene_dict)
    d["objects"][1]["mesh"] = "gone.obj"
    with pytest.raises(SceneError, match="does not exist"):
        scene_from_dict(d, mesh_dir / "s.toml")
    d["objects"] = []
    with pytest.raises(SceneError, match="no objects"):
        scene_from_dict(d, mesh_dir / "s.toml")


def test_unknown_generator_and_bad_params(ball_scene_dict, mesh_dir):
    d = copy.deepcopy(ball_scene_dict)
    d["objects"][1] = {"generator": "teapot"}
    with pytest.raises(SceneError, match="unknown generator"):
        scene_from_dict(d, mesh_dir / "s.toml")
    d["objects"][1] = {"generator": "sphere", "params": {"radius": "big"}}
    with pytest.raises(SceneError, match="params.radius"):
        scene_from_dict(d, mesh_dir / "s.toml")


def test_cli_reports_user_errors_without_traceback(ball_scene_dict, mesh_dir, tmp_path, capsys):
    bad = write_toml(tmp_path / "bad.toml", "[camera]\nposition = [0, 1, 2]\n")
    code = preview_main(["render", str(bad), "--method", "traced", "--samples", "4",
                         "-o", str(tmp_path / "x.png")])
    err = capsys.readouterr().err
    assert code == 2 and "bad.toml" in err and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()
    for args in (["--samples", "0"], ["--samples", "4", "--size", "0x10"]):
        with pytest.raises(SystemExit) as e:
            preview_main(["render", str(bad), "--method", "traced", *args,
                          "-o", str(tmp_path / "x.png")])
        assert e.value.code == 2
    err = capsys.readouterr().err
    assert "must be positive" in err


def test_render_api_rejects_non_positive_samples(ball_scene):
    from preview.reflect import Context, render

    with pytest.raises(ValueError, match="samples must be positive"):
        render(Context.build(ball_scene), "traced", 0)


def test_environment_image_lights_and_is_seen(ball_scene_dict, mesh_dir):
    """A lat-long sky: half bright (upper), half black; a miss looking up sees the bright half."""
    from PIL import Image

    from bake.render.shade import environment_radiance

    img = np.zeros((32, 64, 3), np.uint8)
    img[:16] = 255
    Image.fromarray(img).save(mesh_dir / "sky.png")
    d = copy.deepcopy(ball_scene_dict)
    d["environment"] = {"color": [1.0, 1.0, 1.0], "image": "sky.png"}
    s = scene_from_dict(d, mesh_dir / "s.toml")
    up, down = np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, -1.0, 0.0]])
    np.testing.assert_allclose(environment_radiance(s.environment, up), 1.0)
    np.testing.assert_allclose(environment_radiance(s.environment, down), 0.0)
    d["environment"]["image"] = "nosuch.png"
    with pytest.raises(SceneError, match="environment.image"):
        scene_from_dict(d, mesh_dir / "s.toml")
