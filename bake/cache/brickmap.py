"""Brickmap radiance cache: a sparse, MIP-mapped octree of 8x8x8-voxel bricks.

After Christensen's brick maps, as used for Ratatouille's soft reflections (Shah et al.):
micropolygons (points with an area and a radiance) are splatted into every level of the
map; reflection rays read it back with a filter radius r.

Geometry. The root cube (``origin``, ``size``) is level 0, one brick. Level ``l`` has
``8 * 2**l`` voxels per axis of edge ``size / (8 * 2**l)``, grouped in bricks keyed by
``bx | by << 21 | bz << 42``; only bricks that received weight are stored. Voxel values
sit at voxel centres.

Splat. Every point goes into every level with tent (trilinear) weights onto the 8 voxel
centres around it: weight ``area * t``, sums ``area * t * radiance``. The weight is kept and
division happens at read time, so coverage is never lost and a level's weights sum to the
total area. Within half a voxel of the outer faces the missing outer centre is folded onto
the border voxel (splat and read alike).

Read. ``lookup`` picks the continuous level ``L = log2(size / (8 r))`` (voxel size = r),
clamped to ``[0, depth]``, reads levels ``floor(L)`` and ``floor(L) + 1`` and blends them by
``frac(L)``. A level read interpolates sums and weights trilinearly across brick borders and
returns ``sum t S / sum t W``; coverage is ``sum t [W > 0]``. Where a level holds nothing
around P, its parent answers (repeatedly). Outside the closed root cube: rgb 0, coverage 0.

Normal bins (`bake.cache.normal_bins`): six maps over the same root cube, attached as
``bins``. ``lookup(..., N=normals)`` reads them in one kernel pass: per point the bin weights,
then each bin with weight > 0 read exactly as a plain read, summed weighted by coverage.

A `Brickmap` is treated as immutable once constructed: construction assembles the flat
arrays the numba kernels read (`bake.cache.kernels`); attaching ``bins`` (the builder and
the cache reader do it after construction) packs the six bins' arrays into one set, once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bake.cache import kernels as K
from bake.cache.grid import MAX_DEPTH, continuous_level, pack_keys, unpack_keys
from bake.cache.normal_bins import AXES, BIN_COUNTS, bin_weights
from bake.kernel_cache import kernel_array

_PAD = 2.0**-10  # relative padding of an automatic root cube: no point on an outer face
_F64_CONTRIBUTIONS = 16.0  # mean splats per voxel above which a level sums in float64
_DENSE_MARK_LEVELS = 8  # up to here brick occupancy is found in a dense byte grid (16 MiB)


@dataclass
class BrickLevel:
    """One MIP level: sorted brick keys and the bricks' voxels.

    ``data[b, iz, iy, ix, :C]`` are the weighted radiance sums of a voxel and
    ``data[b, iz, iy, ix, C]`` its weight. The hash table (``table_keys``, -1 = empty;
    ``table_index``, local brick index; ``2**table_bits`` slots, load <= 1/2) is built here.
    """

    keys: np.ndarray
    data: np.ndarray
    table_keys: np.ndarray = field(init=False, repr=False)
    table_index: np.ndarray = field(init=False, repr=False)
    table_bits: int = field(init=False, repr=False)

    def __post_init__(self):
        if self.keys.dtype != np.int64 or self.keys.ndim != 1:
            raise ValueError(f"brick keys must be 1-D int64, got {self.keys.dtype}"
                             f" {self.keys.shape}")
        nb = self.keys.shape[0]
        d = self.data
        if d.dtype != np.float32 or d.ndim != 5 or d.shape[:4] != (nb, 8, 8, 8) or d.shape[4] < 2:
            raise ValueError(f"brick data must be float32 ({nb}, 8, 8, 8, C+1), got"
                             f" {d.dtype} {d.shape}")
        if nb > 1 and not np.all(self.keys[1:] > self.keys[:-1]):
            raise ValueError("brick keys must be strictly increasing")
        if nb and self.keys[0] < 0:
            raise ValueError("brick keys must be non-negative")
        self.table_bits = max(1, int(2 * nb - 1).bit_length())
        self.table_keys, self.table_index = K.build_table(self.keys, self.table_bits)

    def __repr__(self):  # the arrays are megabytes: summarize them
        return f"BrickLevel({self.keys.shape[0]} bricks, {self.data.shape[4] - 1} channels)"


@dataclass
class Brickmap:
    origin: np.ndarray
    size: float
    levels: list[BrickLevel]
    meta: dict = field(default_factory=dict)
    # Normal-aware voxels (`bake.cache.normal_bins`): six maps over the same cube, or None.
    # Assigning it (here or later) packs them for the binned kernel: see __setattr__.
    bins: list | None = None

    def __post_init__(self):
        self.origin = np.array(self.origin, dtype=np.float64).reshape(3)
        self.size = float(self.size)
        if not (np.all(np.isfinite(self.origin)) and math.isfinite(self.size) and self.size > 0):
            raise ValueError(f"root cube must be finite with size > 0: {self.origin}, {self.size}")
        if not 1 <= len(self.levels) <= MAX_DEPTH + 1:
            raise ValueError(f"a brickmap has 1..{MAX_DEPTH + 1} levels, got {len(self.levels)}")
        chans = {lv.data.shape[4] for lv in self.levels}
        if len(chans) != 1:
            raise ValueError(f"levels disagree on channel count: {sorted(chans)}")
        for lvl, lv in enumerate(self.levels):
            k = lv.keys
            if k.size and int(unpack_keys(k).max()) >= (1 << lvl):
                raise ValueError(f"level {lvl} has a brick outside its 2**{lvl} grid")
        self._pack()
        self._bins = _pack_bins(self, self.bins)

    def __setattr__(self, name, value):
        # `build_brickmap` and the cache reader attach the bins to a constructed map; packing
        # them here (after checking them, before the attribute changes) is what keeps the
        # binned kernel's arrays in step with `bins` however they got there.
        if name == "bins" and "_data" in self.__dict__:
            object.__setattr__(self, "_bins", _pack_bins(self, value))
        object.__setattr__(self, name, value)

    def _pack(self):
        """Flat arrays for the kernels; level data become views of one array (no copy when
        they already are consecutive views of one, as a build or a cache file makes them)."""
        lv = self.levels
        nbs = [x.keys.shape[0] for x in lv]
        self._boff = np.concatenate([[0], np.cumsum(nbs)]).astype(np.int64)
        flat = _consecutive(lv)
        if flat is None:
            flat = np.concatenate([x.data for x in lv])
            _rebind(lv, flat, self._boff)
        self._data = flat.reshape(-1, flat.shape[4])
        self._tk = np.concatenate([x.table_keys for x in lv])
        self._ti = np.concatenate([x.table_index + np.int32(b)
                                   for x, b in zip(lv, self._boff[:-1], strict=True)])
        sizes = [x.table_keys.shape[0] for x in lv]
        self._toff = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        self._tbits = np.array([x.table_bits for x in lv], dtype=np.int64)

    def __repr__(self):
        return (f"Brickmap(origin={self.origin.tolist()}, size={self.size}, depth={self.depth},"
                f" bricks={self.brick_counts()}, channels={self.channels},"
                f" bins={len(self.bins) if self.bins else 0}, meta={self.meta!r})")

    @property
    def depth(self) -> int:
        return len(self.levels) - 1

    @property
    def channels(self) -> int:
        return self.levels[0].data.shape[4] - 1

    def voxel_size(self, level) -> float:
        return self.size / (8 * 2**level)

    def brick_counts(self) -> list[int]:
        return [int(x.keys.shape[0]) for x in self.levels]

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays (keys and bricks, as saved; hash tables excluded)."""
        own = sum(x.keys.nbytes + x.data.nbytes for x in self.levels)
        return own + sum(b.nbytes for b in self.bins or ())


def _consecutive(levels):
    """The one array whose consecutive bricks `levels`' data are, as a view, or None."""
    first = levels[0].data
    base = first.base
    if not (isinstance(base, np.ndarray) and base.dtype == np.float32 and base.ndim == 5
            and base.flags.c_contiguous and base.shape[1:] == first.shape[1:]):
        return None
    stride = 4 * int(np.prod(base.shape[1:]))  # (an empty array's strides may be 0)
    start, rest = divmod(first.ctypes.data - base.ctypes.data, stride)
    at = first.ctypes.data
    for x in levels:
        if rest or x.data.base is not base or not x.data.flags.c_contiguous \
                or x.data.ctypes.data != at:
            return None
        at += x.data.shape[0] * stride
    return base[start : start + (at - first.ctypes.data) // stride]


def _rebind(levels, flat, boff):
    """Make each level's data its bricks' view of `flat` (brick offsets `boff`)."""
    for x, a, b in zip(levels, boff[:-1], boff[1:], strict=True):
        x.data = flat[a:b]


@dataclass(frozen=True)
class _PackedBins:
    """The six bins as the binned kernel reads them: one flat map of all their levels.

    Bin m's level l is table ``toff[tl[m] + l]`` / ``tbits[...]``; ``ti`` holds brick indices
    into ``data`` (all bins' bricks, bin by bin); ``depths[m]`` is bin m's depth.
    """

    depths: np.ndarray
    tl: np.ndarray
    data: np.ndarray
    tk: np.ndarray
    ti: np.ndarray
    toff: np.ndarray
    tbits: np.ndarray


def _pack_bins(bm, bins):
    """Check `bins` against the map `bm` and pack them (`_PackedBins`; None without bins).

    A cache file is read into one array, which is used as it is. A build makes six separate
    arrays: their bricks are copied into one and each bin's levels rebound to their part of
    it, so no brick is held twice once this returns (while it runs the bins are held twice:
    41 MiB, 30 bytes a point, on the kitchen).
    """
    if not bins:
        return None
    if len(bins) != len(AXES) or not all(isinstance(m, Brickmap) for m in bins):
        raise ValueError(f"normal bins are {len(AXES)} Brickmaps, got {len(bins)} {bins!r:.80}")
    for m in bins:
        if not (np.array_equal(m.origin, bm.origin) and m.size == bm.size):
            raise ValueError("normal bins must share the plain map's root cube")
        if m.channels != bm.channels:
            raise ValueError(f"normal bins have {m.channels} channels, the map {bm.channels}")
    flat = _consecutive([x for m in bins for x in m.levels])
    if flat is None:
        flat = np.concatenate([x.data for m in bins for x in m.levels])
        start = 0
        for m in bins:
            _rebind(m.levels, flat, m._boff + start)
            m._pack()  # its own arrays view `flat` now (no copy: they are consecutive)
            start += int(m._boff[-1])
    boff = np.concatenate([[0], np.cumsum([int(m._boff[-1]) for m in bins])]).astype(np.int64)
    tsizes = [m._tk.shape[0] for m in bins]
    toff0 = np.concatenate([[0], np.cumsum(tsizes)[:-1]]).astype(np.int64)
    return _PackedBins(
        depths=np.array([m.depth for m in bins], np.int64),
        tl=np.concatenate([[0], np.cumsum([m.depth + 1 for m in bins])[:-1]]).astype(np.int64),
        data=flat.reshape(-1, flat.shape[4]),
        tk=np.concatenate([m._tk for m in bins]),
        ti=np.concatenate([m._ti + np.int32(b) for m, b in zip(bins, boff[:-1], strict=True)]),
        toff=np.concatenate([m._toff + t for m, t in zip(bins, toff0, strict=True)]),
        tbits=np.concatenate([m._tbits for m in bins]))


def _root_cube(P, finest_voxel, bounds):
    if bounds is not None:
        lo, hi = (np.asarray(b, dtype=np.float64).reshape(3) for b in bounds)
        size = float(np.max(hi - lo))
        if not (np.all(np.isfinite(lo)) and math.isfinite(size) and size > 0):
            raise ValueError(f"bounds must be finite with hi > lo: {lo}, {hi}")
        # Used as given (no padding) so callers can align voxels; the cube is closed.
        return (lo + hi) / 2 - size / 2, size
    if P.shape[0] == 0:
        raise ValueError("cannot size a brickmap from zero points: pass bounds")
    return bounding_cube(P.min(axis=0), P.max(axis=0), finest_voxel)


def bounding_cube(lo, hi, finest_voxel):
    """(origin, size): the cube centred on the box (lo, hi), padded by 2**-10 of its extent
    (no point on an outer face), as a map built without bounds sizes itself from its points."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    centre = (lo + hi) / 2
    ext = float(np.max(hi - lo))
    size = ext * (1 + _PAD) if ext > 0 else 8.0 * finest_voxel
    # Padding must survive rounding next to a large |centre|.
    size = max(size, float(np.abs(centre).max()) * 1e-12, 1e-300)
    return centre - size / 2, size


def _depth_for(size, finest_voxel):
    depth = 0
    while depth < MAX_DEPTH and size / (8 * 2 ** (depth + 1)) >= finest_voxel:
        depth += 1
    return depth


def _level_keys(P, area, origin, size, lvl):
    """Sorted keys of the bricks that receive weight at level lvl."""
    if lvl <= _DENSE_MARK_LEVELS:
        nb = 1 << lvl
        grid = np.zeros(nb**3, dtype=np.uint8)
        K.mark_bricks(P, area, origin, size, 8 << lvl, grid)
        idx = np.flatnonzero(grid)  # z-major order is packed-key order
        return pack_keys(idx % nb, idx // nb % nb, idx // (nb * nb))
    return np.unique(K.level_candidates(P, area, origin, size, 8 << lvl))


def build_brickmap(P, area, radiance, finest_voxel: float, *, bounds=None, meta=None,
                   point_size=None, normals=None, normal_bins=0, cube=None):
    """Splat points (P (n,3), area (n,), radiance (n,C)) into a new `Brickmap`.

    depth = the deepest level whose voxel is still >= finest_voxel. With ``bounds=(lo, hi)``
    the root cube is the cube centred on that box (no padding) and points outside it are
    ignored; otherwise it is the bounding cube of P padded by 2**-10. ``point_size`` (n,):
    each point's own size (its dicing rate); a point goes only into the levels whose voxel is
    at least that size (a coarsely diced region stops at a coarse level and its finer reads
    fall back to it), so a need-driven bake also stores fewer bricks. ``normal_bins=6`` with
    ``normals`` (n,3) also builds the normal-aware bins (`bake.cache.normal_bins`). ``cube=(origin,
    size)``: exactly this root cube (as bounds, without recomputing it: the bins share their
    plain map's cube to the bit, which the viewer's one atlas relies on).
    """
    P, area, rad = _checked(P, area, radiance, finest_voxel)
    if normal_bins:
        if normal_bins not in BIN_COUNTS or normals is None:
            raise ValueError(f"normal_bins must be one of {BIN_COUNTS} and needs normals")
        if cube is None:
            cube = _root_cube(P, finest_voxel, bounds)
        bins = _build_bins(P, area, rad, normals, finest_voxel, *cube, point_size)
        bm = plain_of_bins(bins, meta)
        bm.bins = bins
        return bm
    n = P.shape[0]
    if cube is not None:
        origin, size = np.asarray(cube[0], np.float64).reshape(3).copy(), float(cube[1])
        bounds = (origin, origin + size)  # (only selects the points inside, below)
    else:
        origin, size = _root_cube(P, finest_voxel, bounds)
    depth = _depth_for(size, finest_voxel)
    plevel = _point_levels(size, depth, n, point_size)
    if bounds is not None:
        inside = np.all((P >= origin) & (P <= origin + size), axis=1)
        if not inside.all():
            P, area, rad, plevel = P[inside], area[inside], rad[inside], plevel[inside]
    P, area, rad, plevel = _in_brick_order((P, area, rad, plevel), P, origin, size, depth)
    keys = [_level_keys(P, np.where(plevel >= lvl, area, 0.0), origin, size, lvl)
            for lvl in range(depth + 1)]
    bm = _allocate([keys], origin, size, rad.shape[1], meta)[0]
    _splat(bm, P, area, plevel, rad, _use64(P.shape[0], bm))
    return bm


def _checked(P, area, radiance, finest_voxel):
    """A build's inputs as its kernels take them (P, area float64, radiance (n, C) float32),
    or ValueError saying what is wrong with them."""
    P = np.ascontiguousarray(P, dtype=np.float64)
    area = np.ascontiguousarray(area, dtype=np.float64)
    rad = np.ascontiguousarray(radiance, dtype=np.float32)
    if rad.ndim == 1:
        rad = rad[:, None]
    n = P.shape[0]
    if P.ndim != 2 or P.shape[1] != 3 or area.shape != (n,) or rad.ndim != 2 or rad.shape[0] != n:
        raise ValueError(f"shapes must be P (n,3), area (n,), radiance (n,C): got {P.shape},"
                         f" {area.shape}, {rad.shape}")
    if rad.shape[1] < 1:
        raise ValueError("radiance needs at least one channel")
    if not (math.isfinite(finest_voxel) and finest_voxel > 0):
        raise ValueError(f"finest_voxel must be finite and > 0, got {finest_voxel}")
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(area)) and np.all(np.isfinite(rad))):
        raise ValueError("P, area and radiance must be finite")
    if np.any(area < 0):
        raise ValueError("micropolygon areas must be >= 0")
    return P, area, rad


def plain_of_bins(bins, meta=None) -> Brickmap:
    """The plain map of a binned build: the sum of its normal bins, voxel for voxel. The
    bins split every point's area by weights that sum to one (`normal_bins.bin_weights`)
    over one root cube, so each voxel's sums over all points are the sums of the bins' (to
    float32 rounding), and its bricks are the union of theirs: splatting every point once
    more for it cost as much as all six bins together (each point falls in one or two)."""
    first = bins[0]
    keys = [np.unique(np.concatenate([m.levels[lvl].keys for m in bins]))
            for lvl in range(first.depth + 1)]
    bm = _allocate([keys], first.origin, first.size, first.channels, meta)[0]
    for lvl, level in enumerate(bm.levels):
        for m in bins:
            add_bricks(level, m.levels[lvl])
    return bm


def add_bricks(into: BrickLevel, level: BrickLevel, block: int = 256):
    """into.data += level.data for level's bricks, each of which `into` holds; `block`
    bricks at a time, so the gathered temporary stays small (6 MiB at 11 channels) however
    large the level (a streamed build's memory budget counts the map and one chunk)."""
    at = np.searchsorted(into.keys, level.keys)
    for b in range(0, len(at), block):
        into.data[at[b:b + block]] += level.data[b:b + block]


def _in_brick_order(arrays, P, origin, size, depth):
    """`arrays` (each with P's rows) sorted by the finest brick of P: every level's splat then
    walks memory in order."""
    n_fine = 8 << depth
    cell = np.minimum(((P - origin) * (n_fine / size)).astype(np.int64), n_fine - 1) >> 3
    order = np.argsort(pack_keys(cell[:, 0], cell[:, 1], cell[:, 2]), kind="stable")
    del cell
    return [a[order] for a in arrays]


def _allocate(maps_keys, origin, size, channels, meta=None):
    """Zeroed Brickmaps over one root cube, one per entry of `maps_keys` (each a list of
    sorted per-level brick keys), their bricks consecutive views of one array, so attaching
    several as normal bins copies nothing (`_pack_bins`)."""
    nbs = [np.array([k.shape[0] for k in keys], dtype=np.int64) for keys in maps_keys]
    flat = np.zeros((int(sum(x.sum() for x in nbs)), 8, 8, 8, channels + 1), dtype=np.float32)
    maps, at = [], 0
    for keys, nb in zip(maps_keys, nbs, strict=True):
        boff = at + np.concatenate([[0], np.cumsum(nb)])
        levels = [BrickLevel(k, flat[a:b])
                  for k, a, b in zip(keys, boff[:-1], boff[1:], strict=True)]
        maps.append(Brickmap(origin, size, levels, dict(meta or {})))
        at = int(boff[-1])
    return maps


def _use64(points, bm):
    """Levels of `bm` that a build of `points` points sums in float64: coarse levels get many
    splats per voxel (more than _F64_CONTRIBUTIONS on average), and float32 sums would drift."""
    nbs = np.array(bm.brick_counts(), dtype=np.int64)
    return 8.0 * points > _F64_CONTRIBUTIONS * 512 * np.maximum(nbs, 1)


def _splat(bm, P, area, plevel, rad, use64):
    """Splat points into the existing bricks of `bm`, adding to what they hold; levels with
    use64 sum these points in float64 and are added to the map's float32 with one rounding."""
    depth, boff = bm.depth, bm._boff
    nbs = np.diff(boff)
    row64 = np.full(depth + 1, -1, dtype=np.int64)
    row64[use64] = np.concatenate([[0], np.cumsum(nbs[use64] * 512)[:-1]])
    acc64 = np.zeros((int(nbs[use64].sum()) * 512, rad.shape[1] + 1), dtype=np.float64)
    # Interleave coarse and fine levels so a static split of the loop balances threads.
    lv_order = np.array([x for pair in zip(range(depth + 1), range(depth, -1, -1), strict=True)
                         for x in pair][: depth + 1], dtype=np.int64)
    K.splat_all(P, area, plevel, rad, bm.origin, bm.size, lv_order, bm._data, acc64, row64,
                bm._tk, bm._ti, bm._toff, bm._tbits, boff)
    for lvl in np.flatnonzero(use64):
        a, b = boff[lvl] * 512, boff[lvl + 1] * 512
        # float32 + float64 is summed in float64 and rounded once (a fresh map holds zeros)
        np.add(bm._data[a:b], acc64[row64[lvl] : row64[lvl] + (b - a)], out=bm._data[a:b],
               casting="same_kind")


def _query(P, r):
    """Flat (n, 3) float64 points, r as the kernels take it (length 1 or n), P's lead shape."""
    # float64 only: one compiled specialization (the cast costs ~1% of a lookup).
    P = np.asarray(P, dtype=np.float64)
    if P.shape[-1:] != (3,):
        raise ValueError(f"P must have shape (..., 3), got {P.shape}")
    lead = P.shape[:-1]
    flat = kernel_array(P.reshape(-1, 3))
    r = np.asarray(r, dtype=np.float64)
    if r.size == 1:
        return flat, kernel_array(r.reshape(1)), lead
    return flat, kernel_array(r, lead).ravel(), lead


def _read(bm, P, r, fixed, level_seed=None):
    flat, r, lead = _query(P, r)
    rgb = np.empty((flat.shape[0], bm.channels), dtype=np.float32)
    cov = np.empty(flat.shape[0], dtype=np.float32)
    K.lookup_kernel(flat, r, fixed, bm.origin, bm.size, bm.depth, bm._data, bm._tk, bm._ti,
                    bm._toff, bm._tbits, rgb, cov, _seed_arg(level_seed))
    return rgb.reshape(*lead, bm.channels), cov.reshape(lead)


def _seed_arg(level_seed):
    """The kernels' seed: -1 for the blend of two levels, else a 32-bit seed."""
    return -1 if level_seed is None else int(level_seed) & 0xFFFFFFFF


def _read_bins(bm, P, r, N, level_seed=None):
    """The normal-weighted read of bm's bins (`bake.cache.kernels.lookup_bins_kernel`)."""
    flat, r, lead = _query(P, r)
    N = np.asarray(N, dtype=np.float64).reshape(-1, 3)
    if N.shape[0] not in (1, flat.shape[0]):  # one normal for all points, or one per point
        N = np.broadcast_to(N, flat.shape)
    N = kernel_array(N)
    rgb = np.empty((flat.shape[0], bm.channels), dtype=np.float32)
    cov = np.empty(flat.shape[0], dtype=np.float32)
    b = bm._bins
    K.lookup_bins_kernel(flat, r, N, bm.origin, bm.size, b.depths, b.tl, b.data, b.tk, b.ti,
                         b.toff, b.tbits, rgb, cov, _seed_arg(level_seed))
    return rgb.reshape(*lead, bm.channels), cov.reshape(lead)


def lookup(bm: Brickmap, P, r, N=None, level_seed=None):
    """Filtered radiance at P (..., 3) with filter radius r (scalar or P's leading shape).

    Returns (rgb (..., C) float32, coverage (...) float32). r <= 0 or NaN reads the finest
    level, r = inf the root; NaN or out-of-cube P gives rgb 0, coverage 0. N (the hits'
    normals, P's shape): a normal-weighted read of the map's normal bins where it has them
    (`bake.cache.normal_bins`); ignored by a map without bins.

    level_seed (an int): stochastic level selection (Pharr et al. 2024, "Filtering After
    Shading With Stochastic Texture Filtering"): each read takes one of the two levels its
    radius falls between (the finer with the blend's weight fr) instead of blending both,
    so it reads half the voxels and equals the blend in expectation. For reads averaged
    anyway (a pixel's reflection samples): kitchen, 320x180, cache@16, 4 seeds, RMSE
    0.00990 -> 0.00991, shiny 0.01532 -> 0.01531, for a third less time (the 1.3 M reads
    of its 640x360 pass, medians of 7, interleaved: 0.51-0.59 -> 0.35-0.38 s).
    None: the blend (a smooth function of P and r).
    """
    if N is not None and bm.bins:
        return _read_bins(bm, P, r, N, level_seed)
    return _read(bm, P, r, -1, level_seed)


def lookup_level(bm: Brickmap, P, level: int):
    """One level only (no blending), with parent fallback; for the viewer and tests."""
    level = int(level)
    if not 0 <= level <= bm.depth:
        raise ValueError(f"level {level} outside 0..{bm.depth}")
    return _read(bm, P, 0.0, level)


# Normal bins (bake.cache.normal_bins): six plain maps over one root cube, read by normal.
def _point_levels(size, depth, n, point_size):
    """The finest level each point feeds: the deepest l with size / (8 * 2**l) >= its size, as
    _depth_for does for the whole map (clamped to the map's depth)."""
    if point_size is None:
        return np.full(n, depth, dtype=np.int64)
    ps = np.asarray(point_size, dtype=np.float64)
    return np.clip(np.floor(continuous_level(size, ps) + 1e-9), 0, depth).astype(np.int64)


def replace_points(bm: Brickmap, P, area, old, new, *, point_size=None, normals=None) -> None:
    """Replace, in place, the radiance of points the map was built from: the map's sums are
    linear in its points, so splatting them again with their new radiance and with minus their
    area at their old radiance leaves their weights as they were and swaps their sums (the
    lookdev loop's re-shade of one object). The points must be ones that built the map (same
    positions, areas, sizes, normals): any other point's splat is dropped where it finds no
    brick, and changes the weights where it does. Normal bins get their shares by the same
    weights as at build time."""
    P = np.ascontiguousarray(P, dtype=np.float64)
    area = np.ascontiguousarray(area, dtype=np.float64)
    old, new = (np.ascontiguousarray(x, dtype=np.float32) for x in (old, new))
    if (old.shape != new.shape or old.shape != (len(P), bm.channels) or len(P) != len(area)):
        raise ValueError(f"replace_points: points (n,3), area (n,), radiance (n,{bm.channels})"
                         f" twice; got {P.shape}, {area.shape}, {old.shape}, {new.shape}")
    plevel = _point_levels(bm.size, bm.depth, len(P), point_size)
    no64 = np.full(bm.depth + 1, -1, dtype=np.int64)
    order = np.arange(bm.depth + 1, dtype=np.int64)
    for a, rad in ((area, new), (-area, old)):
        K.splat_all(P, a, plevel, rad, bm.origin, bm.size, order, bm._data,
                    np.zeros((0, bm.channels + 1)), no64, bm._tk, bm._ti, bm._toff, bm._tbits,
                    bm._boff)
    if bm.bins and normals is not None:
        w = bin_weights(normals)
        for k, m in enumerate(bm.bins):
            sel = np.flatnonzero(w[:, k] > 0)
            if len(sel):
                ps = None if point_size is None else np.asarray(point_size)[sel]
                replace_points(m, P[sel], area[sel] * w[sel, k], old[sel], new[sel],
                               point_size=ps)


def _build_bins(P, area, radiance, N, finest_voxel, origin, size, point_size=None):
    """Six brickmaps over the cube (origin, size), bin k splatted with area * w_k(N)."""

    cube = (np.asarray(origin, np.float64), float(size))
    maps = []
    for sel, share in _bin_shares(np.asarray(area), N):
        ps = None if point_size is None else np.asarray(point_size)[sel]
        maps.append(build_brickmap(np.asarray(P)[sel], share, np.asarray(radiance)[sel],
                                   finest_voxel, cube=cube, point_size=ps))
    return maps


def _bin_shares(area, N):
    """Per bin, in AXES order: (rows, their area share) of the points with weight in it."""
    w = bin_weights(N)
    for k in range(len(AXES)):
        sel = np.flatnonzero(w[:, k] > 0)
        yield sel, area[sel] * w[sel, k]
