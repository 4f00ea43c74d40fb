"""Scene triangles as flat arrays, and surface points (hits or micropolygons) on them.

`Surface` is the one record every stage passes around: the bake's micropolygons, the
reference's hits and the cached pass's hits are all `Surface`s, so `bake.render.shade` shades them
all the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from bake.render.curvature import ring_averaged, triangle_shape_operators
from bake.render.kernels import interpolate_surface
from bake.render.trace import Hits, Tracer

# Interpolated vertex normals further than this from the face normal are not trusted (a
# box's shared corner vertices average three faces): the face normal is used instead.
_SMOOTH_COS = float(np.cos(np.radians(40.0)))


def take_rows(a: np.ndarray, rows) -> np.ndarray:
    """a[rows] for a slice (a view), a boolean mask or integer rows (a copy, by np.take:
    4-5x faster than fancy indexing rows of an (n, 3) array; the same values)."""
    if isinstance(rows, slice):
        return a[rows]
    rows = np.asarray(rows)
    if rows.dtype == np.bool_:
        rows = np.flatnonzero(rows)
    return np.take(a, rows, axis=0)


@dataclass
class Surface:
    P: np.ndarray  # (n,3) float64 world position
    Ng: np.ndarray  # (n,3) geometric normal, unit, outward (the winding's side)
    N: np.ndarray  # (n,3) shading normal, unit, same side as Ng
    uv: np.ndarray  # (n,2)
    obj: np.ndarray  # (n,) int32 index into scene.objects

    def __len__(self):
        return len(self.P)

    @classmethod
    def empty(cls, n) -> Surface:
        """Uninitialized records for n points (a buffer for `Geometry.surface_at`'s `out`)."""
        return cls(np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 2)),
                   np.empty(n, np.int32))

    def subset(self, rows):
        """The points `rows` (a slice: views; a mask or indices: copies)."""
        return Surface(*(take_rows(x, rows) for x in (self.P, self.Ng, self.N, self.uv,
                                                        self.obj)))

    def rows_of(self, objects):
        """(object index, its rows) for each of `objects` with points here, in that order:
        one comparison per wanted object (textured, detailed, groomed: a few of a scene's),
        rather than a mask per object present."""
        for i in objects:
            rows = np.flatnonzero(self.obj == i)
            if len(rows):
                yield i, rows


class Geometry:
    """The triangles of a set of scene objects, concatenated, with a tracer over them."""

    def __init__(self, scene, object_ids=None, threads=None):
        # Default: what camera rays see (and what shades as occluders); see SceneObject.
        ids = [i for i, o in enumerate(scene.objects) if "camera" in o.visibility] \
            if object_ids is None else list(object_ids)
        verts, faces, normals, uvs, tri_obj = [], [], [], [], []
        offset = 0
        for i in ids:
            o = scene.objects[i]
            verts.append(o.vertices)
            faces.append(o.faces + offset)
            normals.append(o.normals)
            uvs.append(o.uv)
            tri_obj.append(np.full(len(o.faces), i, np.int32))
            offset += len(o.vertices)
        self.object_ids = list(ids)
        self.V = np.concatenate(verts)
        self.F = np.concatenate(faces).astype(np.int32)
        self.VN = np.ascontiguousarray(np.concatenate(normals), dtype=np.float64)
        self.UV = np.ascontiguousarray(np.concatenate(uvs), dtype=np.float64)
        self.tri_obj = np.concatenate(tri_obj)
        fn = np.cross(self.V[self.F[:, 1]] - self.V[self.F[:, 0]],
                      self.V[self.F[:, 2]] - self.V[self.F[:, 0]])
        self.face_area = 0.5 * np.linalg.norm(fn, axis=1)
        # the loader drops degenerate triangles; a zero-area one from elsewhere gets +Y, not NaN
        safe = np.where(self.face_area > 0, 2.0 * self.face_area, 1.0)[:, None]
        self.FN = np.where(self.face_area[:, None] > 0, fn / safe, [0.0, 1.0, 0.0])
        # per triangle: on a coarse stand-in (SceneObject.stand_in), whose hits are read
        self.tri_stand_in = np.array([o.stand_in for o in scene.objects], np.bool_)[self.tri_obj]
        self.tracer = Tracer(self.V, self.F, threads=threads)

    @cached_property
    def shape_operators(self) -> np.ndarray:
        """(F, 6) each triangle's shape operator (`curvature.triangle_shape_operators`)
        averaged over its one-ring (`curvature.ring_averaged`), made on first use: only the
        at-hit specular's curvature reads it."""
        return ring_averaged(triangle_shape_operators(self.V, self.F, self.VN, self.FN,
                                                      _SMOOTH_COS), self.V, self.F)

    def surface_at(self, prim, u, v, out: Surface | None = None) -> Surface:
        """Surface records at barycentric (u, v) of triangles `prim` (u: vertex 1, v: vertex 2).

        `out`: a `Surface` of preallocated arrays at least len(prim) long (the reflection
        pass reuses one for every chunk); the result is views of its first len(prim) rows."""

        prim = np.asarray(prim, np.int64)
        k = len(prim)
        if out is None:
            P, Ng, N, uv = (np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3)),
                            np.empty((k, 2)))
            obj = self.tri_obj[prim]
        else:
            P, Ng, N, uv, obj = out.P[:k], out.Ng[:k], out.N[:k], out.uv[:k], out.obj[:k]
            np.take(self.tri_obj, prim, out=obj)
        interpolate_surface(self.V, self.F, self.VN, self.UV, self.FN, prim,
                            np.asarray(u, np.float32), np.asarray(v, np.float32), _SMOOTH_COS,
                            P, Ng, N, uv)
        return Surface(P=P, Ng=Ng, N=N, uv=uv, obj=obj)

    def hits_surface(self, hits: Hits) -> Surface:
        return self.surface_at(hits.prim[hits.hit], hits.u[hits.hit], hits.v[hits.hit])


def reflection_geometry(scene, visible: Geometry, threads=None, full=False) -> Geometry:
    """What reflection rays see: the `reflected` objects (the cache's content), sharing
    `visible` (every object) when that is all of them. full: at full detail, what the
    traced reference's rays see (a groom's every strand, as the bake dices it, in place of
    its reflection stand-in)."""
    role = "bake" if full else "reflection"
    ids = [i for i, o in enumerate(scene.objects) if o.reflected and role in o.visibility]
    if not ids or ids == list(visible.object_ids):
        return visible
    return Geometry(scene, ids, threads=threads)


def shading_normal(N, Ng):
    """Normalize interpolated normals, falling back to Ng where they are missing or creased."""
    length = np.linalg.norm(N, axis=1, keepdims=True)
    N = np.where(length > 0, N / np.where(length > 0, length, 1.0), Ng)
    bad = np.einsum("ij,ij->i", N, Ng) < _SMOOTH_COS
    N[bad] = Ng[bad]
    return N
