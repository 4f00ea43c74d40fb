"""Procedural meshes for the kitchen: name -> function(**params) -> trimesh.Trimesh.

Every mesh has per-vertex UVs in [0, 1]^2 (`mesh.visual.uv`, v up; a plane may use metres),
outward winding (positive signed volume for closed shapes) and explicit vertex normals:
smooth across gentle bends, split at creases sharper than `crease_angle`. Vertices are duplicated
along UV seams and creases, so closed shapes are watertight once vertices are merged by
position (`trimesh.Trimesh(m.vertices, m.faces)` merges them), not before.
Sizes are metres; objects sit on y = 0 (plane, box, sphere, slab are centred instead).
Sequence defaults are tuples (a list from a scene file works the same).
"""

import numpy as np
import trimesh

from bake.scene import noise
from bake.scene.normals import CREASE_ANGLE, crease_normals


def _make(v, f, uv, vn) -> trimesh.Trimesh:
    v, f = np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)
    e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
    area2 = np.linalg.norm(np.cross(e1, e2), axis=1)
    scale = max(np.ptp(v, axis=0).max(), 1e-12)
    f = f[area2 > 1e-12 * scale * scale]  # poles and axis points make zero-area triangles
    vn = np.asarray(vn, dtype=np.float64)
    vn = vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
    # process=False keeps seam duplicates (UVs, crease normals) that merging would destroy
    return trimesh.Trimesh(vertices=v, faces=f, vertex_normals=vn, process=False,
                           visual=trimesh.visual.TextureVisuals(uv=np.asarray(uv)))


def combine(meshes) -> trimesh.Trimesh:
    """Concatenate meshes keeping UVs and normals (trimesh.util.concatenate can drop UVs
    that have no material image)."""
    offs = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return _make(np.vstack([m.vertices for m in meshes]),
                 np.vstack([m.faces + o for m, o in zip(meshes, offs, strict=True)]),
                 np.vstack([m.visual.uv for m in meshes]),
                 np.vstack([m.vertex_normals for m in meshes]))


def _grid_faces(rows: int, cols: int, row_pairs=None) -> np.ndarray:
    """Two triangles per quad of a rows x cols vertex grid (row-major).

    Winding (a, b, c), (a, c, d) with a->b along a column step and b->c along a row step:
    outward when the surface outside is cross(d/dcol, d/drow).
    """
    pairs = np.asarray(row_pairs if row_pairs is not None
                       else np.c_[np.arange(rows - 1), np.arange(1, rows)]).reshape(-1, 2)
    j = np.arange(cols - 1)
    a = pairs[:, :1] * cols + j
    b = a + 1
    d = pairs[:, 1:] * cols + j
    c = d + 1
    return np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                           np.stack([a, c, d], -1).reshape(-1, 3)])


# Faces of the unit cube: (outward normal, u axis, v axis) with u x v = normal.
_CUBE = [((1, 0, 0), (0, 0, -1), (0, 1, 0)), ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
         ((0, 1, 0), (1, 0, 0), (0, 0, -1)), ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
         ((0, 0, 1), (1, 0, 0), (0, 1, 0)), ((0, 0, -1), (-1, 0, 0), (0, 1, 0))]


def _quad_grid(origin, du, dv, n: int):
    """A flat n x n grid: origin + s*du + t*dv, s, t in [0, 1]; normal along du x dv."""
    s, t = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    st = np.c_[s.ravel(), t.ravel()]  # rows are t (v), columns s (u)
    v = np.asarray(origin, float) + st[:, :1] * du + st[:, 1:] * dv
    nrm = np.cross(du, dv)
    # grid rows step along dv, columns along du: cross(du, dv) is the outside
    return v, _grid_faces(n + 1, n + 1), st, np.broadcast_to(nrm, v.shape)


def plane(width=1.0, depth=1.0, subdivisions=1, uv_metres=False):
    """Rectangle in XZ centred at the origin, normal +Y; u along +X, v along -Z.

    UVs span [0, 1]^2, or [0, width] x [0, depth] with uv_metres (then a tiles texture's
    tile_size is in metres and tiles stay square on a non-square plane).
    """
    n = max(int(subdivisions), 1)
    du, dv = np.array([width, 0.0, 0.0]), np.array([0.0, 0.0, -depth])
    v, f, uv, vn = _quad_grid(-0.5 * du - 0.5 * dv, du, dv, n)
    return _make(v, f, uv * [width, depth] if uv_metres else uv, vn)


def box(extents=(1.0, 1.0, 1.0), subdivisions=1):
    """Axis-aligned box centred at the origin; each face is an n x n grid with UVs [0, 1]^2."""
    e = np.asarray(extents, dtype=np.float64)
    n = max(int(subdivisions), 1)
    parts = []
    for nrm, u, v in _CUBE:
        nrm, u, v = (np.asarray(x, float) for x in (nrm, u, v))
        du, dv = u * e, v * e
        origin = 0.5 * (nrm * e - du - dv)
        parts.append(_make(*_quad_grid(origin, du, dv, n)))
    return combine(parts)


def slab(width=0.3, height=0.3, thickness=0.005):
    """Thin closed wall in the XY plane, centred, faces at z = +-thickness/2 (front = +Z)."""
    return box(extents=(width, height, thickness), subdivisions=1)


def _profile_rows(pts: np.ndarray, crease_deg: float):
    """Profile points -> rows (r, y, n_r, n_y, arc) and the row pairs forming each segment.

    A point between two segments bending more than crease_deg becomes two rows (one per
    segment normal) so the crease stays sharp; gentler bends share one averaged normal.
    """
    seg = np.diff(pts, axis=0)
    length = np.linalg.norm(seg, axis=1)
    keep = np.r_[True, length > 1e-12]  # drop repeated points
    pts, seg, length = pts[keep], seg[length > 1e-12], length[length > 1e-12]
    if len(pts) < 2:
        raise ValueError("a lathe profile needs at least two distinct points")
    # outside is on the right of the walking direction: normal = (dy, -dr)
    sn = np.c_[seg[:, 1], -seg[:, 0]] / length[:, None]
    arc = np.r_[0.0, np.cumsum(length)] / length.sum()
    cos_crease = np.cos(np.radians(crease_deg))
    rows, pairs, end_row = [], [], 0
    for k in range(len(pts)):  # loops over profile points (tens), not surface points
        prev_n, next_n = (sn[k - 1] if k > 0 else None), (sn[k] if k < len(sn) else None)
        if prev_n is not None and next_n is not None and prev_n @ next_n >= cos_crease:
            normals = [prev_n + next_n]
        else:
            normals = [x for x in (prev_n, next_n) if x is not None]
        if pts[k, 0] <= 1e-12 and len(normals) == 1:  # on the axis: smooth pole
            normals = [np.array([0.0, np.sign(normals[0][1]) or 1.0])]
        for m in normals:
            rows.append([pts[k, 0], pts[k, 1], *m, arc[k]])
        if k > 0:
            pairs.append((end_row, len(rows) - len(normals)))  # segment k-1's two rows
        end_row = len(rows) - 1
    return np.asarray(rows), np.asarray(pairs)


def lathe(profile=((0.0, 0.0), (0.05, 0.0), (0.05, 0.1), (0.0, 0.1)), segments=32,
          crease_angle=CREASE_ANGLE):
    """Surface of revolution of profile [[r, y], ...] around +Y.

    Walk the profile with the outside on your right: bottom to top on the outer side
    (then back down an inner side for hollow shapes). Ends on the axis (r = 0) close the
    surface. UV: u = angle / 360 deg, v = arc length / total arc length.
    """
    pts = np.asarray(profile, dtype=np.float64).reshape(-1, 2)
    if not np.isfinite(pts).all() or (pts[:, 0] < 0).any():
        raise ValueError("lathe profile needs finite [r, y] points with r >= 0")
    rows, pairs = _profile_rows(pts, crease_angle)
    seg = max(int(segments), 3)
    u = np.linspace(0.0, 1.0, seg + 1)
    phi = 2.0 * np.pi * u
    # z = -r sin(phi) makes cross(d/dphi, d/dprofile) outward; "0.0 -" avoids -0.0
    c, s = np.cos(phi), 0.0 - np.sin(phi)
    c[-1], s[-1] = 1.0, 0.0  # seam column exactly on top of column 0
    r, y, nr, ny, arc = (rows[:, k, None] for k in range(5))
    v = np.stack(np.broadcast_arrays(r * c, y, r * s), -1).reshape(-1, 3)
    vn = np.stack(np.broadcast_arrays(nr * c, ny, nr * s), -1).reshape(-1, 3)
    uv = np.stack(np.broadcast_arrays(u[None, :], arc), -1).reshape(-1, 2)
    return _make(v, _grid_faces(len(rows), seg + 1, pairs), uv, vn)


def sphere(radius=0.5, subdivisions=24):
    """UV sphere centred at the origin: `subdivisions` latitude bands, twice as many around."""
    n = max(int(subdivisions), 2)
    t = np.linspace(0.0, np.pi, n + 1)
    prof = np.c_[radius * np.sin(t), -radius * np.cos(t)]
    prof[[0, -1], 0] = 0.0
    return lathe(prof, segments=2 * n, crease_angle=180.0)


def potato(radius=0.04, elongation=1.5, lumpiness=0.15, seed=0, subdivisions=24):
    """Lumpy ellipsoid, long axis X (radius * elongation), slightly flattened in Y (0.85)."""
    base = sphere(1.0, subdivisions)
    d = np.asarray(base.vertices)
    # noise on the unit sphere: seam duplicates share positions, so they move together
    lump = noise.fbm3(d * 1.3 + 7.0, octaves=3, seed=seed)
    v = d * (radius * (1.0 + 2.0 * float(lumpiness) * lump))[:, None]
    v *= np.array([float(elongation), 0.85, 1.0])
    # smooth everywhere (no crease), shared by the seam duplicates
    src, f, vn = crease_normals(v, base.faces, crease_deg=180.0)
    return _make(v[src], f, np.asarray(base.visual.uv)[src], vn)


def tube(path=((0.0, 0.0, 0.0), (0.0, 0.2, 0.0)), radius=0.01, segments=12, caps=True):
    """Circular tube swept along a 3D polyline (parallel-transported frames), capped."""
    p = np.asarray(path, dtype=np.float64).reshape(-1, 3)
    if len(p) < 2:
        raise ValueError("a tube path needs at least two points")
    d = np.diff(p, axis=0)
    t = np.r_[d[:1], d[:-1] + d[1:], d[-1:]] if len(p) > 2 else np.r_[d, d]
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    frames = np.empty((len(p), 2, 3))
    ref = np.eye(3)[np.argmin(np.abs(t[0]))]
    nrm = np.cross(t[0], ref)
    nrm /= np.linalg.norm(nrm)
    for k in range(len(p)):  # per path point (tens): parallel transport avoids twisting
        nrm = nrm - (nrm @ t[k]) * t[k]
        nrm /= np.linalg.norm(nrm)
        frames[k] = nrm, np.cross(t[k], nrm)
    seg = max(int(segments), 3)
    a = np.linspace(0.0, 2.0 * np.pi, seg + 1)
    ca, sa = np.cos(a), np.sin(a)
    ca[-1], sa[-1] = 1.0, 0.0
    radial = ca[None, :, None] * frames[:, None, 0] + sa[None, :, None] * frames[:, None, 1]
    v = (p[:, None, :] + radius * radial).reshape(-1, 3)
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(d, axis=1))]
    uv = np.stack(np.broadcast_arrays(a[None, :] / (2 * np.pi), arc[:, None] / arc[-1]),
                  -1).reshape(-1, 2)
    parts = [_make(v, _grid_faces(len(p), seg + 1), uv, radial.reshape(-1, 3))]
    if caps:
        for end, sign in ((0, -1.0), (len(p) - 1, 1.0)):
            ring = v.reshape(len(p), seg + 1, 3)[end, :seg]
            cv = np.vstack([p[end], ring])
            idx = np.arange(seg)
            tri = np.c_[np.zeros(seg, int), 1 + idx, 1 + (idx + 1) % seg]
            tri = tri if sign > 0 else tri[:, [0, 2, 1]]  # ring turns counter-clockwise about t
            cuv = np.vstack([[0.5, 0.5], np.c_[0.5 + 0.5 * ca[:seg], 0.5 + 0.5 * sa[:seg]]])
            parts.append(_make(cv, tri, cuv, np.broadcast_to(sign * t[end], cv.shape)))
    return combine(parts)


def rolled_rim(outer, inner, n=8):
    """Profile points of a rolled lip: a semicircle from the outer top point over to the
    inner one (both [r, y]); n segments."""
    centre, half = 0.5 * (np.asarray(outer) + inner), 0.5 * (np.asarray(outer) - inner)
    a = np.linspace(0.0, np.pi, n + 1)
    up = np.array([-half[1], half[0]])  # half rotated +90 degrees: over the top
    return centre + np.cos(a)[:, None] * half + np.sin(a)[:, None] * up


def _vessel_profile(r_bottom, r_top, height, wall):
    """Open-top vessel with thickness: outside up, rolled rim, inside down to the floor."""
    w = float(wall)
    slope = (r_top - r_bottom) / height
    inner_top = r_top - w * np.sqrt(1 + slope * slope)  # keeps a ~constant wall on flares
    inner_bottom = r_bottom - w * np.sqrt(1 + slope * slope) + slope * w
    return np.vstack([[0.0, 0.0], [r_bottom, 0.0], [r_top, height],
                      rolled_rim([r_top, height], [inner_top, height])[1:-1],
                      [inner_top, height], [inner_bottom, w], [0.0, w]])


def _arc_handle(x_wall, y_mid, reach, half_height, side=1.0, n=14):
    """Half-loop path leaving the wall at x_wall, bulging `reach` outward, in the XY plane."""
    t = np.linspace(0.0, np.pi, n)
    return np.c_[side * (x_wall + reach * np.sin(t)), y_mid + half_height * np.cos(t),
                 np.zeros(n)]


def pot(radius=0.1, height=0.12, wall=0.004, segments=48, handles=True):
    """Cooking pot: straight walls with thickness, rolled rim, floor, two loop handles (+-X)."""
    body = lathe(_vessel_profile(radius, radius, height, wall), segments)
    if not handles:
        return body
    parts = [body]
    for side in (1.0, -1.0):
        path = _arc_handle(radius - 0.5 * wall, 0.75 * height, 0.3 * radius, 0.12 * height,
                           side)
        parts.append(tube(path, radius=0.06 * radius, segments=10))
    return combine(parts)


def pan(radius=0.12, depth=0.04, handle_length=0.18, segments=48):
    """Frying pan: flared wall (floor radius 0.8 * radius), rim, straight handle along +X."""
    wall = 0.003
    body = lathe(_vessel_profile(0.8 * radius, radius, depth, wall), segments)
    y0 = 0.75 * depth
    x = np.linspace(radius - 2.0 * wall, radius + handle_length, 8)
    path = np.c_[x, y0 + 0.2 * np.clip(x - radius, 0.0, None), np.zeros_like(x)]
    return combine([body, tube(path, radius=0.012, segments=12)])


def cup(radius=0.04, height=0.09, wall=0.003, segments=32):
    """Mug: slightly tapered walls, rolled rim, one loop handle on +X."""
    body = lathe(_vessel_profile(0.85 * radius, radius, height, wall), segments)
    path = _arc_handle(radius - 0.5 * wall, 0.55 * height, 0.45 * radius, 0.3 * height)
    return combine([body, tube(path, radius=0.006, segments=10)])


def bottle(radius=0.035, height=0.25, neck_radius=0.012, neck_height=0.08, segments=32):
    """Closed (solid) bottle: body, rounded shoulder, neck, lip."""
    body_top = height - neck_height - 1.2 * (radius - neck_radius)
    a = np.linspace(0.0, 0.5 * np.pi, 7)[1:-1]
    shoulder = np.c_[neck_radius + (radius - neck_radius) * np.cos(a),
                     body_top + (height - neck_height - body_top) * np.sin(a)]
    lip = 1.2 * neck_radius
    prof = np.vstack([[0.0, 0.0], [radius, 0.0], [radius, body_top], shoulder,
                      [neck_radius, height - neck_height], [neck_radius, height - 0.012],
                      [lip, height - 0.009], [lip, height], [0.0, height]])
    return lathe(prof, segments)


GENERATORS = {"plane": plane, "box": box, "sphere": sphere, "potato": potato,
              "lathe": lathe, "pot": pot, "pan": pan, "cup": cup, "bottle": bottle,
              "slab": slab, "tube": tube}
