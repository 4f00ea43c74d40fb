"""Cone tracing on the GPU (`shaders/vct.glsl`, the copy of `preview.vct.cone_trace`): the
reflections mode's per-vertex lobes and a batch of cone traces on fixed rays (a compute
shader), which the tests hold against the CPU march."""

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


class ReflectionPass:
    """The reflections mode's term, drawn over the beauty pass (`shaders/reflections.*`).

    scale 1: one cone per fragment. scale S > 1: one cone per S x S pixels, traced into a
    float buffer of the frame's size / S (the scene's depth drawn there first, so occluded
    reflector texels are not traced), then each frame fragment takes a joint bilateral
    upsample of it (bilinear weights times distance similarity: the term does not bleed
    across silhouettes; a fragment with no texel of its own surface traces its own cone).
    The march costs per cone, so S = 2 and 4 cut it 4 and 16 times; what is lost is detail
    finer than S pixels, which cones wider than a few degrees blur away anyway."""

    def __init__(self, ctx, gpu_bm, scene, vertex_rows, vertex_obj, cone_deg):
        self.ctx, self.gpu_bm, self.scene, self.cone = ctx, gpu_bm, scene, cone_deg
        lobes = object_lobes(scene, cone_deg)[vertex_obj]
        keep = np.flatnonzero(lobes[:, 0] > 0)
        data = np.ascontiguousarray(np.c_[vertex_rows[keep, :6], lobes[keep]], np.float32)
        self.vbo = ctx.buffer(data.tobytes())
        self.programs, self.vaos = {}, {}
        self.buffer = None  # (fbo, texture, depth) at the size last drawn

    def _vao(self, kind):
        """kind: "plain", "buffer" (VCT_BUFFER) or "upsample" (VCT_UPSAMPLE)."""
        if kind not in self.vaos:
            defines = dict(self.gpu_bm.defines)
            if kind != "plain":
                defines[f"VCT_{kind.upper()}"] = 1
            prog = glsl.program(self.ctx, "reflections.vert.glsl", "reflections.frag.glsl",
                                defines=defines)
            self.programs[kind] = prog
            self.vaos[kind] = self.ctx.vertex_array(
                prog, [(self.vbo, "3f 3f 2f", "in_pos", "in_normal", "in_lobe")])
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

    def draw(self, fbo, vp, eye, step, scale, depth_vao, depth_prog):
        """Add the term into `fbo` (bound, its viewport set, beauty's depth in it); `depth_vao`
        and `depth_prog` draw every scene triangle's depth (the buffer's occluders)."""
        ctx = self.ctx
        viewport = ctx.viewport
        if scale > 1:
            size = (max(1, -(-viewport[2] // scale)), max(1, -(-viewport[3] // scale)))
            buf, tex, _ = self._target(size)
            buf.use()
            buf.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            ctx.enable(ctx.DEPTH_TEST)
            depth_prog["view_projection"].write(vp.T.astype("f4").tobytes())
            depth_vao.render(ctx.TRIANGLES)
            ctx.depth_func = "<="
            _, vao = self._prepare("buffer", vp, eye, step)
            vao.render(ctx.TRIANGLES)
            fbo.use()
            ctx.viewport = viewport
            prog, vao = self._prepare("upsample", vp, eye, step)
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
