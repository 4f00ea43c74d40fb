"""Each compiled kernel is compiled once: its callers hand it one type of every argument.

Numba compiles a kernel anew for each combination of argument types it meets (a read-only
array, a float64 where it had float32, an F-ordered array, an argument left out instead of
None), and the large ones take 10-40 s each: the at-hit kernel compiled three times and the
cache reads two or three, 125 s of a cold test run. A fresh process renders both rungs with
and without normal bins, both methods, and calls the public reads with the odd inputs a
user may pass (read-only views, broadcast radii, float64 values), then counts each kernel's
compiled types.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from bake.kernel_cache import kernel_array

ROOT = Path(__file__).resolve().parents[1]

# Compiled inside another kernel for two targets on purpose (the float64 accumulator of a
# level and the float32 map itself): never called from Python.
TWO_TYPES = {"bake.cache.kernels._splat_level"}

SCRIPT = r"""
import json, sys
from pathlib import Path
import numpy as np
from numba.core.registry import CPUDispatcher
from bake.cache.brickmap import lookup
from bake.pipeline.bakery import bake_scene
from bake.render.hit_lighting import at_hit
from bake.scene.load import scene_from_dict
from preview.reflect import Context, render
from tests.conftest import ball_on_floor

mesh_dir = Path(sys.argv[1])
for rung, bins in (("radiance", 0), ("material", 6)):
    d = ball_on_floor(mesh_dir)
    d["scene"].update(hit_lighting=rung, normal_bins=bins)
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    bm = bake_scene(scene, rate=0.1).brickmap
    ctx = Context.build(scene)
    for method in ("cache", "traced"):
        render(ctx, method, 4, brickmap=bm, size=(32, 18))
    P = np.zeros((5, 3))
    P.setflags(write=False)
    lookup(bm, P, 0.05, N=np.broadcast_to([0.0, 1.0, 0.0], (5, 3)), level_seed=1)
    lookup(bm, P, np.broadcast_to(0.05, (5,)), N=np.array([0.0, 1.0, 0.0]))
    if rung == "material":
        surf = ctx.camera_pass(32, 18)[0].surf.subset(np.arange(5))
        values = lookup(bm, surf.P, 0.05, N=surf.N)[0].astype(np.float64)
        at_hit(scene, surf, np.broadcast_to([0.0, 0.0, 1.0], (5, 3)), values,
               tan_view=0.01, slope_var=np.zeros(5))
types = {}
for name, mod in list(sys.modules.items()):
    if name.split(".")[0] in ("bake", "preview"):
        for key, v in vars(mod).items():
            if isinstance(v, CPUDispatcher) and v.__module__ == name:
                types[f"{name}.{key}"] = [str(s) for s in v.signatures]
print(json.dumps(types))
"""


def test_every_kernel_is_compiled_for_one_type(mesh_dir):
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(mesh_dir)], capture_output=True,
                         text=True, cwd=ROOT, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    types = json.loads(out.stdout.strip().splitlines()[-1])
    # the renders reached the kernels this guards (a silent early return would pass)
    for name in ("bake.render.specular_kernels.specular_from_moments",
                 "bake.cache.kernels.lookup_kernel", "bake.cache.kernels.lookup_bins_kernel",
                 "bake.render.kernels.spawn_local", "bake.render.reflect_kernels.pixel_means",
                 "bake.render.reflect_kernels.keep_samples"):
        assert types.get(name), f"{name} never ran"
    many = {k: v for k, v in types.items() if len(v) > (2 if k in TWO_TYPES else 1)}
    assert not many, json.dumps(many, indent=1)


def test_kernel_array_copies_only_what_a_kernel_cannot_take():
    a = np.arange(6.0)
    assert kernel_array(a) is a and kernel_array(a, (6,)) is a  # already as a kernel takes it
    view = np.broadcast_to(2.0, (4,))
    b = kernel_array(view, (4,))
    assert b.flags.writeable and b.flags.c_contiguous and np.array_equal(b, [2.0] * 4)
    c = kernel_array(np.ones((3, 2)).T, dtype=np.float32)  # F order, float64
    assert c.dtype == np.float32 and c.flags.c_contiguous and c.shape == (2, 3)
    assert kernel_array(0.5, (3,)).tolist() == [0.5, 0.5, 0.5]
