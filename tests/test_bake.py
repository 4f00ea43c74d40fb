"""The bake and the cached reflections against the traced reference and invariants."""

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import tomli_w
import trimesh

from bake.cli import main as bake_main
from bake.pipeline.bakery import bake_scene
from bake.scene.load import load_scene, scene_from_dict
from preview.cli import main as preview_main
from preview.reflect import Context, render
from tests.conftest import transformed

ASSETS = Path(__file__).resolve().parents[1] / "assets"


def cached(scene, samples, rate=None, kernel=None, size=None, bm=None):
    bm = bm or bake_scene(scene, rate=rate).brickmap
    return render(Context.build(scene), "cache", samples, brickmap=bm, kernel=kernel, size=size)


def test_constant_emission_reads_back_exactly_through_the_cache(mesh_dir):
    """A room of constant emission: cached reflections equal it at any sample count."""
    trimesh.creation.box(extents=[4.0, 4.0, 4.0]).export(mesh_dir / "room.obj")
    E = [0.5, 0.7, 0.9]
    d = {"scene": {"rate": 0.25},
         "camera": {"position": [0, 0, 1.5], "look_at": [0, -1.9, 0], "fov": 60,
                    "resolution": [32, 24]},
         "materials": {"wall": {"emission": E, "diffuse": 0.0, "reflectivity": 1.0,
                                "cone": 40.0}},
         "objects": [{"mesh": "room.obj", "material": "wall"}]}
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    for s in (1, 16):
        r = cached(scene, s)
        assert r.reflector.all()
        # own emission E plus reflectivity 1 times the cached E
        np.testing.assert_allclose(r.image.reshape(-1, 3), 2 * np.broadcast_to(E, (32 * 24, 3)),
                                   rtol=1e-5)


def test_cached_matches_traced_on_the_ball_scene(ball_scene):
    traced = render(Context.build(ball_scene), "traced", 64)
    r = cached(ball_scene, 64, rate=0.02)
    m = traced.reflector
    rel = np.sqrt(np.mean((r.image[m] - traced.image[m]) ** 2)) / traced.image[m].mean()
    assert rel < 0.05, rel
    assert np.all(np.isfinite(r.image))


def test_cache_error_falls_as_the_shading_rate_refines(ball_scene_dict, mesh_dir):
    d = copy.deepcopy(ball_scene_dict)
    d["materials"]["ball"] = {"texture": {"kind": "checker", "scale": 6.0}}
    d["materials"]["floor"]["cone"] = 6.0
    d["scene"]["near_field"] = 0.0  # every hit read: the cache's own error is measured
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    ref = render(Context.build(scene), "traced", 256, seed=5)
    m = ref.reflector
    errs = [np.sqrt(np.mean((cached(scene, 64, rate=r).image[m] - ref.image[m]) ** 2))
            for r in (0.16, 0.08, 0.04)]
    assert errs[0] > errs[1] > errs[2], errs


def potato_dict():
    import tomllib

    d = tomllib.loads((ASSETS / "potato.toml").read_text())
    d["scene"]["rate"] = 0.012
    d["scene"]["ao_samples"] = 4
    d["scene"]["near_field"] = 0.0  # every hit read: the kernels' radii are compared
    for light in d["lights"]:
        if light["type"] == "area":
            light["samples"] = 4
    return d


@pytest.fixture(scope="module")
def potato_pair():
    """The potato scene and the same scene 100 times larger, cached at 16 samples."""
    d = potato_dict()
    size = (96, 54)
    out = {}
    for scale in (1.0, 100.0):
        scene = scene_from_dict(transformed(d, scale), ASSETS / "potato.toml")
        bm = bake_scene(scene).brickmap
        ctx = Context.build(scene)
        out[scale] = {k: render(ctx, "cache", 16, brickmap=bm, kernel=k, size=size)
                      for k in ("footprint", "paper")}
    return out


def test_footprint_kernel_is_scale_invariant(potato_pair):
    a, b = potato_pair[1.0]["footprint"], potato_pair[100.0]["footprint"]
    m = a.reflector & b.reflector
    rel = np.sqrt(np.mean((a.image[m] - b.image[m]) ** 2)) / a.image[m].mean()
    assert rel < 0.01, rel


def test_paper_kernel_depends_on_scale(potato_pair):
    """sqrt(h tan / s) has units sqrt(length): 100x larger scene, 10x relatively smaller r."""
    fp = [potato_pair[s]["footprint"] for s in (1.0, 100.0)]
    pp = [potato_pair[s]["paper"] for s in (1.0, 100.0)]
    m = fp[0].reflector & fp[1].reflector

    def rel(x, y):
        return np.sqrt(np.mean((x.image[m] - y.image[m]) ** 2)) / x.image[m].mean()

    assert rel(pp[0], pp[1]) > 3 * rel(fp[0], fp[1])


def test_bake_and_render_cli(mesh_dir, ball_scene_dict, tmp_path, capsys):
    scene_path = mesh_dir / "scene.toml"
    scene_path.write_text(tomli_w.dumps(ball_scene_dict))
    cache = tmp_path / "ball.rcache"
    assert bake_main([str(scene_path), "-o", str(cache), "--rate", "0.05", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"points", "bricks", "levels", "bytes", "seconds", "cache"}
    assert set(out["seconds"]) == {"dice", "shade", "build", "total"}
    assert out["bytes"] == cache.stat().st_size and out["points"] > 1000
    img = tmp_path / "c.exr"
    assert preview_main(["render", str(scene_path), "--method", "cache", "--cache", str(cache),
                         "--samples", "4", "--size", "32x18", "-o", str(img), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["image"] == str(img) and img.exists() and img.with_suffix(".png").exists()
    assert out["rays"] > 0 and out["seconds"] > 0


def test_render_with_a_damaged_cache_is_a_clear_error(mesh_dir, ball_scene_dict, tmp_path,
                                                      capsys):
    scene_path = mesh_dir / "scene.toml"
    scene_path.write_text(tomli_w.dumps(ball_scene_dict))
    bad = tmp_path / "bad.rcache"
    bad.write_bytes(b"not a cache at all")
    code = preview_main(["render", str(scene_path), "--method", "cache", "--cache", str(bad),
                         "--samples", "4", "-o", str(tmp_path / "x.png")])
    err = capsys.readouterr().err
    assert code == 2 and "bad.rcache" in err and "Traceback" not in err


def test_default_scenes_load():
    for name in ("kitchen.toml", "potato.toml"):
        s = load_scene(ASSETS / name)
        assert any(o.reflector for o in s.objects) and len(s.objects) >= 3


def test_dented_surface_is_shaded_on_the_traced_surface(mesh_dir):
    """Regression: dented micropolygons were shaded at their displaced positions, so the
    half displaced below the (undisplaced) traced surface shadowed themselves: a dented
    plane under a directional light baked at about half its radiance."""
    write = (mesh_dir / "plane.obj").write_text
    write("v -1 0 1\nv 1 0 1\nv 1 0 -1\nv -1 0 -1\nf 1 2 3\nf 1 3 4\n")
    d = {"scene": {"rate": 0.02},
         "camera": {"position": [0, 2, 2], "look_at": [0, 0, 0], "resolution": [16, 16]},
         "lights": [{"type": "directional", "direction": [0.0, -1.0, 0.0], "intensity": 1.0}],
         "materials": {"dented": {"color": [0.5, 0.5, 0.5],
                                  "dents": {"amplitude": 0.01, "scale": 0.1}}},
         "objects": [{"mesh": "plane.obj", "material": "dented"}]}
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    bm = bake_scene(scene).brickmap
    from bake.cache.brickmap import lookup

    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-0.8, 0.8, 2000), np.zeros(2000),
                         rng.uniform(-0.8, 0.8, 2000)])
    rgb, cov = lookup(bm, P, np.full(2000, 0.05))
    # unshadowed: albedo / pi * E * cos, cos of the bumped normal is ~1 (mean over dents)
    assert np.all(cov > 0.99)
    np.testing.assert_allclose(rgb[:, :3].mean(), 0.5 / np.pi, rtol=0.03)


def test_unwritable_outputs_are_clear_errors(mesh_dir, ball_scene_dict, tmp_path, capsys):
    """Regression: `bake -o` into a path that cannot exist raised a FileNotFoundError
    traceback; now one line naming the path, status 2, nothing written."""
    scene_path = mesh_dir / "scene.toml"
    scene_path.write_text(tomli_w.dumps(ball_scene_dict))
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    code = bake_main([str(scene_path), "-o", str(blocker / "x.rcache"), "--rate", "0.2"])
    err = capsys.readouterr().err
    assert code == 2 and "a_file" in err and "Traceback" not in err
    code = preview_main(["render", str(scene_path), "--method", "traced", "--samples", "1",
                         "--size", "8x8", "-o", str(blocker / "x.png")])
    err = capsys.readouterr().err
    assert code == 2 and "a_file" in err
    assert blocker.read_text() == "not a folder"


def test_traced_hits_are_shaded_with_the_bakes_surface_detail(mesh_dir):
    """Regression: the reference shaded reflection hits without their material's dents and
    scratches while the bake shaded micropolygons with them, so the two methods disagreed
    on every bumped reflected object (a strongly scratched wall: ~10% in mean radiance)."""
    from tests.test_reflect import write_quad_obj

    write_quad_obj(mesh_dir / "floor.obj", [[-4, 0, 4], [4, 0, 4], [4, 0, -4], [-4, 0, -4]],
                   [[0, 0], [1, 0], [1, 1], [0, 1]])
    write_quad_obj(mesh_dir / "wall.obj", [[-2, 0, -2], [2, 0, -2], [2, 4, -2], [-2, 4, -2]],
                   [[0, 0], [1, 0], [1, 1], [0, 1]])
    d = {"scene": {"rate": 0.02},
         "camera": {"position": [0, 1, 3], "look_at": [0, -0.3, 0], "fov": 50,
                    "resolution": [48, 32]},
         "lights": [{"type": "directional", "direction": [0, 0, -1], "intensity": 1.0}],
         "materials": {"mirror": {"diffuse": 0.0, "reflectivity": 1.0, "cone": 0.0,
                                  "trace_below": 0.0},
                       "wall": {"color": [0.8, 0.8, 0.8],
                                "scratches": {"depth": 1.0, "density": 60.0}}},
         "objects": [{"mesh": "floor.obj", "material": "mirror", "reflected": False},
                     {"mesh": "wall.obj", "material": "wall", "reflector": False}]}
    scene = scene_from_dict(d, mesh_dir / "s.toml")
    ctx = Context.build(scene)
    traced = render(ctx, "traced", 4)
    cached = render(ctx, "cache", 4, brickmap=bake_scene(scene).brickmap)
    m = traced.reflector & (traced.image.sum(axis=2) > 0)
    assert m.sum() > 200
    np.testing.assert_allclose(cached.image[m].mean(), traced.image[m].mean(), rtol=0.03)


def test_render_json_splits_the_time(ball_scene_dict, mesh_dir, capsys):
    """render --json names where the time went: embree in each pass, the hits' lookup."""
    scene_path = mesh_dir / "scene.toml"
    scene_path.write_text(tomli_w.dumps(ball_scene_dict))
    for method in ("cache", "traced"):
        out = mesh_dir / f"{method}.png"
        assert preview_main(["render", str(scene_path), "--method", method, "--samples", "4",
                             "--size", "32x18", "-o", str(out), "--json"]) == 0
        r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        parts = ("seconds_primary_in_embree", "seconds_reflect_in_embree",
                 "seconds_reflect_in_lookup")
        assert all(0 < r[k] for k in parts), r
        assert r["seconds_primary_in_embree"] <= r["seconds_primary"]
        assert r["seconds_reflect_in_embree"] <= r["seconds_reflect"]
        assert r["seconds_reflect_in_lookup"] <= r["seconds_reflect"]
        assert r["seconds"] == pytest.approx(r["seconds_primary"] + r["seconds_reflect"])
