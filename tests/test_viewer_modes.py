"""The viewer's mode registry and keymap (preview/viewer/modes.py): every consumer reads
the registry (a mode added to it is checked, offered by `--mode` and drawn), side-by-side's
window size inverts its frame size, and the keymap's keys exist, are documented by the help
made from it and do to the settings what their help line says."""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np
import pytest
from moderngl_window.context.base import BaseKeys
from test_viewer import POTATO, _settings

from bake.scene.load import load_scene
from preview.viewer import commands
from preview.viewer.app import ViewerWindow
from preview.viewer.modes import (
    CACHE_READS,
    CHANNELS,
    KEY_ACTIONS,
    KEY_NAMES,
    KEYMAP,
    MOUSE_HELP,
    REGISTRY,
    SHORTCUTS,
    VOXEL_CHOICES,
    Mode,
    Settings,
    glyph,
    help_lines,
    key_action,
    key_codes,
)
from preview.viewer.renderer import Renderer


# The registry -----------------------------------------------------------------------------
class Silhouette(Mode):
    """A mode a test adds: the shaded scene with nothing over it."""

    name = "silhouette"

    def surface(self, settings):
        return "beauty"


def _mode_choices(sub_name):
    parser = argparse.ArgumentParser()
    commands.register(parser.add_subparsers(dest="command"))
    sub = parser._subparsers._group_actions[0].choices[sub_name]
    return next(a.choices for a in sub._actions if "--mode" in a.option_strings)


def test_the_modes_are_the_registry():
    assert list(REGISTRY) == ["beauty", "cache", "bricks", "spheres", "side-by-side",
                              "reflections"]
    assert all(name == mode.name for name, mode in REGISTRY.items())
    for name in REGISTRY:
        Settings(mode=name).check()
    with pytest.raises(ValueError, match="side-by-side"):
        Settings(mode="wireframe").check()
    assert tuple(_mode_choices("shot")) == tuple(REGISTRY) == tuple(_mode_choices("view"))


def test_a_mode_added_to_the_registry_is_checked_offered_and_drawn(gl, monkeypatch):
    monkeypatch.setitem(REGISTRY, Silhouette.name, Silhouette())
    Settings(mode="silhouette").check()
    assert "silhouette" in _mode_choices("shot")
    r = Renderer(gl, load_scene(POTATO))  # no cache: the cache surfaces would be beauty too
    size = (64, 36)
    shot = r.shot(_settings(mode="silhouette"), size)
    assert r.direct(_settings(mode="silhouette"))  # opaque, by Mode's default
    assert np.array_equal(shot, r.shot(_settings(mode="beauty"), size))
    assert r.hud_lines(_settings(mode="silhouette")) == ["mode silhouette"]


@pytest.mark.parametrize("window", [(1280, 720), (641, 383), (2, 10)])
def test_side_by_side_fills_the_window(window):
    mode = REGISTRY["side-by-side"]
    size = mode.size_to_fill(window)
    frame = mode.frame_size(size)
    assert min(size) >= 1
    if min(window) > 3 * 22:  # room for a panel under the captions
        assert frame[0] <= window[0] < frame[0] + 3 and frame[1] == window[1]
    assert REGISTRY["cache"].size_to_fill(window) == REGISTRY["cache"].frame_size(window)


# The keymap -------------------------------------------------------------------------------
def test_every_key_exists_has_an_action_and_a_help_line():
    assert KEY_NAMES and all(hasattr(BaseKeys, name) for name in KEY_NAMES), KEY_NAMES
    lines = help_lines()
    assert len(lines) == len(KEYMAP) + len(MOUSE_HELP)
    for binding, line in zip(KEYMAP, lines, strict=False):
        assert binding.help and binding.actions
        assert all(callable(a) for a in binding.actions.values())
        assert line.split() == [*binding.keys_label.split(), *binding.help.split()]
        shown = line[:32].strip()
        keys = list(binding.actions)
        # The label names the keys it handles (a range by its ends).
        assert shown.startswith(glyph(keys[0])) and shown.endswith(glyph(keys[-1])), shown
    assert sum(len(b.actions) for b in KEYMAP) == len(KEY_ACTIONS)  # no key bound twice
    assert set(SHORTCUTS) >= {"v", "o", "s", "9 / 0", "e / E", f"1..{len(REGISTRY)}", "Esc"}
    assert SHORTCUTS["click (spheres mode)"] == REGISTRY["spheres"].click_help


class App(SimpleNamespace):
    """What the keymap's actions may use of the window, recording its calls."""

    def __init__(self, brickmap=None, kernel="footprint"):
        super().__init__(brickmap=brickmap, scene=SimpleNamespace(kernel=kernel), calls=[])

    def reset_camera(self):
        self.calls.append("reset_camera")

    def toggle_help(self):
        self.calls.append("toggle_help")

    def quit(self):
        self.calls.append("quit")


def press(settings, app, key, shift=False):
    key_action(key, shift)(settings, app)
    settings.check()  # every key leaves valid settings
    return settings


def test_keys_do_what_their_help_says():
    bm = SimpleNamespace(depth=3, origin=np.array([-1.0, 0.0, 2.0]), size=4.0)
    app, s = App(bm), Settings()
    for i, name in enumerate(REGISTRY):  # 1..n: the modes in registry order
        assert press(s, app, f"NUMBER_{i + 1}").mode == name
    assert [press(s, app, "RIGHT_BRACKET").level for _ in range(5)] == [0, 1, 2, 3, 3]
    assert [press(s, app, "LEFT_BRACKET").level for _ in range(4)] == [2, 1, 0, 0]
    assert press(s, app, "A").level is None
    assert press(s, app, "LEFT_BRACKET").level == bm.depth - 1  # from all levels: finest - 1
    assert [press(s, app, "C").channel for _ in CHANNELS] == [*CHANNELS[1:], CHANNELS[0]]
    assert press(s, app, "C", shift=True).channel == CHANNELS[1]  # shift: the same key
    assert [press(s, app, "L").cache_read for _ in CACHE_READS] == ["lattice", "auto", "exact"]
    assert press(s, app, "E").exposure == -0.5
    assert press(s, app, "E", shift=True).exposure == 0.0
    assert [press(s, app, "MINUS").cone, press(s, app, "EQUAL").cone] == [9.0, 10.0]
    assert [press(s, app, "COMMA").samples, press(s, app, "PERIOD").samples] == [8, 16]
    assert press(s, app, "K").kernel == "paper" and press(s, app, "K").kernel == "footprint"
    assert press(Settings(), App(kernel="paper"), "K").kernel == "footprint"
    assert press(s, app, "B").over == "beauty" and press(s, app, "B").over == "cache"
    assert press(s, app, "O").outlines is False and press(s, app, "O").outlines is True
    assert [press(s, app, "V").voxel_color for _ in VOXEL_CHOICES] == [*VOXEL_CHOICES[1:],
                                                                       None]
    # s: off, along x, y, z, off, each through the root cube's middle, thickness kept.
    slices = [press(s, app, "S").slice for _ in range(4)]
    assert [x and x[0] for x in slices] == [0, 1, 2, None]
    assert slices[1] == (1, bm.origin[1] + bm.size / 2, bm.size / 8)
    assert press(s, app, "NUMBER_0").slice is None  # no slab: nothing to move
    press(s, app, "S")
    assert press(s, app, "NUMBER_0").slice == (0, 1.0 + 0.25, 0.5)
    assert press(s, app, "NUMBER_9").slice == (0, 1.0, 0.5)
    assert press(Settings(), App(), "S").slice is None  # no cache, no slab
    for key, call in (("R", "reset_camera"), ("H", "toggle_help"), ("ESCAPE", "quit")):
        press(s, app, key)
        assert app.calls[-1] == call
    assert key_action("F5") is None and key_action(None) is None


def test_the_window_runs_the_keymap_and_prints_its_help(capsys):
    keys = SimpleNamespace(**{name: f"code-{name}" for name in KEY_NAMES},
                           ACTION_PRESS="press")
    io = SimpleNamespace(want_capture_keyboard=False)
    win = App(SimpleNamespace(depth=2))
    win.settings = Settings()
    win.show_help = False
    win.wnd = SimpleNamespace(keys=keys)
    win.imgui = SimpleNamespace(key_event=lambda *a: None)
    win.imgui_mod = SimpleNamespace(get_io=lambda: io)
    win.key_names = key_codes(keys)
    plain, shift = SimpleNamespace(shift=False), SimpleNamespace(shift=True)
    ViewerWindow.on_key_event(win, "code-NUMBER_3", "press", plain)
    ViewerWindow.on_key_event(win, "code-E", "press", shift)
    ViewerWindow.on_key_event(win, "code-C", "release", plain)  # releases do nothing
    ViewerWindow.on_key_event(win, "code-unbound", "press", plain)
    assert (win.settings.mode, win.settings.exposure, win.settings.channel) == (
        "bricks", 0.5, "rgb")
    io.want_capture_keyboard = True  # typing into a widget
    ViewerWindow.on_key_event(win, "code-NUMBER_1", "press", plain)
    assert win.settings.mode == "bricks"
    ViewerWindow.toggle_help(win)
    assert win.show_help and capsys.readouterr().out.splitlines() == help_lines()


def test_the_moving_frame_drops_per_fragment_detail(gl):
    """While the camera moves (`Renderer.moving`, the window's drag) beauty surfaces, in the
    beauty and reflections modes alike, are drawn without per-fragment textures and bump
    (`Renderer.fragment_detail`): the frame is the still frame with `fragment_detail` off,
    a different frame key (the still frame is drawn again once the camera stops), and
    `moving_detail` keeps the detail while moving."""
    scene = load_scene(POTATO.parent / "kitchen.toml")  # textures and dents
    r = Renderer(gl, scene)
    size = (96, 54)
    for mode in ("beauty", "reflections"):
        s = _settings(mode=mode)
        frames, keys = {}, {}
        for moving, detail, moving_detail in ((False, True, False), (True, True, False),
                                              (False, False, False), (True, True, True)):
            r.moving = moving
            s.fragment_detail, s.moving_detail = detail, moving_detail
            keys[moving, detail, moving_detail] = r.frame_key(s, size)
            r.draw(s, size)
            frames[moving, detail, moving_detail] = r.read_linear()
        r.moving = False
        np.testing.assert_array_equal(frames[True, True, False], frames[False, False, False])
        np.testing.assert_array_equal(frames[True, True, True], frames[False, True, False])
        assert np.abs(frames[True, True, False] - frames[False, True, False]).max() > 0.01
        assert keys[True, True, False] != keys[False, True, False]
