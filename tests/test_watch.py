"""`preview watch`: each save redoes only what its edit needs, and ends where a fresh bake of
the edited scene ends. Driven as a user drives it: a process watching a copied scene, saves
made the way editors make them (a new file renamed over the old one)."""

from __future__ import annotations

import copy
import json
import os
import queue
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import tomli_w

from bake.pipeline.bakery import bake_scene
from bake.scene.load import scene_from_dict
from preview.images import read_exr
from preview.reflect import Context, render
from tests.conftest import ball_on_floor

SIZE, SAMPLES = (48, 27), 4


def _save(path: Path, d: dict):
    tmp = path.with_name(path.name + ".swp")
    tmp.write_text(tomli_w.dumps(d))
    os.replace(tmp, path)  # as vim and sed -i save


def _fresh(d, mesh_dir):
    """A fresh bake and render of the scene dict, as watch renders it."""
    scene = scene_from_dict(copy.deepcopy(d), mesh_dir / "scene.toml")
    ctx = Context.build(scene)
    bm = bake_scene(scene, geometry=ctx.visible).brickmap  # uniform, as watch bakes
    return render(ctx, "cache", SAMPLES, brickmap=bm, size=SIZE, seed=0).image


class _Lines:
    def __init__(self, proc):
        self.q = queue.Queue()
        threading.Thread(target=lambda: [self.q.put(x) for x in proc.stdout], daemon=True).start()

    def next(self, timeout=120):
        return json.loads(self.q.get(timeout=timeout))


def test_watch_redoes_only_what_each_save_needs(mesh_dir):
    scene_file = mesh_dir / "scene.toml"
    d = ball_on_floor(mesh_dir)
    _save(scene_file, d)
    out = mesh_dir / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "preview.cli", "watch", str(scene_file), "-o", str(out),
         "--size", f"{SIZE[0]}x{SIZE[1]}", "--samples", str(SAMPLES), "--json",
         "--max-updates", "5"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = _Lines(proc)
    try:
        first = lines.next(timeout=240)
        assert first["change"] == "initial" and first["rebaked"] == "all"
        image = Path(first["image"])
        assert image.is_file() and Path(first["cache"]).is_file()

        # a reflector's lobe: nothing the cache holds
        d["materials"]["floor"]["cone"] = 22.0
        _save(scene_file, d)
        u = lines.next()
        assert u["change"] == "render" and u["rebaked"] == [] and u["seconds_bake"] == 0

        # a reflected object's colour: that object alone, equal to a fresh bake
        d["materials"]["ball"]["color"] = [0.1, 0.8, 0.2]
        _save(scene_file, d)
        u = lines.next()
        assert u["change"] == "material" and u["rebaked"] == ["ball"] and u["seconds_bake"] > 0
        got = read_exr(image.with_suffix(".exr"))
        want = _fresh(d, mesh_dir)
        assert float(np.sqrt(np.mean((got - want) ** 2))) <= 1e-3
        kept = image.read_bytes()

        # a broken save: one line, the last good image stays
        scene_file.write_text(tomli_w.dumps(d) + "\nbroken = [\n")
        u = lines.next()
        assert u["change"] == "error" and "not valid TOML" in u["error"]
        assert image.read_bytes() == kept

        # a fixed save that moves the ball: a full bake, equal to a fresh one
        d["objects"][1]["transform"]["translate"] = [0.3, 0.5, 0.0]
        _save(scene_file, d)
        u = lines.next()
        assert u["change"] == "rebake" and u["rebaked"] == "all"
        got = read_exr(image.with_suffix(".exr"))
        assert float(np.sqrt(np.mean((got - _fresh(d, mesh_dir)) ** 2))) <= 1e-3
        assert proc.wait(timeout=60) == 0
    finally:
        proc.kill()
    err = proc.stderr.read()
    assert "Traceback" not in err and err.count("error:") == 1
    leftovers = [p.name for p in out.iterdir() if p.name.startswith(".") or ".tmp" in p.name]
    assert not leftovers  # nothing half-written


def test_a_reflector_edit_shows_a_coarse_frame_first_then_the_full_render(mesh_dir):
    """After a save the session hands over a coarse frame (half size, one sample, over the
    camera pass it kept) before the final one; the final equals a fresh full render of the
    edited scene, the coarse a fresh render at the coarse size and sample count."""
    from PIL import Image

    from preview.images import to_png_bytes_array
    from preview.watch import COARSE_SAMPLES, LookdevSession, coarse_size

    scene_file = mesh_dir / "scene.toml"
    d = ball_on_floor(mesh_dir)
    _save(scene_file, d)
    session = LookdevSession(scene_file, mesh_dir / "out", None, size=SIZE, samples=SAMPLES)
    session.initial()
    before = read_exr(session.image_path.with_suffix(".exr"))
    d["materials"]["floor"]["cone"] = 25.0
    _save(scene_file, d)
    frames = []
    u = session.update(on_frame=frames.append)
    assert u.change == "render" and [f.final for f in frames] == [False, True]
    coarse, final = frames[0].render, frames[1].render
    small = coarse_size(SIZE)
    assert coarse.image.shape[:2] == small[::-1] and coarse.stats["samples"] == COARSE_SAMPLES
    assert coarse.stats["camera_pass_reused"] and final.stats["camera_pass_reused"]
    scene = scene_from_dict(copy.deepcopy(d), scene_file)
    ctx = Context.build(scene)
    bm = bake_scene(scene, geometry=ctx.visible).brickmap
    want = render(ctx, "cache", SAMPLES, brickmap=bm, size=SIZE, seed=0).image
    assert float(np.sqrt(np.mean((final.image - want) ** 2))) <= 1e-6
    want_coarse = render(ctx, "cache", COARSE_SAMPLES, brickmap=bm, size=small, seed=0).image
    assert float(np.sqrt(np.mean((coarse.image - want_coarse) ** 2))) <= 1e-6
    assert np.abs(want - before).max() > 1e-3  # the edit shows (the test could tell)
    # on disk the final frame replaced the coarse one
    png = np.asarray(Image.open(u.image).convert("RGB"))
    assert np.array_equal(png, to_png_bytes_array(want))


def test_a_toml_over_a_usd_stage_watches_the_stage_too():
    from preview.watch import referenced_files

    assets = Path(__file__).resolve().parents[1] / "assets"
    watched = referenced_files(assets / "potato_usd.toml")
    assert watched == [(assets / "potato_usd.toml").resolve(), (assets / "potato.usda").resolve()]
