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
