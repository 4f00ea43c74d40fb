"""A `bake.cache.brickmap.Brickmap` on the GPU: a 3D texture atlas of its bricks and its hash index.

The atlas holds every level's bricks back to back (global brick b at atlas brick
``(b % ax, b // ax % ay, b // (ax * ay))``), RGBA = three weighted sums and the weight,
exactly as stored (division happens in the shader, as on the CPU). The index is the CPU's
own open-addressing tables (`BrickLevel.table_keys`/`table_index`), packed as
``uvec4(key_lo, key_hi, global_brick, 0)``; ``shaders/brickmap.glsl`` reads both.
"""

from __future__ import annotations

import math

import numpy as np

from bake.cache.normal_bins import READ_FLOOR
from preview.viewer import glsl

MAX_LEVELS = 22  # BM_MAX_LEVELS in brickmap.glsl
MAX_MAPS = 7  # BM_MAX_MAPS: the plain map and six normal bins
TABLE_WIDTH = 4096  # BM_TABLE_WIDTH in brickmap.glsl
F32_LIMIT = 1 << 30  # atlas bytes above which the atlas is stored as half floats


def atlas_shape(n_bricks: int, max_texels: int = 2048):
    """Bricks per axis (ax, ay, az) of a near-cubic atlas within the texture size limit; ax
    and ay are powers of two, so the shader places brick b with shifts and masks (llvmpipe
    runs integer division one lane at a time)."""
    per_axis = max(1, max_texels // 8)
    if n_bricks > per_axis**3:
        raise ValueError(f"{n_bricks} bricks do not fit a {max_texels}^3 atlas")
    cap = 1 << (per_axis.bit_length() - 1)  # largest power of two <= per_axis
    ax = min(cap, 1 << max(0, math.ceil(math.log2(max(1.0, n_bricks ** (1 / 3))))))
    ay = min(cap, 1 << max(0, math.ceil(math.log2(max(1.0, math.sqrt(n_bricks / ax))))))
    az = max(1, math.ceil(n_bricks / (ax * ay)))
    if az > per_axis:
        raise ValueError(f"{n_bricks} bricks do not fit a {max_texels}^3 atlas")
    return ax, ay, az


def maps_of(bm):
    """The maps uploaded: the plain map, then its normal bins if it has them."""
    maps = [bm, *(bm.bins or ())]
    for m in maps[1:]:
        if m.depth != bm.depth or not np.allclose(m.origin, bm.origin) or m.size != bm.size:
            raise ValueError("normal bins must share the plain map's root cube and depth")
    return maps


def atlas_array(bm, shape):
    """(az*8, ay*8, ax*8, 4) float32 texels of every brick (all maps), in global order."""
    ax, ay, az = shape
    # RGB sums and the weight. A map of the material hit-lighting rung holds its
    # view-independent radiance in the first three channels (then the lights' moments, which
    # only a reflection read evaluates): the viewer shows that part.
    data = np.concatenate([lv.data[..., [0, 1, 2, -1]] for m in maps_of(bm) for lv in m.levels])
    pad = ax * ay * az - data.shape[0]
    if pad:
        data = np.concatenate([data, np.zeros((pad, 8, 8, 8, 4), np.float32)])
    data = data.reshape(az, ay, ax, 8, 8, 8, 4).transpose(0, 3, 1, 4, 2, 5, 6)
    return np.ascontiguousarray(data.reshape(az * 8, ay * 8, ax * 8, 4))


def table_array(bm):
    """The levels' hash tables as (slots, 4) uint32 and each level's table offset."""
    rows, offsets, start, boff = [], [], 0, 0
    for lv in (lv for m in maps_of(bm) for lv in m.levels):
        k = lv.table_keys.astype(np.int64)
        t = np.zeros((k.shape[0], 4), np.uint32)
        ku = k.view(np.uint64)
        t[:, 0] = (ku & np.uint64(0xFFFFFFFF)).astype(np.uint32)
        t[:, 1] = (ku >> np.uint64(32)).astype(np.uint32)
        idx = lv.table_index.astype(np.int64)
        t[:, 2] = np.where(idx >= 0, idx + boff, -1).astype(np.int64).astype(np.uint32)
        rows.append(t)
        offsets.append(start)
        start += k.shape[0]
        boff += lv.keys.shape[0]
    return np.concatenate(rows), offsets


def max_probe(table_keys, bits):
    """The longest linear-probe walk in a table (hits and misses ending at an empty slot)."""
    occupied = np.asarray(table_keys) != -1
    if occupied.all():
        return len(occupied)
    # A walk ends at the first empty slot: the longest run of occupied slots (cyclic).
    start = int(np.flatnonzero(~occupied)[0])
    rolled = np.roll(occupied, -start)
    edges = np.flatnonzero(np.diff(np.r_[0, rolled.astype(np.int8), 0]))
    runs = edges[1::2] - edges[0::2]
    return int(runs.max()) + 1 if len(runs) else 1


class GpuBrickmap:
    """Upload once; `bind(program)` before drawing with a program that includes brickmap.glsl."""

    def __init__(self, ctx, bm, half=None):
        if bm.depth + 1 > MAX_LEVELS:
            raise ValueError(f"the viewer reads at most {MAX_LEVELS} levels")
        self.ctx, self.bm = ctx, bm
        max3d = int(ctx.info.get("GL_MAX_3D_TEXTURE_SIZE", 2048))
        maps = maps_of(bm)
        self.n_maps = len(maps)
        self.shape = atlas_shape(sum(sum(m.brick_counts()) for m in maps), max3d)
        texels = atlas_array(bm, self.shape)
        self.half = texels.nbytes > F32_LIMIT if half is None else half
        ax, ay, az = self.shape
        if self.half:
            self.atlas = ctx.texture3d((ax * 8, ay * 8, az * 8), 4,
                                       texels.astype(np.float16).tobytes(), dtype="f2")
        else:
            self.atlas = ctx.texture3d((ax * 8, ay * 8, az * 8), 4, texels.tobytes(), dtype="f4")
        self.atlas.filter = (ctx.NEAREST, ctx.NEAREST)
        self.atlas.repeat_x = self.atlas.repeat_y = self.atlas.repeat_z = False
        table, self.toff = table_array(bm)
        self.max_probe = max(max_probe(lv.table_keys, lv.table_bits)
                             for m in maps for lv in m.levels)
        rows = -(-len(table) // TABLE_WIDTH)
        padded = np.full((rows * TABLE_WIDTH, 4), 0xFFFFFFFF, np.uint32)
        padded[: len(table)] = table
        self.table = ctx.texture((TABLE_WIDTH, rows), 4, padded.tobytes(), dtype="u4")
        self.table.filter = (ctx.NEAREST, ctx.NEAREST)
        self.tbits = [lv.table_bits for m in maps for lv in m.levels]
        self.nbytes = texels.nbytes // (2 if self.half else 1) + table.nbytes
        self._compute = None

    @property
    def defines(self):
        """Compile-time defines of programs that read this map (brickmap.glsl)."""
        if self.n_maps != MAX_MAPS:
            return {}
        return {"BM_BINS": 1, "BM_READ_FLOOR": repr(float(READ_FLOOR))}

    def bind(self, prog, texture_unit=0):
        """Set a program's brickmap uniforms; the atlas and table take units u and u+1."""
        pad = MAX_LEVELS * self.n_maps - len(self.toff)  # BM_MAX_TABLES
        self.atlas.use(texture_unit)
        self.table.use(texture_unit + 1)
        values = {"bm_atlas": texture_unit, "bm_table": texture_unit + 1,
                  "bm_max_probe": self.max_probe, "bm_atlas_bricks": self.shape,
                  "bm_origin": tuple(float(x) for x in self.bm.origin),
                  "bm_size": float(self.bm.size), "bm_depth": self.bm.depth,
                  "bm_toff": list(self.toff) + [0] * pad, "bm_tbits": self.tbits + [1] * pad}
        for name, value in values.items():
            if name in prog:
                u = prog[name]
                if isinstance(value, list):  # the compiler may trim an array's unused tail
                    value = value[: u.array_length]
                u.value = value

    def lookup(self, P, r=0.0, level=None, N=None):
        """GPU reads at points P (n,3): (rgb (n,3), coverage (n,)) like `bake.cache.brickmap.lookup`
        (level=None, filter radius r; with normals N, the normal bins' read) or
        `lookup_level` (level given)."""
        P = np.asarray(P, np.float64).reshape(-1, 3)
        n = P.shape[0]
        if self._compute is None:
            self._compute = glsl.program(self.ctx, compute="lookup.comp.glsl",
                                         defines=self.defines)
        pts = np.zeros((max(n, 1), 4), np.float32)
        pts[:n, :3] = P
        pts[:n, 3] = np.broadcast_to(np.asarray(r, np.float64), (n,))
        nrm = np.zeros_like(pts)
        if N is not None:
            nrm[:n, :3] = np.broadcast_to(np.asarray(N, np.float64).reshape(-1, 3), (n, 3))
        bufs = [self.ctx.buffer(a.tobytes()) for a in (pts, nrm)]
        out = self.ctx.buffer(reserve=pts.nbytes)
        cs = self._compute
        self.bind(cs)
        cs["count"].value = n
        cs["fixed_level"].value = -1 if level is None else int(level)
        cs["use_normals"].value = int(N is not None and level is None)
        bufs[0].bind_to_storage_buffer(1)
        out.bind_to_storage_buffer(2)
        bufs[1].bind_to_storage_buffer(3)
        cs.run(group_x=max(1, math.ceil(n / 64)))
        res = np.frombuffer(out.read(), np.float32).reshape(-1, 4)[:n]
        for b in (*bufs, out):
            b.release()
        return res[:, :3].copy(), res[:, 3].copy()

    def release(self):
        self.atlas.release()
        self.table.release()
        if self._compute is not None:
            self._compute.release()
