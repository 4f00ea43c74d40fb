"""USD scenes (.usd, .usda, .usdc, .usdz; the optional extra `usd`: usd-core's pxr).

A first reader, sharing the glTF reader's mapping (`bake.scene.gltf`): each UsdGeomMesh
(faces fan-triangulated, `normals` or `primvars:normals` per vertex, `primvars:st`) placed
by its world transform and handed to `bake.scene.meshes.to_scene_object`; a bound
UsdPreviewSurface's diffuseColor, metallic, roughness and emissiveColor become the glTF
metallic-roughness factors and go through `gltf.pbr_material`, so the two formats map
materials the same way. Stage units: positions are scaled by metersPerUnit (the project
works in metres) and a Z-up stage is turned Y-up. Lights: UsdLux intensity x 2^exposure x
color is radiance, as the project's area lights take it: a RectLight is an area light
(width along its X, height along Y, emitting along -Z), a SphereLight a point light of
radiant intensity radiance x pi r^2 (its disc seen from afar), a DistantLight a
directional light of that irradiance along -Z, a DomeLight the constant environment
(its texture is ignored). Camera: the first UsdGeomCamera; fov = 2 atan(verticalAperture
/ 2 focalLength).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import trimesh

from bake.errors import SceneError
from bake.scene import gltf, meshes
from bake.scene.types import Camera, Environment, Light, Material, RadianceCamera, Scene

EXTENSIONS = ("usd", "usda", "usdc", "usdz")


def is_usd(path) -> bool:
    return Path(path).suffix.lower().lstrip(".") in EXTENSIONS


def _pxr():
    try:
        from pxr import Gf, Usd, UsdGeom, UsdLux, UsdShade  # optional: the `usd` extra
    except ImportError:
        raise SceneError("USD scenes need the optional extra 'usd' (pip install "
                         "'radiance-cache-preview[usd]', which installs usd-core)") from None
    return Gf, Usd, UsdGeom, UsdLux, UsdShade


def load_usd(path) -> Scene:
    path = Path(path)
    _, Usd, UsdGeom, UsdLux, UsdShade = _pxr()
    if not path.is_file():
        raise SceneError("no such file", path)
    try:
        stage = Usd.Stage.Open(str(path))
    except Exception as e:  # pxr raises Tf errors for unreadable layers
        raise SceneError(f"cannot open USD stage: {str(e).strip().splitlines()[-1]}",
                         path) from None
    if stage is None:
        raise SceneError("cannot open USD stage", path)
    units = np.eye(4) * UsdGeom.GetStageMetersPerUnit(stage)
    units[3, 3] = 1.0
    if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z:  # Z up -> Y up: -90 deg about X
        units = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]]) @ units
    cache = UsdGeom.XformCache()

    def world(prim):  # USD matrices are row-vector: transpose to the project's columns
        return units @ np.array(cache.GetLocalToWorldTransform(prim), np.float64).T

    objects, materials, lights, env, camera = [], {}, [], np.zeros(3), None
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            obj = _mesh(UsdGeom.Mesh(prim), world(prim), materials, UsdGeom, UsdShade, path)
            if obj is not None:
                objects.append(obj)
        elif prim.IsA(UsdGeom.Camera) and camera is None:
            camera = _camera(UsdGeom.Camera(prim), world(prim))
        elif prim.HasAPI(UsdLux.LightAPI) or prim.IsA(UsdLux.BoundableLightBase) or \
                prim.IsA(UsdLux.NonboundableLightBase):
            light = UsdLux.LightAPI(prim)
            radiance = (light.GetIntensityAttr().Get() * 2.0 ** light.GetExposureAttr().Get()
                        * np.asarray(light.GetColorAttr().Get(), np.float64))
            m = world(prim)
            if prim.IsA(UsdLux.DomeLight):
                env = env + radiance
            elif (made := _light(prim, UsdLux, radiance, m)) is not None:
                lights.append(made)
    if not objects:
        raise SceneError("the stage has no meshes with triangles", path)
    scene = Scene(path=path, camera=None, radiance_camera=RadianceCamera(), lights=lights,
                  environment=Environment(color=env), objects=objects, materials=materials)
    scene.rate = scene.extent / gltf.RATE_DIVISIONS
    scene.camera = camera or gltf.default_camera(scene, path)
    return scene


def _mesh(mesh, matrix, materials, UsdGeom, UsdShade, path):
    """One UsdGeomMesh as a world-space SceneObject (faces fan-triangulated)."""
    points = np.asarray(mesh.GetPointsAttr().Get() or [], np.float64)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get() or [], np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get() or [], np.int64)
    if not len(points) or not len(counts):
        return None
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    faces = np.array([[indices[s], indices[s + k], indices[s + k + 1]]
                      for s, n in zip(starts, counts, strict=True) for k in range(1, n - 1)],
                     np.int64).reshape(-1, 3)
    kwargs = {}
    normals = mesh.GetNormalsAttr().Get()
    primvars = UsdGeom.PrimvarsAPI(mesh)
    if normals is None and primvars.HasPrimvar("normals"):
        normals = primvars.GetPrimvar("normals").Get()
    if normals is not None and len(normals) == len(points):
        kwargs["vertex_normals"] = np.asarray(normals, np.float64)
    st = primvars.GetPrimvar("st").Get() if primvars.HasPrimvar("st") else None
    uv = np.asarray(st, np.float64) if st is not None and len(st) == len(points) else \
        np.zeros((len(points), 2))
    tm = trimesh.Trimesh(points, faces, process=False,
                         visual=trimesh.visual.TextureVisuals(uv=uv), **kwargs)
    name = str(mesh.GetPath())
    material = _material(mesh.GetPrim(), materials, UsdShade, path)
    obj = meshes.to_scene_object(name, tm, matrix, material, path, name)
    obj.reflector = material.reflectivity > 0
    return obj


def _material(prim, materials, UsdShade, path) -> Material:
    """The bound UsdPreviewSurface through the glTF mapping (`gltf.pbr_material`)."""
    bound, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
    if not bound:
        return Material(name=f"{prim.GetPath()}.default")
    key = str(bound.GetPath())
    if key not in materials:
        shader = bound.ComputeSurfaceSource()[0]

        def value(name, default):
            i = shader.GetInput(name) if shader else None
            v = i.Get() if i else None
            return default if v is None else v

        color = [float(c) for c in value("diffuseColor", (0.18, 0.18, 0.18))]
        pbr = {"baseColorFactor": color + [1.0], "metallicFactor": float(value("metallic", 0.0)),
               "roughnessFactor": float(value("roughness", 0.5))}
        doc = {"name": key, "pbrMetallicRoughness": pbr,
               "emissiveFactor": [float(c) for c in value("emissiveColor", (0, 0, 0))]}
        materials[key] = gltf.pbr_material(doc, len(materials), {}, path)
    return materials[key]


def _light(prim, UsdLux, radiance, m) -> Light | None:
    color = radiance / max(float(radiance.max()), 1e-300)
    scale = float(radiance.max())
    down = m[:3, :3] @ np.array([0.0, 0.0, -1.0])
    if prim.IsA(UsdLux.RectLight):
        r = UsdLux.RectLight(prim)
        w, h = r.GetWidthAttr().Get(), r.GetHeightAttr().Get()
        u, v = m[:3, 0] * w, m[:3, 1] * h
        corner = m[:3, 3] - 0.5 * (u + v)
        if np.dot(np.cross(u, v), down) < 0:  # emit along -Z: order the edges so u x v is
            u, v = v, u
        return Light(type="area", color=color, intensity=scale, position=corner, u=u, v=v,
                     name=str(prim.GetPath()))
    if prim.IsA(UsdLux.SphereLight):
        r = UsdLux.SphereLight(prim).GetRadiusAttr().Get() * np.linalg.norm(m[:3, 0])
        return Light(type="point", color=color, intensity=scale * math.pi * r * r,
                     position=m[:3, 3].copy(), name=str(prim.GetPath()))
    if prim.IsA(UsdLux.DistantLight):
        return Light(type="directional", color=color, intensity=scale,
                     direction=down / np.linalg.norm(down), name=str(prim.GetPath()))
    return None


def _camera(cam, m) -> Camera:
    g = cam.GetCamera()
    fov = math.degrees(2 * math.atan(g.verticalAperture / (2 * g.focalLength)))
    aspect = g.horizontalAperture / g.verticalAperture
    pos, forward = m[:3, 3].copy(), -m[:3, 2] / np.linalg.norm(m[:3, 2])
    return Camera(position=pos, look_at=pos + forward, up=m[:3, 1] / np.linalg.norm(m[:3, 1]),
                  fov=fov, width=round(gltf.CAMERA_ROWS * aspect), height=gltf.CAMERA_ROWS)
