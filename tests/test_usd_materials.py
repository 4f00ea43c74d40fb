"""UsdPreviewSurface's specular workflow and opacity (bake/scene/usd.py, README "glTF and USD
scenes"): F0 = mean(specularColor), the diffuse albedo whole, metallic unused; specularColor
unused in the metallic workflow; opacity below 1 named once in the log."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from bake.scene.generators import plane
from bake.scene.load import load_scene
from tests.test_usd import add_material, add_mesh

pytest.importorskip("pxr")


def _surface(stage, path, floor, diffuse, specular, rough, workflow, metallic=1.0, opacity=None):
    from pxr import Gf, Sdf, UsdShade

    add_material(stage, path, diffuse, metallic, rough, bind=[floor.GetPrim()])
    shader = UsdShade.Shader.Get(stage, f"{path}/surface")
    shader.CreateInput("specularColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*specular))
    shader.CreateInput("useSpecularWorkflow", Sdf.ValueTypeNames.Int).Set(workflow)
    if opacity is not None:
        shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(opacity)


def test_specular_workflow_and_opacity(tmp_path, caplog):
    from pxr import Gf, Usd, UsdGeom

    path = tmp_path / "looks.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    floors = []
    for i, name in enumerate(("glossy", "matte", "metal_flow", "glass")):
        f = add_mesh(stage, f"/set/{name}", plane(width=1.0, depth=1.0))
        UsdGeom.Xformable(f).AddTranslateOp().Set(Gf.Vec3d(2.0 * i, 0.0, 0.0))
        floors.append(f)
    _surface(stage, "/looks/glossy", floors[0], (0.5, 0.4, 0.3), (0.9, 0.6, 0.3), 0.6, 1)
    _surface(stage, "/looks/matte", floors[1], (0.5, 0.4, 0.3), (0.02, 0.02, 0.02), 0.7, 1)
    # the metallic workflow: specularColor unused (F0 is glTF's 0.04 for a dielectric)
    _surface(stage, "/looks/metal_flow", floors[2], (0.5, 0.4, 0.3), (1.0, 1.0, 1.0), 0.7, 0,
             metallic=0.0, opacity=1.0)
    _surface(stage, "/looks/glass", floors[3], (0.9, 0.9, 0.9), (0.04, 0.04, 0.04), 0.1, 1,
             opacity=0.25)
    stage.GetRootLayer().Save()

    with caplog.at_level(logging.INFO, logger="bake.scene.usd"):
        scene = load_scene(path)
    glossy, matte, metal_flow, glass = scene.objects
    m = glossy.material
    assert (m.diffuse, m.specular, m.reflectivity) == (1.0, pytest.approx(0.6),
                                                       pytest.approx(0.6))
    np.testing.assert_allclose(m.color, [0.5, 0.4, 0.3], rtol=1e-6)
    assert m.roughness == pytest.approx(0.36) and m.lobe == "ggx" and glossy.reflector
    m = matte.material  # rough, F0 under the dielectric's: not a reflector
    assert (m.diffuse, m.specular, m.reflectivity) == (1.0, pytest.approx(0.02), 0.0)
    assert not matte.reflector
    m = metal_flow.material
    assert (m.diffuse, m.specular, m.reflectivity) == (1.0, pytest.approx(0.04), 0.0)
    m = glass.material  # smooth: a reflector at its F0
    assert m.reflectivity == pytest.approx(0.04) and glass.reflector
    notes = [r.getMessage() for r in caplog.records if "opacity" in r.getMessage()]
    assert notes == [f"{path}: opacity is not read (surfaces are opaque): /looks/glass"], notes
