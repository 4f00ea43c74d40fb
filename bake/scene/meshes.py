"""Mesh input for the scene: files through trimesh, built-in generators, transforms, checks.

NaN or infinite vertices are an error; degenerate (zero-area) triangles are dropped with a
count in the log; an object left with no triangles is an error naming the object.
"""

from __future__ import annotations

import inspect
import logging

import numpy as np
import trimesh

from bake.errors import SceneError
from bake.scene.fields import check_params
from bake.scene.generators import GENERATORS
from bake.scene.types import SceneObject

log = logging.getLogger(__name__)
MAX_TESSELLATION = 1024  # generators' subdivisions / segments (the fuzz test's OOM)


def load_mesh_file(path, file, key) -> trimesh.Trimesh:
    if not path.is_file():
        raise SceneError(f"mesh file {path} does not exist", file, key)
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for malformed files
        raise SceneError(f"cannot load mesh {path}: {e}", file, key) from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise SceneError(f"mesh {path} has no triangles", file, key)
    return loaded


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


def to_scene_object(name, mesh: trimesh.Trimesh, matrix, material, file, key):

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
    normals = _vertex_normals(world, f)
    return SceneObject(name=name, vertices=world, faces=f.astype(np.int32), normals=normals,
                       uv=uv, material=material)


def _vertex_normals(v, f):
    """Area-weighted vertex normals; vertices used by no face get their face's... none: +Y."""
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    length = np.linalg.norm(n, axis=1)
    n[length == 0] = [0.0, 1.0, 0.0]
    length[length == 0] = 1.0
    return n / length[:, None]
