"""Reyes-style dicing: every triangle of every `reflected` object into micropolygons.

A triangle whose longest edge is e is split uniformly into n*n sub-triangles with
n = ceil(e / rate), so every micropolygon edge is at most `rate` before displacement
(dents move corners along the normal by at most the dent amplitude, so an edge can grow by
at most 2 * amplitude: the documented factor is 1 + 2 * amplitude / rate). Nothing is culled
or hidden: back faces and faces no camera sees are diced like any other, because reflection
rays can reach them.

Each micropolygon carries its centroid P, shading normal N (interpolated, then dents and
scratches), geometric normal Ng of the displaced sub-triangle, area, uv and object id: a
`bake.render.geometry.Surface` plus an `area` array. Memory is linear in micropolygons: triangles
are processed in groups of equal n, in chunks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bake.cache.normal_bins import AXES
from bake.errors import SceneError
from bake.render.geometry import _SMOOTH_COS, Surface, shading_normal
from bake.scene.detail import DENT_DEFAULTS, dent_height

# Micropolygons diced per call of `_dice_faces` (whole triangles): its temporaries (the
# grid, the sub-triangles' corners, the interpolated normals) are ~300 B a micropolygon beside
# the result, which is written into arrays allocated once for a chunk (`_gather`). 2^15, half
# a streaming chunk: kitchen 2.5 mm streaming peak 745-753 MiB (8 runs), 765 at 2^20 (1 run).
CHUNK_MICROPOLYGONS = 1 << 15
# Micropolygons per shading stream (`stream_blocks`): the bake's shading batch, so a range is
# shaded in one call; it fixes which random numbers each point gets, so changing it changes
# the bake's noise (not its mean), and every bake path must use the same one. It is also the
# smallest a streaming chunk can be (a chunk holds whole ranges), and shading a range is a
# chunk's largest memory (its shadow and AO rays, ~700 B a micropolygon): 2^16 (was 2^17)
# took the kitchen's 2.5 mm streaming peak from ~790 to ~746 MiB at no more CPU time.
STREAM_BLOCK = 1 << 16


@dataclass
class Micropolygons:
    surface: Surface
    area: np.ndarray  # (n,) float64
    size: np.ndarray  # (n,) the dicing rate each was made at (the finest cache voxel it feeds)
    # (n,3) the undisplaced centroid: on the traced surface, where the point is shaded. Its
    # displaced position (surface.P, dents) only places its splat: shading there would start
    # shadow and AO rays under the traced surface and darken half the dented points.
    base: np.ndarray | None = None
    base_Ng: np.ndarray | None = None  # (n,3) the undisplaced (traced) face normal there
    # (n,) int32: the first triangle (in its object) of the range it was diced in, which
    # names its shading stream (`stream_blocks`); None: one stream per object
    stream: np.ndarray | None = None

    def __len__(self):
        return len(self.area)


def _template(n):
    """Barycentric weights (n*n, 3 corners, 3 vertices) of the uniform n-subdivision."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    up = (i + j) <= n - 1
    dn = (i + j) <= n - 2
    iu, ju, idn, jdn = i[up], j[up], i[dn], j[dn]

    def bary(a, b):  # weights of vertices (v0, v1, v2) at grid point (a, b) / n
        a, b = a / n, b / n
        return np.stack([1 - a - b, a, b], axis=-1)

    ups = np.stack([bary(iu, ju), bary(iu + 1, ju), bary(iu, ju + 1)], axis=1)
    dns = np.stack([bary(idn + 1, jdn), bary(idn + 1, jdn + 1), bary(idn, jdn + 1)], axis=1)
    return np.concatenate([ups, dns])


def _lattice(n):
    """The n-subdivision's grid points (m, 3 barycentric weights, computed as `_template`
    computes its corners) and each sub-triangle's corners as indices into them (n*n, 3): a
    grid point is a corner of up to six sub-triangles, so it is placed and displaced once."""
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    on = (i + j) <= n
    a, b = i[on], j[on]
    index = np.full((n + 1, n + 1), -1)
    index[a, b] = np.arange(len(a))
    weights = np.stack([1 - a / n - b / n, a / n, b / n], axis=-1)
    iu, ju = np.nonzero((np.add.outer(np.arange(n), np.arange(n))) <= n - 1)
    idn, jdn = np.nonzero((np.add.outer(np.arange(n), np.arange(n))) <= n - 2)
    ups = np.stack([index[iu, ju], index[iu + 1, ju], index[iu, ju + 1]], axis=1)
    dns = np.stack([index[idn + 1, jdn], index[idn + 1, jdn + 1], index[idn, jdn + 1]], axis=1)
    return weights, np.concatenate([ups, dns])


def longest_edges(tri):
    """(k,) longest edge of each triangle of tri (k, 3, 3)."""
    return np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2).max(axis=1)


def _steps(longest, rate):
    """n = ceil(e / rate), at least 1, as floats: a tiny rate's n (and n^2) can pass int64."""
    return np.maximum(1.0, np.ceil(longest / rate - 1e-9))


def subdivisions(tri, rate, longest=None):
    """Per-triangle n (k,) such that every sub-edge is at most `rate`; `longest`: the
    triangles' `longest_edges`, when the caller asks for many rates."""
    longest = longest_edges(tri) if longest is None else longest
    return _steps(longest, rate).astype(np.int64)


def micropolygon_counts(scene, per_object) -> dict:
    """Micropolygons `dice_scene` would make, per object index, for `per_object` (an
    `object_rates` result), without dicing: the sum of n^2. Floats (inf for an absurd rate),
    so a budget can be checked before anything is allocated."""
    with np.errstate(over="ignore"):
        return {i: float(np.sum(_triangle_counts(scene, i, r))) for i, r in per_object.items()}


def _triangle_counts(scene, index, rate) -> np.ndarray:
    """(k,) float micropolygons of each triangle of object `index` at `rate` (n^2)."""
    o = scene.objects[index]
    n = _steps(longest_edges(o.vertices[o.faces]), rate)
    with np.errstate(over="ignore"):  # past 1e308: inf, which any budget refuses
        return n * n


@dataclass(frozen=True)
class TriangleRange:
    """Triangles [start, stop) of object `obj`, which make `count` micropolygons."""

    obj: int
    start: int
    stop: int
    count: int


def stream_blocks(scene, per_object, block=None) -> list[TriangleRange]:
    """Every object of `per_object` (an `object_rates` result) cut into consecutive triangle
    ranges of at most `block` micropolygons (default `STREAM_BLOCK`), greedily from its first
    triangle; a triangle of more than `block` is a range alone. The cut depends only on the
    object, its rates and `block`: it is what names the shading streams (module docstring)."""
    block = STREAM_BLOCK if block is None else int(block)
    out = []
    for i, r in per_object.items():
        counts = _triangle_counts(scene, i, r)
        ends = np.concatenate([[0.0], np.cumsum(counts)])  # exact: integers below 2^53
        start = 0
        while start < len(counts):
            stop = int(np.searchsorted(ends, ends[start] + block, side="right")) - 1
            stop = max(stop, start + 1)
            out.append(TriangleRange(i, start, stop, int(ends[stop] - ends[start])))
            start = stop
    return out


def chunk_blocks(blocks, budget) -> list[list[TriangleRange]]:
    """Consecutive `blocks` grouped into chunks of at most `budget` micropolygons (a block
    larger than that is a chunk alone): what a streaming bake holds in memory at once."""
    chunks, current, held = [], [], 0
    for b in blocks:
        if current and held + b.count > budget:
            chunks.append(current)
            current, held = [], 0
        current.append(b)
        held += b.count
    if current:
        chunks.append(current)
    return chunks


def dice_blocks(scene, per_object, blocks, progress=None) -> Micropolygons:
    """Micropolygons of the triangle ranges `blocks` (`stream_blocks` of `per_object`), in
    order, each tagged with its stream (`Micropolygons.stream`); written as they are diced
    into arrays of the blocks' exact count (`_gather`)."""

    def parts():
        for k, b in enumerate(blocks):
            yield from _range_parts(scene, b.obj, per_object[b.obj], b.start, b.stop)
            if progress:
                progress(k + 1, len(blocks))

    return _gather(parts(), sum(b.count for b in blocks))


def diced_bounds(scene, object_ids):
    """(lo, hi) of everything dicing `object_ids` can place, at any rate: their vertices,
    grown by their dents' amplitude (a displaced corner moves at most that far along its unit
    normal, and a centroid stays inside its corners' hull). The bake's root cube comes from
    it, so it is known before anything is diced and is the same for every bake path."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for i in object_ids:
        o = scene.objects[i]
        m = o.material
        grow = abs(float({**DENT_DEFAULTS, **m.dents}["amplitude"])) if m.dents else 0.0
        lo = np.minimum(lo, o.vertices.min(axis=0) - grow)
        hi = np.maximum(hi, o.vertices.max(axis=0) + grow)
    return lo, hi


def cover_triangles(scene, index, rate):
    """What dicing object `index` at `rate` (a number or one per triangle) can reach, per
    triangle, for `bake.cache.streaming.StreamingBuild.cover`: its corners (k, 3, 3), how far
    dents may move its micropolygons off it (k,), their size (k,), and the normal bins
    (`bake.cache.normal_bins.AXES`) their shading normals may fall in (k, 6) (a bin whose
    axis a normal has no positive component along gets no weight)."""
    o = scene.objects[index]
    corners = o.vertices[o.faces]
    m = o.material
    amplitude = abs(float({**DENT_DEFAULTS, **m.dents}["amplitude"])) if m.dents else 0.0
    size = np.broadcast_to(np.asarray(rate, np.float64), (len(o.faces),))
    return corners, np.full(len(o.faces), amplitude), size, _normal_bins(o, corners)


def _normal_bins(o, corners):
    """(k, 6): the bins an undiced triangle's micropolygon normals may fall in. Undented, a
    normal is the normalized interpolation of the vertex normals (a convex combination:
    positive along an axis only where a vertex normal is, exactly, in floating point too), or
    the face normal where `shading_normal` falls back to it, which needs an interpolated
    normal within SMOOTH_COS of the face normal's cone: impossible where every unit vertex
    normal has N.Ng above it (a convex combination of them is no longer than 1). The face
    normal's rounding gets 1e-9. Dented micropolygons tilt their faces: every bin."""
    face = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    length = np.linalg.norm(face, axis=1, keepdims=True)
    Ng = face / np.where(length > 0, length, 1.0)
    vn = o.normals[o.faces]  # (k, 3 vertices, 3)
    vlen = np.linalg.norm(vn, axis=2)
    unit = np.all(np.abs(vlen - 1) < 1e-6, axis=1)
    cos = np.einsum("kvx,kx->kv", vn, Ng).min(axis=1)
    fallback = ~unit | (cos <= _SMOOTH_COS + 1e-6)
    bins = (vn @ AXES.T).max(axis=1) > 0
    bins |= fallback[:, None] & (Ng @ AXES.T > -1e-9)
    bins |= (length == 0) | bool(o.material.dents)
    return bins


def dice_object(scene, index, rate, block=None) -> Micropolygons:
    """Micropolygons of one object; `rate` is a number or one per triangle; in the ranges of
    `stream_blocks`, which the shading streams follow."""
    return dice_blocks(scene, {index: rate}, stream_blocks(scene, {index: rate}, block))


def _range_parts(scene, index, rate, start, stop):
    """Micropolygons of triangles [start, stop) of object `index` (`rate`: a number or one per
    triangle of the object), grouped by n, tagged with stream `start`: yielded in parts of
    about `CHUNK_MICROPOLYGONS`, each made only once the one before is taken."""
    o = scene.objects[index]
    tri = o.vertices[o.faces[start:stop]]
    rate = np.broadcast_to(np.asarray(rate, np.float64), (len(o.faces),))[start:stop]
    ns = subdivisions(tri, rate)
    for n in np.unique(ns):
        faces = start + np.flatnonzero(ns == n)
        per_chunk = max(1, CHUNK_MICROPOLYGONS // (n * n))
        template, lattice = _template(int(n)), _lattice(int(n))
        for s in range(0, len(faces), per_chunk):
            chunk = faces[s:s + per_chunk]
            mp = _dice_faces(o, index, chunk, template, lattice)
            mp.size = np.repeat(rate[chunk - start], len(template))
            mp.stream = np.full(len(mp.area), start, np.int32)
            yield mp


def _centroids(T):
    """Each triangle's centroid, T (k, 3 corners, xyz): the arithmetic of T.mean(axis=1)
    (corners summed in order, then / 3), without numpy's generic strided reduction (which
    cost the kitchen's dicing 0.3 s)."""
    return (T[:, 0] + T[:, 1] + T[:, 2]) / 3.0


def _dice_faces(o, index, faces, template, lattice):
    f = o.faces[faces]
    # grid points (faces, m, xyz) from barycentric weights of the three vertices, displaced
    # once each; then every sub-triangle's corners (faces * sub, 3 corners, xyz) from them
    weights, corner = lattice
    G = np.einsum("mv,fvx->fmx", weights, o.vertices[f])
    base = _centroids(G[:, corner].reshape(-1, 3, 3))
    m = o.material
    if m.dents is not None:
        Nv = np.einsum("mv,fvx->fmx", weights, o.normals[f])
        Nv /= np.maximum(np.linalg.norm(Nv, axis=-1, keepdims=True), 1e-300)
        h = dent_height(G.reshape(-1, 3), **m.dents).reshape(G.shape[:-1])
        G = G + h[..., None] * Nv
    P = G[:, corner].reshape(-1, 3, 3)
    cross = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    length = np.linalg.norm(cross, axis=1)
    area = 0.5 * length
    parent = np.repeat(np.cross(o.vertices[f[:, 1]] - o.vertices[f[:, 0]],
                                o.vertices[f[:, 2]] - o.vertices[f[:, 0]]), len(template), axis=0)
    parent /= np.maximum(np.linalg.norm(parent, axis=1, keepdims=True), 1e-300)
    Ng = np.where(length[:, None] > 0, cross / np.where(length > 0, length, 1)[:, None], parent)
    centre = template.mean(axis=1)  # barycentric centroid of each sub-triangle
    bary = np.broadcast_to(centre, (len(f),) + centre.shape).reshape(-1, 3)
    fv = np.repeat(f, len(template), axis=0)
    N = np.einsum("kv,kvx->kx", bary, o.normals[fv])
    uv = np.einsum("kv,kvx->kx", bary, o.uv[fv])
    surf = Surface(P=_centroids(P), Ng=Ng, N=shading_normal(N, Ng), uv=uv,
                   obj=np.full(len(area), index, np.int32))
    return Micropolygons(surf, area, np.empty(0), base, parent)


def _fields(mp: Micropolygons) -> list:
    """Every per-micropolygon array of `mp`, in `_from_fields` order (stream may be None)."""
    s = mp.surface
    return [s.P, s.Ng, s.N, s.uv, s.obj, mp.area, mp.size, mp.base, mp.base_Ng, mp.stream]


def _from_fields(a) -> Micropolygons:
    return Micropolygons(Surface(*a[:5]), *a[5:])


def _gather(parts, total) -> Micropolygons:
    """`parts` (Micropolygons, possibly made one by one as this takes them) concatenated into
    arrays of `total` rows allocated once, each part copied in as it comes: dicing then holds
    the result and one part, where collecting the parts to concatenate them held the result
    twice (a streaming chunk's dicing peak). One part is returned as it is."""
    out, at, whole = None, 0, None
    for p in parts:  # (taken to the end: a generator's progress calls follow its parts)
        n = len(p)
        if at + n > total:
            raise ValueError(f"diced more micropolygons than the {total} counted")
        if at == 0 and n == total:
            whole, at = p, total
            continue
        if out is None:
            out = [None if a is None else np.empty((total,) + a.shape[1:], a.dtype)
                   for a in _fields(p)]
        for k, a in enumerate(_fields(p)):
            if a is None:  # a part with one stream per object: so is the whole
                out[k] = None
            elif out[k] is not None:
                out[k][at:at + n] = a
        at += n
    if at != total or (whole is None and out is None):
        raise ValueError(f"diced {at} micropolygons where {total} were counted")
    return whole if whole is not None else _from_fields(out)


def _concat(parts):
    return _gather(parts, sum(len(p) for p in parts))


def baked_objects(scene) -> list[int]:
    """Indices of the objects a bake dices: the reflected ones the bake sees.

    None is a `SceneError`, not an empty cache: the brickmap's root cube bounds the baked
    points, so an empty one has no cube and no level to read, and a scene without a
    reflected object is almost always a mistake (reflection rays see only reflected
    objects; its reflections show just the environment, which the traced method renders
    without a cache). The need-driven bake refuses its own empty case the same way."""
    ids = [i for i, o in enumerate(scene.objects) if o.reflected and "bake" in o.visibility]
    if not ids:
        raise SceneError("no object has reflected = true: nothing to bake into a cache "
                         "(reflections would show only the environment; `preview render "
                         "--method traced` renders them without one)", scene.path, "objects")
    return ids


def object_rates(scene, rate=None, object_ids=None, rates=None) -> dict:
    """The dicing rate of every object to dice (a number, or an array per triangle):
    `rates` (a need estimate) first, then the object's own override, then `rate`, then the
    scene's. Default objects: `baked_objects`."""
    ids = baked_objects(scene) if object_ids is None else list(object_ids)
    rates = rates or {}
    return {i: rates[i] if i in rates else (scene.objects[i].rate or rate or scene.rate)
            for i in ids}


def dice_scene(scene, rate=None, object_ids=None, rates=None, progress=None) -> Micropolygons:
    """Micropolygons of the objects `object_rates` names, each at its rate (in the ranges of
    `stream_blocks`)."""
    per_object = object_rates(scene, rate, object_ids, rates)
    parts = []
    for k, (i, r) in enumerate(per_object.items()):
        parts.append(dice_object(scene, i, r))
        if progress:
            progress(k + 1, len(per_object))
    if not parts:
        raise ValueError("no reflected objects to dice")
    return _concat(parts)
