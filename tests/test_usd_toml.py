"""A TOML scene over a USD stage or a glTF file (`[scene] usd = ...`, `gltf = ...`): the
TOML's settings, camera, lights and `[[prims]]` overrides on top of what the file says.

Truth is a plain TOML scene that spells out, by README's mapping table, what the file and
the overrides together stand for: the two load the same and their traced renders agree.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import tomli_w

from bake.cli import main as bake_main
from bake.errors import SceneError
from bake.scene.generators import plane, sphere
from bake.scene.load import load_scene, scene_from_dict
from preview.reflect import Context, render
from tests.test_gltf import twin as gltf_twin
from tests.test_gltf import write_gltf
from tests.test_usd import add_material, add_mesh

pytest.importorskip("pxr")

CAMERA = {"position": [0.0, 1.2, 3.0], "look_at": [0.0, 0.2, 0.0], "fov": 40.0,
          "resolution": [48, 24]}
BULB_RADIUS, BULB_RADIANCE = 0.05, 300.0


def write_stage(folder):
    """A glossy floor and a metal ball under a small sphere light, Y up, metres."""
    from pxr import Gf, Usd, UsdGeom, UsdLux

    path = folder / "set.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    floor = add_mesh(stage, "/set/floor", plane(width=3.0, depth=3.0, subdivisions=4))
    ball = add_mesh(stage, "/set/ball", sphere(radius=0.4, subdivisions=12))
    UsdGeom.Xformable(ball).AddTranslateOp().Set(Gf.Vec3d(0.2, 0.5, -0.1))
    add_material(stage, "/set/tile", (0.3, 0.35, 0.4), 0.0, 0.3, bind=[floor.GetPrim()])
    add_material(stage, "/set/gold", (0.9, 0.7, 0.2), 1.0, 0.6, bind=[ball.GetPrim()])
    bulb = UsdLux.SphereLight.Define(stage, "/set/bulb")
    bulb.CreateRadiusAttr(BULB_RADIUS)
    bulb.CreateIntensityAttr(BULB_RADIANCE)
    UsdGeom.Xformable(bulb).AddTranslateOp().Set(Gf.Vec3d(0.5, 2.0, 1.0))
    stage.GetRootLayer().Save()
    return path


OVER = {
    "scene": {"usd": "set.usda", "rate": 0.05, "kernel": "paper", "ao_samples": 4, "seed": 3},
    "camera": CAMERA,
    "environment": {"color": [0.1, 0.12, 0.14]},
    "lights": [{"type": "directional", "direction": [-0.3, -1.0, -0.5], "intensity": 0.5}],
    "prims": [
        {"path": "/set/fl*", "lobe": "cone", "cone": 12.0, "reflected": False},
        {"path": "/set/ball", "reflector": False, "rate": 0.02},
    ],
}


def usd_twin():
    """What OVER over set.usda stands for, in plain TOML (README's mapping)."""
    gold_f0 = 0.04 + (0.6 - 0.04) * 1.0  # mean base colour 0.6, metallic 1
    return {
        "scene": {"rate": 0.05, "kernel": "paper", "ao_samples": 4, "seed": 3},
        "camera": CAMERA,
        "environment": {"color": [0.1, 0.12, 0.14]},
        "lights": [
            {"type": "point", "position": [0.5, 2.0, 1.0],
             "intensity": BULB_RADIANCE * math.pi * BULB_RADIUS ** 2},
            {"type": "directional", "direction": [-0.3, -1.0, -0.5], "intensity": 0.5}],
        "materials": {
            "tile": {"color": [0.3, 0.35, 0.4], "diffuse": 1.0, "specular": 0.04,
                     "shininess": 2 / 0.09 ** 2 - 2, "reflectivity": 0.04, "lobe": "cone",
                     "cone": 12.0, "roughness": 0.09},
            "gold": {"color": [0.9, 0.7, 0.2], "diffuse": 0.0, "specular": gold_f0,
                     "shininess": 2 / 0.36 ** 2 - 2, "reflectivity": gold_f0, "lobe": "ggx",
                     "roughness": 0.36},
        },
        "objects": [
            {"name": "floor", "generator": "plane", "material": "tile", "reflected": False,
             "params": {"width": 3.0, "depth": 3.0, "subdivisions": 4}},
            {"name": "ball", "generator": "sphere", "material": "gold", "reflector": False,
             "rate": 0.02, "params": {"radius": 0.4, "subdivisions": 12},
             "transform": {"translate": [0.2, 0.5, -0.1]}},
        ],
    }


def same_scene(a, b, size=(48, 24)):
    """Same settings, objects, materials, lights; traced renders equal to float32 rounding
    of the file's vertices."""
    assert (a.rate, a.kernel, a.ao_samples, a.seed) == (b.rate, b.kernel, b.ao_samples, b.seed)
    for x, y in zip(a.objects, b.objects, strict=True):
        np.testing.assert_allclose(x.vertices, y.vertices, atol=1e-6)
        np.testing.assert_allclose(x.normals, y.normals, atol=1e-6)
        assert (x.reflected, x.reflector, x.rate) == (y.reflected, y.reflector, y.rate), x.name
        assert (x.material.lobe, x.material.texture) == (y.material.lobe, y.material.texture)
        for k in ("color", "emission", "diffuse", "specular", "shininess", "reflectivity",
                  "roughness", "cone"):
            np.testing.assert_allclose(getattr(x.material, k), getattr(y.material, k),
                                       rtol=1e-6, err_msg=f"{x.name} {k}")
    assert [lt.type for lt in a.lights] == [lt.type for lt in b.lights]
    for x, y in zip(a.lights, b.lights, strict=True):
        assert x.intensity == pytest.approx(y.intensity)
    img_a = render(Context.build(a), "traced", 4, size=size, seed=3).image
    img_b = render(Context.build(b), "traced", 4, size=size, seed=3).image
    assert img_b.max() > 0.01  # something is lit
    rmse = float(np.sqrt(np.mean((img_a - img_b) ** 2)))
    assert rmse < 1e-5 * float(img_b.mean()) + 1e-7, rmse


def test_toml_over_usd_is_its_plain_toml_twin(tmp_path):
    write_stage(tmp_path)
    over = scene_from_dict(OVER, tmp_path / "over.toml")
    twin = scene_from_dict(usd_twin(), tmp_path / "twin.toml")
    assert [o.name for o in over.objects] == ["/set/floor", "/set/ball"]
    same_scene(over, twin)
    # the stage alone: its own rate (extent / 256), every prim reflected, no kernel change
    alone = load_scene(tmp_path / "set.usda")
    assert alone.rate == pytest.approx(3.0 / 256) and alone.kernel == "footprint"
    assert all(o.reflected for o in alone.objects) and alone.objects[1].reflector
    assert alone.objects[0].material.lobe == "ggx"  # the override did not leak into the file's


def test_toml_over_gltf_is_its_plain_toml_twin(tmp_path):
    write_gltf(tmp_path)
    over = {"scene": {"gltf": "set.gltf", "rate": 0.04, "ao_samples": 4},
            "prims": [{"path": "fl??r", "lobe": "cone", "cone": 20.0, "reflectivity": 0.3}]}
    want = gltf_twin(0.04)
    want["materials"]["tile"].update(lobe="cone", cone=20.0, reflectivity=0.3)
    same_scene(scene_from_dict(over, tmp_path / "over.toml"),
               scene_from_dict(want, tmp_path / "twin.toml"))


def test_prims_material_replaces_and_later_entries_win(tmp_path):
    write_stage(tmp_path)
    d = copy.deepcopy(OVER)
    d["materials"] = {"chalk": {"color": [0.9, 0.9, 0.9], "reflectivity": 0.0}}
    d["prims"] = [{"path": "/set/*", "material": "chalk"},
                  {"path": "/set/ball", "reflectivity": 0.5, "cone": 5.0}]
    floor, ball = scene_from_dict(d, tmp_path / "over.toml").objects
    assert floor.material.name == "chalk" and not floor.reflector
    assert ball.material.reflectivity == 0.5 and ball.material.cone == 5.0 and ball.reflector
    np.testing.assert_allclose(ball.material.color, 0.9)  # the rest is chalk's
    assert floor.material.reflectivity == 0.0  # the ball's copy, not the shared chalk


@pytest.mark.parametrize("edit, words", [
    (lambda d: d["prims"].append({"path": "/set/lamp*", "cone": 3.0}),
     ["prims[2].path", "matches no object", "/set/floor"]),
    (lambda d: d["prims"].append({"path": "/set/ball", "shiny": True}),
     ["prims[2].shiny", "unknown key"]),
    (lambda d: d["prims"].append({"path": "/set/ball", "cone": 95.0}), ["prims[2].cone"]),
    (lambda d: d["scene"].update(usd="gone.usda"), ["scene.usd", "does not exist"]),
    (lambda d: d["scene"].update(usd="set.toml"), ["scene.usd", "is not a"]),
    (lambda d: d["scene"].update(gltf="set.glb"), ["give one of"]),
])
def test_bad_overrides_are_one_line(tmp_path, capsys, edit, words):
    write_stage(tmp_path)
    d = copy.deepcopy(OVER)
    edit(d)
    with pytest.raises(SceneError):
        scene_from_dict(d, tmp_path / "over.toml")
    (tmp_path / "over.toml").write_text(tomli_w.dumps(d))
    assert bake_main([str(tmp_path / "over.toml"), "-o", str(tmp_path / "x.rcache")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err and "over.toml" in err
    assert all(w in err for w in words), err
    assert not (tmp_path / "x.rcache").exists()
