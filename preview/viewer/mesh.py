"""The scene's triangles as one vertex buffer for rasterizing, with material values baked
per vertex (albedo from `bake.render.shade.material_arrays`, textures evaluated at the corners:
what the cache and lattice passes draw with), and beside it what the beauty pass shades each
fragment from (`surface_vertices`: uv, vertex and face normals).

Triangles are unshared (3 vertices each) so creased corners take the face normal, with the
same 40-degree rule as `bake.render.geometry.shading_normal`.
"""

from __future__ import annotations

import numpy as np

from bake.render.geometry import Surface, shading_normal
from bake.render.shade import material_arrays

# per vertex: position 3, normal 3, albedo 3, emission 3, (specular, shininess) 2
LAYOUT = "3f 3f 3f 3f 2f"
ATTRIBUTES = ("in_pos", "in_normal", "in_albedo", "in_emission", "in_spec")


def camera_objects(scene):
    """(index, object) of every object the camera sees (not, say, a reflection-only coarse
    groom of `bake.hair`), in the vertex buffer's order."""
    return [(i, o) for i, o in enumerate(scene.objects) if "camera" in o.visibility]


def _corner_face_normals(P):
    """Each corner's face normal (unit; zero for a degenerate triangle) of unshared corners P."""
    tri = P.reshape(-1, 3, 3)
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    return np.repeat(fn, 3, axis=0)


def scene_vertices(scene):
    """(n*3, 14) float32 vertex rows of the triangles of every object the camera sees
    (`camera_objects`), and each row's object."""
    rows, objs = [], []
    for i, o in camera_objects(scene):
        f = o.faces.reshape(-1)
        P = o.vertices[f]
        Ng = _corner_face_normals(P)
        N = shading_normal(o.normals[f].copy(), Ng)
        surf = Surface(P=P, Ng=Ng, N=N, uv=o.uv[f], obj=np.full(len(f), i, np.int32))
        albedo, emission, spec, shin = material_arrays(scene, surf)
        rows.append(np.c_[P, N, albedo, emission, spec, shin].astype(np.float32))
        objs.append(surf.obj)
    return np.concatenate(rows), np.concatenate(objs)


# per vertex, beside scene_vertices' rows: uv 2, vertex normal 3, face normal 3
SURFACE_LAYOUT = "2f 3f 3f"
SURFACE_ATTRIBUTES = ("in_uv", "in_vnormal", "in_face_normal")


def surface_vertices(scene):
    """(n*3, 8) float32 rows matching `scene_vertices`' for the beauty pass's per-fragment
    shading: uv, the object's own vertex normal (the fragment interpolates it and falls back
    to the face normal as `bake.render.geometry` does at a hit) and the face normal."""
    rows = []
    for _, o in camera_objects(scene):
        f = o.faces.reshape(-1)
        rows.append(np.c_[o.uv[f], o.normals[f], _corner_face_normals(o.vertices[f])])
    return np.concatenate(rows).astype(np.float32)


def light_uniforms(scene, max_lights=8):
    """Uniform arrays for beauty.frag.glsl. Area lights are drawn as a point at their centre
    with their power (radiance * area * cos at the light): no shadows in the raster."""
    kinds = {"point": 0, "spot": 1, "directional": 2, "area": 3}
    lights = scene.lights[:max_lights]
    u = {"n_lights": len(lights)}
    pos, dirn, col, params = [], [], [], []
    for light in lights:
        c = np.asarray(light.color, float) * light.intensity
        p = np.zeros(3) if light.position is None else np.asarray(light.position, float)
        d = np.array([0.0, -1.0, 0.0]) if light.direction is None else np.asarray(light.direction)
        cone = (np.cos(np.radians(light.cone)), np.cos(np.radians(light.cone + light.penumbra)))
        if light.type == "area":
            n = np.cross(light.u, light.v)
            area = np.linalg.norm(n)
            p = p + 0.5 * (np.asarray(light.u) + np.asarray(light.v))
            d = n / area
            c = c * area
        pos.append(tuple(p))
        dirn.append(tuple(d))
        col.append(tuple(c))
        params.append((float(kinds[light.type]), cone[0], cone[1], 0.0))
    pad = max_lights - len(lights)
    u["light_pos"] = pos + [(0.0, 0.0, 0.0)] * pad
    u["light_dir"] = dirn + [(0.0, 0.0, 0.0)] * pad
    u["light_color"] = col + [(0.0, 0.0, 0.0)] * pad
    u["light_params"] = params + [(0.0, 0.0, 0.0, 0.0)] * pad
    u["env_color"] = tuple(float(x) for x in scene.environment.color)
    return u
