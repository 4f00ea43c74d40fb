"""What is drawn over a mode's surfaces: brick outlines, voxel centres, probe rays with
their filter spheres, placed images (panels) and text labels. Each draws into the bound
framebuffer. Outlines and voxels can be limited to a slice (`Settings.slice`)."""

from __future__ import annotations

import numpy as np

from bake.cache.grid import unpack_keys
from preview.viewer import glsl
from preview.viewer.gpu_brickmap import TABLE_WIDTH
from preview.viewer.modes import VOXEL_COLORS
from preview.viewer.outline_segments import merged_edges

# Level colours (linear RGB, alpha): outlines of level l use PALETTE[l % 8].
PALETTE = [(1.0, 0.2, 0.2, 1.0), (1.0, 0.7, 0.1, 1.0), (0.3, 1.0, 0.2, 1.0),
           (0.1, 0.9, 1.0, 1.0), (0.3, 0.4, 1.0, 1.0), (1.0, 0.3, 1.0, 1.0),
           (1.0, 1.0, 1.0, 1.0), (0.6, 0.6, 0.6, 1.0)]
RAY_COLOR = (1.0, 1.0, 0.0, 1.0)
MISS_COLOR = (0.5, 0.5, 0.5, 1.0)
HIT_COLOR = (1.0, 0.1, 0.1, 1.0)
SPHERE_COLOR = (0.1, 0.6, 1.0, 0.45)


def brick_instances(bm, level):
    """(nb, 4) float32 rows (bx, by, bz, level) of one level's bricks."""
    k = bm.levels[level].keys
    return np.c_[unpack_keys(k), np.full(len(k), level)].astype(np.float32)


def brick_coords(bm):
    """(total bricks, 4) uint32 rows (bx, by, bz, level) in global brick order (the atlas's)."""
    rows = [np.c_[unpack_keys(k), np.full(len(k), lvl)]
            for lvl, k in enumerate(lv.keys for lv in bm.levels)]
    return np.concatenate(rows).astype(np.uint32)


def voxel_entries(bm):
    """Every stored voxel with weight > 0 as uint32 ``global_brick << 9 | iz << 6 | iy << 3 |
    ix`` in global brick order, and each level's (first, count) in that array."""
    if sum(bm.brick_counts()) >= 1 << 23:
        raise ValueError("voxel points pack the brick index in 23 bits: too many bricks")
    entries, ranges, boff, start = [], [], 0, 0
    for lv in bm.levels:
        nz = np.flatnonzero(lv.data[..., -1].reshape(-1) > 0)  # brick * 512 + voxel
        entries.append((nz + boff * 512).astype(np.uint32))
        ranges.append((start, len(nz)))
        start += len(nz)
        boff += lv.keys.shape[0]
    return np.concatenate(entries), ranges


def slab_range(slice_):
    """(axis, lo, hi) of a `Settings.slice` (axis, position, thickness); axis -1: none."""
    if slice_ is None:
        return -1, 0.0, 0.0
    axis, pos, thickness = slice_
    return int(axis), float(pos) - 0.5 * float(thickness), float(pos) + 0.5 * float(thickness)


GL_CLIP_DISTANCE = (0x3000, 0x3001)  # the slab's two clip planes (slab.glsl)


def _set_slab(prog, slice_):
    axis, lo, hi = slab_range(slice_)
    prog["slab_axis"].value = axis
    if "slab_range" in prog:
        prog["slab_range"].value = (lo, hi)


def _clip_planes(ctx, on):
    for plane in GL_CLIP_DISTANCE:
        (ctx.enable_direct if on else ctx.disable_direct)(plane)


def _unit_sphere(n_lat=12, n_lon=24):
    th = np.linspace(0, np.pi, n_lat + 1)
    ph = np.linspace(0, 2 * np.pi, n_lon + 1)
    T, Ph = np.meshgrid(th, ph, indexing="ij")
    V = np.stack([np.sin(T) * np.cos(Ph), np.cos(T), np.sin(T) * np.sin(Ph)], -1).reshape(-1, 3)
    idx = np.arange((n_lat + 1) * (n_lon + 1)).reshape(n_lat + 1, n_lon + 1)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3),
                        np.stack([a, c, d], -1).reshape(-1, 3)])
    return V[F.reshape(-1)].astype(np.float32)


class BrickOutlines:
    """Edges of every level's bricks, merged into maximal grid-line segments
    (`outline_segments.merged_edges`: the same pixels as 12 lines a brick, with ~12x fewer
    line primitives on surface-like maps), one static buffer a level, built on first draw.
    A slice clips the segments at the slab's faces (two clip planes): an edge inside the
    slab belongs to a brick that meets it, so culling whole bricks first removes nothing
    more."""

    def __init__(self, ctx, bm):
        self.ctx, self.bm = ctx, bm
        self._progs = {}  # encoded -> program
        self._buffers = {}  # level -> (buffer or None, segments)
        self._vaos = {}  # (level, encoded) -> vertex array

    def _prog(self, encoded):
        if encoded not in self._progs:
            self._progs[encoded] = glsl.program(self.ctx, "bricks.vert.glsl", "color.frag.glsl",
                                                defines=glsl.ENCODE if encoded else None)
        return self._progs[encoded]

    def segments(self, level):
        """(m, 2, 3) float32 world end points of a level's merged outline segments."""

        seg = merged_edges(unpack_keys(self.bm.levels[level].keys))
        edge = self.bm.size / 2**level
        return (self.bm.origin + seg * edge).astype(np.float32)

    def _buffer(self, level):
        if level not in self._buffers:
            seg = self.segments(level).reshape(-1, 3)
            buf = self.ctx.buffer(seg.tobytes()) if len(seg) else None
            self._buffers[level] = (buf, len(seg) // 2)
        return self._buffers[level]

    def count(self, level):
        """Line segments drawn for a level."""
        return self._buffer(level)[1]

    def release(self):
        for x in (*self._vaos.values(), *self._progs.values(),
                  *(buf for buf, _ in self._buffers.values() if buf is not None)):
            x.release()
        self._vaos, self._progs, self._buffers = {}, {}, {}

    def draw(self, view_projection, level=None, slice_=None, encoding=None):
        """level None: all levels, coloured by level. slice_: only what lies in the slab.
        encoding: (exposure, channel) to write display values (`glsl.set_encoding`)."""
        prog = self._prog(encoding is not None)
        prog["view_projection"].write(view_projection.T.astype("f4").tobytes())
        _set_slab(prog, slice_)
        glsl.set_encoding(prog, encoding)
        levels = range(self.bm.depth + 1) if level is None else [level]
        _clip_planes(self.ctx, True)
        for lvl in levels:
            buf, _ = self._buffer(lvl)
            if buf is None:
                continue
            key = (lvl, encoding is not None)
            if key not in self._vaos:
                self._vaos[key] = self.ctx.vertex_array(prog, [(buf, "3f", "in_pos")])
            prog["color"].value = PALETTE[lvl % len(PALETTE)]
            self._vaos[key].render(self.ctx.LINES)
        _clip_planes(self.ctx, False)


class VoxelPoints:
    """Centres of the stored voxels with weight > 0, drawn as square points (one draw per
    level range of a single buffer of packed voxel indices); the vertex shader reads each
    voxel's sums and weight from the GPU atlas (`GpuBrickmap`), so nothing is copied."""

    def __init__(self, ctx, bm, gpu_bm):

        self.ctx, self.bm, self.gpu_bm = ctx, bm, gpu_bm
        self._variants = {}  # encoded -> (program, vertex array)
        entries, self.ranges = voxel_entries(bm)
        self.counts = [n for _, n in self.ranges]
        coords = brick_coords(bm)
        rows = max(1, -(-len(coords) // TABLE_WIDTH))
        padded = np.zeros((rows * TABLE_WIDTH, 4), np.uint32)
        padded[: len(coords)] = coords
        self.bricks = ctx.texture((TABLE_WIDTH, rows), 4, padded.tobytes(), dtype="u4")
        self.bricks.filter = (ctx.NEAREST, ctx.NEAREST)
        self.buf = ctx.buffer(entries.tobytes() if len(entries) else b"\0\0\0\0")
        self.nbytes = entries.nbytes + padded.nbytes

    def _variant(self, encoded):
        if encoded not in self._variants:
            prog = glsl.program(self.ctx, "voxels.vert.glsl", "color.frag.glsl",
                                defines=glsl.ENCODE if encoded else None)
            vao = self.ctx.vertex_array(prog, [(self.buf, "u", "in_voxel")])
            self._variants[encoded] = (prog, vao)
        return self._variants[encoded]

    def draw(self, view_projection, level=None, color_by="radiance", slice_=None,
             point_size=3.0, encoding=None):
        """level None: every level's voxels (coarse first, finer on top). encoding: as
        `BrickOutlines.draw`."""

        p, vao = self._variant(encoding is not None)
        glsl.set_encoding(p, encoding)
        p["view_projection"].write(view_projection.T.astype("f4").tobytes())
        self.gpu_bm.bind(p, 0)
        self.bricks.use(2)
        p["bricks"].value = 2
        p["color_by"].value = VOXEL_COLORS.index(color_by)
        p["point_size"].value = float(point_size)
        if "palette" in p:
            p["palette"].value = PALETTE
        _set_slab(p, slice_)
        if level is None:
            first, n = 0, sum(self.counts)
        else:
            first, n = self.ranges[level]
        if n:
            self.ctx.enable(self.ctx.PROGRAM_POINT_SIZE)
            _clip_planes(self.ctx, True)
            vao.render(self.ctx.POINTS, vertices=n, first=first)
            _clip_planes(self.ctx, False)

    def release(self):
        for prog, vao in self._variants.values():
            vao.release()
            prog.release()
        self.buf.release()
        self.bricks.release()


class ProbeOverlay:
    """A probe's reflection rays (primitive lines), hit points and filter spheres."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.lines = glsl.program(ctx, "colored.vert.glsl", "color.frag.glsl")
        self.spheres = glsl.program(ctx, "sphere.vert.glsl", "color.frag.glsl")
        self.sphere_mesh = ctx.buffer(_unit_sphere().tobytes())
        self.n_sphere_vertices = self.sphere_mesh.size // 12

    def draw(self, view_projection, probe, sphere_color=SPHERE_COLOR):
        if probe is None or not probe.hit_surface:
            return
        vp = view_projection.T.astype("f4").tobytes()
        ctx = self.ctx
        ends = probe.hit_points_or_ends()
        seg = np.empty((2 * len(ends), 3))
        seg[0::2] = probe.origin
        seg[1::2] = ends
        col = np.where(probe.hit[:, None], RAY_COLOR, MISS_COLOR).repeat(2, axis=0)
        self.lines["view_projection"].write(vp)
        self.lines["point_size"].value = 5.0
        rows = np.c_[seg, col].astype(np.float32)
        buf = ctx.buffer(rows.tobytes())
        vao = ctx.vertex_array(self.lines, [(buf, "3f 4f", "in_pos", "in_color")])
        vao.render(ctx.LINES)
        vao.release()
        buf.release()
        if probe.hit.any():
            spheres = np.c_[probe.hit_point[probe.hit], probe.radius[probe.hit]].astype(np.float32)
            sbuf = ctx.buffer(spheres.tobytes())
            self.spheres["view_projection"].write(vp)
            self.spheres["color"].value = sphere_color
            svao = ctx.vertex_array(self.spheres, [(self.sphere_mesh, "3f", "in_pos"),
                                                   (sbuf, "4f/i", "in_sphere")])
            svao.render(ctx.TRIANGLES, instances=len(spheres))
            svao.release()
            sbuf.release()
            pts = np.c_[probe.hit_point[probe.hit],
                        np.tile(HIT_COLOR, (int(probe.hit.sum()), 1))].astype(np.float32)
            pbuf = ctx.buffer(pts.tobytes())
            pvao = ctx.vertex_array(self.lines, [(pbuf, "3f 4f", "in_pos", "in_color")])
            ctx.enable(ctx.PROGRAM_POINT_SIZE)
            pvao.render(ctx.POINTS)
            pvao.release()
            pbuf.release()


class ImageLayer:
    """Float images placed pixel for pixel at an offset of the target (panels, text)."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.prog = glsl.program(ctx, "present.vert.glsl", "image.frag.glsl")
        self.vao = ctx.vertex_array(self.prog, [])

    def texture(self, rgba_top_down):
        """A float texture from an (h, w, 3|4) image with row 0 at the top."""
        img = np.asarray(rgba_top_down, np.float32)
        if img.shape[2] == 3:
            img = np.concatenate([img, np.ones(img.shape[:2] + (1,), np.float32)], axis=2)
        img = np.ascontiguousarray(img[::-1])
        tex = self.ctx.texture((img.shape[1], img.shape[0]), 4, img.tobytes(), dtype="f4")
        tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
        return tex

    def draw(self, tex, x, y_bottom):
        tex.use(0)
        self.prog["image"].value = 0
        self.prog["offset"].value = (int(x), int(y_bottom))
        self.vao.render(self.ctx.TRIANGLES, vertices=3)


def text_image(lines, width, height=None, size=14, color=(1.0, 1.0, 1.0), background=0.6):
    """Linear RGBA float (h, w, 4) of text lines (row 0 at the top), via Pillow."""
    from PIL import Image, ImageDraw, ImageFont

    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    height = height or (size + 4) * len(lines) + 4
    im = Image.new("L", (max(1, int(width)), max(1, int(height))), 0)
    draw = ImageDraw.Draw(im)
    for i, line in enumerate(lines):
        draw.text((4, 2 + i * (size + 4)), line, fill=255, font=font)
    a = np.asarray(im, np.float32) / 255.0
    out = np.empty(a.shape + (4,), np.float32)
    # Straight alpha for SRC_ALPHA blending over a darkened (alpha `background`) box.
    alpha = np.maximum(a, background)
    out[..., :3] = np.asarray(color, np.float32) * (a / alpha)[..., None]
    out[..., 3] = alpha
    return out
