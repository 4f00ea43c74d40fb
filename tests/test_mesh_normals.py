"""Vertex normals of scene objects: a mesh's own kept (through the transform), computed ones
smooth across shared positions and split at creases."""

import copy

import numpy as np
import pytest
import trimesh

from bake.errors import SceneError
from bake.scene import meshes
from bake.scene.load import scene_from_dict
from bake.scene.normals import crease_normals
from bake.scene.types import Material
from tests.conftest import BASE
from tests.test_assets import ROOT, _load_generate

# the box's 6 faces, for files where its 8 corners are shared by all of them
CUBE_FACES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                       [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
CUBE_VERTS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def scene_object(mesh, matrix=None, crease_angle=None):
    return meshes.to_scene_object("x", mesh, np.eye(4) if matrix is None else matrix,
                                  Material("m"), None, "objects[0]", crease_angle=crease_angle)


def by_position(o):
    """For each used vertex: the normal of the first vertex at the same position."""
    used = np.unique(o.faces)
    _, inv = np.unique(o.vertices[used] + 0.0, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    first = np.zeros(inv.max() + 1, int)
    first[inv[::-1]] = np.arange(len(inv))[::-1]
    return o.normals[used], o.normals[used][first[inv]], inv


@pytest.mark.parametrize("name, params", [("sphere", {}), ("sphere", {"subdivisions": 8}),
                                          ("potato", {})])
def test_generator_seam_duplicates_share_one_normal(name, params):
    """UV-seam duplicates (and the poles' copies) agree; before, normals averaged per
    vertex index made the sphere's seam differ by 8-24 degrees and the potato's by 20."""
    m = meshes.generate(name, params, None, "objects[0].generator")
    matrix = meshes.transform_matrix([0.1, 0.2, 0.3], [10, 20, 30], 1.5)
    o = scene_object(m, matrix)
    n, first, inv = by_position(o)
    assert len(np.unique(inv)) < len(inv)  # there are duplicates to compare
    np.testing.assert_allclose(n, first, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(o.normals, axis=1), 1.0, atol=1e-12)


def test_sphere_keeps_its_analytic_normals():
    m = meshes.generate("sphere", {"radius": 0.5}, None, "g")
    o = scene_object(m, meshes.transform_matrix([1.0, 2.0, 3.0], [0, 0, 0], 2.0))
    np.testing.assert_allclose(o.normals, (o.vertices - [1.0, 2.0, 3.0]) / 1.0, atol=1e-12)


def test_lathe_keeps_its_crease_split_normals():
    m = meshes.generate("lathe", {"segments": 16}, None, "g")
    o = scene_object(m)
    np.testing.assert_array_equal(o.normals, m.vertex_normals)
    assert set(np.round(o.normals[:, 1], 9)) >= {-1.0, 0.0, 1.0}  # the split corners


def test_ply_box_with_shared_corners_shades_flat(tmp_path):
    trimesh.Trimesh(CUBE_VERTS, CUBE_FACES, process=False).export(tmp_path / "box.ply")
    mesh = meshes.load_mesh_file(tmp_path / "box.ply", None, "mesh")
    assert len(mesh.vertices) == 8 and not meshes._has_normals(mesh)  # no nx/ny/nz
    o = scene_object(mesh, meshes.transform_matrix([0, 0, 0], [0, 30, 0], [1.0, 2.0, 0.5]))
    tri = o.vertices[o.faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    for k in range(3):  # every corner of every face carries the face's own normal
        np.testing.assert_allclose(o.normals[o.faces[:, k]], fn, atol=1e-12)
    assert len(o.vertices) == 24  # each corner split into its three faces' copies


def test_crease_angle_key_smooths_or_splits(tmp_path):
    trimesh.Trimesh(CUBE_VERTS, CUBE_FACES, process=False).export(tmp_path / "box.ply")
    d = copy.deepcopy(BASE)
    d["objects"] = [{"mesh": "box.ply", "material": "ball", "crease_angle": 120.0}]
    o = scene_from_dict(d, tmp_path / "s.toml").objects[0]
    # 90-degree edges are smooth under 120: one normal a corner, along the diagonal
    assert len(o.vertices) == 8
    np.testing.assert_allclose(o.normals, CUBE_VERTS / np.sqrt(3), atol=1e-12)
    for bad in (-1.0, 181.0, "sharp"):
        d["objects"][0]["crease_angle"] = bad
        with pytest.raises(SceneError, match="crease_angle"):
            scene_from_dict(d, tmp_path / "s.toml")


def test_obj_vn_kept_through_rotation_and_nonuniform_scale(tmp_path):
    """The file's normals (deliberately not the faces': a smooth-shaded box) survive the
    load and are transformed by the inverse transpose, renormalised."""
    own = trimesh.unitize(CUBE_VERTS * [1.0, 2.0, 3.0])
    trimesh.Trimesh(CUBE_VERTS, CUBE_FACES, vertex_normals=own, process=False).export(
        tmp_path / "box.obj", include_normals=True)
    assert "vn " in (tmp_path / "box.obj").read_text()
    mesh = meshes.load_mesh_file(tmp_path / "box.obj", None, "mesh")
    assert meshes._has_normals(mesh)
    matrix = meshes.transform_matrix([0.5, 0, 0], [20, -35, 50], [1.0, 3.0, 0.25])
    o = scene_object(mesh, matrix)
    assert len(o.vertices) == len(mesh.vertices)  # not split: the file's normals are used
    # each loaded vertex back to its cube corner (trimesh may reorder or split them)
    corner = np.argmin(np.linalg.norm(np.asarray(mesh.vertices)[:, None] - CUBE_VERTS,
                                      axis=2), axis=1)
    want = own[corner] @ np.linalg.inv(matrix[:3, :3])  # (M^-T n)^T
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    np.testing.assert_allclose(o.normals, want, atol=1e-6)  # the file stores float32
    # a plain M n would be wrong here (the scale is far from uniform)
    plain = trimesh.unitize(own[corner] @ matrix[:3, :3].T)
    assert np.abs(plain - want).max() > 0.1


def test_glb_normals_survive_the_load():
    """The spoon asset's crease-split normals, as its generator wrote them (before, the
    load dropped them: trimesh's force='mesh' copies geometry without its cache)."""
    mesh = meshes.load_mesh_file(ROOT / "assets" / "meshes" / "spoon.glb", None, "mesh")
    assert meshes._has_normals(mesh)
    o = scene_object(mesh)
    np.testing.assert_allclose(o.normals, _load_generate().ladle().vertex_normals, atol=1e-6)


def test_crease_normals_split_only_creases_at_any_scale():
    """A lathe cylinder merged by position (no normals): the rims' 90-degree edges split,
    the 30-degree turns around the axis stay smooth, the same at 1e-4 and 1e5 scale."""
    m = meshes.generate("lathe", {"segments": 12}, None, "g")
    merged = trimesh.Trimesh(m.vertices, m.faces)  # one vertex per position, no normals
    v = np.asarray(merged.vertices)
    src, f, n = crease_normals(v, merged.faces, 40.0)
    # the lathe's own normals at the same corners (its profile splits the same creases)
    lathe_n = np.asarray(m.vertex_normals)[np.asarray(m.faces)].reshape(-1, 3)
    assert np.einsum("ij,ij->i", n[f].reshape(-1, 3), lathe_n).min() > np.cos(np.radians(16))
    assert len(src) == 2 * 12 + 2 * 12 + 2  # each rim vertex twice, the two cap centres
    for scale in (1e-4, 1e5):
        s_src, s_f, s_n = crease_normals(v * scale, merged.faces, 40.0)
        np.testing.assert_array_equal(s_src, src)
        np.testing.assert_allclose(s_n[s_f], n[f], atol=1e-9)
