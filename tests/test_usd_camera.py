"""`--camera /PRIM/PATH`: the UsdGeomCamera a USD stage is viewed through, on the commands that
take a scene (bake, preview render, preview shot); wrong paths and non-USD scenes are one line."""

from __future__ import annotations

import math

import numpy as np
import pytest
import tomli_w

from bake.cli import main as bake_main
from bake.scene.generators import plane, sphere
from bake.scene.load import load_scene
from preview.cli import main as preview_main
from preview.images import read_exr
from tests.test_usd import add_mesh

pytest.importorskip("pxr")


def _stage(path, cameras=("front", "side")):
    """A ball on a floor under a distant light; `front` at +Z looking down -Z, `side` at +X
    turned 90 degrees about Y (looking down -X), its own aperture."""
    from pxr import Gf, Usd, UsdGeom, UsdLux

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)  # (unauthored, USD's fallback is centimetres)
    add_mesh(stage, "/set/floor", plane(width=3.0, depth=3.0))
    ball = add_mesh(stage, "/set/ball", sphere(radius=0.4, subdivisions=3))
    UsdGeom.Xformable(ball).AddTranslateOp().Set(Gf.Vec3d(0.0, 0.4, 0.0))
    UsdLux.DistantLight.Define(stage, "/set/sun").CreateIntensityAttr(2.0)
    for name in cameras:
        cam = UsdGeom.Camera.Define(stage, f"/set/{name}")
        xf = UsdGeom.Xformable(cam)
        if name == "front":
            xf.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.5, 3.0))
        else:
            xf.AddTranslateOp().Set(Gf.Vec3d(2.5, 0.6, 0.0))
            xf.AddRotateYOp().Set(90.0)
            cam.CreateFocalLengthAttr(35.0)
            cam.CreateVerticalApertureAttr(20.0)
            cam.CreateHorizontalApertureAttr(30.0)
    stage.GetRootLayer().Save()
    return path


def test_camera_by_prim_path(tmp_path):
    path = _stage(tmp_path / "set.usda")
    first = load_scene(path).camera
    np.testing.assert_allclose(first.position, [0.0, 0.5, 3.0])
    side = load_scene(path, camera="/set/side").camera
    np.testing.assert_allclose(side.position, [2.5, 0.6, 0.0], atol=1e-12)
    forward = (side.look_at - side.position) / np.linalg.norm(side.look_at - side.position)
    np.testing.assert_allclose(forward, [-1.0, 0.0, 0.0], atol=1e-12)
    assert side.fov == pytest.approx(math.degrees(2 * math.atan(20.0 / 70.0)))
    assert (side.width, side.height) == (540, 360)
    # a TOML over the stage: --camera wins over its [camera]
    toml = tmp_path / "over.toml"
    toml.write_text(tomli_w.dumps({"scene": {"usd": "set.usda"}, "camera": {
        "position": [0.0, 2.0, 2.0], "look_at": [0.0, 0.0, 0.0]}}))
    np.testing.assert_allclose(load_scene(toml).camera.position, [0.0, 2.0, 2.0])
    np.testing.assert_allclose(load_scene(toml, camera="/set/side").camera.position,
                               [2.5, 0.6, 0.0], atol=1e-12)


def test_render_through_the_chosen_camera(tmp_path):
    """preview render --camera /set/side gives the image of the stage whose only camera it is."""
    both = _stage(tmp_path / "both.usda")
    only = _stage(tmp_path / "only.usda", cameras=("side",))
    images = []
    for scene, extra in ((both, ["--camera", "/set/side"]), (only, []), (both, [])):
        out = tmp_path / f"{scene.stem}{len(extra)}.exr"
        assert preview_main(["render", str(scene), "--method", "traced", "--samples", "1",
                             "--size", "24x16", "-o", str(out), "--json", *extra]) == 0
        images.append(read_exr(out))
    np.testing.assert_array_equal(images[0], images[1])
    assert np.abs(images[0] - images[2]).max() > 0.05  # the first camera sees another view


@pytest.mark.parametrize("camera, problem", [
    ("/set/floor", "--camera /set/floor: a Mesh, not a Camera (the stage's cameras: "
                   "/set/front, /set/side)"),
    ("/set/nope", "--camera /set/nope: no prim there (the stage's cameras: /set/front, "
                  "/set/side)"),
])
def test_wrong_camera_is_one_line(tmp_path, capfd, camera, problem):
    path = _stage(tmp_path / "set.usda")
    out = tmp_path / "x.rcache"
    assert bake_main([str(path), "-o", str(out), "--camera", camera]) == 2
    err = capfd.readouterr().err.strip()
    assert err == f"bake: error: {path}: {problem}", err
    assert not out.exists()


def test_camera_needs_a_usd_stage_and_a_prim_path(tmp_path, capfd):
    toml = tmp_path / "plain.toml"
    toml.write_text(tomli_w.dumps({"objects": [{"name": "ball", "generator": "sphere"}]}))
    assert bake_main([str(toml), "--camera", "/set/cam"]) == 2
    err = capfd.readouterr().err.strip()
    assert "plain.toml: --camera /set/cam: picks a camera of the USD stage" in err, err
    assert "\n" not in err
    with pytest.raises(SystemExit) as e:  # argparse: a usage error, exit 2
        bake_main([str(toml), "--camera", "cam"])
    assert e.value.code == 2
    assert "expected a prim path such as /set/cam, got 'cam'" in capfd.readouterr().err
