"""Bricks mode's voxel points and slice, offscreen (EGL) on the potato scene: the points land
where their voxel centres project with the scene camera, coloured by radiance they carry the
CPU radiance of their voxels, and a slice keeps only the voxels and bricks in its slab.
The CPU side is written from the brickmap's definition (keys, data, voxel size, origin),
not from the viewer's code. Failure images go to VIEWER_FAILURES (see test_viewer)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_viewer import _segment_distance, dump

ROOT = Path(__file__).resolve().parents[1]
POTATO = ROOT / "assets" / "potato.toml"
SIZE = (320, 180)
LEVEL = 2


@pytest.fixture(scope="module")
def potato():
    from bake.pipeline.bakery import bake_scene
    from bake.scene.load import load_scene

    scene = load_scene(POTATO)
    return scene, bake_scene(scene, rate=0.01).brickmap


@pytest.fixture(scope="module")
def renderer(gl, potato):
    from preview.viewer.renderer import Renderer

    return Renderer(gl, *potato)


def _settings(**kw):
    from preview.viewer.modes import Settings

    kw.setdefault("hud", False)
    return Settings(**kw)


def cpu_voxels(bm, level):
    """Centres and radiance (sums / weight) of a level's voxels with weight > 0."""
    lv = bm.levels[level]
    m = (1 << 21) - 1
    b = np.c_[lv.keys & m, (lv.keys >> 21) & m, lv.keys >> 42]
    w = lv.data[..., -1]
    nb, iz, iy, ix = np.nonzero(w > 0)  # data is [brick, iz, iy, ix, channel]
    centre = bm.origin + (8 * b[nb] + np.c_[ix, iy, iz] + 0.5) * bm.voxel_size(level)
    return centre, lv.data[nb, iz, iy, ix, :3] / w[nb, iz, iy, ix, None]  # (what it shows)


def _changed(shot, base):
    return np.abs(shot.astype(int) - base.astype(int)).sum(axis=2) > 12


def _pixel_centres(mask):
    ys, xs = np.nonzero(mask)
    return np.c_[xs + 0.5, ys + 0.5]


def _cheb(a, b):
    """Chebyshev distance from each row of a to the nearest row of b (pixels)."""
    if len(b) == 0:
        return np.full(len(a), np.inf)
    return cKDTree(b).query(a, p=np.inf)[0]


def _in_frame(xy, w, h):
    return (xy[:, 0] >= 0) & (xy[:, 0] < w) & (xy[:, 1] >= 0) & (xy[:, 1] < h)


def _check_points(name, shot, base, xy, settings, w, h):
    """Every changed pixel is covered by a point square at a projected centre, and every
    in-frame projected centre's own pixel is changed. Returns the changed mask."""
    changed = _changed(shot, base)
    reach = settings.voxel_px / 2 + 0.25
    stray = _cheb(_pixel_centres(changed), xy) > reach
    inside = xy[_in_frame(xy, w, h)]
    drawn = changed[inside[:, 1].astype(int), inside[:, 0].astype(int)]
    if stray.any() or drawn.mean() < 0.98 or len(inside) < 50:
        where = dump(name, image=shot, reference=base, difference=changed.astype(np.float32))
        pytest.fail(f"{stray.sum()} changed pixels away from the projected voxel centres, "
                    f"{(~drawn).sum()} of {len(inside)} projected centres not drawn; see {where}")
    return changed


def test_voxel_points_land_at_projected_centres(potato, renderer):
    scene, bm = potato
    w, h = SIZE
    centre, _ = cpu_voxels(bm, LEVEL)
    xy, depth = renderer.camera.project(centre, w, h)
    assert np.all(depth > 0), "this check assumes every voxel is in front of the camera"
    base = renderer.shot(_settings(mode="beauty"), SIZE)
    s = _settings(mode="bricks", level=LEVEL, over="beauty", outlines=False, voxel_color="level")
    _check_points("voxel_points", renderer.shot(s, SIZE), base, xy, s, w, h)


def test_voxel_points_carry_the_cpu_radiance(potato, renderer):
    from preview.images import to_png_bytes_array

    scene, bm = potato
    w, h = SIZE
    centre, rad = cpu_voxels(bm, LEVEL)
    s = _settings(mode="bricks", level=LEVEL, over="beauty", outlines=False,
                  voxel_color="radiance")
    shot = renderer.shot(s, SIZE)
    renderer.draw(s, SIZE)  # the float frame (the shot may be drawn encoded, directly)
    linear = renderer.read_linear()
    xy, _ = renderer.camera.project(centre, w, h)
    # Voxels whose pixel no other voxel's point square reaches: that pixel is theirs alone.
    d, _ = cKDTree(xy).query(xy, k=2, p=np.inf)
    alone = (d[:, 1] > s.voxel_px + 1) & _in_frame(xy, w, h)
    assert alone.sum() >= 20, f"only {alone.sum()} isolated voxel points to check"
    col, row = xy[alone, 0].astype(int), xy[alone, 1].astype(int)
    want = to_png_bytes_array(rad[alone].astype(np.float32))
    got = shot[row, col]
    err = np.abs(got.astype(int) - want.astype(int)).max(axis=1)
    rel = np.abs(linear[row, col, :3] - rad[alone]) / np.maximum(np.abs(rad[alone]), 1e-6)
    assert np.ptp(want.astype(int), axis=0).max() > 20, "the voxels should differ in colour"
    if err.max() > 1 or rel.max() > 1e-5:
        marks = np.zeros((h, w), np.float32)
        marks[row, col] = 1.0
        where = dump("voxel_radiance", image=shot, reference=marks)
        pytest.fail(f"{(err > 1).sum()} of {alone.sum()} voxel pixels off their CPU radiance "
                    f"by more than 8-bit rounding (worst {err.max()}), float frame worst "
                    f"relative {rel.max():.2e}; see {where}")


def _slab(bm, centre, level, layers):
    """A slab along x through the middle voxel layer, `layers` voxel layers thick, its faces
    on voxel faces (half a voxel from any centre)."""
    v = bm.voxel_size(level)
    k = np.round((np.median(centre[:, 0]) - bm.origin[0]) / v - 0.5)
    return 0, float(bm.origin[0] + (k + 0.5) * v), layers * v


def test_slice_keeps_only_the_voxels_in_the_slab(potato, renderer):
    scene, bm = potato
    w, h = SIZE
    centre, _ = cpu_voxels(bm, LEVEL)
    slab = _slab(bm, centre, LEVEL, 3)
    keep = np.abs(centre[:, 0] - slab[1]) <= slab[2] / 2
    assert 50 < keep.sum() < 0.5 * len(keep)
    xy, _ = renderer.camera.project(centre, w, h)
    base = renderer.shot(_settings(mode="beauty"), SIZE)
    kw = {"mode": "bricks", "level": LEVEL, "over": "beauty", "outlines": False,
          "voxel_color": "level"}
    s = _settings(**kw, slice=slab)
    _check_points("voxel_slice", renderer.shot(s, SIZE), base, xy[keep], s, w, h)
    # The same frame without the slice has points away from the slab's: the cut is real.
    whole = _changed(renderer.shot(_settings(**kw), SIZE), base)
    assert (_cheb(_pixel_centres(whole), xy[keep]) > 5).sum() > 100


def _clipped_edges(bm, level, slab, w, h, camera):
    """Projected ends (A, B) of a level's brick edges cut to the slab (bricks that meet it)."""
    axis, pos, thickness = slab
    lo, hi = pos - thickness / 2, pos + thickness / 2
    edge = bm.size / 2**level
    m = (1 << 21) - 1
    keys = bm.levels[level].keys
    b = np.c_[keys & m, (keys >> 21) & m, keys >> 42]
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float)
    pairs = [(i, j) for i in range(8) for j in range(i + 1, 8)
             if np.abs(corners[i] - corners[j]).sum() == 1]
    P, Q, n_bricks = [], [], 0
    for bi in b:
        c = bm.origin + (bi + corners) * edge
        if c[:, axis].min() > hi or c[:, axis].max() < lo:
            continue
        n_bricks += 1
        for i, j in pairs:
            p, q = c[i], c[j]
            d = q[axis] - p[axis]
            if d == 0:
                if lo <= p[axis] <= hi:
                    P.append(p)
                    Q.append(q)
                continue
            t0, t1 = sorted(((lo - p[axis]) / d, (hi - p[axis]) / d))
            t0, t1 = max(t0, 0.0), min(t1, 1.0)
            if t0 < t1:
                P.append(p + t0 * (q - p))
                Q.append(p + t1 * (q - p))
    A, da = camera.project(np.array(P), w, h)
    B, db = camera.project(np.array(Q), w, h)
    assert np.all(da > 0) and np.all(db > 0)
    return A, B, n_bricks


def test_slice_cuts_the_brick_outlines(potato, renderer):
    scene, bm = potato
    w, h = SIZE
    centre, _ = cpu_voxels(bm, LEVEL)
    axis, pos, _ = _slab(bm, centre, LEVEL, 3)
    v = bm.voxel_size(LEVEL)
    slab = (axis, pos + 0.13 * v, 3.3 * v)  # faces off the voxel and brick faces
    A, B, n_bricks = _clipped_edges(bm, LEVEL, slab, w, h, renderer.camera)
    assert 0 < n_bricks < bm.brick_counts()[LEVEL]
    base = renderer.shot(_settings(mode="beauty"), SIZE)
    shot = renderer.shot(_settings(mode="bricks", level=LEVEL, over="beauty", slice=slab), SIZE)
    outline = _changed(shot, base)
    pix = _pixel_centres(outline)
    far = _segment_distance(pix, A, B) > 1.5
    mid = (A + B) / 2
    mid = mid[_in_frame(mid, w, h)]
    lit = _cheb(mid, pix) <= 1.5
    if far.any() or lit.mean() < 0.9 or len(mid) < 20:
        where = dump("bricks_slice", image=shot, reference=base,
                     difference=outline.astype(np.float32))
        pytest.fail(f"{far.sum()} outline pixels off the cut edges, {(~lit).sum()} of "
                    f"{len(mid)} cut edges without pixels; see {where}")
    whole = _changed(renderer.shot(_settings(mode="bricks", level=LEVEL, over="beauty"), SIZE),
                     base)
    assert (_segment_distance(_pixel_centres(whole), A, B) > 3).sum() > 100


def test_hud_and_settings(potato, renderer):
    from preview.viewer.modes import Settings

    _, bm = potato
    s = _settings(mode="bricks", level=LEVEL, voxel_color="coverage", slice=(1, 0.0, 0.1))
    lines = renderer.hud_lines(s)
    n = int((bm.levels[LEVEL].data[..., -1] > 0).sum())
    assert any(line.startswith("voxels:") and f" {n} with weight > 0" in line for line in lines)
    assert "slice: -0.05 <= y <= 0.05" in lines
    with pytest.raises(ValueError, match="voxel colour"):
        Settings(voxel_color="pink").check()
    with pytest.raises(ValueError, match="slice"):
        Settings(slice=(3, 0.0, 0.1)).check()
    with pytest.raises(ValueError, match="slice"):
        Settings(slice=(0, 0.0, 0.0)).check()


def test_shot_command_voxels_and_slice(gl, potato, tmp_path, capsys):
    import json

    from PIL import Image

    from bake.cache.cachefile import save_brickmap
    from preview.cli import main

    _, bm = potato
    cache = tmp_path / "potato.rcache"
    save_brickmap(cache, bm)
    out = tmp_path / "voxels.png"
    assert main(["shot", str(POTATO), "--mode", "bricks", "--cache", str(cache), "--size",
                 "96x54", "--voxels", "radiance", "--slice", "x,0.1,0.2", "-o", str(out),
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["voxel_counts"] == [int((lv.data[..., -1] > 0).sum()) for lv in bm.levels]
    assert report["slice"] == [0, 0.1, 0.2]
    assert Image.open(out).size == (96, 54)
    with pytest.raises(SystemExit):
        main(["shot", str(POTATO), "--mode", "bricks", "--slice", "w,0,1", "-o", str(out)])
    assert "AXIS,POS,THICKNESS" in capsys.readouterr().err


def test_window_shortcuts_and_default_slice(potato):
    from preview.viewer.app import default_slice
    from preview.viewer.modes import SHORTCUTS

    _, bm = potato
    assert {"v", "o", "s", "9 / 0"} <= set(SHORTCUTS)
    axis, pos, thickness = default_slice(bm, 1)
    assert axis == 1 and pos == bm.origin[1] + bm.size / 2 and thickness == bm.size / 8
    assert default_slice(bm, 2, (1, 0.3, 0.02)) == (2, bm.origin[2] + bm.size / 2, 0.02)


def test_view_without_a_display_is_a_clear_error(monkeypatch, capsys):
    """Regression: `preview view` with no DISPLAY ended in pyglet's traceback."""
    from preview.cli import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", str(POTATO)]) == 2
    err = capsys.readouterr().err
    assert "DISPLAY" in err and "preview shot" in err and "Traceback" not in err
