"""The viewer's cache reads of a map with normal bins (bake.cache.normal_bins), offscreen (EGL) on
the thin-wall scene: the GLSL read by normal equals the CPU `lookup(..., N=...)`, the cache
mode shows each side of the wall its own colour (no leak, as reflections read it), and the
lattice read follows the same bins. Failure images go to VIEWER_FAILURES (see test_viewer)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_viewer import _settings, dump

SLAB = Path(__file__).resolve().parents[1] / "assets" / "slab.toml"
SIZE = (160, 90)


@pytest.fixture(scope="module")
def slab():
    from bake.pipeline.bakery import bake_scene
    from bake.scene.load import load_scene

    scene = load_scene(SLAB)
    scene.normal_bins = 6
    return scene, bake_scene(scene, rate=0.004).brickmap


def test_glsl_binned_read_matches_cpu_lookup_with_normals(gl, slab):
    from bake.cache.brickmap import lookup
    from preview.viewer.gpu_brickmap import GpuBrickmap

    _, bm = slab
    assert bm.bins
    rng = np.random.default_rng(2)
    n = 4000
    # Both faces of the wall (z = +-2.5 mm) and the floor, with normals of all kinds.
    P = np.c_[rng.uniform(-0.12, 0.12, n), rng.uniform(0.0, 0.08, n),
              rng.choice([0.0025, -0.0025, 0.03], n)]
    N = rng.normal(size=(n, 3))
    N[: n // 2, :2] *= 0.1  # half of them near +-Z: the wall's own normals
    N[:10] = 0.0  # a zero normal reads all bins equally
    # ...as do normals with a NaN or inf component; a tiny one still picks its bins
    # (regression, review: the GLSL weights differed from bin_weights for these).
    N[10:20] = [np.nan, 0.0, 1.0]
    N[20:30] = [np.inf, 0.0, 0.0]
    N[30:40] = [0.0, 0.0, 1e-25]
    N[40:50] = [1e-30, -2e-30, -1e-25]
    P = P.astype(np.float32).astype(np.float64)
    r = rng.uniform(0.001, 0.02, n)
    rgb, cov = lookup(bm, P, r, N=N)
    grgb, gcov = GpuBrickmap(gl, bm).lookup(P, r, N=N)
    assert (cov > 0).mean() > 0.5
    err = np.abs(grgb - rgb) / np.maximum(np.abs(rgb), 1e-2)
    assert err.max() < 1e-3, f"worst relative rgb error {err.max():.2e}"
    assert np.abs(gcov - cov).max() < 1e-4
    plain, _ = lookup(bm, P, r)  # ...and the bins make a difference here
    assert np.abs(plain - rgb).max() > 0.1


@pytest.mark.parametrize("cache_read", ["exact", "lattice"])
def test_cache_mode_shows_each_side_of_the_wall_its_own_colour(gl, slab, cache_read):
    """At the pixels whose camera ray hits the red front face (5 mm in front of the green
    back), the cache read is red: without the bins the voxels there mix both faces."""
    from preview.reflect import Context, camera_rays
    from preview.viewer.renderer import Renderer

    scene, bm = slab
    ctx = Context.build(scene)
    O, D = camera_rays(scene.camera, *SIZE)
    hits = ctx.visible.tracer.intersect(O, D)
    names = np.array([o.name for o in scene.objects])
    front = np.zeros(SIZE[0] * SIZE[1], bool)
    front[hits.hit] = names[ctx.visible.hits_surface(hits).obj] == "front"
    assert front.sum() > 300
    r = Renderer(gl, scene, bm)
    radius = bm.voxel_size(bm.depth - 2)  # wider than the wall: its voxels hold both faces
    r.draw(_settings(mode="cache", cache_read=cache_read, radius=radius), SIZE)
    frame = r.read_linear().reshape(-1, 4)
    red, green = frame[front, 0].sum(), frame[front, 1].sum()
    leak = green / (red + green)
    if leak > 2e-3:
        where = dump(f"bins_{cache_read}", image=frame.reshape(SIZE[1], SIZE[0], 4))
        pytest.fail(f"{cache_read}: green leaks into the red face ({leak:.2%}); see {where}")
    # The same read without the bins does leak (so this check can fail).
    plain = r.gpu_bm.lookup(ctx.visible.hits_surface(hits).P[front[hits.hit]], radius)[0]
    assert plain[:, 1].sum() / plain[:, :2].sum() > 0.02


def test_bins_share_the_plain_maps_root_cube_off_centre(gl):
    """Regression (review): the bins recomputed their cube from (origin, origin + size) and
    came out an ulp off for scenes away from the origin; the viewer then refused the map."""
    from bake.cache.brickmap import build_brickmap
    from preview.viewer.gpu_brickmap import GpuBrickmap

    for seed in range(12):
        rng = np.random.default_rng(seed)
        P = rng.random((500, 3)) * rng.uniform(0.1, 3.0) + rng.uniform(-50, 50, 3)
        N = rng.normal(size=(500, 3))
        bm = build_brickmap(P, np.full(500, 1e-4), np.ones((500, 3)), 0.05, normals=N,
                            normal_bins=6)
        for m in bm.bins:
            assert m.size == bm.size and np.array_equal(m.origin, bm.origin), seed
            assert m.depth == bm.depth
        GpuBrickmap(gl, bm).release()
