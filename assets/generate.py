"""Write the file-loaded assets: assets/meshes/spoon.glb (a kitchen ladle) and
assets/potato.usda (the potato scene, assets/potato.toml, as an artist's USD stage).

Deterministic: the same code writes the same bytes, so the committed files can be
regenerated and diffed. Run: python assets/generate.py (potato.usda needs the `usd` extra).
"""

import math
from pathlib import Path

import numpy as np

from bake.scene.generators import GENERATORS, combine, lathe, rolled_rim, tube
from bake.scene.types import Camera

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ASSETS = Path(__file__).resolve().parent
OUT = ASSETS / "meshes" / "spoon.glb"
POTATO_USD = ASSETS / "potato.usda"
# What UsdPreviewSurface says of the potato scene's materials (diffuseColor, metallic,
# roughness); the cone lobes and the potato's skin are potato_usd.toml's to add
LOOKS = {"table": ((0.25, 0.22, 0.20), 0.0, 0.3), "wall": ((0.30, 0.32, 0.34), 0.0, 0.35),
         "potato": ((0.50, 0.36, 0.20), 0.0, 0.7)}


def ladle():
    """Hemispherical bowl with a wall and rolled rim, plus a long handle hooked at the top."""
    R, wall = 0.035, 0.002
    t = np.linspace(0.0, 0.5 * np.pi, 9)
    outer = np.c_[R * np.sin(t), -R * np.cos(t)]  # bottom pole up to the rim, outside
    ri = R - wall
    inner = np.c_[ri * np.sin(t), -ri * np.cos(t)][::-1]  # rim back down to the pole, inside
    outer[0, 0] = inner[-1, 0] = 0.0
    prof = np.vstack([outer, rolled_rim(outer[-1], inner[0], 6)[1:-1], inner])
    bowl = lathe(prof, segments=24)
    # handle: leaves the rim at +X, rises steeply, ends in a hook that bends back over
    s = np.linspace(0.0, 1.0, 14)
    path = np.c_[R - wall + 0.03 * s, -0.004 + 0.22 * s, np.zeros_like(s)]
    a = np.linspace(0.0, np.pi, 7)[1:]
    hook = path[-1] + np.c_[-0.012 * (1 - np.cos(a)), 0.012 * np.sin(a), np.zeros_like(a)]
    handle = tube(np.vstack([path, hook]), radius=0.004, segments=10)
    return combine([bowl, handle])


def potato_usda() -> str:
    """assets/potato.toml as USD text: each generator's mesh (float32 points, per-vertex
    normals and st) under its TOML transform, UsdPreviewSurface looks (LOOKS), the softbox
    as a RectLight, the environment as a DomeLight, the camera. The key spot is not here
    (the reader takes no UsdLuxShapingAPI): potato_usd.toml adds it."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade, Vt

    toml = tomllib.loads((ASSETS / "potato.toml").read_text())
    stage = Usd.Stage.CreateInMemory("potato.usda")
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/set").GetPrim())
    looks = {}
    for name, (color, metallic, rough) in LOOKS.items():
        mat = UsdShade.Material.Define(stage, f"/set/looks/{name}")
        shader = UsdShade.Shader.Define(stage, f"/set/looks/{name}/surface")
        shader.CreateIdAttr("UsdPreviewSurface")
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*color))
        shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(metallic)
        shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(rough)
        mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        looks[name] = mat
    for obj in toml["objects"]:
        mesh = GENERATORS[obj["generator"]](**obj.get("params", {}))
        m = UsdGeom.Mesh.Define(stage, f"/set/{obj['name']}")
        m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(mesh.vertices, np.float32)))
        m.CreateFaceVertexCountsAttr([3] * len(mesh.faces))
        m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(
            np.asarray(mesh.faces, np.int32).ravel()))
        m.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(mesh.vertex_normals, np.float32)))
        m.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        m.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # the triangles are the surface
        st = UsdGeom.PrimvarsAPI(m).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                  UsdGeom.Tokens.vertex)
        st.Set(Vt.Vec2fArray.FromNumpy(np.asarray(mesh.visual.uv, np.float32)))
        t = obj.get("transform", {})  # the TOML's order: scale, rotate X, Y, Z, translate
        x = UsdGeom.Xformable(m)
        x.AddTranslateOp().Set(Gf.Vec3d(*t.get("translate", [0, 0, 0])))
        x.AddRotateXYZOp().Set(Gf.Vec3f(*t.get("rotate", [0, 0, 0])))
        if "scale" in t:
            x.AddScaleOp().Set(Gf.Vec3f(*np.broadcast_to(t["scale"], 3).tolist()))
        UsdShade.MaterialBindingAPI.Apply(m.GetPrim()).Bind(looks[obj["material"]])
    (box,) = [light for light in toml["lights"] if light["type"] == "area"]
    u, v = np.asarray(box["u"], float), np.asarray(box["v"], float)
    rect = UsdLux.RectLight.Define(stage, "/set/softbox")
    # width along its X = v, height along Y = u, emitting along -Z = u x v: the reader's
    # area light is then the TOML's, corner and edges alike
    rect.CreateWidthAttr(float(np.linalg.norm(v)))
    rect.CreateHeightAttr(float(np.linalg.norm(u)))
    rect.CreateIntensityAttr(float(box["intensity"]))
    axes = [v / np.linalg.norm(v), u / np.linalg.norm(u)]
    axes.append(np.cross(axes[0], axes[1]))  # local +Z, against the emission
    centre = np.asarray(box["position"], float) + 0.5 * (u + v)
    rows = [list(a) + [0.0] for a in axes] + [list(centre) + [1.0]]
    UsdGeom.Xformable(rect).AddTransformOp().Set(Gf.Matrix4d(rows))
    sky = UsdLux.DomeLight.Define(stage, "/set/sky")
    sky.CreateColorAttr(Gf.Vec3f(*toml["environment"]["color"]))
    sky.CreateIntensityAttr(1.0)
    c = toml["camera"]
    cam = Camera(position=np.asarray(c["position"], float), look_at=np.asarray(c["look_at"],
                 float), fov=c["fov"])
    right, up, back = cam.basis()
    camera = UsdGeom.Camera.Define(stage, "/set/camera")
    camera.CreateFocalLengthAttr(50.0)
    vertical = 2 * 50.0 * math.tan(math.radians(c["fov"]) / 2)
    camera.CreateVerticalApertureAttr(vertical)
    camera.CreateHorizontalApertureAttr(vertical * c["resolution"][0] / c["resolution"][1])
    rows = [list(right) + [0.0], list(up) + [0.0], list(back) + [0.0],
            list(cam.position) + [1.0]]
    UsdGeom.Xformable(camera).AddTransformOp().Set(Gf.Matrix4d(rows))
    return stage.GetRootLayer().ExportToString()


def main():
    OUT.parent.mkdir(parents=True, exist_ok=True)
    # normals explicitly: the crease-split normals are part of the asset, not recomputed
    data = ladle().export(file_type="glb", include_normals=True)
    OUT.write_bytes(data)
    print(f"wrote {OUT} ({len(data)} bytes)")
    try:
        text = potato_usda()
    except ImportError:
        print(f"not written: {POTATO_USD} (needs the `usd` extra, usd-core)")
        return
    POTATO_USD.write_text(text)
    print(f"wrote {POTATO_USD} ({len(text)} bytes)")


if __name__ == "__main__":
    main()
