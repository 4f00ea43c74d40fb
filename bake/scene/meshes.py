"""Mesh input for the scene: files through trimesh, built-in generators, transforms, checks.

NaN or infinite vertices are an error; degenerate (zero-area) triangles are dropped with a
count in the log; an object left with no triangles is an error naming the object. Normals:
the mesh's own where it has them (a file's, a generator's), else `bake.scene.normals`.
"""

from __future__ import annotations

import inspect
import logging

import numpy as np
import trimesh

from bake.errors import SceneError
from bake.scene.fields import check_params
from bake.scene.generators import GENERATORS
from bake.scene.normals import CREASE_ANGLE, crease_normals, transform_normals
from bake.scene.types import SceneObject

log = logging.getLogger(__name__)
MAX_TESSELLATION = 1024  # generators' subdivisions / segments (the fuzz test's OOM)


def load_mesh_file(path, file, key) -> trimesh.Trimesh:
    """A mesh file as one Trimesh (every geometry of a glTF scene placed by its node), with
    the file's own vertex normals when it has them (glTF NORMAL, OBJ vn, PLY nx/ny/nz).

    The file is loaded as a scene and flattened here, not with trimesh.load(force="mesh"):
    that path copies each geometry without trimesh's cache, which is where its loaders keep
    a file's normals (trimesh issue #2390), so they were silently recomputed."""
    if not path.is_file():
        raise SceneError(f"mesh file {path} does not exist", file, key)
    try:
        scene = trimesh.load_scene(path, process=False)
        parts = [(scene.geometry[g], matrix) for matrix, g in
                 (scene.graph[node] for node in scene.graph.nodes_geometry)
                 if isinstance(scene.geometry[g], trimesh.Trimesh) and len(scene.geometry[g].faces)]
    except Exception as e:  # trimesh raises many types for malformed files
        raise SceneError(f"cannot load mesh {path}: {e}", file, key) from None
    if not parts:
        raise SceneError(f"mesh {path} has no triangles", file, key)
    return _flatten(parts, path)


def _flatten(parts, path) -> trimesh.Trimesh:
    """(Trimesh, 4x4 node matrix) pairs as one Trimesh in the file's frame."""
    vertices, faces, uvs, normals, offset = [], [], [], [], 0
    for mesh, matrix in parts:
        v = np.asarray(mesh.vertices, np.float64)
        f = np.asarray(mesh.faces, np.int64)
        vertices.append(v @ matrix[:3, :3].T + matrix[:3, 3])
        faces.append((f[:, ::-1] if np.linalg.det(matrix[:3, :3]) < 0 else f) + offset)
        uv = getattr(mesh.visual, "uv", None)
        uvs.append(np.zeros((len(v), 2)) if uv is None or len(uv) != len(v)
                   else np.asarray(uv, np.float64))
        normals.append(transform_normals(mesh.vertex_normals, matrix) if _has_normals(mesh)
                       else None)
        offset += len(v)
    if any(n is None for n in normals) and not all(n is None for n in normals):
        log.info("mesh %s: some parts have no normals: computing every part's", path)
    own = None if any(n is None for n in normals) else np.vstack(normals)
    return trimesh.Trimesh(vertices=np.vstack(vertices), faces=np.vstack(faces),
                           vertex_normals=own, process=False,
                           visual=trimesh.visual.TextureVisuals(uv=np.vstack(uvs)))


def _has_normals(mesh: trimesh.Trimesh) -> bool:
    """Whether the mesh came with vertex normals (a file's, a generator's), as opposed to
    ones trimesh would compute on first access: loaders and constructors put given normals
    in the cache, the property computes them lazily (trimesh's own exporters ask the same)."""
    return "vertex_normals" in mesh._cache


def generate(name, params, file, key) -> trimesh.Trimesh:

    if name not in GENERATORS:
        raise SceneError(f"unknown generator {name!r} (known: {', '.join(sorted(GENERATORS))})",
                         file, key)
    fn = GENERATORS[name]
    defaults = {k: p.default for k, p in inspect.signature(fn).parameters.items()
                if p.default is not inspect.Parameter.empty}
    checked = check_params(params, defaults, file, key.replace("generator", "params"))
    for k in ("subdivisions", "segments"):  # a hostile count must not exhaust memory
        if isinstance(checked.get(k), int) and not 0 <= checked[k] <= MAX_TESSELLATION:
            raise SceneError(f"{k} must be in [0, {MAX_TESSELLATION}], got {checked[k]}",
                             file, key.replace("generator", f"params.{k}"))
    try:
        return fn(**checked)
    except MemoryError:
        raise SceneError(f"generator {name!r}: its parameters need more memory than there is",
                         file, key) from None
    except (ValueError, TypeError) as e:
        raise SceneError(f"generator {name!r} refused its parameters: {e}", file, key) from None


def transform_matrix(translate, rotate_deg, scale):
    """4x4 world matrix: scale, then rotate (X, then Y, then Z, degrees), then translate."""
    if isinstance(scale, bool) or not isinstance(scale, (int, float, list)) or (
            isinstance(scale, list) and not all(isinstance(x, (int, float))
                                                and not isinstance(x, bool) for x in scale)):
        return f"expected a number or [x, y, z], got {scale!r}"
    s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)) if not isinstance(
        scale, list) or len(scale) == 3 else None
    if s is None or not np.all(np.isfinite(s)) or np.any(s == 0):
        return f"scale must be finite and non-zero, got {scale!r}"
    rx, ry, rz = np.radians(rotate_deg)
    m = np.eye(4)
    m[:3, :3] = (trimesh.transformations.rotation_matrix(rz, [0, 0, 1])[:3, :3]
                 @ trimesh.transformations.rotation_matrix(ry, [0, 1, 0])[:3, :3]
                 @ trimesh.transformations.rotation_matrix(rx, [1, 0, 0])[:3, :3]
                 @ np.diag(s))
    m[:3, 3] = translate
    return m


def to_scene_object(name, mesh: trimesh.Trimesh, matrix, material, file, key,
                    crease_angle=None):
    """A world-space SceneObject. Normals: the mesh's own (a file's or a generator's),
    through the transform's inverse transpose, unless `crease_angle` (degrees) is given or
    the mesh has none; then computed smooth across shared positions and split at creases
    sharper than `crease_angle` (default `CREASE_ANGLE`), duplicating vertices there."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    if not np.all(np.isfinite(v)):
        raise SceneError(f"object {name!r} has NaN or infinite vertices", file, key)
    if len(f) == 0 or f.min() < 0 or f.max() >= len(v):
        raise SceneError(f"object {name!r} has no valid triangles", file, key)
    uv = getattr(mesh.visual, "uv", None)
    uv = np.zeros((len(v), 2)) if uv is None or len(uv) != len(v) else np.asarray(uv, float)
    world = v @ matrix[:3, :3].T + matrix[:3, 3]
    tri = world[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    # Relative threshold: a triangle is degenerate when its area is at rounding level of its edges.
    edge2 = np.max(np.sum((tri - np.roll(tri, 1, axis=1)) ** 2, axis=2), axis=1)
    keep = area2 > 1e-12 * np.maximum(edge2, np.finfo(float).tiny)
    if not np.all(keep):
        log.info("object %s: dropped %d degenerate triangles", name, int((~keep).sum()))
    f = f[keep]
    if len(f) == 0:
        raise SceneError(f"object {name!r}: every triangle is degenerate", file, key)
    if np.linalg.det(matrix[:3, :3]) < 0:  # a mirroring transform flips the winding
        f = f[:, ::-1]
    normals = None
    if crease_angle is None and _has_normals(mesh):
        normals = transform_normals(mesh.vertex_normals, matrix)
        bad = ~(np.linalg.norm(normals[np.unique(f)], axis=1) > 0.5)  # zero, NaN: unusable
        if bad.any():
            log.info("object %s: %d of its own normals are zero or not finite: computing "
                     "them all instead", name, int(bad.sum()))
            normals = None
    if normals is None:
        src, f, normals = crease_normals(world, f, CREASE_ANGLE if crease_angle is None
                                         else crease_angle)
        world, uv = world[src], uv[src]
    return SceneObject(name=name, vertices=world, faces=f.astype(np.int32), normals=normals,
                       uv=uv, material=material)
