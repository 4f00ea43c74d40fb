"""Voxel cone tracing (`preview.vct`, `shaders/vct.glsl`): analytic cases on hand-built maps,
the GLSL march against the CPU's on fixed rays, the render and the viewer mode."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from bake.cache.brickmap import build_brickmap, lookup
from bake.pipeline.bakery import bake_scene
from bake.progress import Progress
from bake.scene.load import scene_from_dict
from bake.scene.types import Environment
from preview.reflect import Context, Render
from preview.vct import cone_trace, lobe_tan_half, render_vct, sub_cones
from preview.viewer.commands import make_shot
from preview.viewer.gpu_brickmap import GpuBrickmap
from preview.viewer.gpu_vct import SCALE_LADDER, MovingScale, next_scale
from preview.viewer.gpu_vct import cone_trace as gpu_cone_trace
from preview.viewer.modes import REGISTRY, Settings
from preview.viewer.renderer import Renderer
from tests.conftest import ball_on_floor

ENV = np.array([0.2, 0.3, 0.4])
EMISSION = np.array([1.0, 0.5, 0.25])


def _scene(env=ENV):
    return SimpleNamespace(environment=Environment(np.asarray(env, float)))


def _grid(n):
    u = (np.arange(n) + 0.5) / n
    return np.stack(np.meshgrid(u, u), -1).reshape(-1, 2)


@pytest.fixture(scope="module")
def closed_box():
    """The six faces of the unit cube, densely sampled, each point emitting EMISSION."""
    uv = _grid(96)
    faces = []
    for axis in range(3):
        for side in (0.0, 1.0):
            P = np.insert(uv, axis, side, axis=1)
            faces.append(P)
    P = np.concatenate(faces)
    area = np.full(len(P), 1.0 / 96**2)
    # the root cube a little larger than the box, as a bake's bounds are
    return build_brickmap(P, area, np.tile(EMISSION, (len(P), 1)), 1.0 / 64,
                          bounds=(np.full(3, -0.25), np.full(3, 1.25)),
                          meta={"hit_lighting": "radiance"})


@pytest.fixture(scope="module")
def ramp_plane():
    """A floor z = 0.5 across the cube whose radiance ramps along x, and nothing else."""
    uv = _grid(128)
    P = np.c_[uv, np.full(len(uv), 0.5)]
    rad = np.c_[P[:, 0], 1.0 - P[:, 0], np.full(len(P), 0.5)]
    return build_brickmap(P, np.full(len(P), 1.0 / 128**2), rad, 1.0 / 64,
                          bounds=(np.zeros(3), np.ones(3)), meta={"hit_lighting": "radiance"})


def _directions(n, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_closed_box_reads_its_emission_from_inside(closed_box):
    D = _directions(64)
    O = np.full((64, 3), 0.5) + 0.2 * _directions(64, 1)
    for tan in (0.02, 0.2):
        L = cone_trace(closed_box, _scene(), O, D, tan)
        np.testing.assert_allclose(L, np.tile(EMISSION, (64, 1)), rtol=1e-3)
    # A wide cone (31 degrees) reads the walls at coarse levels, where a wall's coverage is
    # partial and the step (half a diameter) long: some leak past it to the sky (the voxel
    # cone tracer's known leak), bounded here.
    L = cone_trace(closed_box, _scene(), O, D, 0.6)
    np.testing.assert_allclose(L, np.tile(EMISSION, (64, 1)), rtol=0.2)


def test_empty_region_and_miss_see_the_environment(ramp_plane):
    # upwards from above the floor: nothing in the way, out of the cube
    O = np.array([[0.3, 0.4, 0.8], [0.5, 0.5, 0.99], [2.0, 2.0, 2.0]])
    D = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [0.0, 0.0, -1.0]])
    L = cone_trace(ramp_plane, _scene(), O, D, 0.1)
    np.testing.assert_allclose(L, np.tile(ENV, (3, 1)), rtol=1e-12)


def test_narrow_cone_reads_what_lookup_reads_at_the_hit(ramp_plane):
    x = np.linspace(0.2, 0.8, 7)
    O = np.c_[x, np.full(7, 0.5), np.full(7, 0.8)]
    D = np.tile([0.0, 0.0, -1.0], (7, 1))
    tan = 0.01
    L = cone_trace(ramp_plane, _scene(), O, D, tan)
    hit = O.copy()
    hit[:, 2] = 0.5
    want, cov = lookup(ramp_plane, hit, 0.3 * tan)
    assert np.all(cov > 0.99)
    np.testing.assert_allclose(L, want, atol=0.01)


def test_no_nan_at_grazing_cones_and_the_border(ramp_plane):
    n = 200
    rng = np.random.default_rng(3)
    # grazing: leaving the floor nearly in its plane, with the plane fade on
    O = np.c_[rng.random((n, 2)), np.full(n, 0.5)]
    D = np.c_[rng.normal(size=(n, 2)), np.full(n, 1e-9)]
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    Ng = np.tile([0.0, 0.0, 1.0], (n, 1))
    for tan in (0.0, 1e-6, 0.3, 50.0):
        assert np.isfinite(cone_trace(ramp_plane, _scene(), O, D, tan, Ng=Ng)).all()
    # on the root cube's faces and corners, along and out of them
    O = np.array([[0, 0, 0], [1, 1, 1], [1, 0.5, 0.5], [0.5, 0.0, 0.5]], float)
    D = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    assert np.isfinite(cone_trace(ramp_plane, _scene(), O, D, 0.2)).all()
    d, t = sub_cones(Ng[:4], Ng[:4], np.full(4, 0.5), 16)
    assert np.isfinite(d).all() and np.all(d[:, 2] >= 0) and np.isfinite(t).all()


def test_ggx_equivalent_cone_widens_with_roughness():
    t = lobe_tan_half(np.array([True, True, False]), np.radians([5, 5, 10]), [0.05, 0.3, 0.3])
    assert t[0] < t[1] <= np.tan(np.radians(45)) and t[2] == pytest.approx(np.tan(np.radians(10)))


def test_glsl_closed_box_and_miss(gl, closed_box, ramp_plane):
    D = _directions(64)
    O = np.full((64, 3), 0.5) + 0.2 * _directions(64, 1)
    L = gpu_cone_trace(gl, GpuBrickmap(gl, closed_box), _scene(), O, D, 0.2)
    np.testing.assert_allclose(L, np.tile(EMISSION, (64, 1)), rtol=1e-3)
    O = np.array([[0.3, 0.4, 0.8], [0.5, 0.5, 0.99]])
    D = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    L = gpu_cone_trace(gl, GpuBrickmap(gl, ramp_plane), _scene(), O, D, 0.1)
    np.testing.assert_allclose(L, np.tile(ENV, (2, 1)), rtol=1e-6)


@pytest.fixture(scope="module")
def ball_baked(tmp_path_factory):
    d = tmp_path_factory.mktemp("vct")
    trimesh.creation.box(extents=[4.0, 0.1, 4.0]).export(d / "floor.obj")
    trimesh.creation.icosphere(subdivisions=3, radius=0.5).export(d / "ball.obj")
    scene = scene_from_dict(ball_on_floor(d), d / "scene.toml")
    return scene, bake_scene(scene, progress=Progress(enabled=False)).brickmap


def test_glsl_against_cpu_on_fixed_rays(gl, ball_baked):
    scene, bm = ball_baked
    rng = np.random.default_rng(5)
    n = 400
    O = np.c_[rng.uniform(-1.5, 1.5, n), np.zeros(n), rng.uniform(-1.5, 1.5, n)]
    D = _directions(n, 6)
    D[:, 1] = np.abs(D[:, 1]) + 0.05
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    Ng = np.tile([0.0, 1.0, 0.0], (n, 1))
    tan = rng.uniform(0.05, 0.4, n)
    cpu = cone_trace(bm, scene, O, D, tan, Ng=Ng)
    gpu = gpu_cone_trace(gl, GpuBrickmap(gl, bm), scene, O, D, tan, Ng=Ng)
    assert np.sqrt(np.mean((cpu - gpu) ** 2)) <= 0.01
    assert np.ptp(cpu[:, 0]) > 0.01  # the rays see more than the sky


def test_render_vct_and_the_reflections_mode(gl, ball_baked):
    scene, bm = ball_baked
    ctx = Context.build(scene)
    out = render_vct(ctx, 1, brickmap=bm, size=(64, 36))
    assert isinstance(out, Render) and out.image.shape == (36, 64, 3)
    assert np.isfinite(out.image).all() and out.reflector.any()
    assert render_vct(ctx, 4, brickmap=bm, size=(64, 36)).stats["cones"] == 4 * out.reflector.sum()
    assert "reflections" in REGISTRY
    refl, report, r = make_shot(gl, scene, bm, Settings(mode="reflections", hud=False), (64, 36))
    beauty, _, _ = make_shot(gl, scene, bm, Settings(mode="beauty", hud=False), (64, 36),
                             renderer=r)
    assert report["frame"] == [64, 36]
    differs = np.any(refl != beauty, axis=2)
    assert differs.any() and not differs[~out.reflector].any()


def test_render_cli_cone_traces(tmp_path, mesh_dir, capsys):
    """preview render --method vct: the cache baked (or read) and marched, no reflection rays."""
    import json

    import tomli_w

    from preview.cli import main as preview_main
    from tests.conftest import ball_on_floor

    scene = mesh_dir / "scene.toml"
    scene.write_text(tomli_w.dumps(ball_on_floor(mesh_dir)))
    out = tmp_path / "v.png"
    assert preview_main(["render", str(scene), "--method", "vct", "--samples", "2", "--size",
                         "32x18", "-o", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert r["method"] == "vct" and r["cones"] > 0 and out.exists()
    assert out.with_suffix(".exr").exists()


def test_gl_and_cpu_reflection_terms_agree_as_pngs(tmp_path, mesh_dir, gl):
    """`shot --mode reflections --component reflected` against `render --method vct
    --component reflected` (the issue's check, small): 8-bit sRGB RMSE <= 0.02; and the own
    component is the beauty frame's."""
    import tomli_w
    from PIL import Image

    from bake.cli import main as bake_main
    from preview.cli import main as preview_main
    from tests.conftest import ball_on_floor

    scene = mesh_dir / "scene.toml"
    scene.write_text(tomli_w.dumps(ball_on_floor(mesh_dir)))
    cache = tmp_path / "c.rcache"
    assert bake_main([str(scene), "-o", str(cache), "--json"]) == 0
    common = ["--cache", str(cache), "--size", "64x36", "--component", "reflected"]
    assert preview_main(["shot", str(scene), "--mode", "reflections", *common,
                         "-o", str(tmp_path / "gl.png")]) == 0
    assert preview_main(["render", str(scene), "--method", "vct", "--samples", "1", *common,
                         "-o", str(tmp_path / "cpu.png")]) == 0
    a, b = (np.asarray(Image.open(tmp_path / n), float) / 255 for n in ("gl.png", "cpu.png"))
    assert a.max() > 0.05  # there is a reflection term to compare
    assert float(np.sqrt(np.mean((a - b) ** 2))) <= 0.02
    assert preview_main(["shot", str(scene), "--mode", "reflections", "--cache", str(cache),
                         "--size", "64x36", "--component", "own", "-o",
                         str(tmp_path / "own.png")]) == 0
    assert preview_main(["shot", str(scene), "--mode", "beauty", "--cache", str(cache),
                         "--size", "64x36", "-o", str(tmp_path / "beauty.png")]) == 0
    own = np.asarray(Image.open(tmp_path / "own.png"), int)
    beauty = np.asarray(Image.open(tmp_path / "beauty.png"), int)
    assert np.abs(own - beauty).max() <= 1
    assert preview_main(["shot", str(scene), "--mode", "beauty", "--cache", str(cache),
                         "--component", "reflected", "-o", str(tmp_path / "x.png")]) == 2


def test_cone_buffer_upsampled_follows_the_every_pixel_frame(gl, ball_baked):
    """One cone per 2x2 or 4x4 pixels (`Settings.vct_scale`), joint-bilateral upsampled: the
    reflection term stays close to the every-pixel frame (the one held against the CPU
    march), nothing changes off the reflectors, and each frame is its own (a larger scale
    is a coarser term, not the same one)."""
    scene, bm = ball_baked
    frames = {}
    for scale in (1, 2, 4):
        s = Settings(mode="reflections", hud=False, component="reflected", vct_scale=scale)
        img, _, _ = make_shot(gl, scene, bm, s, (128, 72))
        frames[scale] = np.asarray(img, float) / 255
    ctx = Context.build(scene)
    reflector = render_vct(ctx, 1, brickmap=bm, size=(128, 72)).reflector
    full = frames[1]
    assert full[reflector].max() > 0.05 and not full[~reflector].any()
    for scale in (2, 4):
        f = frames[scale]
        assert not f[~reflector].any()  # the term only on reflector pixels
        assert float(np.sqrt(np.mean((f - full) ** 2))) <= 0.02
        assert np.abs(f - full).max() > 0  # it is another (coarser) frame
    with pytest.raises(ValueError, match="positive integer"):
        Settings(mode="reflections", vct_scale=0).check()


def test_cones_the_plane_fade_never_opens_for_read_nothing(gl, ramp_plane):
    """The own-plane fade is at most D.Ng / (PLANE_REACH tan) - 1 (`preview.vct.fade_opens`):
    a cone leaving lower than that sees the environment with no read, on the CPU and in
    GLSL; a steeper one reads as before (only its steps the fade zeroes are not read)."""
    n = 64
    rng = np.random.default_rng(11)
    O = np.c_[rng.uniform(0.3, 0.7, (n, 2)), np.full(n, 0.5)]
    tan = 0.2
    elev = np.where(np.arange(n) < n // 2, 0.3, 0.6)  # sin: 0.3 < 2 tan = 0.4 < 0.6
    az = rng.uniform(0, 2 * np.pi, n)
    D = np.c_[np.sqrt(1 - elev**2) * np.cos(az), np.sqrt(1 - elev**2) * np.sin(az), elev]
    Ng = np.tile([0.0, 0.0, 1.0], (n, 1))
    stats = {}
    low = cone_trace(ramp_plane, _scene(), O[: n // 2], D[: n // 2], tan, Ng=Ng[: n // 2],
                     stats=stats)
    np.testing.assert_allclose(low, np.tile(ENV, (n // 2, 1)), rtol=1e-12)
    assert stats["reads"] == 0
    gpu = gpu_cone_trace(gl, GpuBrickmap(gl, ramp_plane), _scene(), O, D, tan, Ng=Ng)
    np.testing.assert_allclose(gpu[: n // 2], np.tile(ENV, (n // 2, 1)), rtol=1e-6)
    cpu = cone_trace(ramp_plane, _scene(), O, D, tan, Ng=Ng)
    np.testing.assert_allclose(gpu, cpu, atol=1e-3)


def test_moving_scale_rises_over_the_budget_and_falls_back():
    """The moving frame's pixels per cone (`gpu_vct.MovingScale`, a function of the frame
    times fed to it): up the ladder from the panel's scale while frames average over the
    budget (two frames a step: one slow frame is not a trend), held in the band between
    SCALE_DOWN of it and it, back down to the panel's scale (never under it) once under."""
    ms = MovingScale()
    drawn = []
    for t in [300] * 8 + [120] * 4 + [50] * 8:
        scale = ms.current(4)
        drawn.append(scale)
        ms.record(4, scale, t, budget_ms=200)
    assert drawn == [4, 4, 6, 6, 8, 8, 8, 8] + [8] * 4 + [8, 6, 6, 4, 4, 4, 4, 4]
    assert next_scale(4, 4, [300]) == 4  # one frame decides nothing
    assert next_scale(8, 8, [900, 900]) == 8 and next_scale(6, 8, [1, 1]) == 8
    assert [x for x in SCALE_LADDER if x > 1][:3] == [2, 3, 4]
    assert next_scale(1, 1, [400, 400], 200) == 2 and next_scale(5, 5, [400, 400], 200) == 6


def test_the_moving_frame_takes_the_texels_around_instead_of_a_fallback_cone(gl, ball_baked):
    """While the camera moves (`Renderer.vct_frame`) the cone buffer's upsample traces no
    cone of its own for a fragment with no texel of its surface: it takes the reflector
    texels around it. The term stays within a small RMSE of the still frame's (which keeps
    the fallback), off the reflectors nothing; the frame keys differ (the still frame is
    drawn again once the camera stops, with or without per-fragment detail); slow moving
    frames fed to `Renderer.frame_timed` raise the moving scale, never the still one."""
    scene, bm = ball_baked
    r = Renderer(gl, scene, bm)
    size = (128, 72)
    s = Settings(mode="reflections", hud=False, vct_scale=4, vct_budget_ms=0,
                 fragment_detail=False)  # (beauty under the term: the same moving or still)
    frames, keys = {}, {}
    for moving in (False, True):
        r.moving = moving
        keys[moving] = r.frame_key(s, size)
        r.draw(s, size)
        frames[moving] = r.read_linear()[..., :3]
    assert r.vct_frame(s) == (4, False)
    r.moving = False
    assert r.vct_frame(s) == (4, True) and keys[True] != keys[False]
    r.draw(replace(s, mode="beauty"), size)
    beauty = r.read_linear()[..., :3]
    still, moving = frames[False] - beauty, frames[True] - beauty  # the terms
    reflector = render_vct(Context.build(scene), 1, brickmap=bm, size=size).reflector
    assert still.max() > 0.05 and np.isfinite(moving).all()
    assert not moving[~reflector].any() and not still[~reflector].any()
    assert float(np.sqrt(np.mean((moving - still) ** 2))) <= 0.01  # (measured 0.0065)
    assert np.abs(moving - still).max() > 0  # (some fragments took the fallback when still)
    # The buffer holds reflector texels (the distance to the eye in alpha) and zeros, not
    # what its depth pass leaves in colour unmasked (undefined: NaN, 1e28, alpha 1e-45).
    w, h = r._reflections.buffer[1].size
    buf = np.frombuffer(r._reflections.buffer[1].read(), np.float32).reshape(h, w, 4)
    assert np.isfinite(buf).all() and ((buf[..., 3] > 1.0) | (buf == 0).all(axis=2)).all()
    s.vct_budget_ms = 100.0
    r.moving = True
    for _ in range(2):
        r.draw(s, size)
        r.frame_timed(s, 500.0)
    assert r.vct_frame(s) == (6, False)
    r.moving = False
    assert r.vct_frame(s) == (4, True)
    r.frame_timed(s, 500.0)  # (no moving frame drawn since: nothing recorded)
    r.moving = True
    assert r.vct_frame(s) == (6, False)
