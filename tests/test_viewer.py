"""The viewer, offscreen through EGL: every mode on the potato scene, checked against the
CPU (the camera convention, the brickmap read, projected bricks and hits, `render`'s own
images). On failure the images are written to VIEWER_FAILURES (default: a temp folder),
named in the assertion message."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from bake.render.reflect_kernels import FILTER_SCALE

ROOT = Path(__file__).resolve().parents[1]
POTATO = ROOT / "assets" / "potato.toml"
FAILURES = Path(os.environ.get("VIEWER_FAILURES", Path(tempfile.gettempdir()) / "viewer-failures"))
SIZE = (160, 90)


def dump(name, **images):
    """Write images (float linear or uint8) as PNGs for a failing test; returns the folder."""
    from PIL import Image

    from preview.images import to_png_bytes_array

    out = FAILURES / name
    out.mkdir(parents=True, exist_ok=True)
    for key, img in images.items():
        img = np.asarray(img)
        if img.dtype != np.uint8:
            if img.ndim == 2:
                img = np.repeat(img[..., None], 3, axis=2).astype(np.float32)
            img = to_png_bytes_array(img[..., :3])
        Image.fromarray(img).save(out / f"{key}.png")
    return out


@pytest.fixture(scope="module")
def potato():
    from bake.pipeline.bakery import bake_scene
    from bake.scene.load import load_scene
    from preview.reflect import Context

    scene = load_scene(POTATO)
    bm = bake_scene(scene, rate=0.01).brickmap
    return scene, bm, Context.build(scene)


@pytest.fixture(scope="module")
def renderer(gl, potato):
    from preview.viewer.renderer import Renderer

    scene, bm, _ = potato
    return Renderer(gl, scene, bm)


def _settings(**kw):
    from preview.viewer.modes import Settings

    kw.setdefault("hud", False)
    return Settings(**kw)


# The brickmap read ------------------------------------------------------------------------
def test_glsl_read_matches_cpu_lookup(gl, potato, renderer):
    from bake.cache.brickmap import lookup, lookup_level

    scene, bm, _ = potato
    rng = np.random.default_rng(3)
    # Points on the surfaces (where the cache has data), jittered, and anywhere in the cube.
    V = np.concatenate([o.vertices for o in scene.objects])
    on = V[rng.integers(0, len(V), 6000)] + rng.normal(0, bm.voxel_size(bm.depth), (6000, 3))
    anywhere = bm.origin + rng.random((2000, 3)) * bm.size
    P = np.concatenate([on, anywhere]).astype(np.float32).astype(np.float64)
    r = np.exp(rng.uniform(np.log(bm.voxel_size(bm.depth) / 4), np.log(bm.size), len(P)))
    g = renderer.gpu_bm
    cases = [("radius", lookup(bm, P, r), g.lookup(P, r))]
    cases += [(f"level{lv}", lookup_level(bm, P, lv), g.lookup(P, level=lv))
              for lv in range(bm.depth + 1)]
    for name, (rgb, cov), (grgb, gcov) in cases:
        rgb = rgb[:, :3]  # (a material map's view-independent part: what the viewer shows)
        assert (cov > 0).mean() > 0.5, name  # the points mostly see data
        err = np.abs(grgb - rgb) / np.maximum(np.abs(rgb), 1e-2)
        assert err.max() < 1e-3, f"{name}: GLSL vs CPU rgb, worst relative {err.max():.2e}"
        assert np.abs(gcov - cov).max() < 1e-4, name


def test_cache_mode_pixels_are_reads_at_the_hit(potato, renderer):
    """Each cache-mode pixel is the read at that pixel's surface point (the ray-traced hit)."""
    from bake.cache.brickmap import lookup_level
    from preview.reflect import camera_rays

    scene, bm, ctx = potato
    renderer.draw(_settings(mode="cache", level=bm.depth), SIZE)
    frame = renderer.read_linear()
    O, D = camera_rays(scene.camera, *SIZE)
    hits = ctx.visible.tracer.intersect(O, D)
    P = O[hits.hit] + D[hits.hit] * hits.t[hits.hit, None]
    rgb = lookup_level(bm, P, bm.depth)[0][:, :3]
    got = frame.reshape(-1, 4)[hits.hit, :3]
    rel = np.abs(got - rgb).mean(axis=1) / np.maximum(rgb.mean(axis=1), 1e-2)
    ok = np.median(rel) < 0.02 and np.mean(rel < 0.1) > 0.95
    if not ok:
        ref = np.zeros((SIZE[0] * SIZE[1], 3), np.float32)
        ref[hits.hit] = rgb
        ref = ref.reshape(SIZE[1], SIZE[0], 3)
        where = dump("cache_mode", image=frame, reference=ref,
                     difference=np.abs(frame[..., :3] - ref))
        pytest.fail(f"cache pixels differ from CPU reads (median rel {np.median(rel):.3f}); "
                    f"see {where}")


def _grow(mask):
    """The mask dilated by one pixel (8-neighbourhood)."""
    p = np.pad(mask, 1)
    h, w = mask.shape
    return np.any([p[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] for dy in (-1, 0, 1)
                   for dx in (-1, 0, 1)], axis=0)


# Beauty: the camera convention ------------------------------------------------------------
def test_beauty_mask_is_the_traced_hit_mask(potato, renderer):
    from preview.reflect import camera_rays

    scene, _, ctx = potato
    w, h = SIZE
    renderer.draw(_settings(mode="beauty"), SIZE)
    frame = renderer.read_linear()[..., :3]
    env = np.asarray(scene.environment.color, np.float32)
    raster = np.any(np.abs(frame - env) > 1e-6, axis=2)
    O, D = camera_rays(scene.camera, w, h)
    traced = ctx.visible.tracer.intersect(O, D).hit.reshape(h, w)
    assert traced.sum() > 0.3 * w * h and (~traced).sum() > 0.02 * w * h
    edge = _grow(traced) & _grow(~traced)  # pixels within one of the mask's boundary
    bad = (raster != traced) & ~edge
    if bad.any():
        where = dump("beauty_mask", image=frame, reference=traced.astype(np.float32),
                     difference=(raster != traced).astype(np.float32))
        pytest.fail(f"{bad.sum()} pixels off the traced mask away from its edges; see {where}")


# Bricks: outlines where the level's bricks project ----------------------------------------
def _segment_distance(pts, a, b):
    ab = b - a
    t = np.clip(((pts[:, None] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
    return np.linalg.norm(pts[:, None] - (a + t[..., None] * ab), axis=-1).min(axis=1)


def test_brick_outlines_are_the_projected_bricks(potato, renderer):
    from preview.viewer.overlays import brick_instances

    scene, bm, _ = potato
    w, h = SIZE
    level = 1
    base = renderer.shot(_settings(mode="beauty"), SIZE).astype(int)
    shot = renderer.shot(_settings(mode="bricks", level=level, over="beauty"), SIZE).astype(int)
    outline = np.abs(shot - base).sum(axis=2) > 12
    ys, xs = np.nonzero(outline)
    pix = np.c_[xs + 0.5, ys + 0.5]
    edge = bm.size / 2**level
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if np.abs(corners[a] - corners[b]).sum() == 1]
    A, B, C = [], [], []
    for bx, by, bz, _ in brick_instances(bm, level):
        world = bm.origin + (np.array([bx, by, bz]) + corners) * edge
        xy, depth = renderer.camera.project(world, w, h)
        assert np.all(depth > 0), "this check assumes every corner is in front of the camera"
        C.append(xy)
        A += [xy[a] for a, _ in pairs]
        B += [xy[b] for _, b in pairs]
    A, B, C = np.array(A), np.array(B), np.concatenate(C)
    far = _segment_distance(pix, A, B) > 1.5
    inside = C[(C[:, 0] > 2) & (C[:, 0] < w - 2) & (C[:, 1] > 2) & (C[:, 1] < h - 2)]
    missing = [c for c in inside if np.min(np.hypot(*(pix - c).T)) > 1.5]
    if far.any() or missing or len(inside) < 4:
        where = dump("bricks", image=shot.astype(np.uint8), reference=base.astype(np.uint8),
                     difference=outline.astype(np.float32))
        pytest.fail(f"{far.sum()} outline pixels off the projected edges, {len(missing)} of "
                    f"{len(inside)} projected corners without an outline; see {where}")


def test_brick_counts_in_shot_report(gl, potato):
    """The shot reports one count a level, each the number of distinct bricks in that
    level's key array (counted here, not by `brick_counts`), and its HUD prints them."""
    from preview.viewer.commands import make_shot

    scene, bm, ctx = potato
    settings = _settings(mode="bricks", level=2)
    _, report, r = make_shot(gl, scene, bm, settings, SIZE, reflect_ctx=ctx)
    distinct = [len(np.unique(lv.keys)) for lv in bm.levels]
    assert len(distinct) == bm.depth + 1 and min(distinct) > 0
    assert report["brick_counts"] == distinct
    hud = "bricks " + "  ".join(f"L{i}:{n}" for i, n in enumerate(distinct))
    assert hud in r.hud_lines(settings)


# Spheres: the filter sphere at the projected hit ------------------------------------------
def test_filter_sphere_lands_at_the_projected_hit(gl, potato, renderer):
    from preview.viewer.probe import auto_probe, probe_pixel

    scene, bm, ctx = potato
    size = (320, 180)
    w, h = size
    pixel = auto_probe(ctx, size)
    probe = probe_pixel(ctx, pixel, size, 1, brickmap=bm)
    assert probe.hit_surface and probe.hit[0]
    # footprint kernel, s = 1: r = c h tan(theta), theta the wall's 8 or the table's 10 degrees
    assert np.isclose(probe.radius[0], FILTER_SCALE * probe.h[0]
                      * np.tan(np.radians([8.0, 10.0]))).any()
    renderer.probe = probe
    base = renderer.shot(_settings(mode="beauty"), size).astype(int)
    shot = renderer.shot(_settings(mode="spheres", samples=1, over="beauty"), size).astype(int)
    changed = np.abs(shot - base).sum(axis=2) > 12
    xy, depth = renderer.camera.project(probe.hit_point[0], w, h)
    hx, hy = xy[0]
    f = h / 2 / np.tan(np.radians(scene.camera.fov) / 2)
    rad_px = probe.radius[0] * f / depth[0]
    assert rad_px > 3, "the test wants a sphere a few pixels wide"
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    dist = np.hypot(xs - hx, ys - hy)
    oxy, _ = renderer.camera.project(probe.origin, w, h)
    ox, oy = oxy[0]
    on_ray = _segment_distance(np.c_[xs.ravel(), ys.ravel()], np.array([[ox, oy]]),
                               np.array([[hx, hy]])).reshape(h, w) < 1.5
    disk_filled = changed[dist < rad_px - 1.5].mean()
    stray = changed & (dist > rad_px + 1.5) & ~on_ray
    if disk_filled < 0.95 or stray.any():
        where = dump("spheres", image=shot.astype(np.uint8), reference=base.astype(np.uint8),
                     difference=changed.astype(np.float32))
        pytest.fail(f"sphere at ({hx:.1f}, {hy:.1f}) r {rad_px:.1f}px: disk {disk_filled:.2f} "
                    f"filled, {stray.sum()} stray pixels; see {where}")


# Side-by-side: the panels are render's images ---------------------------------------------
def test_side_by_side_panels_equal_render(gl, potato, renderer):
    from preview.images import to_png_bytes_array
    from preview.reflect import render
    from preview.viewer.sidebyside import CAPTION_HEIGHT, compare

    scene, bm, ctx = potato
    size = (64, 36)
    w, h = size
    renderer.comparison = compare(ctx, bm, 2, size, seed=5)
    shot = renderer.shot(_settings(mode="side-by-side"), size)
    linear = renderer.read_linear()
    assert shot.shape == (h + CAPTION_HEIGHT, 3 * w, 3)
    for i, method in enumerate(("cache", "traced")):
        ref = render(ctx, method, 2, brickmap=bm, size=size, seed=5).image
        panel = linear[:h, i * w:(i + 1) * w, :3]
        if not np.array_equal(panel, ref):
            where = dump(f"side_by_side_{method}", image=panel, reference=ref,
                         difference=np.abs(panel - ref))
            pytest.fail(f"{method} panel is not render's image; see {where}")
        encoded = shot[:h, i * w:(i + 1) * w].astype(int)
        assert np.abs(encoded - to_png_bytes_array(ref)).max() <= 1
    assert renderer.comparison.error > 0


def test_side_by_side_schedule_and_progressive(potato):
    from preview.viewer.sidebyside import Progressive, schedule

    assert schedule(16, (64, 36)) == [((16, 9), 1), ((32, 18), 4), ((64, 36), 16)]
    assert schedule(8, (64, 36))[1:] == [((32, 18), 4), ((64, 36), 8)]
    assert schedule(64, (64, 36))[1:] == [((32, 18), 4), ((32, 18), 16), ((64, 36), 64)]
    assert schedule(4, (64, 36))[1:] == [((64, 36), 4)]
    assert schedule(1, (64, 36)) == [((16, 9), 1), ((64, 36), 1)]
    scene, bm, ctx = potato
    prog = Progressive(ctx, bm, 2, (32, 18))
    got, deadline = [], time.time() + 30
    while time.time() < deadline and not (got and got[-1].final):
        item = prog.latest()
        if isinstance(item, Exception):
            raise item
        if item is not None:
            got.append(item)
        time.sleep(0.01)
    assert got and got[-1].final and got[-1].samples == 2
    assert all(c.cached.image.shape == (18, 32, 3) for c in got)


# Command line and errors ------------------------------------------------------------------
def test_shot_command_writes_png_and_json(gl, potato, tmp_path, capsys):
    import json

    from PIL import Image

    from bake.cache.cachefile import save_brickmap
    from preview.cli import main

    _, bm, _ = potato
    cache = tmp_path / "potato.rcache"
    save_brickmap(cache, bm)
    out = tmp_path / "bricks.png"
    assert main(["shot", str(POTATO), "--mode", "bricks", "--cache", str(cache), "--size",
                 "96x54", "--level", "2", "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["brick_counts"] == bm.brick_counts()
    assert Image.open(out).size == (96, 54)
    assert main(["shot", str(POTATO), "--mode", "cache", "--cache", str(cache), "--level", "9",
                 "-o", str(tmp_path / "x.png")]) == 2
    assert "outside 0.." in capsys.readouterr().err


def test_missing_egl_is_a_clear_error(monkeypatch):
    import moderngl

    from preview.viewer import offscreen

    def fail(*a, **k):
        raise Exception("libEGL.so: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_context", fail)
    with pytest.raises(offscreen.ViewerError, match="libegl1"):
        offscreen.create_context()


# The window, once, under Xvfb ---------------------------------------------------------------
def _imgui_title_bar(img):
    """Fraction of the panel's title bar strip (imgui's default blue) in a screenshot."""
    strip = img[10:16, 20:150].astype(int)
    return float(((strip[..., 2] - strip[..., 0]) > 40).mean())


@pytest.mark.parametrize("orbit", [0.0, 2.0])
def test_window_under_xvfb(tmp_path, orbit):
    """Open, draw frames (still, or the camera dragged every frame), screenshot, close. The
    panel must be on screen either way (regression: while the camera moved, imgui drew into
    the renderer's framebuffer and the window showed no panel)."""
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("Xvfb is not installed (Debian package `xvfb`): the windowed path is "
                    "untested here")
    display = f":{90 + (os.getpid() + int(orbit)) % 50}"
    server = subprocess.Popen([xvfb, display, "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        shot = tmp_path / "window.png"
        env = dict(os.environ, DISPLAY=display)
        code = ("from preview.viewer.app import smoke; "
                f"smoke({str(POTATO)!r}, {str(shot)!r}, frames=6, mode='cache', orbit={orbit})")
        run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, timeout=120, cwd=ROOT)
        assert run.returncode == 0, run.stdout + run.stderr
        from PIL import Image

        img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
        assert img.shape[0] > 100 and img.shape[1] > 100
        # The scene fills the frame centre (cache mode, scene camera) and the panel is drawn.
        assert img.std() > 5
        if _imgui_title_bar(img) < 0.9:
            where = dump(f"window_orbit{orbit}", image=img.astype(np.uint8))
            pytest.fail(f"no imgui panel on screen (orbit {orbit} deg a frame); see {where}")
    finally:
        server.terminate()
        server.wait(timeout=10)
