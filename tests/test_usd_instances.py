"""Which USD prims are drawn: instances and PointInstancers give the geometry of their
flattened twin; proxy, guide and invisible prims do not appear; unsupported prims are named
once; a broken stage is one line.

Truth: the same set written three ways (plain prims, instanceable references, a
PointInstancer) traces the same image; a stage with extra hidden prims traces the image of
the stage without them.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from bake.cli import main as bake_main
from bake.scene.generators import box, plane, sphere
from bake.scene.load import load_scene
from preview.reflect import Context, render
from tests.test_usd import add_material, add_mesh

pytest.importorskip("pxr")

# (translate, rotate about Y in degrees, uniform scale) of each crate; 180 degrees and 0.5
# are exact in the PointInstancer's half-float orientations and float scales
PLACES = [((-0.6, 0.0, 0.0), 0.0, 1.0), ((0.6, 0.0, 0.2), 180.0, 1.0),
          ((0.0, 0.0, -0.6), 0.0, 0.5)]


def _stage(path):
    from pxr import Gf, Usd, UsdGeom, UsdLux

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    floor = add_mesh(stage, "/set/floor", plane(width=3.0, depth=3.0, subdivisions=2))
    add_material(stage, "/set/looks/tile", (0.3, 0.3, 0.3), 0.0, 0.2, bind=[floor.GetPrim()])
    add_material(stage, "/set/looks/red", (0.8, 0.2, 0.1), 0.0, 0.9)
    sun = UsdLux.DistantLight.Define(stage, "/set/sun")
    sun.CreateIntensityAttr(2.0)
    UsdGeom.Xformable(sun).AddRotateXOp().Set(-60.0)
    cam = UsdGeom.Camera.Define(stage, "/set/cam")
    UsdGeom.Xformable(cam).AddTranslateOp().Set(Gf.Vec3d(0.0, 1.0, 3.0))
    UsdGeom.Xformable(cam).AddRotateXOp().Set(-15.0)
    return stage


def _crate(stage, root):
    """A crate: a box raised onto the floor and a ball on it, both red, under `root`."""
    from pxr import Gf, UsdGeom, UsdShade

    UsdGeom.Xform.Define(stage, root)
    b = add_mesh(stage, f"{root}/box", box(extents=(0.3, 0.3, 0.3)))
    UsdGeom.Xformable(b).AddTranslateOp().Set(Gf.Vec3d(0.0, 0.15, 0.0))
    s = add_mesh(stage, f"{root}/ball", sphere(radius=0.1, subdivisions=8))
    UsdGeom.Xformable(s).AddTranslateOp().Set(Gf.Vec3d(0.05, 0.4, 0.0))
    red = UsdShade.Material(stage.GetPrimAtPath("/set/looks/red"))
    for prim in (b.GetPrim(), s.GetPrim()):
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(red)


def _place(stage, path, where):
    from pxr import Gf, UsdGeom

    (t, ry, k) = where
    x = UsdGeom.Xformable(stage.GetPrimAtPath(path))
    x.AddTranslateOp().Set(Gf.Vec3d(*t))
    x.AddRotateYOp().Set(ry)
    x.AddScaleOp().Set(Gf.Vec3f(k, k, k))


def flattened(folder):
    stage = _stage(folder / "flat.usda")
    for i, where in enumerate(PLACES):
        _crate(stage, f"/set/crate{i}")
        _place(stage, f"/set/crate{i}", where)
    stage.GetRootLayer().Save()
    return folder / "flat.usda"


def instanced(folder):
    stage = _stage(folder / "instanced.usda")
    stage.CreateClassPrim("/protos")  # abstract: not drawn where it is defined
    _crate(stage, "/protos/crate")
    for i, where in enumerate(PLACES):
        prim = stage.DefinePrim(f"/set/crate{i}", "Xform")
        prim.GetReferences().AddInternalReference("/protos/crate")
        prim.SetInstanceable(True)
        _place(stage, f"/set/crate{i}", where)
    stage.GetRootLayer().Save()
    return folder / "instanced.usda"


def point_instanced(folder):
    from pxr import Gf, UsdGeom

    stage = _stage(folder / "points.usda")
    pi = UsdGeom.PointInstancer.Define(stage, "/set/crates")
    _crate(stage, "/set/crates/protos/crate")  # beneath the instancer: drawn only through it
    pi.CreatePrototypesRel().SetTargets(["/set/crates/protos/crate"])
    extra = ((0.0, 0.0, 0.9), 0.0, 1.0)  # a fourth instance, switched off below
    places = PLACES + [extra]
    pi.CreateProtoIndicesAttr([0] * len(places))
    pi.CreatePositionsAttr([Gf.Vec3f(*t) for t, _, _ in places])
    pi.CreateOrientationsAttr([Gf.Quath(1, 0, 0, 0) if ry == 0 else Gf.Quath(0, 0, 1, 0)
                               for _, ry, _ in places])
    pi.CreateScalesAttr([Gf.Vec3f(k, k, k) for _, _, k in places])
    pi.DeactivateId(len(places) - 1)
    stage.GetRootLayer().Save()
    return folder / "points.usda"


def traced(scene, size=(64, 32)):
    return render(Context.build(scene), "traced", 4, size=size, seed=5).image


def test_instances_and_point_instances_trace_like_their_flattened_twin(tmp_path):
    flat = load_scene(flattened(tmp_path))
    assert len(flat.objects) == 1 + 2 * len(PLACES)
    want = traced(flat)
    assert want.max() > 0.01
    scenes = [load_scene(instanced(tmp_path)), load_scene(point_instanced(tmp_path))]
    for scene in scenes:
        assert len(scene.objects) == len(flat.objects)  # the switched-off instance is gone
        assert len({o.name for o in scene.objects}) == len(scene.objects)  # unique names
        for a, b in zip(flat.objects, scene.objects, strict=True):
            np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-6)
            np.testing.assert_allclose(a.normals, b.normals, atol=1e-6)
            np.testing.assert_allclose(a.material.color, b.material.color)
        rmse = float(np.sqrt(np.mean((traced(scene) - want) ** 2)))
        assert rmse < 1e-5 * float(want.mean()) + 1e-7, rmse
    names = [o.name for o in scenes[1].objects]
    assert names[1:3] == ["/set/crates[0]/crate/box", "/set/crates[0]/crate/ball"]


def test_proxy_guide_and_invisible_prims_do_not_appear(tmp_path, caplog):
    from pxr import Gf, Usd, UsdGeom, UsdLux

    plain = flattened(tmp_path)
    hidden = tmp_path / "hidden.usda"
    stage = Usd.Stage.Open(str(plain))
    stage.GetRootLayer().Export(str(hidden))
    stage = Usd.Stage.Open(str(hidden))
    # in plain view of the camera, each would change the image if it were drawn
    for path, purpose in (("/set/proxy_box", "proxy"), ("/set/guide_box", "guide")):
        m = add_mesh(stage, path, box(extents=(0.4, 0.4, 0.4)))
        m.CreatePurposeAttr(purpose)
        UsdGeom.Xformable(m).AddTranslateOp().Set(Gf.Vec3d(0.0, 0.5, 0.8))
    group = UsdGeom.Xform.Define(stage, "/set/proxy_group")  # inherited by its child
    group.CreatePurposeAttr("proxy")
    add_mesh(stage, "/set/proxy_group/child", sphere(radius=0.3))
    hide = UsdGeom.Xform.Define(stage, "/set/hidden")
    hide.CreateVisibilityAttr(UsdGeom.Tokens.invisible)
    add_mesh(stage, "/set/hidden/child", sphere(radius=0.3))  # inherits invisible
    UsdLux.SphereLight.Define(stage, "/set/hidden/lamp").CreateIntensityAttr(1e4)
    render_box = add_mesh(stage, "/set/render_box", box(extents=(0.2, 0.2, 0.2)))
    render_box.CreatePurposeAttr("render")  # drawn: a final-frame renderer's purpose
    # unsupported prims, each to be named once
    UsdGeom.Cube.Define(stage, "/set/cube_a")
    UsdGeom.Cube.Define(stage, "/set/cube_b")
    UsdLux.CylinderLight.Define(stage, "/set/tube")
    stage.GetRootLayer().Save()

    with caplog.at_level(logging.INFO, logger="bake.scene.usd"):
        scene = load_scene(hidden)
    want = load_scene(plain)
    names = [o.name for o in want.objects] + ["/set/render_box"]
    assert [o.name for o in scene.objects] == names
    assert len(scene.lights) == len(want.lights)
    scene.objects.pop()  # the render-purpose box is drawn; without it, the plain set
    np.testing.assert_array_equal(traced(scene), traced(want))
    notes = [r.getMessage().split("not read: ")[1] for r in caplog.records
             if "not read: " in r.getMessage()]
    assert len(notes) == 1 and notes[0].count("Cube") == 1, notes
    assert notes[0] == "2 Cube (/set/cube_a, /set/cube_b); 1 CylinderLight (/set/tube)"


def _refused(path, capfd):
    out = path.parent / "x.rcache"
    assert bake_main([str(path), "-o", str(out)]) == 2
    err = capfd.readouterr().err.strip()  # capfd: pxr's own warnings would go to fd 2
    assert "\n" not in err and "Traceback" not in err and "Warning" not in err, err
    assert not out.exists()
    return err


def test_missing_reference_sublayer_and_bad_syntax_are_one_line(tmp_path, capfd):
    ref = tmp_path / "ref.usda"
    ref.write_text('#usda 1.0\ndef Xform "set" {\n'
                   '    def Mesh "chair" (references = @chair.usda@</chair>) {}\n}\n')
    err = _refused(ref, capfd)
    assert "ref.usda: [/set/chair]" in err and "chair.usda" in err
    sub = tmp_path / "sub.usda"
    sub.write_text('#usda 1.0\n(\n    subLayers = [@layout.usda@]\n)\n')
    err = _refused(sub, capfd)
    assert "sub.usda" in err and "layout.usda" in err and "sublayer" in err
    bad = tmp_path / "bad.usda"
    bad.write_text('#usda 1.0\ndef Xform "set" { garbage }\n')
    err = _refused(bad, capfd)
    assert "bad.usda: cannot open USD stage" in err and ":2:" in err  # the line it broke on


def test_missing_texture_is_one_line(tmp_path, capfd):
    from pxr import Usd

    path = tmp_path / "tex.usda"
    stage = Usd.Stage.CreateNew(str(path))
    floor = add_mesh(stage, "/set/floor", plane())
    add_material(stage, "/set/tile", None, texture="gone.png", bind=[floor.GetPrim()])
    stage.GetRootLayer().Save()
    err = _refused(path, capfd)
    assert "tex.usda: [/set/tile/texture.inputs:file]: texture image gone.png does not exist" \
        in err, err
