"""[[grooms]] entries of a scene file: strands grown or read, one scene object per granularity."""

from __future__ import annotations

import numpy as np

from bake.scene.fields import material_named
from bake.scene.groom import WIDEN, Groom, Strands, grow, ribbons, select, widen_factor
from bake.scene.types import SceneObject


def _granularity(r, key, default):
    g = r.get(key, default, float)
    if not 0 < g <= 1:
        raise r.error(key, f"must be in (0, 1], got {g}")
    return g


def _load_file(path, r, root_width, tip_width):
    key = "file"
    if not path.is_file():
        raise r.error(key, f"strand file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: np.asarray(z[k]) for k in z.files}
    except Exception as e:  # numpy raises several types for damaged files
        raise r.error(key, f"cannot read strand file {path}: {e}") from None
    pts = data.get("points")
    if pts is None or pts.ndim != 3 or pts.shape[2] != 3 or pts.shape[1] < 2 or len(pts) < 1:
        raise r.error(key, f"{path}: 'points' must be an array (n_strands, n_points >= 2, 3)")
    pts = pts.astype(np.float64)
    if not np.all(np.isfinite(pts)):
        raise r.error(key, f"{path}: 'points' has NaN or infinite values")
    n, k = pts.shape[:2]
    if "widths" in data:
        w = data["widths"].astype(np.float64)
        if w.shape == (n,):
            w = np.repeat(w[:, None], k, axis=1)
        if w.shape != (n, k) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise r.error(key, f"{path}: 'widths' must be positive, shape ({n}, {k}) or ({n},)")
    else:
        w = np.broadcast_to(root_width + (tip_width - root_width) * np.linspace(0, 1, k),
                            (n, k)).copy()
    first = pts[:, 1] - pts[:, 0]
    if np.any(np.linalg.norm(first, axis=1) == 0) and "normals" not in data:
        raise r.error(key, f"{path}: a strand's first segment has zero length")
    normals = data.get("normals", first).astype(np.float64)
    if normals.shape != (n, 3) or not np.all(np.isfinite(normals)):
        raise r.error(key, f"{path}: 'normals' must be finite, shape ({n}, 3)")
    ln = np.linalg.norm(normals, axis=1, keepdims=True)
    if np.any(ln == 0):
        raise r.error(key, f"{path}: 'normals' has a zero vector")
    return Strands(points=pts, widths=w, normals=normals / ln)


def groom_objects(r, objects, materials, base):
    """The scene objects of one [[grooms]] entry (a `bake.scene.TableReader`): one per distinct
    granularity among camera, reflection and bake (g = 1), each with its visibility roles."""

    name = r.get("name", r.prefix, str)
    file = r.get("file", None, str)
    on = r.get("on", None, str)
    root_width = r.positive("root_width", 0.0005)
    tip_width = r.positive("tip_width", 0.2 * root_width)
    seed = r.get("seed", 0, int)
    if file is None:
        if on is None:
            raise r.error("on", "is required: the name of the object to grow from (or give "
                                "a strand 'file')")
        by_name = {o.name: o for o in objects}
        if on not in by_name:
            raise r.error("on", f"no object named {on!r} (known: "
                                f"{', '.join(by_name) or 'none'})")
        count = r.positive("count", 1000, int)
        length = r.positive("length", 0.01)
        segments = r.positive("segments", 8, int)
        if segments > 64:
            raise r.error("segments", f"must be at most 64, got {segments}")
        curl = r.get("curl", 0.0, float)
        if curl < 0:
            raise r.error("curl", f"must not be negative, got {curl}")
        clump = r.get("clump", 0.0, float)
        if not 0 <= clump <= 1:
            raise r.error("clump", f"must be in [0, 1], got {clump}")
        o = by_name[on]
        strands = grow(o.vertices, o.faces, o.normals, count=count, length=length,
                       root_width=root_width, tip_width=tip_width, curl=curl, clump=clump,
                       segments=segments, seed=seed)
    else:
        for k in ("on", "count", "length", "segments", "curl", "clump"):
            if k in r.table:
                raise r.error(k, "applies only to grown grooms (this one reads a 'file')")
        strands = _load_file(base / file, r, root_width, tip_width)
    camera_g = _granularity(r, "camera_granularity", 1.0)
    reflection_g = _granularity(r, "reflection_granularity", 0.1)
    widen = r.get("widen", "coverage", str)
    if widen not in WIDEN:
        raise r.error("widen", f"must be one of {WIDEN}, got {widen!r}")
    root_color, tip_color = r.vec("root_color"), r.vec("tip_color")
    if (root_color is None) != (tip_color is None):
        raise r.error("root_color" if root_color is None else "tip_color",
                      "give both root_color and tip_color (a ramp), or neither")
    material = material_named(r, name, materials)
    reflected = r.get("reflected", True, bool)
    rate = r.positive("rate", None)
    r.finish()
    roles = {}
    for role, g in (("camera", camera_g), ("reflection", reflection_g), ("bake", 1.0)):
        roles.setdefault(g, set()).add(role)
    out = []
    for g in sorted(roles, reverse=True):
        kept = select(len(strands), g, seed)
        if len(kept) == 0:
            raise r.error("reflection_granularity" if "reflection" in roles[g]
                          else "camera_granularity",
                          f"granularity {g} keeps none of the {len(strands)} strands")
        V, F, VN, UV = ribbons(strands, kept, widen_factor(g, widen), seed)
        label = name if g == 1.0 else f"{name}@g{g:g}"
        obj = SceneObject(name=label, vertices=V, faces=F, normals=VN, uv=UV,
                          material=material, reflected=reflected, reflector=False, rate=rate)
        obj.visibility = frozenset(roles[g])
        obj.hair = Groom(name=name, strands=strands, granularity=g, seed=seed, kept=kept,
                         root_color=root_color, tip_color=tip_color)
        out.append(obj)
    return out

