"""USD stages: a Z-up, centimetre stage written here with pxr loads in metres, Y up, with the
glTF reader's material mapping and UsdLux lights converted."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bake.scene.load import load_scene

pxr = pytest.importorskip("pxr")


def test_usd_stage_units_axes_materials_lights(tmp_path):
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade

    path = tmp_path / "set.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    quad = UsdGeom.Mesh.Define(stage, "/set/floor")
    quad.CreatePointsAttr([(-100, -100, 0), (100, -100, 0), (100, 100, 0), (-100, 100, 0)])
    quad.CreateFaceVertexCountsAttr([4])
    quad.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    quad.CreateNormalsAttr([(0, 0, 1)] * 4)
    UsdGeom.Xformable(quad).AddTranslateOp().Set(Gf.Vec3d(0, 0, 10))
    mat = UsdShade.Material.Define(stage, "/set/steel")
    shader = UsdShade.Shader.Define(stage, "/set/steel/surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.5, 0.5, 0.5))
    shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(1.0)
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.5)
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    UsdShade.MaterialBindingAPI.Apply(quad.GetPrim()).Bind(mat)
    sun = UsdLux.DistantLight.Define(stage, "/set/sun")
    sun.CreateIntensityAttr(2.0)
    sun.CreateExposureAttr(1.0)
    UsdLux.DomeLight.Define(stage, "/set/sky").CreateIntensityAttr(0.25)
    cam = UsdGeom.Camera.Define(stage, "/set/cam")
    cam.CreateFocalLengthAttr(50.0)
    cam.CreateVerticalApertureAttr(24.0)
    cam.CreateHorizontalApertureAttr(48.0)
    stage.GetRootLayer().Save()

    s = load_scene(path)
    (floor,) = s.objects
    np.testing.assert_allclose(floor.vertices[:, 1], 0.1)  # 10 cm up Z is 0.1 m up Y
    np.testing.assert_allclose(np.ptp(floor.vertices, axis=0), [2.0, 0.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(floor.normals, [[0, 1, 0]] * len(floor.normals), atol=1e-9)
    assert len(floor.faces) == 2 and floor.reflector
    m = floor.material
    assert (m.lobe, m.roughness, m.diffuse) == ("ggx", 0.25, 0.0)
    assert m.reflectivity == pytest.approx(0.5)
    (light,) = s.lights
    assert light.type == "directional" and light.intensity == pytest.approx(4.0)
    np.testing.assert_allclose(light.direction, [0, -1, 0], atol=1e-9)  # -Z of a Z-up stage
    np.testing.assert_allclose(s.environment.color, 0.25)
    assert s.camera.fov == pytest.approx(math.degrees(2 * math.atan(24 / 100)))
    assert (s.camera.width, s.camera.height) == (720, 360)


# ---- helpers the other USD tests share (tests/test_usd_*.py, tests/test_stale_cache.py) ----

def add_mesh(stage, path, mesh):
    """A UsdGeomMesh of a trimesh (triangles, per-vertex normals and st, float32 as USD
    stores them); its transform is the caller's (xform ops)."""
    from pxr import Sdf, UsdGeom, Vt

    m = UsdGeom.Mesh.Define(stage, path)
    m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(mesh.vertices, np.float32)))
    m.CreateFaceVertexCountsAttr([3] * len(mesh.faces))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(mesh.faces, np.int32).ravel()))
    m.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(mesh.vertex_normals, np.float32)))
    m.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    st = UsdGeom.PrimvarsAPI(m).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                              UsdGeom.Tokens.vertex)
    st.Set(Vt.Vec2fArray.FromNumpy(np.asarray(mesh.visual.uv, np.float32)))
    return m


def add_material(stage, path, diffuse, metallic=0.0, roughness=0.5, texture=None, bind=()):
    """A UsdPreviewSurface material (diffuseColor from a UsdUVTexture of `texture` when
    given), bound to the prims `bind`."""
    from pxr import Gf, Sdf, UsdShade

    mat = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    color = shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f)
    if texture is None:
        color.Set(Gf.Vec3f(*diffuse))
    else:
        tex = UsdShade.Shader.Define(stage, f"{path}/texture")
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(texture)
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
        color.ConnectToSource(tex.ConnectableAPI(), "rgb")
    shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(metallic)
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(roughness)
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    for prim in bind:
        UsdShade.MaterialBindingAPI.Apply(prim).Bind(mat)
    return mat
