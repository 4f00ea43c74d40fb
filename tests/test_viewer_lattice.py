"""Cache mode's display lattice (preview/viewer/lattice.py), offscreen (EGL) on the potato
scene: the lattice geometry is the triangle's own, the shader's cell interpolation is exact
for a linear function of position (checked per pixel at the ray-traced hit), and the frame
read through the lattice is the exact per-fragment read's within a tolerance. Failure images
go to VIEWER_FAILURES (see test_viewer)."""

from __future__ import annotations

import numpy as np
import pytest
from test_viewer import POTATO, _settings, dump

SIZE = (320, 180)


@pytest.fixture(scope="module")
def potato():
    from bake.pipeline.bakery import bake_scene
    from bake.scene.load import load_scene
    from preview.reflect import Context

    scene = load_scene(POTATO)
    return scene, bake_scene(scene, rate=0.01).brickmap, Context.build(scene)


@pytest.fixture()
def renderer(gl, potato):
    from preview.viewer.renderer import Renderer

    scene, bm, _ = potato
    return Renderer(gl, scene, bm)


def test_lattice_points_lie_on_the_triangle_at_their_barycentrics():
    from preview.viewer.lattice import lattice_counts, lattice_points

    rng = np.random.default_rng(3)
    tri = rng.normal(size=(5, 3, 3))
    n = np.array([1, 2, 3, 7, 2])
    P = lattice_points(tri, n)
    assert len(P) == lattice_counts(n).sum() == 3 + 6 + 10 + 36 + 6
    first = np.r_[0, np.cumsum(lattice_counts(n))]
    for t in range(len(tri)):
        A, B, C = tri[t]
        m, k = n[t], first[t]
        for j in range(m + 1):
            for i in range(m + 1 - j):
                want = A + i / m * (B - A) + j / m * (C - A)
                assert np.allclose(P[k], want, atol=1e-12), (t, i, j)
                k += 1
        assert k == first[t + 1]


def test_lattice_spacing_is_half_a_voxel_within_budget_and_widened_beyond(gl, potato):
    from preview.viewer import mesh
    from preview.viewer.lattice import Lattice, lattice_counts

    scene, bm, _ = potato
    rows, _ = mesh.scene_vertices(scene)
    lat = Lattice(gl, bm, rows[:, :3])
    voxel = bm.voxel_size(bm.depth)
    assert lat.choose_spacing(voxel) == 0.5 * voxel
    full = int(lattice_counts(lat.steps(0.5 * voxel)).sum())
    small = Lattice(gl, bm, rows[:, :3], budget=full // 4)
    s = small.choose_spacing(voxel)
    assert s > 0.5 * voxel
    assert int(lattice_counts(small.steps(s)).sum()) <= full // 4
    # ...and not wider than it needs to be: 10% finer would break the budget.
    assert int(lattice_counts(small.steps(0.9 * s)).sum()) > full // 4


def _hits(ctx, scene):
    from preview.reflect import camera_rays

    O, D = camera_rays(scene.camera, *SIZE)
    hits = ctx.visible.tracer.intersect(O, D)
    return hits.hit, O[hits.hit] + D[hits.hit] * hits.t[hits.hit, None]


def test_lattice_interpolation_is_exact_for_a_linear_field(potato, renderer):
    """Values f(P) = a linear function of position stored at the lattice points must come
    back as f(hit) at every pixel: linear interpolation on a planar cell is exact, so any
    indexing or barycentric mistake in the shader shows up here."""
    from preview.viewer.lattice import lattice_points

    scene, bm, ctx = potato
    s = _settings(mode="cache", cache_read="lattice")
    renderer.draw(s, SIZE)  # reads the lattice; then replace it:
    lat = renderer.lattice
    # Coarse cells, many pixels wide, so a wrong corner or weight is a visible error (at the
    # display spacing a cell is about a pixel and the values across it barely differ).
    n = lat.steps(bm.size / 12)
    assert n.max() >= 3
    P = lattice_points(lat.tri, n)
    lo, span = bm.origin, bm.size

    def field(X):
        u = (X - lo) / span  # in [0, 1] over the cache cube: float16 keeps ~1e-3
        return np.c_[u, 0.25 + 0.5 * u[:, 0] - 0.25 * u[:, 2]]

    lat.load(n, field(P))
    renderer.draw(s, SIZE)
    frame = renderer.read_linear().reshape(-1, 4)
    hit, X = _hits(ctx, scene)
    # Pixel centres along silhouettes may see another triangle than the traced ray's centre.
    err = np.abs(frame[hit] - field(X)).max(axis=1)
    ok = np.median(err) < 2e-3 and np.mean(err < 5e-3) > 0.98
    if not ok:
        want = np.zeros((SIZE[0] * SIZE[1], 4), np.float32)
        want[hit] = field(X)
        where = dump("lattice_linear", image=frame.reshape(SIZE[1], SIZE[0], 4)[::1, :, :3],
                     reference=want.reshape(SIZE[1], SIZE[0], 4)[..., :3],
                     difference=np.abs(frame - want).reshape(SIZE[1], SIZE[0], 4)[..., :3] * 50)
        pytest.fail(f"lattice interpolation of a linear field: median error "
                    f"{np.median(err):.2e}, {np.mean(err >= 5e-3):.1%} pixels over 5e-3; "
                    f"see {where}")


@pytest.mark.parametrize("level", [None, 2])
def test_lattice_frame_matches_the_exact_read(potato, renderer, level):
    """The interactive (lattice) frame against the exact per-fragment GLSL read."""
    _, bm, _ = potato
    exact = renderer.draw(_settings(mode="cache", level=level), SIZE) and \
        renderer.read_linear()
    lattice = renderer.draw(_settings(mode="cache", level=level, cache_read="lattice"),
                            SIZE) and renderer.read_linear()
    m = exact[..., 3] > 0
    assert m.mean() > 0.3
    diff = np.abs(lattice[..., :3] - exact[..., :3])[m]
    rel = np.sqrt((diff**2).mean()) / exact[..., :3][m].mean()
    if rel > 0.02 or np.mean(diff.max(axis=1) > 0.1 * exact[..., :3][m].max()) > 0.01:
        where = dump(f"lattice_vs_exact_{level}", image=lattice, reference=exact,
                     difference=np.abs(lattice - exact)[..., :3] * 10)
        pytest.fail(f"lattice frame is {rel:.2%} RMSE from the exact read; see {where}")


def test_constant_cache_reads_back_exactly_through_the_lattice(gl):
    """A constant-radiance cache must read back as that constant everywhere it covers."""
    from bake.cache.brickmap import build_brickmap
    from bake.pipeline.dice import dice_scene
    from bake.scene.load import load_scene
    from preview.viewer.renderer import Renderer

    scene = load_scene(POTATO)
    mp = dice_scene(scene, 0.02)
    c = np.array([0.3, 0.55, 0.8])
    bm = build_brickmap(mp.surface.P, mp.area, np.tile(c, (len(mp), 1)), 0.02)
    r = Renderer(gl, scene, bm)
    r.draw(_settings(mode="cache", level=bm.depth, cache_read="lattice"), SIZE)
    frame = r.read_linear()
    full = frame[..., 3] > 0.999  # fully covered: every tap on the surface
    assert full.mean() > 0.2
    assert np.abs(frame[full][:, :3] - c).max() < 1e-3  # float16 storage of the lattice


def test_frames_are_reused_only_while_nothing_changes(potato, renderer):
    s = _settings(mode="cache")
    renderer.draw(s, SIZE, reuse=True)
    n = renderer.frames_drawn
    renderer.draw(s, SIZE, reuse=True)
    assert renderer.frames_drawn == n  # same settings, camera, size: the frame is kept
    renderer.camera.orbit(2.0, 0.0)
    renderer.draw(s, SIZE, reuse=True)
    assert renderer.frames_drawn == n + 1
    renderer.draw(_settings(mode="cache", exposure=1.0), SIZE, reuse=True)
    assert renderer.frames_drawn == n + 2
    renderer.lattice.update(*renderer.cache_read_args(s))  # loaded (else: exact meanwhile)
    renderer.moving = True  # auto read switches to the lattice: a different frame
    renderer.draw(_settings(mode="cache", exposure=1.0, cache_read="auto"), SIZE, reuse=True)
    renderer.moving = False
    renderer.draw(_settings(mode="cache", exposure=1.0, cache_read="auto"), SIZE, reuse=True)
    assert renderer.frames_drawn == n + 4
    renderer.draw(s, SIZE)  # without reuse: always drawn
    renderer.draw(s, SIZE)
    assert renderer.frames_drawn == n + 6


def test_window_reads_the_lattice_only_while_the_view_changes(potato, renderer):
    from types import SimpleNamespace

    from preview.viewer.app import STILL_AFTER, ViewerWindow

    win = SimpleNamespace(renderer=renderer, settings=_settings(mode="cache", cache_read="auto"),
                          last_motion=-STILL_AFTER)
    win._view_key = lambda: ViewerWindow._view_key(win)
    win.last_view = win._view_key()
    ViewerWindow._track_motion(win, 10.0)
    assert not renderer.moving
    renderer.camera.orbit(1.0, 0.0)
    ViewerWindow._track_motion(win, 10.1)
    assert renderer.moving
    ViewerWindow._track_motion(win, 10.1 + 0.5 * STILL_AFTER)
    assert renderer.moving
    ViewerWindow._track_motion(win, 10.1 + 1.5 * STILL_AFTER)
    assert not renderer.moving
    win.settings.exposure = 0.5  # an exposure drag redraws every frame too
    ViewerWindow._track_motion(win, 20.0)
    assert renderer.moving
    ViewerWindow._track_motion(win, 20.0 + 1.5 * STILL_AFTER)
    assert not renderer.moving
    win.settings.level = 1  # a level change is read exactly (re-reading the lattice is slower)
    ViewerWindow._track_motion(win, 30.0)
    assert not renderer.moving
    s = _settings(mode="cache", cache_read="auto")
    renderer.lattice.update(*renderer.cache_read_args(s))
    assert not renderer.uses_lattice(s)
    renderer.moving = True
    assert renderer.uses_lattice(s) and not renderer.uses_lattice(_settings(mode="cache"))
    renderer.moving = False


def test_viewer_draws_only_what_the_camera_sees(potato):
    """Regression: a reflection-only object (a coarse hair groom) was rasterized too."""
    from dataclasses import replace

    from preview.viewer import mesh

    scene, _, _ = potato
    rows, objs = mesh.scene_vertices(scene)
    hidden = replace(scene.objects[0], visibility=frozenset({"reflection", "bake"}))
    scene2 = replace(scene, objects=[hidden, *scene.objects[1:]])
    rows2, objs2 = mesh.scene_vertices(scene2)
    assert 0 not in objs2
    assert len(rows2) == len(rows) - 3 * len(scene.objects[0].faces)


def test_atlas_shape_is_power_of_two_in_x_and_y_and_holds_every_brick():
    from preview.viewer.gpu_brickmap import atlas_shape

    for n in (1, 2, 7, 8, 9, 1000, 2185, 37714, 185815, 256**3 // 2):
        ax, ay, az = atlas_shape(n)
        assert ax & (ax - 1) == 0 and ay & (ay - 1) == 0, (n, ax, ay)
        assert ax * ay * az >= n and max(ax, ay, az) * 8 <= 2048
        assert ax * ay * (az - 1) < n  # no empty slab of bricks at the end
    with pytest.raises(ValueError):
        atlas_shape(256**3 + 1)


def test_lattice_budget_below_three_points_a_triangle_stops_at_one_step(gl, potato):
    """Regression (review): the bisection doubled the spacing forever when 3 points a
    triangle already exceeded the budget."""
    from preview.viewer import mesh
    from preview.viewer.lattice import Lattice, lattice_counts

    scene, bm, _ = potato
    rows, _ = mesh.scene_vertices(scene)
    lat = Lattice(gl, bm, rows[:, :3], budget=len(rows) - 1)  # < 3 points a triangle
    s = lat.choose_spacing(bm.voxel_size(bm.depth))
    assert np.all(lat.steps(s) == 1)
    assert int(lattice_counts(lat.steps(s)).sum()) == len(rows)


def test_lattice_reads_an_infinite_radius_as_the_root(gl, potato, renderer):
    """Regression (review): --radius inf (the root level, as `lookup` documents) crashed the
    lattice's level choice."""
    from preview.viewer.lattice import read_level

    _, bm, _ = potato
    assert read_level(bm, None, float("inf")) == 0
    exact = renderer.draw(_settings(mode="cache", radius=float("inf")), SIZE) and \
        renderer.read_linear()
    lattice = renderer.draw(_settings(mode="cache", radius=float("inf"),
                                      cache_read="lattice"), SIZE) and renderer.read_linear()
    m = exact[..., 3] > 0
    assert m.mean() > 0.3
    diff = (lattice - exact)[..., :3][m]
    assert np.sqrt((diff**2).mean()) < 0.02 * exact[..., :3][m].mean()


def test_very_bright_cache_reads_finite_through_the_lattice(gl):
    """Regression (review): radiance over float16's range became inf, and NaN (black) where
    a cell weight was 0 or slightly negative."""
    from bake.cache.brickmap import build_brickmap
    from bake.pipeline.dice import dice_scene
    from bake.scene.load import load_scene
    from preview.viewer.renderer import Renderer

    scene = load_scene(POTATO)
    mp = dice_scene(scene, 0.02)
    bm = build_brickmap(mp.surface.P, mp.area, np.tile([1e5, 3e4, 1.0], (len(mp), 1)), 0.02)
    r = Renderer(gl, scene, bm)
    r.draw(_settings(mode="cache", cache_read="lattice"), SIZE)
    frame = r.read_linear()
    covered = frame[..., 3] > 0.5
    assert covered.mean() > 0.2 and np.isfinite(frame).all()
    assert np.all(frame[covered][:, 0] > 6e4)  # clamped at 65504, not black


def test_auto_read_prefetches_the_lattice_and_draws_exact_until_it_is_ready(potato, renderer):
    import time

    _, bm, _ = potato
    lat = renderer.lattice
    s = _settings(mode="cache", cache_read="auto", level=1)  # a read not loaded yet
    lvl, radius = renderer.cache_read_args(s)
    assert not lat.ready(lvl, radius)
    renderer.moving = True
    try:
        renderer.uses_lattice(s)  # starts the prefetch
        t0 = time.perf_counter()
        while not renderer.uses_lattice(s):
            assert time.perf_counter() - t0 < 30, "the prefetch never finished"
            time.sleep(0.01)
        assert lat.key == lat.read_key(lvl, radius)
        moving = renderer.draw(s, SIZE) and renderer.read_linear()
    finally:
        renderer.moving = False
    # The prefetched lattice is the one a synchronous read gives.
    lat.key = None
    lat.update(lvl, radius)
    again = renderer.draw(_settings(mode="cache", cache_read="lattice", level=1), SIZE) and \
        renderer.read_linear()
    np.testing.assert_array_equal(moving, again)
    # update() waits for a prefetch of the same read rather than starting another.
    lat.prefetch(2, radius)
    assert lat.update(2, radius) and lat._pending is None and lat.key == (2, None)


def test_no_background_read_under_numbas_workqueue_layer(potato, renderer, monkeypatch):
    """numba's workqueue layer aborts on parallel kernels from two threads: no prefetch."""
    import numba

    lat = renderer.lattice
    monkeypatch.setattr(numba, "threading_layer", lambda: "workqueue")
    lat.prefetch(0, 0.0)
    assert lat._pending is None or lat._pending[0] != (0, None)
    assert lat.update(0, 0.0) and lat.key == (0, None)  # read on the calling thread instead
