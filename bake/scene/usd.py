"""USD scenes (.usd, .usda, .usdc, .usdz; the optional extra `usd`: usd-core's pxr).

The stage is composed by pxr (sublayers, references, payloads, variants); a layer that
does not parse or a composition error (a missing sublayer or reference) is one
`SceneError` line naming the prim. `bake.scene.usd_walk` says which prims are drawn and
where (instances and PointInstancers flattened, purposes, visibility); each drawn
UsdGeomMesh (faces fan-triangulated, `normals` or `primvars:normals` per vertex,
`primvars:st`) is handed to `bake.scene.meshes.to_scene_object`, triangulated once per
prototype. A bound UsdPreviewSurface's diffuseColor (or the file of the UsdUVTexture
feeding it), metallic, roughness and emissiveColor become the glTF metallic-roughness
factors and go through `gltf.pbr_material`, so the two formats map materials the same way
(the specular workflow's specularColor, and opacity's one log line: `_material`).
Stage units: positions are scaled by metersPerUnit (the project works in metres) and a
Z-up stage is turned Y-up. Lights (`bake.scene.usd_lights`): UsdLux intensity x
2^exposure x color is radiance; RectLight and DiskLight are area lights (a disc as the
square of its area), SphereLight a point light, DistantLight a directional one, DomeLight
the environment (its lat-long texture resampled into the project's frame).
Camera: the first UsdGeomCamera; fov = 2 atan(verticalAperture / 2 focalLength). Drawn
prims of other types are named once in a log warning, by type.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import trimesh

from bake.errors import SceneError
from bake.scene import gltf, meshes, usd_lights, usd_walk
from bake.scene.types import Camera, Environment, Material, RadianceCamera, Scene

log = logging.getLogger(__name__)
EXTENSIONS = ("usd", "usda", "usdc", "usdz")


def is_usd(path) -> bool:
    return Path(path).suffix.lower().lstrip(".") in EXTENSIONS


def _pxr():
    try:
        from pxr import Tf, Usd, UsdGeom, UsdLux, UsdShade  # optional: the `usd` extra
    except ImportError:
        raise SceneError("USD scenes need the optional extra 'usd' (pip install "
                         "'radiance-cache-preview[usd]', which installs usd-core)") from None
    return Tf, Usd, UsdGeom, UsdLux, UsdShade


def load_usd(path, camera: str | None = None) -> Scene:
    """The stage's scene; `camera`: the prim path of the UsdGeomCamera to view it through
    (`--camera`; default the first drawn camera in traversal order)."""
    path = Path(path)
    Tf, Usd, UsdGeom, UsdLux, UsdShade = _pxr()
    if not path.is_file():
        raise SceneError("no such file", path)
    stage = _open(path, Tf, Usd)
    units = np.eye(4) * UsdGeom.GetStageMetersPerUnit(stage)
    units[3, 3] = 1.0
    if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z:  # Z up -> Y up: -90 deg about X
        units = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1.0]]) @ units
    drawn, unsupported = usd_walk.walk(stage, Usd, UsdGeom)
    if unsupported:  # once per stage, every type with its count and first paths
        log.warning("%s: not read: %s", path, "; ".join(
            f"{len(paths)} {kind} ({', '.join(paths[:3])}{', ...' if len(paths) > 3 else ''})"
            for kind, paths in sorted(unsupported.items())))
    objects, materials, lights, env, cameras, shapes = [], {}, [], np.zeros(3), {}, {}
    sky = None  # the textured domes' image, radiance applied
    see_through = []  # materials whose opacity is not read
    for d in drawn:
        prim, m = d.prim, units @ d.matrix
        if prim.IsA(UsdGeom.Mesh):
            if d.source not in shapes:  # one triangulation per prototype, however many uses
                shapes[d.source] = _shape(UsdGeom.Mesh(prim), UsdGeom)
            if shapes[d.source] is not None:
                material = _material(prim, materials, UsdShade, path, see_through)
                obj = meshes.to_scene_object(d.name, shapes[d.source], m, material, path,
                                             d.name)
                obj.reflector = material.reflectivity > 0
                objects.append(obj)
        elif prim.IsA(UsdGeom.Camera):
            cameras[d.name] = _camera(UsdGeom.Camera(prim), m)
        elif prim.IsA(UsdLux.DomeLight):
            radiance = usd_lights.radiance(prim, UsdLux)
            image = usd_lights.dome_image(prim, UsdLux, m, path,
                                          None if sky is None else sky.shape[:2])
            if image is None:
                env = env + radiance
            else:  # textured domes are summed on the first one's grid, radiance applied
                sky = image * radiance if sky is None else sky + image * radiance
        elif (made := usd_lights.light(prim, UsdLux, m)) is not None:
            lights.append(made)
    if not objects:
        raise SceneError("the stage has no meshes with triangles", path)
    if see_through:  # once per stage
        log.warning("%s: opacity is not read (surfaces are opaque): %s", path,
                    ", ".join(see_through[:3]) + (", ..." if len(see_through) > 3 else ""))
    environment = Environment(color=env) if sky is None else \
        Environment(color=np.ones(3), image=(sky + env).astype(np.float32))
    scene = Scene(path=path, camera=None, radiance_camera=RadianceCamera(), lights=lights,
                  environment=environment, objects=objects, materials=materials)
    scene.rate = scene.extent / gltf.RATE_DIVISIONS
    if camera is not None:
        scene.camera = _chosen(stage, cameras, camera, path)
    else:
        scene.camera = next(iter(cameras.values()), None) or gltf.default_camera(scene, path)
    return scene


def _chosen(stage, cameras: dict, camera: str, path):
    """The drawn camera named `camera`, or one `SceneError` line saying why there is none."""
    if camera in cameras:
        return cameras[camera]
    # INSTANCER[i]/... names a point instance's camera, not a prim of the stage
    prim = stage.GetPrimAtPath(camera) if "[" not in camera else None
    why = ("no prim there" if not prim else
           f"a {prim.GetTypeName() or 'typeless prim'}, not a Camera" if prim.GetTypeName()
           != "Camera" else "hidden (invisible, or of purpose proxy or guide)")
    names = ", ".join(cameras) or "none"
    raise SceneError(f"--camera {camera}: {why} (the stage's cameras: {names})", path)


def _open(path: Path, Tf, Usd):
    """The composed stage, or one `SceneError` line: a layer that does not parse, or the
    first composition error (a sublayer, reference or payload that is not there), named by
    the prim it is on. pxr's own warnings are trapped: the error says it once."""
    try:
        with Tf.DiagnosticTrap() as trap:
            stage = Usd.Stage.Open(str(path))
            # a layer still open in this process (a stage not yet collected) is reused by
            # Open as it was read: re-read any that changed on disk since (a sublayer edit)
            stage.Reload()
            trap.Clear()
    except Tf.ErrorException as e:  # a layer that does not parse, or cannot be read
        first = str(e.args[0].commentary if e.args else e).strip().splitlines()
        raise SceneError(f"cannot open USD stage: {first[0] if first else 'unknown error'}",
                         path) from None
    if stage is None:
        raise SceneError("cannot open USD stage", path)
    errors = stage.GetCompositionErrors()
    if errors:
        e = errors[0]
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise SceneError(f"{str(e).strip()}{more}", path, str(e.rootSite.path))
    return stage


def _shape(mesh, UsdGeom) -> trimesh.Trimesh | None:
    """One UsdGeomMesh in its own space: faces fan-triangulated, per-vertex normals and st."""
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
    return trimesh.Trimesh(points, faces, process=False,
                           visual=trimesh.visual.TextureVisuals(uv=uv), **kwargs)


def _material(prim, materials, UsdShade, path, see_through) -> Material:
    """The bound UsdPreviewSurface through the glTF mapping (`gltf.pbr_material`); a
    diffuseColor read from a UsdUVTexture is an `image` texture of its file. The specular
    workflow (`useSpecularWorkflow` 1) takes F0 = mean(specularColor) with the whole
    diffuseColor diffuse; metallic is then unused, and specularColor is unused otherwise
    (as the UsdPreviewSurface spec says). A material whose opacity is below 1, or fed by a
    texture, is added to `see_through` (the reader's one log line)."""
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

        texture = _texture(shader.GetInput("diffuseColor") if shader else None, UsdShade,
                           path, key)
        # under a texture the colour is the texture's; F0 of a metal then takes white, as
        # a glTF material's default baseColorFactor
        color = [1.0, 1.0, 1.0] if texture else \
            [float(c) for c in value("diffuseColor", (0.18, 0.18, 0.18))]
        pbr = {"baseColorFactor": color + [1.0], "metallicFactor": float(value("metallic", 0.0)),
               "roughnessFactor": float(value("roughness", 0.5))}
        doc = {"name": key, "pbrMetallicRoughness": pbr,
               "emissiveFactor": [float(c) for c in value("emissiveColor", (0, 0, 0))]}
        materials[key] = gltf.pbr_material(doc, len(materials), {}, path)
        materials[key].texture = texture
        if int(value("useSpecularWorkflow", 0)) == 1:
            spec = np.asarray(value("specularColor", (0, 0, 0)), np.float64)
            if (spec < 0).any():
                raise SceneError("specularColor must not be negative", path, key)
            _specular_workflow(materials[key], spec, float(value("roughness", 0.5)))
        opacity = shader.GetInput("opacity") if shader else None
        alpha = opacity.Get() if opacity else None
        if opacity and (opacity.HasConnectedSource() or alpha is not None and alpha < 1.0):
            see_through.append(key)
    return materials[key]


def _specular_workflow(m: Material, specular_color, roughness):
    """UsdPreviewSurface's specular workflow over the glTF mapping's material: the project's
    specular weight is one number, so F0 = mean(specularColor) (its tint is not kept);
    diffuse 1 (diffuseColor is the diffuse albedo itself); a reflector when roughness is
    below `REFLECTOR_ROUGHNESS` or F0 above the dielectric 0.04, as a metal would be."""
    f0 = float(np.mean(specular_color))
    m.diffuse, m.specular = 1.0, f0
    reflector = roughness < gltf.REFLECTOR_ROUGHNESS or f0 > gltf.DIELECTRIC_F0
    m.reflectivity = f0 if reflector else 0.0


def _texture(input_, UsdShade, path, key) -> dict | None:
    """The image texture of a UsdUVTexture connected to `input_` (its `file`, resolved by
    the stage's resolver; `sourceColorSpace` raw is linear, sRGB and auto decode as sRGB,
    EXR is linear either way). Its st reader, wrap modes, scale and bias are not read:
    textures are looked up by `primvars:st` and wrap."""
    if input_ is None or not input_.HasConnectedSource():
        return None
    source = input_.GetConnectedSources()[0][0].source
    tex = UsdShade.Shader(source.GetPrim())
    if tex.GetIdAttr().Get() != "UsdUVTexture":
        log.info("material %s: diffuseColor from a %s shader is not read", key,
                 tex.GetIdAttr().Get())
        return None
    asset = tex.GetInput("file").Get() if tex.GetInput("file") else None
    if asset is None or not asset.path:
        return None
    if asset.resolvedPath.endswith("]"):  # package[member]: no file for `image` to read
        log.info("material %s: a texture inside a .usdz package is not read", key)
        return None
    if not asset.resolvedPath or not Path(asset.resolvedPath).is_file():
        raise SceneError(f"texture image {asset.path} does not exist", path,
                         f"{source.GetPath()}.inputs:file")
    space = tex.GetInput("sourceColorSpace").Get() if tex.GetInput("sourceColorSpace") else None
    return {"kind": "image", "file": asset.resolvedPath, "scale": [1.0, 1.0],
            "srgb": space != "raw"}


def _camera(cam, m) -> Camera:
    g = cam.GetCamera()
    fov = math.degrees(2 * math.atan(g.verticalAperture / (2 * g.focalLength)))
    aspect = g.horizontalAperture / g.verticalAperture
    pos, forward = m[:3, 3].copy(), -m[:3, 2] / np.linalg.norm(m[:3, 2])
    return Camera(position=pos, look_at=pos + forward, up=m[:3, 1] / np.linalg.norm(m[:3, 1]),
                  fov=fov, width=round(gltf.CAMERA_ROWS * aspect), height=gltf.CAMERA_ROWS)
