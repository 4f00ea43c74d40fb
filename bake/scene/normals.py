"""Vertex normals: computed for meshes that come without them, carried through transforms.

Computed normals are smooth across shared *positions*, not vertex indices: files and
generators duplicate vertices along UV seams, and normals averaged per index made the two
copies of a seam disagree (the built-in sphere's by 16 degrees, the potato's by 26 in the
kitchen). Where two faces meet at an edge more sharply than the crease angle the surface is
split, so a box stored with 8 shared corners shades flat. Vectorised throughout (meshes of
millions of triangles): trimesh's face adjacency, component labels and angle-weighted
normals do the graph work.
"""

from __future__ import annotations

import numpy as np
import trimesh

# Degrees. Faces meeting more sharply than this are shaded as separate surfaces. 40: the
# lathe generator's default too; tessellated curves bend far less per edge (a 24-band sphere
# 7.5 degrees, a 12-sided tube 30), boxes and rims 90.
CREASE_ANGLE = 40.0


def crease_normals(v, f, crease_deg=CREASE_ANGLE):
    """Corner-angle-weighted vertex normals (Thuerrner and Wuethrich), smooth across shared
    positions, split at edges whose faces' normals differ by more than `crease_deg`.

    v (n, 3), f (m, 3) non-degenerate triangles. Returns (src, faces, normals): vertex k of
    the result copies vertex src[k] of v (positions, UVs), `faces` (m, 3) index the result
    and `normals` (k, 3) are unit. A vertex is split into one copy per fan of faces that
    smooth edges join around it; seam duplicates stay separate vertices (their UVs differ)
    but share one normal. Vertices no face uses are dropped.
    """
    v, f = np.asarray(v, np.float64), np.asarray(f, np.int64)
    m = len(f)
    # one id per position; + 0.0 makes -0.0 and 0.0 one position (a lathe's axis points)
    _, pos = np.unique(v + 0.0, axis=0, return_inverse=True)
    pf = pos.reshape(-1)[f]
    tri = v[f]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn = cross / np.linalg.norm(cross, axis=1, keepdims=True)  # our own unitize: trimesh's
    # has an absolute threshold (1e-12), which would zero the faces of a millimetre mesh
    angles = trimesh.triangles.angles(tri / max(float(np.ptp(v, axis=0).max()), 1e-300))
    pairs, edges = trimesh.graph.face_adjacency(faces=pf, return_edges=True)
    pairs, edges = pairs.reshape(-1, 2), edges.reshape(-1, 2)
    cos = np.einsum("ij,ij->i", fn[pairs[:, 0]], fn[pairs[:, 1]])
    smooth = cos >= np.cos(np.radians(crease_deg))
    pairs, edges = pairs[smooth], edges[smooth]
    # a smooth edge joins its two faces' corners at each of its two ends
    links = np.concatenate([np.c_[_corner(pf, pairs[:, 0], edges[:, k]),
                                  _corner(pf, pairs[:, 1], edges[:, k])] for k in (0, 1)])
    fan = trimesh.graph.connected_component_labels(links, node_count=3 * m)
    fans = int(fan.max()) + 1
    n = trimesh.geometry.weighted_vertex_normals(vertex_count=fans, faces=fan.reshape(m, 3),
                                                 face_normals=fn, face_angles=angles)
    # a fan whose faces cancel (a folded fin) takes one of its faces' normals
    flat = ~(np.einsum("ij,ij->i", n, n) > 0.25)
    if flat.any():
        some_corner = np.empty(fans, np.int64)
        some_corner[fan] = np.arange(3 * m)
        n[flat] = fn[some_corner[flat] // 3]
    key, inverse = np.unique(f.reshape(-1) * fans + fan, return_inverse=True)
    return key // fans, inverse.reshape(m, 3), n[key % fans]


def _corner(pf, faces, position):
    """Corner index (3 * face + slot) of each of `faces` at position id `position`."""
    return 3 * faces + np.argmax(pf[faces] == position[:, None], axis=1)


def transform_normals(normals, matrix):
    """Normals through the 4x4 `matrix`: by the inverse transpose of its linear part (normals
    stay perpendicular to the surface under a non-uniform scale, and follow a mirror),
    renormalised. Zero normals stay zero."""
    n = np.asarray(normals, np.float64) @ np.linalg.inv(np.asarray(matrix, np.float64)[:3, :3])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(length > 0, length, 1.0)
