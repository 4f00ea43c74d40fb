"""The viewer's hot reload and panel edits (preview/viewer/hot_reload.py, edits.py): saves of
the scene file and panel edits go through the lookdev loop's one rule, and what the viewer
then draws equals a fresh viewer of a fresh bake of the edited scene; a broken save keeps
the last good frame and shows its one line; "save" writes the edit keeping the file's
comments. Offscreen through EGL (the code the window runs each frame), then once in the
window under Xvfb."""

from __future__ import annotations

import copy
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from test_viewer import ROOT, _settings

from bake.pipeline.bakery import bake_scene
from bake.scene.load import load_scene
from tests.conftest import ball_on_floor

SIZE = (96, 54)
COMMENT = "# the artist's note: keep me\n"


def _write(path: Path, d: dict):
    """The scene as an artist's file: a comment on top and one after the floor's cone."""
    text = COMMENT + re.sub(r"^(cone = [0-9.]+)$", r"\1  # soft", tomli_w.dumps(d),
                            flags=re.M)
    tmp = path.with_name(path.name + ".swp")
    tmp.write_text(text)
    os.replace(tmp, path)  # as editors save


def _next_change(hot, renderer, timeout=180):
    deadline = time.time() + timeout
    while time.time() < deadline:
        change = hot.poll(renderer)
        if change is not None:
            return change
        time.sleep(0.05)
    pytest.fail("no reload arrived")


def _fresh_shots(gl, path, modes):
    """Shots of a fresh viewer on a fresh (uniform) bake of the scene file."""
    from preview.viewer.renderer import Renderer

    scene = load_scene(path)
    r = Renderer(gl, scene, bake_scene(scene).brickmap)
    return {m: r.shot(_settings(mode=m, **kw), SIZE) for m, kw in modes.items()}


MODES = {"beauty": {}, "cache": {"level": None}, "reflections": {}}


def _shots(renderer):
    return {m: renderer.shot(_settings(mode=m, **kw), SIZE) for m, kw in MODES.items()}


def _assert_same(got, want, what):
    for m in want:
        worst = int(np.abs(got[m].astype(int) - want[m].astype(int)).max())
        assert worst <= 1, f"{what}: {m} frame differs from a fresh viewer's by {worst}"


def test_saves_and_panel_edits_reload_as_a_fresh_viewer_would_draw(gl, mesh_dir):
    from preview.viewer.edits import LightEditor, MaterialEditor, Save
    from preview.viewer.hot_reload import HotReload
    from preview.viewer.renderer import Renderer
    from preview.watch import LookdevSession, SceneWatcher

    path = mesh_dir / "scene.toml"
    d = ball_on_floor(mesh_dir)
    _write(path, d)
    watcher = SceneWatcher(path)
    session = LookdevSession(path)
    session.start()
    hot = HotReload(session, watcher)
    try:
        r = Renderer(gl, session.scene, session.bake.brickmap)
        before = _shots(r)

        # a save of a reflected object's colour: that object re-shaded, drawn as fresh
        d["materials"]["ball"]["color"] = [0.1, 0.8, 0.2]
        _write(path, d)
        change = _next_change(hot, r)
        assert change.change == "material" and change.rebaked == ["ball"]
        now = _shots(r)
        _assert_same(now, _fresh_shots(gl, path, MODES), "after the colour save")
        assert np.abs(now["beauty"].astype(int) - before["beauty"]).max() > 10

        # a broken save: the last good frame stays, its one line is shown
        path.write_text(path.read_text() + "\nbroken = [\n")
        change = _next_change(hot, r)
        assert change.change == "error"
        assert hot.status.startswith("error: ") and "not valid TOML" in hot.status
        assert "\n" not in hot.status
        for m, img in _shots(r).items():
            assert np.array_equal(img, now[m]), m

        # the next good save resumes: a reflector's cone, re-rendered over the same bake
        d["materials"]["floor"]["cone"] = 30.0
        _write(path, d)
        change = _next_change(hot, r)
        assert change.change == "render" and change.rebaked == []
        assert not hot.status.startswith("error")
        _assert_same(_shots(r), _fresh_shots(gl, path, MODES), "after the cone save")

        # a panel edit (unsaved): applied by the same rule, drawn as the edited file would be
        assert MaterialEditor().set(hot, "ball", {"color": np.float32([0.9, 0.9, 0.1])})
        change = _next_change(hot, r)
        assert change.change == "material" and change.rebaked == ["ball"]
        assert "0.9, 0.9, 0.1" not in path.read_text()  # not saved yet
        edited = mesh_dir / "edited.toml"
        edited.write_text(hot.text)
        _assert_same(_shots(r), _fresh_shots(gl, edited, MODES), "after the panel edit")

        # save: the file holds the edit and keeps its comments; its reload re-renders only
        assert Save.unsaved(hot)
        Save.save(hot)
        text = path.read_text()
        assert text.startswith(COMMENT) and "cone = 30.0  # soft" in text
        assert load_scene(path).materials["ball"].color.tolist() == [0.9, 0.9, 0.1]
        change = _next_change(hot, r)
        assert change.change == "render" and change.rebaked == [] and not Save.unsaved(hot)

        # a light from the panel: a rebake
        assert LightEditor().set(hot, "lights[0]", {"intensity": 2.5})
        change = _next_change(hot, r)
        assert change.change == "rebake" and change.rebaked == "all"
        assert hot.session.scene.lights[0].intensity == 2.5

        # an object the file cannot hold an edit for: refused in one line, nothing reloads
        assert not MaterialEditor().set(hot, "nothing", {"diffuse": 0.5})
        assert hot.status.startswith("cannot edit: ") and "\n" not in hot.status
    finally:
        hot.close()


# The window, under Xvfb ---------------------------------------------------------------------
SCRIPT = r'''
import json, os, sys, time
from pathlib import Path
import numpy as np
from preview.viewer.app import scripted
from preview.viewer.commands import start_hot_reload
from preview.viewer.edits import MaterialEditor, Save
from bake.scene.load import load_scene
from preview.scene_edits import edit_material

path, out = Path(sys.argv[1]), Path(sys.argv[2])
hot = start_hot_reload(path, load_scene(path), quiet=True)
log = {"changes": [], "status": []}
state = {"step": 0, "t": time.time()}

def shot(app, name):
    app._screenshot(out / f"{name}.png")

def script(app):
    s = state
    if app.hot.loads != len(log["changes"]):
        log["changes"].append(app.hot.loads)
        log["status"].append(app.hot.status)
    if s["step"] == 0 and app.frames >= 3:  # a save from an editor
        shot(app, "before")
        text = edit_material(path.read_text(), "ball", {"color": [0.1, 0.8, 0.1]})
        tmp = path.with_name("scene.toml.swp"); tmp.write_text(text); os.replace(tmp, path)
        s["step"] = 1
    elif s["step"] == 1 and app.hot.loads == 1:  # a broken save
        path.write_text(path.read_text() + "\nbroken = [\n")
        s["step"] = 2
    elif s["step"] == 2 and app.hot.status.startswith("error"):
        log["error_shown"] = app.hot.status
        shot(app, "broken")
        MaterialEditor().set(app.hot, "ball", {"color": [0.1, 0.1, 0.9]})  # the panel's edit
        s["step"] = 3
    elif s["step"] == 3 and app.hot.loads == 2:
        Save.save(app.hot)
        s["step"] = 4
    elif s["step"] == 4 and app.hot.loads == 3:
        shot(app, "after")
        s["step"] = 5
    if s["step"] == 5 or time.time() - s["t"] > 150:
        (out / "log.json").write_text(json.dumps(log))
        return False
    return True

scripted(hot, script, mode="beauty", size=(960, 540))
'''


def test_window_hot_reload_and_panel_save_under_xvfb(mesh_dir):
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("Xvfb is not installed (Debian package `xvfb`): the windowed path is "
                    "untested here")
    path = mesh_dir / "scene.toml"
    d = ball_on_floor(mesh_dir)
    _write(path, copy.deepcopy(d))
    display = f":{140 + os.getpid() % 50}"
    server = subprocess.Popen([xvfb, display, "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        env = dict(os.environ, DISPLAY=display)
        run = subprocess.run([sys.executable, "-c", SCRIPT, str(path), str(mesh_dir)], env=env,
                             capture_output=True, text=True, timeout=240, cwd=ROOT)
        assert run.returncode == 0, run.stdout + run.stderr
    finally:
        server.terminate()
        server.wait(timeout=10)
    from PIL import Image

    log = json.loads((mesh_dir / "log.json").read_text())
    assert "error_shown" in log and "not valid TOML" in log["error_shown"], log
    assert log["changes"] == [1, 2, 3], log  # the save, the panel edit, the saved file
    assert log["status"][0].startswith("reloaded: re-shaded ball")
    assert log["status"][2].startswith("reloaded: re-rendered")
    text = path.read_text()
    assert text.startswith(COMMENT) and "cone = 15.0  # soft" in text
    assert load_scene(path).materials["ball"].color.tolist() == [0.1, 0.1, 0.9]
    # right of the panel (imgui's ~260 px), where the ball is: orange, then green with the
    # save (kept through the broken one), then blue with the panel's edit, saved
    img = {k: np.asarray(Image.open(mesh_dir / f"{k}.png").convert("RGB"))[:, 300:].astype(int)
           for k in ("before", "broken", "after")}

    def dominant(k, c):
        other = np.delete(img[k], c, axis=2).max(axis=2)
        return int((img[k][..., c] - other > 60).sum())

    assert dominant("before", 0) > 500 and dominant("before", 1) + dominant("before", 2) < 50
    assert dominant("broken", 1) > 500 and dominant("broken", 0) < 50
    assert dominant("after", 2) > 500 and dominant("after", 1) < 50
