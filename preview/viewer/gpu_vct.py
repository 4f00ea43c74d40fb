"""Cone tracing on the GPU (`shaders/vct.glsl`, the copy of `preview.vct.cone_trace`): the
reflections mode's per-vertex lobes and a batch of cone traces on fixed rays (a compute
shader), which the tests hold against the CPU march; the mode's pass and the moving
frame's pixels per cone, raised while frames run over a budget (`MovingScale`)."""

from __future__ import annotations

import math

import numpy as np

from preview.vct import START, STEP, lobe_tan_half
from preview.viewer import glsl


def object_lobes(scene, cone_deg=None):
    """(objects, 2) float32: each object's reflectivity (0 for a non-reflector) and the tan
    half-angle of its cone (`preview.vct.lobe_tan_half`; `cone_deg` overrides cone lobes'
    angles, as `bake.render.lobes.reflection_lobe` does)."""
    mats = [o.material for o in scene.objects]
    refl = np.where(scene.reflector_mask(), [m.reflectivity for m in mats], 0.0)
    theta = np.radians([m.cone if cone_deg is None else cone_deg for m in mats])
    tan = lobe_tan_half(np.array([m.lobe == "ggx" for m in mats]), theta,
                        [m.roughness for m in mats])
    return np.c_[refl, tan].astype(np.float32)


def set_march(prog, scene, step=STEP, start=START):
    """The march's uniforms (vct.glsl)."""
    if "vct_step" in prog:  # (a program whose march the compiler dropped has none)
        prog["vct_step"].value = float(step)
    if "vct_start" in prog:
        prog["vct_start"].value = float(start)
    if "vct_env" in prog:
        prog["vct_env"].value = tuple(float(x) for x in scene.environment.color)


def cone_trace(ctx, gpu_bm, scene, O, D, tan_half, Ng=None, step=STEP, start=START):
    """(n,3) float32 radiance of `preview.vct.cone_trace`'s cones, marched by vct.glsl (a
    constant environment; Ng: the plane fade, as the CPU's `Ng`)."""
    O = np.asarray(O, np.float64).reshape(-1, 3)
    n = len(O)
    bufs = np.zeros((3, max(n, 1), 4), np.float32)
    bufs[0, :n, :3], bufs[0, :n, 3] = O, np.broadcast_to(tan_half, (n,))
    bufs[1, :n, :3] = D
    if Ng is not None:
        bufs[1, :n, 3] = 1.0
        bufs[2, :n, :3] = Ng
    prog = glsl.program(ctx, compute="vct.comp.glsl", defines=gpu_bm.defines)
    gpu_bm.bind(prog)
    set_march(prog, scene, step, start)
    prog["count"].value = n
    gl_bufs = [ctx.buffer(b.tobytes()) for b in bufs]
    out = ctx.buffer(reserve=bufs[0].nbytes)
    for i, b in enumerate(gl_bufs):
        b.bind_to_storage_buffer(1 + i)
    out.bind_to_storage_buffer(4)
    prog.run(group_x=max(1, math.ceil(n / 64)))
    res = np.frombuffer(out.read(), np.float32).reshape(-1, 4)[:n, :3].copy()
    for b in (*gl_bufs, out):
        b.release()
    prog.release()
    return res


def vertex_array(ctx, prog, vbo, layout, attributes):
    """A vertex array of `vbo` (rows of `layout`, one format per name in `attributes`) for
    `prog`, the attributes its compiler dropped skipped as padding (moderngl refuses to bind
    a name the program lacks: the upsample without its fallback trace needs no normal)."""
    present = [a for a in attributes if a in prog]
    fmt = " ".join(f if a in present else f"{f[0]}x4" for f, a in
                   zip(layout.split(), attributes, strict=True))
    return ctx.vertex_array(prog, [(vbo, fmt, *present)])


def runs(mask):
    """[(first, count)] of the runs of True in `mask` (the vertex ranges to draw)."""
    edges = np.flatnonzero(np.diff(np.r_[0, np.asarray(mask, np.int8), 0]))
    return [(int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


# The pixels per cone a moving frame may take (`next_scale`): the panel's own, then those of
# these above it. 8 is the panel slider's top: past it a buffer texel outgrows the features
# the cones resolve, and the frame's fixed costs (beauty, the upsample) dominate anyway.
SCALE_LADDER = (1, 2, 3, 4, 6, 8)
MOVING_BUDGET_MS = 1000 / 6  # a moving frame's budget: 6 fps, a margin over issue 15's 5
SCALE_WINDOW = 2  # frames at a scale before it changes (one slow frame is not a trend)
# Step down only under this share of the budget: a step down costs up to (S / S')^2 more
# march (8 -> 6 -> 4: 1.8 and 2.25 times), so a frame near the budget stays where it is.
SCALE_DOWN = 0.6


def next_scale(scale, target, frame_ms, budget_ms=MOVING_BUDGET_MS):
    """The moving frame's next pixels per cone after frames of `frame_ms` (ms, the last
    ones drawn at `scale`): up the ladder (`SCALE_LADDER` above the panel's `target`) when
    the last SCALE_WINDOW averaged over `budget_ms`, down towards `target` when under
    SCALE_DOWN of it, else `scale` (also with fewer frames than SCALE_WINDOW)."""
    ladder = sorted({target, *(x for x in SCALE_LADDER if x > target)})
    scale = max(scale, target)
    if len(frame_ms) < SCALE_WINDOW or scale not in ladder:
        return scale if scale in ladder else target
    mean = sum(frame_ms[-SCALE_WINDOW:]) / SCALE_WINDOW
    i = ladder.index(scale)
    if mean > budget_ms:
        return ladder[min(i + 1, len(ladder) - 1)]
    if mean < SCALE_DOWN * budget_ms:
        return ladder[max(i - 1, 0)]
    return scale


class MovingScale:
    """The moving frame's pixels per cone (the window's: `Renderer.vct_frame`), fed the
    time of each moving frame drawn (`record`); the still frame always takes the panel's.
    It stays between drags: the next one starts where the last settled."""

    def __init__(self):
        self.scale = 1
        self.times = []  # ms of the frames drawn at `scale` since it last changed

    def current(self, target):
        """The scale of the next moving frame with the panel at `target`."""
        return max(self.scale, target)

    def record(self, target, scale, ms, budget_ms=MOVING_BUDGET_MS):
        """A moving frame drawn at `scale` took `ms`; returns the next frame's scale."""
        if scale != self.scale:  # (the panel's scale moved past it)
            self.scale, self.times = scale, []
        self.times.append(ms)
        nxt = next_scale(scale, target, self.times, budget_ms)
        if nxt != scale:
            self.scale, self.times = nxt, []
        return self.current(target)


class ReflectionPass:
    """The reflections mode's term, drawn over the beauty pass (`shaders/reflections.*`).

    scale 1: one cone per fragment. scale S > 1: one cone per S x S pixels, traced into a
    float buffer of the frame's size / S (the scene's depth drawn there first, so occluded
    reflector texels are not traced), then each frame fragment takes a joint bilateral
    upsample of it (bilinear weights times distance similarity: the term does not bleed
    across silhouettes). A fragment with no texel of its own surface (a reflector thinner
    than a texel) traces its own cone when `fallback`, else takes its reflector texels'
    bilinear mean regardless of distance (the moving frame's: no cone at full resolution).
    The march costs per cone, so S = 2 and 4 cut it 4 and 16 times; what is lost is detail
    finer than S pixels, which cones wider than a few degrees blur away anyway.

    The buffer's occluders leave out hair: strands are thinner than a texel, so one over a
    texel's centre would hide the reflector behind it from every fragment between strands
    (the fallback's work, or nothing); and they are most of a groomed scene's vertices (the
    kitchen's fur: 150k of 182k, ~10 ms of the pass on llvmpipe at 160x90)."""

    def __init__(self, ctx, gpu_bm, scene, vertex_rows, vertex_obj, cone_deg):
        self.ctx, self.gpu_bm, self.scene, self.cone = ctx, gpu_bm, scene, cone_deg
        lobes = object_lobes(scene, cone_deg)[vertex_obj]
        keep = np.flatnonzero(lobes[:, 0] > 0)
        data = np.ascontiguousarray(np.c_[vertex_rows[keep, :6], lobes[keep]], np.float32)
        self.vbo = ctx.buffer(data.tobytes())
        hair = np.array([o.hair is not None for o in scene.objects], bool)[vertex_obj]
        self.occluders = runs(~hair)
        self.programs, self.vaos = {}, {}
        self.buffer = None  # (fbo, texture, depth) at the size last drawn

    def _vao(self, kind):
        """kind: "plain", "buffer" (VCT_BUFFER), "upsample" (VCT_UPSAMPLE) or "fallback"
        (VCT_UPSAMPLE with VCT_FALLBACK: a fragment with no texel of its own traces)."""
        if kind not in self.vaos:
            defines = dict(self.gpu_bm.defines)
            for name in {"plain": (), "buffer": ("BUFFER",), "upsample": ("UPSAMPLE",),
                         "fallback": ("UPSAMPLE", "FALLBACK")}[kind]:
                defines[f"VCT_{name}"] = 1
            prog = glsl.program(self.ctx, "reflections.vert.glsl", "reflections.frag.glsl",
                                defines=defines)
            self.programs[kind] = prog
            self.vaos[kind] = vertex_array(self.ctx, prog, self.vbo, "3f 3f 2f",
                                           ("in_pos", "in_normal", "in_lobe"))
        return self.programs[kind], self.vaos[kind]

    def _prepare(self, kind, vp, eye, step):
        prog, vao = self._vao(kind)
        self.gpu_bm.bind(prog)
        set_march(prog, self.scene, step)
        prog["view_projection"].write(vp.T.astype("f4").tobytes())
        prog["eye"].value = tuple(float(x) for x in eye)
        return prog, vao

    def _target(self, size):
        if self.buffer is None or self.buffer[1].size != size:
            self._release_buffer()
            tex = self.ctx.texture(size, 4, dtype="f4")
            tex.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            depth = self.ctx.depth_renderbuffer(size)
            self.buffer = (self.ctx.framebuffer([tex], depth), tex, depth)
        return self.buffer

    def draw(self, fbo, vp, eye, step, scale, depth_vao, depth_prog, fallback=True):
        """Add the term into `fbo` (bound, its viewport set, beauty's depth in it); `depth_vao`
        and `depth_prog` draw the scene triangles' depth (the buffer's occluders: the
        `occluders` runs of them)."""
        ctx = self.ctx
        viewport = ctx.viewport
        if scale > 1:
            size = (max(1, -(-viewport[2] // scale)), max(1, -(-viewport[3] // scale)))
            buf, tex, _ = self._target(size)
            buf.use()
            buf.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            ctx.enable(ctx.DEPTH_TEST)
            depth_prog["view_projection"].write(vp.T.astype("f4").tobytes())
            # The depth program writes no colour: unmasked, its texels hold undefined values
            # (llvmpipe: leftovers, NaN and 1e28 among them, a few hundred of the kitchen's
            # 14400 at 4x4) that the upsample read as reflector texels where their alpha was
            # > 0 (the kitchen's NaN pixels). moderngl applies the mask on `use`.
            buf.color_mask = (False, False, False, False)
            buf.use()
            for first, count in self.occluders:
                depth_vao.render(ctx.TRIANGLES, vertices=count, first=first)
            buf.color_mask = (True, True, True, True)
            buf.use()
            ctx.depth_func = "<="
            _, vao = self._prepare("buffer", vp, eye, step)
            vao.render(ctx.TRIANGLES)
            fbo.use()
            ctx.viewport = viewport
            prog, vao = self._prepare("fallback" if fallback else "upsample", vp, eye, step)
            tex.use(location=7)  # (the atlas and table take the first units: gpu_brickmap)
            prog["vct_buffer"].value = 7
            prog["vct_scale"].value = int(scale)
            prog["vct_origin"].value = (float(viewport[0]), float(viewport[1]))
        else:
            prog, vao = self._prepare("plain", vp, eye, step)
        ctx.enable(ctx.DEPTH_TEST | ctx.BLEND)
        ctx.depth_func = "<="
        ctx.blend_func = ctx.ONE, ctx.ONE, ctx.ZERO, ctx.ONE
        vao.render(ctx.TRIANGLES)
        ctx.depth_func = "<"
        ctx.disable(ctx.DEPTH_TEST | ctx.BLEND)

    def _release_buffer(self):
        if self.buffer is not None:
            for x in self.buffer:
                x.release()
            self.buffer = None

    def release(self):
        self._release_buffer()
        for x in (*self.vaos.values(), *self.programs.values(), self.vbo):
            x.release()
        self.vaos, self.programs = {}, {}
