"""A cache remembers what it was baked from; every reader flags a cache its scene outgrew.

Regression: a cache baked from another scene, or before the scene was edited, was used
without a word (bake, move a reflected object in the same file, render: the old reflection).
"""

from __future__ import annotations

import copy

import pytest
import tomli_w
from PIL import Image

from bake.cache.cachefile import load_brickmap, save_brickmap
from bake.cli import main as bake_main
from bake.errors import BakeError
from bake.pipeline.bakery import bake_scene
from bake.pipeline.fingerprint import cache_inputs, compare
from bake.scene.generators import plane, sphere
from bake.scene.load import scene_from_dict
from preview.caches import check_cache, load_cache_for
from preview.cli import main as preview_main
from tests.conftest import ball_on_floor


def _scene(mesh_dir, d):
    return scene_from_dict(d, mesh_dir / "scene.toml")


def _moved(d, dy=0.2):
    d = copy.deepcopy(d)
    d["objects"][1]["transform"]["translate"][1] += dy
    return d


def test_inputs_follow_what_the_bake_reads(mesh_dir):
    base = ball_on_floor(mesh_dir)
    before = cache_inputs(_scene(mesh_dir, base))
    # moving the ball changes its own part and the occluders (it shadows the floor)
    moved = compare(before, _scene(mesh_dir, _moved(base)))
    assert moved.stale and set(moved.changed) == {"object ball", "occluders"}
    # a baked material field: that object alone
    d = copy.deepcopy(base)
    d["materials"]["ball"]["color"] = [0.1, 0.9, 0.1]
    assert compare(before, _scene(mesh_dir, d)).changed == ("material ball",)
    # lights, environment, rate
    for key, edit in (("lights", lambda d: d["lights"][0].update(intensity=5.0)),
                      ("environment", lambda d: d["environment"].update(color=[1, 1, 1])),
                      ("settings", lambda d: d["scene"].update(rate=0.04))):
        d = copy.deepcopy(base)
        edit(d)
        assert compare(before, _scene(mesh_dir, d)).changed == (key,)
    # reflector-side edits are not part of it: the floor's cone, reflectivity, trace_below;
    # the material rung (the default) has no radiance camera: nothing at all
    d = copy.deepcopy(base)
    d["materials"]["floor"].update(cone=25.0, reflectivity=0.5, trace_below=1.0)
    state = compare(before, _scene(mesh_dir, d))
    assert not state.stale and not state.view_changed
    # ... and it evaluates the specular at each hit, so a specular edit is not stale either
    d["materials"]["ball"].update(specular=0.9, shininess=200.0)
    assert not compare(before, _scene(mesh_dir, d)).stale
    # on the radiance rung with the auto radiance camera, the lobe edit is a note on the view
    # (its pre-trace saw the old lobes) and the specular edit is stale
    r = copy.deepcopy(base)
    r["scene"]["hit_lighting"] = "radiance"
    radiance = cache_inputs(_scene(mesh_dir, r))
    r2 = copy.deepcopy(r)
    r2["materials"]["floor"].update(cone=25.0)
    state = compare(radiance, _scene(mesh_dir, r2))
    assert not state.stale and state.view_changed
    r2["materials"]["ball"].update(specular=0.9)
    assert compare(radiance, _scene(mesh_dir, r2)).changed == ("material ball",)
    d["radiance_camera"] = {"mode": "scene"}
    explicit = cache_inputs(_scene(mesh_dir, d))
    d2 = copy.deepcopy(d)
    d2["materials"]["floor"]["cone"] = 5.0
    assert compare(explicit, _scene(mesh_dir, d2)) == compare(explicit, _scene(mesh_dir, d))
    assert not compare(explicit, _scene(mesh_dir, d2)).view_changed  # no pre-trace: no view
    # the same scene: nothing
    same = compare(before, _scene(mesh_dir, base))
    assert not same.stale and not same.view_changed and not same.unknown


def test_every_reader_refuses_a_stale_cache(mesh_dir, capsys):
    scene_file = mesh_dir / "scene.toml"
    base = ball_on_floor(mesh_dir)
    scene_file.write_text(tomli_w.dumps(base))
    cache = mesh_dir / "scene.rcache"
    assert bake_main([str(scene_file), "-o", str(cache), "--json"]) == 0
    out = mesh_dir / "r.png"
    render = ["render", str(scene_file), "--method", "cache", "--samples", "2",
              "--cache", str(cache), "--size", "16x9", "-o", str(out)]
    assert preview_main(render) == 0 and out.exists()
    out.unlink()
    capsys.readouterr()

    scene_file.write_text(tomli_w.dumps(_moved(base)))  # move the ball in the same file
    assert preview_main(render) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "stale cache" in err and "object ball" in err
    assert "Traceback" not in err and not out.exists()
    shot = ["shot", str(scene_file), "--mode", "cache", "--cache", str(cache), "--size",
            "16x9", "-o", str(mesh_dir / "s.png")]
    assert preview_main(shot) == 2
    assert "stale cache" in capsys.readouterr().err

    # --allow-stale reads it and says what changed
    assert preview_main(render + ["--allow-stale"]) == 0 and out.exists()
    err = capsys.readouterr().err
    assert "warning" in err and "object ball" in err


def test_a_cache_without_inputs_is_read_with_a_note(ball_scene, tmp_path, capsys):
    bm = bake_scene(ball_scene).brickmap
    assert set(bm.meta["inputs"]) >= {"object ball", "object floor", "lights", "settings"}
    bm.meta.pop("inputs")
    path = tmp_path / "old.rcache"
    save_brickmap(path, bm)
    notes = []
    got = load_cache_for(path, ball_scene, note=notes.append)
    assert got.brick_counts() == load_brickmap(path).brick_counts()
    assert len(notes) == 1 and "cannot tell" in notes[0]


def test_rate_override_is_compared_as_baked(ball_scene):
    bm = bake_scene(ball_scene, rate=0.08).brickmap
    assert not check_cache(bm, ball_scene, "x", note=lambda _: None).stale
    ball_scene.rate = 0.03  # the file's rate changed; the --rate bake did not read it
    assert not check_cache(bm, ball_scene, "x", note=lambda _: None).stale
    bm2 = bake_scene(ball_scene).brickmap
    ball_scene.rate = 0.04
    with pytest.raises(BakeError, match="stale cache.*settings"):
        check_cache(bm2, ball_scene, "x", note=lambda _: None)


def _usd_set(folder):
    """root.usda: a sublayer geo.usda (a textured floor and a ball referenced from
    ball.usda) under a distant light and a camera."""
    from pxr import Gf, Usd, UsdGeom, UsdLux

    from tests.test_usd import add_material, add_mesh  # here: that module needs pxr

    Image.new("RGB", (4, 4), (200, 120, 60)).save(folder / "tile.png")
    ball = Usd.Stage.CreateNew(str(folder / "ball.usda"))
    ball.SetDefaultPrim(UsdGeom.Xform.Define(ball, "/ball").GetPrim())
    m = add_mesh(ball, "/ball/geo", sphere(radius=0.4, subdivisions=8))
    UsdGeom.Xformable(m).AddTranslateOp().Set(Gf.Vec3d(0.0, 0.0, 0.0))
    ball.GetRootLayer().Save()
    geo = Usd.Stage.CreateNew(str(folder / "geo.usda"))
    floor = add_mesh(geo, "/set/floor", plane(width=3.0, depth=3.0, subdivisions=2))
    add_material(geo, "/set/tile", None, 0.0, 0.2, texture="tile.png", bind=[floor.GetPrim()])
    prim = geo.DefinePrim("/set/ball", "Xform")
    prim.GetReferences().AddReference("ball.usda")
    UsdGeom.Xformable(prim).AddTranslateOp().Set(Gf.Vec3d(0.0, 0.5, 0.0))
    geo.GetRootLayer().Save()
    root = Usd.Stage.CreateNew(str(folder / "root.usda"))
    root.GetRootLayer().subLayerPaths.append("geo.usda")
    sun = UsdLux.DistantLight.Define(root, "/set/sun")
    sun.CreateIntensityAttr(2.0)
    UsdGeom.Xformable(sun).AddRotateXOp().Set(-60.0)
    cam = UsdGeom.Camera.Define(root, "/set/cam")
    UsdGeom.Xformable(cam).AddTranslateOp().Set(Gf.Vec3d(0.0, 1.0, 4.0))
    root.GetRootLayer().Save()
    return folder / "root.usda"


def test_editing_a_file_the_stage_references_makes_the_cache_stale(tmp_path, capsys):
    """The sublayer, the referenced file and the texture are read by content through the
    composed stage: an edit in any of them is caught, an undo makes the cache current."""
    pytest.importorskip("pxr")
    scene = _usd_set(tmp_path)
    cache = tmp_path / "set.rcache"
    assert bake_main([str(scene), "-o", str(cache), "--rate", "0.1", "--need", "all"]) == 0
    render = ["render", str(scene), "--method", "cache", "--samples", "2", "--cache",
              str(cache), "--size", "16x9", "-o", str(tmp_path / "r.png")]
    assert preview_main(render) == 0
    capsys.readouterr()

    def retouch(name, old, new):
        path = tmp_path / name
        text = path.read_text()
        assert old in text
        path.write_text(text.replace(old, new))

    png = (tmp_path / "tile.png").read_bytes()
    edits = [  # (edit, undo, the part named stale)
        (lambda: retouch("geo.usda", "xformOp:translate = (0, 0.5, 0)",
                         "xformOp:translate = (0, 0.6, 0)"),
         lambda: retouch("geo.usda", "xformOp:translate = (0, 0.6, 0)",
                         "xformOp:translate = (0, 0.5, 0)"), "object /set/ball/geo"),
        (lambda: retouch("ball.usda", "translate = (0, 0, 0)", "translate = (0.1, 0, 0)"),
         lambda: retouch("ball.usda", "translate = (0.1, 0, 0)", "translate = (0, 0, 0)"),
         "object /set/ball/geo"),
        (lambda: Image.new("RGB", (4, 4), (10, 200, 60)).save(tmp_path / "tile.png"),
         lambda: (tmp_path / "tile.png").write_bytes(png), "material /set/floor"),
    ]
    for edit, undo, part in edits:
        edit()
        assert preview_main(render) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "stale cache" in err and part in err, err
        undo()
        assert preview_main(render) == 0, capsys.readouterr().err
        capsys.readouterr()
