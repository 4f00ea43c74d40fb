"""The TOML scene loader: a file (or a dict) to a `bake.scene.types.Scene`.

Unknown keys, wrong types and impossible values are `SceneError`s naming the file and key.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bake.errors import SceneError
from bake.scene import gltf, meshes, usd
from bake.scene.fields import TableReader, material_named
from bake.scene.load_file import apply_prims, file_scene
from bake.scene.load_groom import groom_objects
from bake.scene.load_material import read_material
from bake.scene.textures import load_image
from bake.scene.types import (
    HIT_LIGHTING,
    KERNELS,
    LIGHT_TYPES,
    Camera,
    Environment,
    Light,
    RadianceCamera,
    Scene,
    SceneObject,
)

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


def load_scene(path, camera: str | None = None) -> Scene:
    """The scene of a TOML file, a glTF file (.gltf, .glb: `bake.scene.gltf`) or a USD stage
    (`bake.scene.usd`), by the file's extension: every command takes its scene through here.
    `camera`: a UsdGeomCamera's prim path (`--camera`), the view instead of the stage's first
    camera (and of a TOML's `[camera]` over the stage); only a USD stage has one."""
    path = Path(path)
    if gltf.is_gltf(path):
        if camera is not None:
            raise SceneError(f"--camera {camera}: picks a USD camera, and this is glTF", path)
        return gltf.load_gltf(path)
    if usd.is_usd(path):
        return usd.load_usd(path, camera)
    try:
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise SceneError("no such file", path) from None
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(f"cannot read: {e}", path) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"not valid TOML: {e}", path) from None
    return scene_from_dict(data, path, camera)


def scene_from_dict(data: dict, path=None, camera: str | None = None) -> Scene:
    file = path
    base = Path(path).parent if path is not None else Path.cwd()
    top = TableReader(data, file, "")
    s = top.sub("scene")
    # [scene] usd / gltf: the file's scene, which this overrides (and `camera`, its view)
    under = file_scene(s, base, camera)
    rate = s.positive("rate", under.rate if under else Scene.rate)
    kernel = s.get("kernel", Scene.kernel, str)
    if kernel not in KERNELS:
        raise s.error("kernel", f"must be one of {KERNELS}, got {kernel!r}")
    hit_lighting = s.get("hit_lighting", Scene.hit_lighting, str)
    if hit_lighting not in HIT_LIGHTING:
        raise s.error("hit_lighting", f"must be one of {HIT_LIGHTING}, got {hit_lighting!r}")
    ao_samples = s.positive("ao_samples", 16, int)
    ao_distance = s.positive("ao_distance", math.inf)
    seed = s.get("seed", 0, int)
    normal_bins = s.get("normal_bins", Scene.normal_bins, int)
    if normal_bins not in (0, 6):
        raise s.error("normal_bins", f"must be 0 (off) or 6, got {normal_bins}")
    near_field = s.get("near_field", Scene.near_field, float)
    if not near_field >= 0:
        raise s.error("near_field", f"must be 0 (off) or positive, got {near_field}")
    s.finish()

    # over a file, a table the TOML leaves out is the file's
    keep = under is not None and "camera" not in data
    view = under.camera if keep else _camera(top.sub("camera"))
    if camera is not None:  # --camera: the stage's camera it names, over a [camera] (read)
        view = under.camera
    radiance_camera = _radiance_camera(top.sub("radiance_camera"))
    keep = under is not None and "environment" not in data
    environment = under.environment if keep else _environment(top.sub("environment"), base)

    lights_raw = top.get("lights", [])
    if not isinstance(lights_raw, list):
        raise top.error("lights", "must be an array of tables ([[lights]])")
    lights = (under.lights if under else []) + [
        _light(TableReader(t, file, f"lights[{i}]")) for i, t in enumerate(lights_raw)]

    mats_raw = top.get("materials", {})
    if not isinstance(mats_raw, dict):
        raise top.error("materials", "must be a table of tables ([materials.NAME])")
    materials = {name: read_material(name, TableReader(t, file, f"materials.{name}"))
                 for name, t in mats_raw.items()}

    objs_raw = top.get("objects", [])
    if not isinstance(objs_raw, list):
        raise top.error("objects", "must be an array of tables ([[objects]])")
    objects = [_object(TableReader(t, file, f"objects[{i}]"), materials, base)
               for i, t in enumerate(objs_raw)]
    objects = (under.objects if under else []) + [o for o in objects if o is not None]
    if "prims" in data:
        apply_prims(top.get("prims"), objects, materials, file)
    grooms_raw = top.get("grooms", [])
    if not isinstance(grooms_raw, list):
        raise top.error("grooms", "must be an array of tables ([[grooms]])")
    if grooms_raw:

        for i, t in enumerate(grooms_raw):
            objects += groom_objects(TableReader(t, file, f"grooms[{i}]"), objects, materials,
                                     base)
    top.finish()
    if not objects:
        raise SceneError("the scene has no objects with triangles", file, "objects")
    return Scene(path=Path(path) if path else None, camera=view,
                 radiance_camera=radiance_camera, lights=lights, environment=environment,
                 objects=objects, materials={**(under.materials if under else {}), **materials},
                 rate=rate, kernel=kernel,
                 ao_samples=ao_samples, ao_distance=ao_distance, seed=seed,
                 normal_bins=normal_bins, hit_lighting=hit_lighting, near_field=near_field)


def _camera(r: TableReader) -> Camera:
    r.required("position")
    r.required("look_at")
    pos, look = r.vec("position"), r.vec("look_at")
    up = r.vec("up", [0.0, 1.0, 0.0])
    fov = r.positive("fov", 40.0)
    if fov >= 180:
        raise r.error("fov", f"must be below 180 degrees, got {fov}")
    res = r.get("resolution", [640, 360])
    if not (isinstance(res, list) and len(res) == 2 and all(
            isinstance(x, int) and not isinstance(x, bool) and x > 0 for x in res)):
        raise r.error("resolution", f"expected [width, height], positive integers, got {res!r}")
    r.finish()
    back = pos - look
    if np.linalg.norm(back) == 0:
        raise r.error("look_at", "equals the camera position")
    if np.linalg.norm(np.cross(up, back)) < 1e-9 * np.linalg.norm(back) * np.linalg.norm(up):
        raise r.error("up", "is parallel to the viewing direction (or zero)")
    return Camera(position=pos, look_at=look, up=up, fov=fov, width=res[0], height=res[1])


def _radiance_camera(r: TableReader) -> RadianceCamera:
    mode = r.get("mode", "auto", str)
    if mode not in ("auto", "scene", "explicit"):
        raise r.error("mode", f"must be 'auto', 'scene' or 'explicit', got {mode!r}")
    position = r.vec("position")
    if mode == "explicit" and position is None:
        raise r.error("position", "is required when mode = 'explicit'")
    r.finish()
    return RadianceCamera(mode=mode, position=position)


def _environment(r: TableReader, base: Path) -> Environment:
    color = r.vec("color", [0.0, 0.0, 0.0])
    image_name = r.get("image", None, str)
    r.finish()
    image = None
    if image_name is not None:

        try:
            image = load_image(base / image_name)
        except SceneError as e:
            raise SceneError(f"cannot read environment image: {e.problem}", r.file,
                             r.key("image")) from None
    return Environment(color=color, image=image)


def _light(r: TableReader) -> Light:
    r.required("type")
    kind = r.get("type", None, str)
    if kind not in LIGHT_TYPES:
        raise r.error("type", f"must be one of {LIGHT_TYPES}, got {kind!r}")
    light = Light(type=kind, name=r.get("name", "", str), color=r.vec("color", [1.0, 1.0, 1.0]),
                  intensity=r.get("intensity", 1.0, float))
    if light.intensity < 0 or np.any(light.color < 0):
        raise r.error("intensity", "colour and intensity must not be negative")
    if kind in ("point", "spot", "area"):
        r.required("position")
        light.position = r.vec("position")
    if kind in ("spot", "directional"):
        direction = r.vec("direction")
        target = r.vec("look_at")
        if direction is None and target is not None and kind == "spot":
            direction = target - light.position
        if direction is None or np.linalg.norm(direction) == 0:
            raise r.error("direction", "a non-zero direction (or look_at, for spots) is required")
        light.direction = direction / np.linalg.norm(direction)
    if kind == "spot":
        light.cone = r.positive("cone", 30.0)
        light.penumbra = r.get("penumbra", 5.0, float)
    if kind == "area":
        r.required("u")
        r.required("v")
        light.u, light.v = r.vec("u"), r.vec("v")
        if np.linalg.norm(np.cross(light.u, light.v)) == 0:
            raise r.error("u", "u and v must span a rectangle (not parallel or zero)")
        light.samples = r.positive("samples", 16, int)
    r.finish()
    return light


def _object(r: TableReader, materials: dict, base: Path) -> SceneObject | None:

    name = r.get("name", r.prefix, str)
    mesh_file, generator = r.get("mesh", None, str), r.get("generator", None, str)
    if (mesh_file is None) == (generator is None):
        raise r.error("mesh", "give exactly one of 'mesh' (a file) or 'generator'")
    params = r.get("params", {})
    if not isinstance(params, dict):
        raise r.error("params", "must be a table")
    if mesh_file is not None:
        if params:
            raise r.error("params", "only generators take params")
        mesh = meshes.load_mesh_file(base / mesh_file, r.file, r.key("mesh"))
    else:
        mesh = meshes.generate(generator, params, r.file, r.key("generator"))
    material = material_named(r, name, materials)
    t = r.sub("transform")
    matrix = meshes.transform_matrix(t.vec("translate", [0, 0, 0]), t.vec("rotate", [0, 0, 0]),
                                     t.get("scale", 1.0))
    if isinstance(matrix, str):
        raise t.error("scale", matrix)
    t.finish()
    reflected = r.get("reflected", True, bool)
    reflector = r.get("reflector", material.reflectivity > 0, bool)
    rate = r.positive("rate", None)
    crease_angle = r.get("crease_angle", None, float)
    if crease_angle is not None and not 0 <= crease_angle <= 180:
        raise r.error("crease_angle", f"must be in [0, 180] degrees, got {crease_angle}")
    r.finish()
    obj = meshes.to_scene_object(name, mesh, matrix, material, r.file, r.prefix,
                                 crease_angle=crease_angle)
    obj.reflected, obj.reflector, obj.rate = reflected, reflector, rate
    return obj
