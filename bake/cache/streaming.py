"""A brickmap built from chunks of points that are never all in memory at once.

The bricks a point gives weight to depend on where dicing puts it, which is only known once
it is diced; finding them first would mean dicing everything twice. Instead the set is
bounded from the triangles, before anything is diced (`StreamingBuild.cover`): a triangle's
micropolygon centroids lie inside it, moved at most its dent amplitude, and a point gives
tent weight only to bricks within half a voxel of it, so every brick that a box test
(`_tri_box`, Akenine-Moeller's separating axes) finds within that reach of a triangle, at
each level down to the one its dicing rate feeds, is a candidate. The map is allocated over
the candidates in anonymous memory that the system zeroes on first touch (`_lazy_zeros`),
so candidates no point reaches cost address space, not memory. Chunks are then diced once,
shaded and splatted (`splat`), or their partial sums added (`add`, the Dask bake's
reduction), and `finish` copies the bricks that received weight, in order, into a map of
their own, giving the candidates' memory back as it goes (`_compact`). The result holds
exactly the bricks a build of all the points finds (`build_brickmap` keeps a brick iff some
point gives it weight) with the same sums up to summation order.

Precision: a build sums a level in float64 where points are many per voxel, rounding once;
here each chunk's float64 sums are rounded into the map's float32 once per chunk (`_splat`),
and which levels do so is decided by the chunk's own points (its accumulators then stay
within 48 bytes a point of the chunk).
"""

from __future__ import annotations

import mmap

import numpy as np
from numba import njit

from bake.cache.brickmap import (
    BrickLevel,
    Brickmap,
    _bin_shares,
    _depth_for,
    _in_brick_order,
    _point_levels,
    _splat,
    _use64,
    add_bricks,
)
from bake.cache.grid import pack_keys
from bake.cache.normal_bins import AXES, BIN_COUNTS

_MOVE_BLOCK = 256  # bricks copied between two give-backs of pages while compacting


class StreamingBuild:
    """cover (every triangle, any grouping) -> allocate -> splat or add (every chunk) ->
    finish: the module docstring."""

    def __init__(self, cube, finest_voxel, normal_bins=0):
        if normal_bins not in BIN_COUNTS:
            raise ValueError(f"normal_bins must be one of {BIN_COUNTS}")
        self.origin = np.asarray(cube[0], np.float64).reshape(3).copy()
        self.size = float(cube[1])
        self.depth = _depth_for(self.size, finest_voxel)
        self.bins = bool(normal_bins)
        self.maps = 1 + (len(AXES) if normal_bins else 0)
        self._found = [[[] for _ in range(self.depth + 1)] for _ in range(self.maps)]
        self._keys = None  # the candidates, once the covers are done (`_candidates`)
        self._maps = None

    def cover(self, corners, grow, point_size, bins=None):
        """Candidate bricks of triangles `corners` (k, 3, 3), whose micropolygons may move
        `grow` (k,) off them and are diced at `point_size` (k,) (the finest level they feed);
        `bins` (k, 6) bool: the normal bins their micropolygons may fall in (default all)."""
        corners = np.ascontiguousarray(corners, np.float64).reshape(-1, 3, 3)
        grow = np.ascontiguousarray(np.broadcast_to(grow, len(corners)), np.float64)
        plevel = _point_levels(self.size, self.depth, len(corners), point_size)
        for lvl in range(self.depth + 1):
            keys, tri = _cover_level(corners, grow, plevel, self.origin, self.size, lvl)
            self._found[0][lvl].append(np.unique(keys))
            for m in range(1, self.maps):
                self._found[m][lvl].append(self._found[0][lvl][-1] if bins is None
                                           else np.unique(keys[bins[tri, m - 1]]))

    def candidate_bytes(self, channels) -> int:
        """Bytes of the map `allocate` makes (every candidate brick's, backed or not): an
        upper bound on the finished map's, known once every triangle is covered."""
        if self._maps is not None:  # allocated already
            return int(_flat_of(self._maps).nbytes)
        return sum(len(k) for ks in self._candidates() for k in ks) * 512 * (channels + 1) * 4

    def _candidates(self):
        """Per map, per level, the sorted candidate keys (the covers' union, made once)."""
        if self._found is not None:
            self._keys = [[np.unique(np.concatenate(f)) if f else np.empty(0, np.int64)
                           for f in found] for found in self._found]
            self._found = None
        return self._keys

    def allocate(self, channels, meta=None):
        """The zeroed maps over every candidate brick (lazily: module docstring)."""
        keys, self._keys = self._candidates(), None
        total = sum(len(k) for ks in keys for k in ks)
        flat = _lazy_zeros((total, 8, 8, 8, channels + 1))
        self._maps = _over(flat, keys, self.origin, self.size, meta)
        self._points = np.zeros(self.maps, np.int64)

    def splat(self, P, area, radiance, point_size=None, normals=None):
        """Add a chunk's points (every point once, in any chunks)."""
        P = np.ascontiguousarray(P, dtype=np.float64)
        area = np.ascontiguousarray(area, dtype=np.float64)
        plevel = _point_levels(self.size, self.depth, len(P), point_size)
        rad = np.ascontiguousarray(radiance, dtype=np.float32)
        rad = rad[:, None] if rad.ndim == 1 else rad
        # Sorted once for every map: a bin's rows, taken in order from the sorted points, are
        # what sorting that bin's points alone gives (the sort is stable), so its sums are the
        # same to the bit, without seven sorts and their copies (the chunk's splat peak).
        P, area, rad, plevel, *N = _in_brick_order(
            (P, area, rad, plevel) + (() if normals is None else (normals,)), P, self.origin,
            self.size, self.depth)
        for m, (rows, a) in enumerate(self._shares(area, N[0] if N else None)):
            if m == 0 and self.bins:
                continue  # the plain map is its bins' sum, made by `finish`
            Pm, rm, pl = (P, rad, plevel) if isinstance(rows, slice) else (
                P[rows], rad[rows], plevel[rows])
            _splat(self._maps[m], Pm, a, pl, rm, _use64(len(Pm), self._maps[m]))
            del Pm, rm, pl

    def add(self, partial):
        """Add partial sums (`partial` of a build over this root cube from some of the
        points: per map, per level, (keys, data)): the reduction of a bake split into tasks."""
        for bm, levels in zip(self._maps, partial, strict=True):
            for lv, (keys, data) in zip(bm.levels, levels, strict=True):
                if not len(keys):
                    continue
                at = np.searchsorted(lv.keys, keys)
                if np.any(at >= len(lv.keys)) or np.any(lv.keys[np.minimum(
                        at, len(lv.keys) - 1)] != keys):
                    raise ValueError("partial sums hold a brick outside the covered set")
                lv.data[at] += data

    def partial(self) -> list:
        """Per map, per level, (keys, data) of the bricks that received weight so far,
        copied: what a Dask task returns for its chunk (and `add` takes)."""
        return [[(lv.keys[k], lv.data[k]) for lv in bm.levels
                 for k in [_has_weight(lv.data)]] for bm in self._maps]

    def finish(self) -> Brickmap:
        """The map (with its bins) of the bricks that received weight: module docstring."""
        maps, self._maps = self._maps, None
        if self.bins:  # the plain map: its bins' sum (`brickmap.plain_of_bins`)
            for lvl, level in enumerate(maps[0].levels):
                for m in maps[1:]:
                    add_bricks(level, m.levels[lvl])
        flat = _flat_of(maps)
        keep = [[_has_weight(lv.data) for lv in bm.levels] for bm in maps]
        keys = [[lv.keys[k] for lv, k in zip(bm.levels, ks, strict=True)]
                for bm, ks in zip(maps, keep, strict=True)]
        src = np.flatnonzero(np.concatenate([k for ks in keep for k in ks]))
        meta = maps[0].meta
        del maps
        kept = _compact(flat, src)
        out = _over(kept, keys, self.origin, self.size, meta)
        bm = out[0]
        if self.bins:
            for m in out[1:]:
                m.meta = {}
            bm.bins = out[1:]
        return bm

    def _shares(self, area, normals):
        """Per map (the plain one, then each bin): (rows, area share) of a chunk's points,
        split across bins as a build splits them."""
        yield slice(None), area
        if self.bins:
            if normals is None:
                raise ValueError("a build with normal bins needs normals")
            yield from _bin_shares(area, normals)


def _over(flat, maps_keys, origin, size, meta):
    """Brickmaps whose levels are consecutive views of `flat`, one per entry of `maps_keys`."""
    maps, at = [], 0
    for keys in maps_keys:
        levels = []
        for k in keys:
            levels.append(BrickLevel(k, flat[at:at + len(k)]))
            at += len(k)
        maps.append(Brickmap(origin, size, levels, dict(meta or {})))
    return maps


def _flat_of(maps):
    """The one array all maps' bricks are consecutive views of (`_over` made it so)."""
    data = maps[0].levels[0].data
    return data.base if isinstance(data.base, np.ndarray) else data


def _lazy_zeros(shape):
    """A float32 array in fresh anonymous memory: zero, and backed by memory only where
    written. (numpy's own large zeros ask for huge pages, which one write would fill.)"""
    nbytes = max(int(np.prod(shape)) * 4, 1)
    mem = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    if hasattr(mmap, "MADV_NOHUGEPAGE"):
        mem.madvise(mmap.MADV_NOHUGEPAGE)
    return np.ndarray(shape, np.float32, buffer=mem)


def _has_weight(data):
    """(nb,) bool: bricks with a voxel of weight > 0 (a build keeps exactly those)."""
    out = np.zeros(len(data), bool)
    _has_weight_kernel(data, out)
    return out


def _compact(flat, src):
    """Bricks `src` (increasing) of `flat`, in order, in a new lazily zeroed array: 4 KiB
    pieces that are all zero (voxels no point reached) are not written, so they stay
    unbacked there too, and `flat`'s pages behind each block read are given back as it goes,
    so the two together hold about what `flat` held."""
    out = _lazy_zeros((len(src),) + flat.shape[1:])
    mem = flat.base if isinstance(flat.base, mmap.mmap) else None
    brick, page, done = flat[0].nbytes if len(flat) else 0, mmap.PAGESIZE, 0
    rows, dst = flat.reshape(len(flat), -1), out.reshape(len(src), -1)
    for s in range(0, len(src), _MOVE_BLOCK):
        _copy_nonzero(rows, src[s:s + _MOVE_BLOCK], dst, s)
        if mem is not None:  # every brick before the next one to read is copied or empty
            upto = (int(src[s + _MOVE_BLOCK]) if s + _MOVE_BLOCK < len(src) else len(flat))
            upto = min(upto * brick // page * page, len(mem))
            if upto > done:
                mem.madvise(mmap.MADV_DONTNEED, done, upto - done)
                done = upto
    return out


@njit(cache=True)
def _copy_nonzero(rows, src, dst, at):
    """dst[at + k] = rows[src[k]], piece by piece of 1024 floats, skipping all-zero pieces
    (dst is zero there already, and a read of an untouched page does not back it)."""
    for k in range(src.shape[0]):
        a, b = rows[src[k]], dst[at + k]
        for p0 in range(0, a.shape[0], 1024):
            p1 = min(p0 + 1024, a.shape[0])
            for i in range(p0, p1):
                if a[i] != 0.0:
                    b[p0:p1] = a[p0:p1]
                    break


@njit(cache=True, inline="always")
def _apart(p0, p1, p2, r):
    """Whether a triangle's projections p0..p2 on an axis miss a box's [-r, r] there."""
    return min(p0, min(p1, p2)) > r or max(p0, max(p1, p2)) < -r


@njit(cache=True, inline="always")
def _edge_axes_apart(ex, ey, ez, a, b, d, h):
    """Whether one of the axes edge x unit_k (k = x, y, z) separates triangle (a, b, d)
    (3-tuples, box-centred) from the cube of half-extent h."""
    # e x X = (0, ez, -ey), e x Y = (-ez, 0, ex), e x Z = (ey, -ex, 0)
    r = h * (abs(ez) + abs(ey))
    if _apart(ez * a[1] - ey * a[2], ez * b[1] - ey * b[2], ez * d[1] - ey * d[2], r):
        return True
    r = h * (abs(ez) + abs(ex))
    if _apart(ex * a[2] - ez * a[0], ex * b[2] - ez * b[0], ex * d[2] - ez * d[0], r):
        return True
    r = h * (abs(ey) + abs(ex))
    return _apart(ey * a[0] - ex * a[1], ey * b[0] - ex * b[1], ey * d[0] - ex * d[1], r)


@njit(cache=True, inline="always")
def _tri_box(v, cx, cy, cz, h):
    """Whether triangle v (3, 3) overlaps the cube of centre (cx, cy, cz) and half-extent h:
    no separating axis among the 13 of Akenine-Moeller (2001). Scalars only (no array is
    made per test)."""
    a = (v[0, 0] - cx, v[0, 1] - cy, v[0, 2] - cz)
    b = (v[1, 0] - cx, v[1, 1] - cy, v[1, 2] - cz)
    d = (v[2, 0] - cx, v[2, 1] - cy, v[2, 2] - cz)
    for k in range(3):  # the box's own axes
        if _apart(a[k], b[k], d[k], h):
            return False
    e0 = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    e1 = (d[0] - b[0], d[1] - b[1], d[2] - b[2])
    e2 = (a[0] - d[0], a[1] - d[1], a[2] - d[2])
    nx = e0[1] * e1[2] - e0[2] * e1[1]  # the triangle's plane
    ny = e0[2] * e1[0] - e0[0] * e1[2]
    nz = e0[0] * e1[1] - e0[1] * e1[0]
    if abs(nx * a[0] + ny * a[1] + nz * a[2]) > h * (abs(nx) + abs(ny) + abs(nz)):
        return False
    for e in (e0, e1, e2):
        if _edge_axes_apart(e[0], e[1], e[2], a, b, d, h):
            return False
    return True


@njit(cache=True)
def _cover_level(corners, grow, plevel, o, size, lvl):
    """(keys, triangle) of every brick of level `lvl` within reach of a triangle that feeds
    it (with repeats): the brick's box grown by half a voxel (the tent's reach), the
    triangle's `grow` and a rounding margin."""
    nb = np.int64(1) << lvl
    edge = size / nb
    voxel = edge / 8
    margin = 1e-6 * voxel + 1e-12 * (size + np.abs(o).max())
    keys, tris = [], []
    for t in range(corners.shape[0]):
        if plevel[t] < lvl:
            continue
        v = corners[t]
        reach = voxel / 2 + grow[t] + margin
        lo = np.empty(3, np.int64)
        hi = np.empty(3, np.int64)
        for k in range(3):
            lo[k] = min(max(np.int64(np.floor((v[:, k].min() - reach - o[k]) / edge)), 0),
                        nb - 1)
            hi[k] = min(max(np.int64(np.floor((v[:, k].max() + reach - o[k]) / edge)), 0),
                        nb - 1)
        single = lo[0] == hi[0] and lo[1] == hi[1] and lo[2] == hi[2]
        for bz in range(lo[2], hi[2] + 1):
            for by in range(lo[1], hi[1] + 1):
                for bx in range(lo[0], hi[0] + 1):
                    # one candidate brick: the bounds test already says it is reached
                    if single or _tri_box(v, o[0] + (bx + 0.5) * edge, o[1] + (by + 0.5) * edge,
                                          o[2] + (bz + 0.5) * edge, edge / 2 + reach):
                        keys.append(pack_keys(bx, by, bz))
                        tris.append(t)
    return np.array(keys, np.int64), np.array(tris, np.int64)


@njit(cache=True)
def _has_weight_kernel(data, out):
    """out[b] = whether brick b has a voxel of weight > 0 (stops at the first)."""
    w = data.shape[-1] - 1
    for b in range(data.shape[0]):
        flat = data[b].reshape(512, data.shape[-1])
        for i in range(512):
            if flat[i, w] > 0:
                out[b] = True
                break
