"""Scene description: dataclasses and the TOML loader.

Units and conventions: metres (any unit works: nothing here assumes a scale), right-handed,
Y up, cameras look down -Z (glTF). Colours are linear RGB. Angles in the file are degrees.
Every problem with a file is a `SceneError` naming the file, the key and the problem.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bake.errors import SceneError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

KERNELS = ("footprint", "paper")
LOBES = ("cone", "ggx")
LIGHT_TYPES = ("point", "spot", "directional", "area")


# ---------------------------------------------------------------------------------------
# Dataclasses
# ---------------------------------------------------------------------------------------
@dataclass
class Camera:
    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    fov: float = 40.0  # vertical, degrees
    width: int = 640
    height: int = 360

    def basis(self):
        """Camera-to-world rotation columns (right, up, back): the camera looks down -back."""
        back = self.position - self.look_at
        back = back / np.linalg.norm(back)
        right = np.cross(self.up, back)
        right = right / np.linalg.norm(right)
        return right, np.cross(back, right), back


@dataclass
class RadianceCamera:
    """Where view-dependent terms are shaded from when baking ('scene', 'auto' or explicit)."""

    mode: str = "auto"
    position: np.ndarray | None = None


@dataclass
class Light:
    type: str
    color: np.ndarray
    intensity: float
    position: np.ndarray | None = None  # point, spot, area (a corner of the rectangle)
    direction: np.ndarray | None = None  # spot, directional: unit, the way light travels
    u: np.ndarray | None = None  # area: the rectangle's two edges from `position`
    v: np.ndarray | None = None
    cone: float = 30.0  # spot: half-angle of full intensity, degrees
    penumbra: float = 5.0  # spot: width of the fall-off beyond `cone`, degrees
    samples: int = 16  # area: shadow samples per shaded point when baking
    name: str = ""


@dataclass
class Environment:
    color: np.ndarray
    image: np.ndarray | None = None  # lat-long linear RGB (h, w, 3), +Y up, -Z at u=0.5


@dataclass
class Material:
    name: str
    color: np.ndarray = field(default_factory=lambda: np.array([0.8, 0.8, 0.8]))
    texture: dict | None = None  # {"kind": ..., params}; replaces `color` when given
    emission: np.ndarray = field(default_factory=lambda: np.zeros(3))
    diffuse: float = 1.0
    specular: float = 0.0  # Blinn-Phong weight: the view-dependent term
    shininess: float = 50.0
    reflectivity: float = 0.0  # > 0 makes the material a reflector
    lobe: str = "cone"
    cone: float = 10.0  # half-angle, degrees
    roughness: float = 0.2  # ggx alpha
    dents: dict | None = None
    scratches: dict | None = None
    # Cone half-angle (deg) under which reflections are traced, not cached; the default is
    # where tracing beats the cache at equal samples (preview.hard_cases.mirror_curve).
    trace_below: float = 3.0  # deg: where tracing wins on the measured curve (README)


@dataclass
class SceneObject:
    name: str
    vertices: np.ndarray  # (n,3) float64, world space
    faces: np.ndarray  # (m,3) int32
    normals: np.ndarray  # (n,3) float64 unit vertex normals, world space
    uv: np.ndarray  # (n,2) float64
    material: Material
    reflected: bool = True
    reflector: bool = False
    rate: float | None = None  # per-object dicing rate override
    # Which passes see it: 'camera' (camera rays and shading occluders), 'reflection'
    # (reflection rays), 'bake' (diced into the cache). Grooms split by granularity.
    visibility: frozenset = frozenset({"camera", "reflection", "bake"})
    hair: object = None  # bake.hair.Groom for a groom's objects


@dataclass
class Scene:
    path: Path | None
    camera: Camera
    radiance_camera: RadianceCamera
    lights: list[Light]
    environment: Environment
    objects: list[SceneObject]
    materials: dict[str, Material]
    rate: float = 0.01  # dicing rate: micropolygon edge length, world units
    kernel: str = "footprint"
    ao_samples: int = 16  # ambient occlusion rays per baked point
    ao_distance: float = math.inf
    seed: int = 0
    normal_bins: int = 0  # normal-aware cache voxels: 0 (off) or 6 axis bins

    @property
    def bounds(self):
        v = np.concatenate([o.vertices for o in self.objects])
        return v.min(0), v.max(0)

    @property
    def extent(self) -> float:
        lo, hi = self.bounds
        return float(np.max(hi - lo))


# ---------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------
class _Reader:
    """Typed access to one TOML table, with errors naming file and key; rejects unknown keys."""

    def __init__(self, table, file, prefix):
        if not isinstance(table, dict):
            raise SceneError("must be a table", file, prefix)
        self.table, self.file, self.prefix, self.used = table, file, prefix, set()

    def key(self, k):
        return f"{self.prefix}.{k}" if self.prefix else k

    def error(self, k, problem):
        return SceneError(problem, self.file, self.key(k))

    def get(self, k, default=None, kind=None):
        self.used.add(k)
        if k not in self.table:
            return default
        value = self.table[k]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self.error(k, f"expected a number, got {type(value).__name__}")
            if not math.isfinite(value):
                raise self.error(k, "must be finite")
            return float(value)
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.error(k, f"expected an integer, got {type(value).__name__}")
            return value
        if kind is bool and not isinstance(value, bool):
            raise self.error(k, f"expected true or false, got {type(value).__name__}")
        if kind is str and not isinstance(value, str):
            raise self.error(k, f"expected a string, got {type(value).__name__}")
        return value

    def vec(self, k, default=None, n=3):
        value = self.get(k)
        if value is None:
            return None if default is None else np.array(default, dtype=np.float64)
        ok = isinstance(value, list) and len(value) == n and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
        if not ok:
            raise self.error(k, f"expected a list of {n} numbers, got {value!r}")
        arr = np.array(value, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            raise self.error(k, "must be finite")
        return arr

    def positive(self, k, default, kind=float):
        value = self.get(k, default, kind)
        if value is not None and value <= 0:
            raise self.error(k, f"must be positive, got {value}")
        return value

    def required(self, k):
        if self.table.get(k) is None:  # None: only from a dict given to scene_from_dict
            raise self.error(k, "is required")

    def sub(self, k):
        self.used.add(k)
        return _Reader(self.table.get(k, {}), self.file, self.key(k))

    def finish(self):
        extra = sorted(set(self.table) - self.used)
        if extra:
            raise self.error(extra[0], f"unknown key (known: {', '.join(sorted(self.used))})")


def _check_params(params: dict, defaults: dict, file, key):
    """Validate a generator's or texture's parameters against its defaults, by type."""
    out = dict(defaults)
    for k, v in params.items():
        if k not in defaults:
            known = ", ".join(sorted(defaults)) or "none"
            raise SceneError(f"unknown parameter (known: {known})", file, f"{key}.{k}")
        want = defaults[k]
        if isinstance(want, bool) or isinstance(v, bool):
            ok = isinstance(v, bool) == isinstance(want, bool)
        elif isinstance(want, (int, float)):
            ok = isinstance(v, (int, float)) and (isinstance(want, float) or isinstance(v, int))
            ok = ok and math.isfinite(v)
        elif isinstance(want, (list, tuple)):
            ok = isinstance(v, list)
        else:
            ok = isinstance(v, type(want)) or want is None
        if not ok:
            raise SceneError(f"expected {type(want).__name__}, got {v!r}", file, f"{key}.{k}")
        out[k] = v
    return out


def load_scene(path) -> Scene:
    path = Path(path)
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
    return scene_from_dict(data, path)


def scene_from_dict(data: dict, path=None) -> Scene:
    file = path
    base = Path(path).parent if path is not None else Path.cwd()
    top = _Reader(data, file, "")
    s = top.sub("scene")
    rate = s.positive("rate", 0.01)
    kernel = s.get("kernel", "footprint", str)
    if kernel not in KERNELS:
        raise s.error("kernel", f"must be one of {KERNELS}, got {kernel!r}")
    ao_samples = s.positive("ao_samples", 16, int)
    ao_distance = s.positive("ao_distance", math.inf)
    seed = s.get("seed", 0, int)
    normal_bins = s.get("normal_bins", 0, int)
    if normal_bins not in (0, 6):
        raise s.error("normal_bins", f"must be 0 (off) or 6, got {normal_bins}")
    s.finish()

    camera = _camera(top.sub("camera"))
    radiance_camera = _radiance_camera(top.sub("radiance_camera"))
    environment = _environment(top.sub("environment"), base)

    lights_raw = top.get("lights", [])
    if not isinstance(lights_raw, list):
        raise top.error("lights", "must be an array of tables ([[lights]])")
    lights = [_light(_Reader(t, file, f"lights[{i}]")) for i, t in enumerate(lights_raw)]

    mats_raw = top.get("materials", {})
    if not isinstance(mats_raw, dict):
        raise top.error("materials", "must be a table of tables ([materials.NAME])")
    materials = {name: _material(name, _Reader(t, file, f"materials.{name}"))
                 for name, t in mats_raw.items()}

    objs_raw = top.get("objects", [])
    if not isinstance(objs_raw, list):
        raise top.error("objects", "must be an array of tables ([[objects]])")
    objects = [_object(_Reader(t, file, f"objects[{i}]"), materials, base)
               for i, t in enumerate(objs_raw)]
    objects = [o for o in objects if o is not None]
    grooms_raw = top.get("grooms", [])
    if not isinstance(grooms_raw, list):
        raise top.error("grooms", "must be an array of tables ([[grooms]])")
    if grooms_raw:
        from bake.hair import groom_objects

        for i, t in enumerate(grooms_raw):
            objects += groom_objects(_Reader(t, file, f"grooms[{i}]"), objects, materials,
                                     base)
    top.finish()
    if not objects:
        raise SceneError("the scene has no objects with triangles", file, "objects")
    return Scene(path=Path(path) if path else None, camera=camera,
                 radiance_camera=radiance_camera, lights=lights, environment=environment,
                 objects=objects, materials=materials, rate=rate, kernel=kernel,
                 ao_samples=ao_samples, ao_distance=ao_distance, seed=seed,
                 normal_bins=normal_bins)


def _camera(r: _Reader) -> Camera:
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


def _radiance_camera(r: _Reader) -> RadianceCamera:
    mode = r.get("mode", "auto", str)
    if mode not in ("auto", "scene", "explicit"):
        raise r.error("mode", f"must be 'auto', 'scene' or 'explicit', got {mode!r}")
    position = r.vec("position")
    if mode == "explicit" and position is None:
        raise r.error("position", "is required when mode = 'explicit'")
    r.finish()
    return RadianceCamera(mode=mode, position=position)


def _environment(r: _Reader, base: Path) -> Environment:
    color = r.vec("color", [0.0, 0.0, 0.0])
    image_name = r.get("image", None, str)
    r.finish()
    image = None
    if image_name is not None:
        from bake.textures import load_image  # optional feature: fails only when used

        try:
            image = load_image(base / image_name)
        except SceneError as e:
            raise SceneError(f"cannot read environment image: {e.problem}", r.file,
                             r.key("image")) from None
    return Environment(color=color, image=image)


def _light(r: _Reader) -> Light:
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


def _material(name: str, r: _Reader) -> Material:
    m = Material(name=name)
    m.color = r.vec("color", m.color)
    tex = r.get("texture")
    if tex is not None:
        m.texture = _texture(tex, r)
    m.emission = r.vec("emission", m.emission)
    m.diffuse = r.get("diffuse", m.diffuse, float)
    m.specular = r.get("specular", m.specular, float)
    m.shininess = r.positive("shininess", m.shininess)
    m.reflectivity = r.get("reflectivity", m.reflectivity, float)
    for k in ("diffuse", "specular", "reflectivity"):
        if getattr(m, k) < 0:
            raise r.error(k, "must not be negative")
    m.lobe = r.get("lobe", m.lobe, str)
    if m.lobe not in LOBES:
        raise r.error("lobe", f"must be one of {LOBES}, got {m.lobe!r}")
    m.cone = r.get("cone", m.cone, float)
    if not 0 <= m.cone < 90:
        raise r.error("cone", f"half-angle must be in [0, 90) degrees, got {m.cone}")
    m.roughness = r.get("roughness", m.roughness, float)
    if not 0 <= m.roughness <= 1:
        raise r.error("roughness", f"must be in [0, 1], got {m.roughness}")
    m.trace_below = r.get("trace_below", m.trace_below, float)
    if not 0 <= m.trace_below <= 90:
        raise r.error("trace_below", f"must be in [0, 90] degrees, got {m.trace_below}")
    for k in ("dents", "scratches"):
        value = r.get(k)
        if value is not None:
            from bake import detail

            if not isinstance(value, dict):
                raise r.error(k, "must be a table")
            defaults = detail.DENT_DEFAULTS if k == "dents" else detail.SCRATCH_DEFAULTS
            setattr(m, k, _check_params(value, defaults, r.file, r.key(k)))
    r.finish()
    return m


def _texture(tex, r: _Reader) -> dict:
    from bake.textures import TEXTURES, texture_defaults

    key = r.key("texture")
    if not isinstance(tex, dict) or "kind" not in tex:
        raise SceneError("must be a table with a 'kind'", r.file, key)
    kind = tex["kind"]
    if not isinstance(kind, str) or kind not in TEXTURES:
        raise SceneError(f"unknown texture kind {kind!r} (known: {', '.join(TEXTURES)})",
                         r.file, f"{key}.kind")
    params = {k: v for k, v in tex.items() if k != "kind"}
    out = _check_params(params, texture_defaults(kind), r.file, key)
    if kind == "image":
        base = Path(r.file).parent if r.file else Path.cwd()
        out["file"] = str(base / out["file"])
        if not Path(out["file"]).is_file():
            raise SceneError(f"image {out['file']} does not exist", r.file, f"{key}.file")
    out["kind"] = kind
    return out


def material_named(r: _Reader, owner: str, materials: dict) -> Material:
    """The material an entry's `material` key names (a default one when absent)."""
    mat_name = r.get("material", None, str)
    if mat_name is None:
        return Material(name=f"{owner}.default")
    if mat_name not in materials:
        raise r.error("material", f"no material named {mat_name!r} (known: "
                                  f"{', '.join(materials) or 'none'})")
    return materials[mat_name]


def _object(r: _Reader, materials: dict, base: Path) -> SceneObject | None:
    from bake import meshes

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
    r.finish()
    obj = meshes.to_scene_object(name, mesh, matrix, material, r.file, r.prefix)
    obj.reflected, obj.reflector, obj.rate = reflected, reflector, rate
    return obj
