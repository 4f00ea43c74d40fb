"""glTF 2.0 scenes (.gltf, .glb): an artist's file to a `bake.scene.types.Scene`.

Geometry comes through trimesh's scene loader, so node hierarchies, TRS and matrix
transforms, multi-primitive meshes and a file's own normals and UVs are read the way every
other mesh file of the project is (`bake.scene.meshes.to_scene_object` places, checks and
keeps the normals of each node's mesh). What trimesh does not keep exactly is read from the
file's own JSON: materials (trimesh stores baseColorFactor as 8-bit colour and drops the
texture's file name), `KHR_lights_punctual` (trimesh ignores it) and the camera (trimesh
needs the optional aspectRatio and places a camera as if it were a root node).

Mapping (README, "glTF and USD scenes", is the user's copy of these tables):

- material: colour = baseColorFactor (linear), or an `image` texture of baseColorTexture's
  file (sRGB; an embedded image is first written to a file named by its content);
  diffuse = 1 - metallic; F0 = 0.04 (1 - metallic) + mean(baseColorFactor) metallic (a
  metal's reflectance is its base colour, here its mean: the project's reflectivity is one
  number) is the Blinn-Phong `specular` and, on reflectors, the `reflectivity`; lobe "ggx"
  with alpha = roughness^2;
  shininess = 2 / alpha^2 - 2 (the Blinn-Phong exponent of the same lobe width, Walter et
  al. 2007), clamped to [1, 10^4]; emission = emissiveFactor x emissive_strength.
- a reflector is a material with metallic > 0 or roughness < `REFLECTOR_ROUGHNESS`; every
  object is reflected.
- lights: glTF's photometric units to the project's radiometric ones at
  `LUMENS_PER_WATT` = 683 lm/W (Blender's importer and exporter use the same factor, so a
  Blender scene comes back with the numbers its artist typed): point and spot candela / 683
  = W/sr, directional lux / 683 = W/m^2. Spot cone = innerConeAngle, penumbra = outer -
  inner (degrees). `range` is ignored (the project's lights do not end).
- camera: the first perspective camera of the scene's node tree; yfov (radians) -> fov
  (degrees); resolution 360 rows times aspectRatio (default 16:9).
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import math
import os
import struct
import tempfile
import urllib.parse
from pathlib import Path

import numpy as np
import trimesh
from trimesh.util import unique_name

from bake.errors import SceneError
from bake.files import atomic_write
from bake.scene import meshes
from bake.scene.types import Camera, Environment, Light, Material, RadianceCamera, Scene

log = logging.getLogger(__name__)

LUMENS_PER_WATT = 683.0  # photometric to radiometric (the 555 nm peak of the eye's curve)
REFLECTOR_ROUGHNESS = 0.5  # dielectrics smoother than this show reflections
DIELECTRIC_F0 = 0.04  # glTF's fixed specular reflectance of non-metals (IOR 1.5)
RATE_DIVISIONS = 256  # default dicing rate: the scene's extent / this
CAMERA_ROWS = 360  # glTF gives no resolution, only an aspect ratio
EXTENSIONS = ("gltf", "glb")
# Where embedded images become files (by content: loads of one file share them; per user,
# so another user's folder of the same name is not written into)
_USER = getattr(os, "getuid", lambda: 0)()
EMBEDDED_DIR = Path(tempfile.gettempdir()) / f"radiance-cache-preview-{_USER}" / "images"


def is_gltf(path) -> bool:
    return Path(path).suffix.lower().lstrip(".") in EXTENSIONS


def load_gltf(path) -> Scene:
    """The whole scene of a glTF file. Every problem is one `SceneError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise SceneError("no such file", path)
    doc = read_json(path)
    _check_images(doc, path)
    try:
        tscene = trimesh.load(path, force="scene", process=False)
    except Exception as e:  # trimesh raises many types for malformed files
        raise SceneError(f"cannot load glTF: {e}", path) from None
    try:
        return _scene(doc, tscene, path)
    except (KeyError, IndexError, TypeError, ValueError, AttributeError, struct.error) as e:
        # a structurally broken file trimesh still loaded (a bad index, a wrong type)
        raise SceneError(f"malformed glTF: {type(e).__name__} {e}", path) from None


def _scene(doc: dict, tscene, path: Path) -> Scene:
    materials = [pbr_material(m, i, doc, path)
                 for i, m in enumerate(doc.get("materials", []))]
    prim_material = _primitive_materials(doc)
    frames = _node_frames(doc)
    order = {name: i for i, name in enumerate(frames)}  # file order, not the graph's
    objects = []
    for node in sorted(tscene.graph.nodes_geometry, key=lambda n: (order.get(n, len(order)), n)):
        matrix, gname = tscene.graph[node]
        mesh = tscene.geometry[gname]
        if not isinstance(mesh, trimesh.Trimesh) or not len(mesh.faces):
            continue  # points and lines have nothing to dice
        index = prim_material.get(gname)
        material = materials[index] if index is not None and index < len(materials) else \
            Material(name=f"{node}.default")
        obj = meshes.to_scene_object(node, mesh, np.asarray(matrix, np.float64), material,
                                     path, f"nodes.{node}")
        obj.reflector = material.reflectivity > 0
        objects.append(obj)
    if not objects:
        raise SceneError("the scene has no meshes with triangles", path)
    world = _world_matrices(doc, tscene, frames)
    lights = _lights(doc, world, path)
    scene = Scene(path=path, camera=None, radiance_camera=RadianceCamera(), lights=lights,
                  environment=Environment(color=np.zeros(3)), objects=objects,
                  materials={m.name: m for m in materials})
    scene.rate = scene.extent / RATE_DIVISIONS
    scene.camera = _camera(doc, world, scene, path)
    return scene


def read_json(path: Path) -> dict:
    """The glTF JSON of a .gltf file or of a .glb's first chunk (the binary container:
    12-byte header 'glTF', version, length; then chunks of length, type, data)."""
    try:
        data = path.read_bytes()
        if data[:4] == b"glTF":
            length, kind = struct.unpack_from("<I4s", data, 12)
            if kind != b"JSON":
                raise ValueError("the first chunk of the .glb is not JSON")
            data = data[20:20 + length]
        doc = json.loads(data.decode("utf-8"))
    except (OSError, ValueError, struct.error, UnicodeDecodeError) as e:
        raise SceneError(f"not a glTF file: {e}", path) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
        raise SceneError("not a glTF file: no 'asset' object", path)
    return doc


def _check_images(doc: dict, path: Path):
    """A missing texture file is the user's mistake, named here: trimesh only logs it."""
    for i, img in enumerate(doc.get("images", [])):
        uri = img.get("uri") if isinstance(img, dict) else None
        if uri and not uri.startswith("data:") and not (path.parent / uri).is_file():
            raise SceneError(f"texture image {uri} does not exist", path, f"images[{i}].uri")


def pbr_material(m: dict, index: int, doc: dict, path: Path) -> Material:
    """One glTF metallic-roughness material as the project's `Material` (module docstring)."""
    name = m.get("name") or f"material{index}"
    pbr = m.get("pbrMetallicRoughness", {})
    base = np.asarray(pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0]), np.float64)[:3]
    metallic = float(pbr.get("metallicFactor", 1.0))
    rough = float(pbr.get("roughnessFactor", 1.0))
    if not (0 <= metallic <= 1 and 0 <= rough <= 1 and np.all(base >= 0)):
        raise SceneError("metallic and roughness must be in [0, 1], colours not negative",
                         path, f"materials[{index}]")
    f0 = DIELECTRIC_F0 + (float(base.mean()) - DIELECTRIC_F0) * metallic  # metals: base colour
    alpha = rough * rough
    strength = m.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get(
        "emissiveStrength", 1.0)
    reflector = metallic > 0 or rough < REFLECTOR_ROUGHNESS
    out = Material(name=name, color=base, diffuse=1.0 - metallic, specular=f0,
                   shininess=float(np.clip(2 / max(alpha, 1e-6) ** 2 - 2, 1, 1e4)),
                   reflectivity=f0 if reflector else 0.0, lobe="ggx", roughness=alpha,
                   emission=np.asarray(m.get("emissiveFactor", [0, 0, 0]), float) * strength)
    texture = _base_texture(m, pbr, doc, path)
    if texture is not None:
        if not np.allclose(base, 1):
            log.info("material %s: baseColorFactor %s is ignored under its texture", name,
                     base.tolist())
        out.texture = texture
    return out


def _base_texture(m: dict, pbr: dict, doc: dict, path: Path) -> dict | None:
    """baseColorTexture as an `image` texture of its file. An embedded image (a .glb's
    buffer, a data: URI) is written once to a file named by its content
    (`embedded_image`), so it is read, wrapped and fingerprinted like any image file."""
    ref = pbr.get("baseColorTexture")
    if ref is None:
        return None
    tex = doc["textures"][ref["index"]]
    img = doc["images"][tex["source"]]
    uri = img.get("uri")
    file = embedded_image(doc, img, path) if not uri or uri.startswith("data:") else \
        path.parent / uri
    return {"kind": "image", "file": str(file), "scale": [1.0, 1.0], "srgb": True}


def embedded_image(doc: dict, img: dict, path: Path) -> Path:
    """An embedded image's bytes (a bufferView of the .glb's BIN chunk or of a buffer, or
    a data: URI) in `EMBEDDED_DIR`/<sha256>.<ext>: the same bytes, the same file."""
    if img.get("uri"):
        data = _data_uri(img["uri"])
    else:
        view = doc["bufferViews"][img["bufferView"]]
        start = view.get("byteOffset", 0)
        data = _buffer(doc, view["buffer"], path)[start:start + view["byteLength"]]
    ext = {"image/png": ".png", "image/jpeg": ".jpg"}.get(img.get("mimeType"), ".png")
    out = EMBEDDED_DIR / f"{hashlib.sha256(data).hexdigest()}{ext}"
    if not out.is_file():
        atomic_write(out, lambda tmp: Path(tmp).write_bytes(data))
    return out


def _data_uri(uri: str) -> bytes:
    head, _, payload = uri.partition(",")
    return base64.b64decode(payload) if head.endswith(";base64") else \
        urllib.parse.unquote_to_bytes(payload)


def _buffer(doc: dict, index: int, path: Path) -> bytes:
    """Buffer `index`: a file beside the scene, a data: URI, or (no uri) the .glb's BIN
    chunk, the one after the JSON chunk (each chunk: length, type, data)."""
    uri = doc["buffers"][index].get("uri")
    if uri:
        return _data_uri(uri) if uri.startswith("data:") else (path.parent / uri).read_bytes()
    data = path.read_bytes()
    json_length = struct.unpack_from("<I", data, 12)[0]
    at = 20 + json_length
    length, kind = struct.unpack_from("<I4s", data, at)
    if kind != b"BIN\x00":
        raise ValueError("the .glb has no BIN chunk")
    return data[at + 8:at + 8 + length]


def _primitive_materials(doc: dict) -> dict:
    """trimesh geometry name -> glTF material index. trimesh names one geometry per
    primitive, in file order, by its mesh's name made unique (`unique_name`); the same
    walk here gives each geometry its primitive's material."""
    names, counts, out = {}, {}, {}
    for m in doc.get("meshes", []):
        for p in m.get("primitives", []):
            name = unique_name(m.get("name", "GLTF"), names, counts=counts)
            names[name] = True
            out[name] = p.get("material")
    return out


def _node_frames(doc: dict) -> list[str]:
    """Node index -> the frame name trimesh's graph gives it (its name, made unique)."""
    index, counts = {}, {}
    for i, n in enumerate(doc.get("nodes", [])):
        index[unique_name(n.get("name", str(i)), index, counts=counts)] = i
    return sorted(index, key=index.get)


def _local(node: dict) -> np.ndarray:
    """A node's own matrix: `matrix` (column-major), else T R S."""
    if "matrix" in node:
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T
    x, y, z, w = node.get("rotation", [0, 0, 0, 1])
    m = trimesh.transformations.quaternion_matrix([w, x, y, z])
    m[:3, :3] *= np.asarray(node.get("scale", [1, 1, 1]), np.float64)
    m[:3, 3] = node.get("translation", [0, 0, 0])
    return m


def _world_matrices(doc: dict, tscene, frames) -> dict:
    """Node index -> world matrix, for the nodes lights and cameras sit on: trimesh's scene
    graph where it holds the node, else (a camera node, which trimesh leaves out of the
    graph) its parent's world matrix times its own."""
    nodes = doc.get("nodes", [])
    parent = {c: i for i, n in enumerate(nodes) for c in n.get("children", [])}
    cache = {}

    def world(i):
        if i not in cache:
            if frames[i] in tscene.graph.nodes and "camera" not in nodes[i]:
                cache[i] = np.asarray(tscene.graph.get(frames[i])[0], np.float64)
            else:
                up = world(parent[i]) if i in parent else np.eye(4)
                cache[i] = up @ _local(nodes[i])
        return cache[i]

    return {i: world(i) for i, n in enumerate(nodes)
            if "camera" in n or "KHR_lights_punctual" in n.get("extensions", {})}


def _unit(v):
    return v / np.linalg.norm(v)


def _lights(doc: dict, world: dict, path: Path) -> list[Light]:
    """KHR_lights_punctual lights at their nodes (module docstring: units, cones)."""
    defs = doc.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", [])
    out = []
    for i, node in enumerate(doc.get("nodes", [])):
        ref = node.get("extensions", {}).get("KHR_lights_punctual")
        if ref is None:
            continue
        try:
            d = defs[ref["light"]]
        except (KeyError, IndexError, TypeError):
            raise SceneError("names a light the file does not define", path,
                             f"nodes[{i}].extensions.KHR_lights_punctual") from None
        m = world[i]
        kind = d.get("type")
        if kind not in ("point", "spot", "directional"):
            raise SceneError(f"unknown light type {kind!r}", path, f"lights[{ref['light']}]")
        light = Light(type=kind, name=d.get("name", node.get("name", f"light{i}")),
                      color=np.asarray(d.get("color", [1, 1, 1]), np.float64),
                      intensity=float(d.get("intensity", 1.0)) / LUMENS_PER_WATT)
        if kind != "directional":
            light.position = m[:3, 3].copy()
        if kind != "point":
            light.direction = _unit(-m[:3, 2])  # the node's -Z
        if kind == "spot":
            spot = d.get("spot", {})
            inner, outer = spot.get("innerConeAngle", 0.0), spot.get("outerConeAngle",
                                                                      math.pi / 4)
            light.cone, light.penumbra = math.degrees(inner), math.degrees(outer - inner)
        out.append(light)
    return out


def _camera(doc: dict, world: dict, scene: Scene, path: Path) -> Camera:
    """The first perspective camera (in node order); without one, a camera on +Z framing
    the scene's bounds, with a log line. look_at is the point on the view axis nearest the
    scene's centre, so the viewer orbits the scene."""
    cams = doc.get("cameras", [])
    lo, hi = scene.bounds
    centre = 0.5 * (lo + hi)
    for i, node in enumerate(doc.get("nodes", [])):
        c = cams[node["camera"]] if "camera" in node and node["camera"] < len(cams) else None
        if c is None or c.get("type") != "perspective":
            continue
        p = c.get("perspective", {})
        m = world[i]
        pos, forward = m[:3, 3].copy(), _unit(-m[:3, 2])
        aspect = float(p.get("aspectRatio", 16 / 9))
        distance = max(float(np.dot(centre - pos, forward)), 1e-6 * scene.extent)
        return Camera(position=pos, look_at=pos + distance * forward, up=_unit(m[:3, 1]),
                      fov=math.degrees(float(p["yfov"])), width=round(CAMERA_ROWS * aspect),
                      height=CAMERA_ROWS)
    return default_camera(scene, path)


def default_camera(scene: Scene, path) -> Camera:
    """For a file without a camera: one on +Z, a little above, framing the bounds."""
    lo, hi = scene.bounds
    centre = 0.5 * (lo + hi)
    log.info("%s has no perspective camera: looking at the scene from +Z", path)
    return Camera(position=centre + np.array([0, 0.3, 1.5]) * scene.extent, look_at=centre,
                  width=round(CAMERA_ROWS * 16 / 9), height=CAMERA_ROWS)
