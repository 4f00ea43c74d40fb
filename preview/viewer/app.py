"""`preview view`: the moderngl-window application with an imgui-bundle panel.

Each frame is `Renderer.draw` + `Renderer.present` into the window's framebuffer: the same
code `preview shot` runs into an offscreen one. Side-by-side comparisons run in a worker
thread (`sidebyside.Progressive`) and refine while the window keeps drawing.

With hot reload (`hot_reload.HotReload`, the default of `preview view`), each frame first
takes a finished reload (a save, or a panel edit: `edits`) into the renderer; the panel shows
the editors and the last reload's line (the error of a broken save, over the last good
scene), and the side-by-side restarts on the new scene, coarse first, then refining.

What differs between modes (their widgets, panel lines, clicks, the state a frame needs)
is asked of the mode (`modes.REGISTRY`); what a key does is looked up in `modes.KEYMAP`,
the table the `h` help is printed from.
"""

from __future__ import annotations

import time

import moderngl_window as mglw
import numpy as np

from bake.pipeline.bakery import bake_scene
from bake.scene.load import load_scene
from preview.images import write_png_bytes
from preview.reflect import Context
from preview.viewer import edits
from preview.viewer.modes import (
    CACHE_READS,
    CHANNELS,
    KERNELS,
    REGISTRY,
    Settings,
    counts_text,
    help_lines,
    key_action,
    key_codes,
)
from preview.viewer.modes import default_slice as default_slice  # (still importable here)
from preview.viewer.offscreen import ViewerError
from preview.viewer.probe import probe_pixel
from preview.viewer.renderer import Renderer
from preview.viewer.sidebyside import Progressive

STILL_AFTER = 0.3  # seconds without camera motion before "auto" draws the exact cache read
IDLE_SLEEP = 0.01  # seconds a frame that changed nothing yields (to the side-by-side worker)


class ViewerWindow(mglw.WindowConfig):
    gl_version = (4, 3)
    title = "preview view"
    window_size = (1280, 720)
    aspect_ratio = None
    vsync = False
    resizable = True
    # Set by `run` before the window opens.
    scene = None
    brickmap = None
    initial = None
    smoke = None  # (screenshot path, frames, orbit) for the test: draw, screenshot, close
    hot_reload = None  # hot_reload.HotReload of the scene, or None (no reload)
    script = None  # script(app) -> bool, run each frame until False (`scripted`: tests)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from imgui_bundle import imgui
        from moderngl_window.integrations.imgui_bundle import ModernglWindowRenderer


        self.imgui_mod = imgui
        imgui.create_context()
        self.imgui = ModernglWindowRenderer(self.wnd)
        self.settings = self.initial or Settings()
        self.settings.hud = False
        self.renderer = Renderer(self.ctx, self.scene, self.brickmap)
        # The backend's key codes -> the keymap's key names.
        self.key_names = key_codes(self.wnd.keys)
        # Still at start (the exact read); each frame prefetches the lattice for the current
        # read in a worker thread (`on_render`), so a drag finds it ready.
        self.last_view = self._view_key()
        self.last_motion = -STILL_AFTER
        self.hot = self.hot_reload
        self.editors = edits.editors()
        self.reflect_ctx = (self.hot.session.ctx if self.hot is not None
                            else Context.build(self.scene))
        self.progressive = None
        self.progressive_key = None
        self.show_help = False
        self.frames = 0
        self.frame_ms = []
        self.status = ""

    # Side-by-side and probes ------------------------------------------------------------
    def update_comparison(self, panel):
        """Show the worker's latest comparison of `panel`-sized images (a new worker when
        the panel size or the settings it depends on changed)."""
        s = self.settings
        if self.hot is not None and self.hot.busy.is_set():
            if self.progressive is not None:  # a bake shares the cores (and the map): wait
                self.progressive.cancel()
                self.progressive = self.progressive_key = None
            return
        loads = self.hot.loads if self.hot is not None else 0
        key = (tuple(panel), s.samples, s.cone, s.kernel, s.seed, loads)
        if key != self.progressive_key:
            if self.progressive is not None:
                self.progressive.cancel()
            self.progressive = Progressive(self.reflect_ctx, self.brickmap, s.samples, key[0],
                                           cone_deg=s.cone, kernel=s.kernel, seed=s.seed)
            self.progressive_key = key
        item = self.progressive.latest()
        if isinstance(item, Exception):
            self.status = f"side-by-side failed: {item}"
        elif item is not None:
            self.renderer.comparison = item

    def probe_at(self, x, y):

        w, h = self.wnd.buffer_size
        s = self.settings
        try:
            p = probe_pixel(self.reflect_ctx, (int(x), int(y)), (w, h), s.samples,
                            brickmap=self.brickmap, cone_deg=s.cone, kernel=s.kernel, seed=s.seed)
        except ValueError as e:
            self.status = str(e)
            return
        self.renderer.probe = p if p.hit_surface else None
        self.settings.probe = (int(x), int(y))
        self.status = "" if p.hit_surface else f"pixel {x},{y} is not a reflector"

    # Frame ------------------------------------------------------------------------------
    def _view_key(self):
        """What a drag changes frame after frame: the camera, and the exposure and channel
        (their sliders redraw a direct frame: `Renderer.direct`)."""
        s = self.settings
        return self.renderer.camera.state(), s.exposure, s.channel

    def _track_motion(self, now):
        """The renderer is `moving` while the view changed in the last STILL_AFTER s: the
        cheap lattice read then, the exact read once it stops."""
        view = self._view_key()
        if view != self.last_view:
            self.last_view, self.last_motion = view, now
        self.renderer.moving = now - self.last_motion < STILL_AFTER

    def take_reload(self):
        """A reload finished since the last frame: draw its scene from now on."""
        if self.hot is None or self.hot.poll(self.renderer) is None:
            return
        session = self.hot.session
        self.scene = session.scene
        self.brickmap = session.bake.brickmap if session.bake is not None else None
        self.reflect_ctx = session.ctx

    def on_render(self, time_s, frametime):
        self.take_reload()
        if self.smoke and self.smoke[2]:
            self.renderer.camera.orbit(self.smoke[2], 0.0)
        t0 = time.perf_counter()
        self._track_motion(t0)
        s = self.settings
        if self.brickmap is not None and s.cache_read == "auto":
            # Read the lattice for the current level/radius while still, for the next drag.
            self.renderer.lattice.prefetch(*self.renderer.cache_read_args(s))
        window = self.wnd.buffer_size
        r = self.renderer
        mode = REGISTRY[s.mode]
        size = mode.size_to_fill(window)  # what the mode draws at to fill the window
        before = r.frames_drawn
        mode.before_frame(self)
        if r.direct(s):  # opaque content: drawn encoded, then copied to the screen
            self.wnd.fbo.clear(0.0, 0.0, 0.0, 1.0)
            self.ctx.copy_framebuffer(self.wnd.fbo, r.display(s, size, reuse=True))
            # Drawing and copying bound the renderer's framebuffer: imgui draws into the
            # bound one, so the window's must be bound again (regression test under Xvfb).
            self.wnd.use()
            self.ctx.viewport = (0, 0, *window)
        else:
            r.draw(s, size, reuse=True)
            self.ctx.viewport = (0, 0, *window)
            r.present(self.wnd.fbo, s)
        self._gui()
        self.ctx.finish()
        ms = 1e3 * (time.perf_counter() - t0)
        r.frame_timed(s, ms)  # a moving cone frame's time sets the next one's pixels per cone
        self.frame_ms.append(ms)
        self.frame_ms = self.frame_ms[-60:]
        self.frames += 1
        if r.frames_drawn == before:  # nothing changed: leave the CPU to the worker
            time.sleep(IDLE_SLEEP)
        if self.smoke and self.frames >= self.smoke[1]:
            self._screenshot(self.smoke[0])
            self.wnd.close()
        if self.script is not None and not self.script(self):  # after the frame: it may
            self.wnd.close()  # screenshot what was just drawn

    def _screenshot(self, path):

        w, h = self.wnd.buffer_size
        data = np.frombuffer(self.wnd.fbo.read(components=3, viewport=(0, 0, w, h)), np.uint8)
        write_png_bytes(path, data.reshape(h, w, 3)[::-1].copy())

    def _gui(self):
        imgui = self.imgui_mod
        s = self.settings
        imgui.new_frame()
        imgui.set_next_window_pos((8, 8), imgui.Cond_.first_use_ever)
        imgui.begin("preview")
        names = list(REGISTRY)
        _, m = imgui.combo("mode", names.index(s.mode), names)
        s.mode = names[m]
        mode = REGISTRY[s.mode]
        bm = self.brickmap
        if bm is not None:
            all_levels = s.level is None
            changed, all_levels = imgui.checkbox("all levels / radius read", all_levels)
            if all_levels:
                s.level = None
            else:
                _, lv = imgui.slider_int("level", s.level if s.level is not None else bm.depth,
                                         0, bm.depth)
                s.level = lv
            imgui.text("bricks: " + counts_text(bm.brick_counts()))
            mode.controls(self, imgui)
        cone = s.cone if s.cone is not None else 0.0
        changed, cone = imgui.slider_float("cone (0 = scene)", cone, 0.0, 45.0)
        s.cone = cone if cone > 0 else None
        _, s.samples = imgui.slider_int("samples", s.samples, 1, 256)
        k = KERNELS.index(s.kernel or self.scene.kernel)
        _, k = imgui.combo("kernel", k, list(KERNELS))
        s.kernel = KERNELS[k]
        _, s.exposure = imgui.slider_float("exposure", s.exposure, -6.0, 6.0)
        _, c = imgui.combo("channel", CHANNELS.index(s.channel), list(CHANNELS))
        s.channel = CHANNELS[c]
        if bm is not None:
            _, c = imgui.combo("cache read", CACHE_READS.index(s.cache_read), list(CACHE_READS))
            s.cache_read = CACHE_READS[c]
            if mode.reads_cache:
                lat = self.renderer.lattice
                imgui.text(f"reading: lattice ({lat.n_points} points, {lat.spacing_voxels:.2g} "
                           f"voxel apart)" if self.renderer.uses_lattice(s) and lat.key
                           else "reading: exact (per fragment)")
        if self.frame_ms:
            imgui.text(f"frame {np.median(self.frame_ms):.1f} ms")
        for line in mode.panel_lines(self):
            imgui.text(line)
        for editor in self.editors:
            editor.controls(self, imgui)
        if self.hot is not None and self.hot.status:
            imgui.text_wrapped(self.hot.status)
        if self.status:
            imgui.text(self.status)
        imgui.text("h: shortcuts")
        imgui.end()
        if self.show_help:
            imgui.begin("shortcuts")
            for line in help_lines():
                imgui.text(line)
            imgui.end()
        imgui.render()
        self.imgui.render(imgui.get_draw_data())

    # Input ------------------------------------------------------------------------------
    def on_resize(self, width, height):
        self.imgui.resize(width, height)

    def _wants_mouse(self):
        return self.imgui_mod.get_io().want_capture_mouse

    def on_key_event(self, key, action, modifiers):
        """A key press imgui does not take runs its action in `modes.KEYMAP`."""
        self.imgui.key_event(key, action, modifiers)
        if (action != self.wnd.keys.ACTION_PRESS
                or self.imgui_mod.get_io().want_capture_keyboard):
            return
        act = key_action(self.key_names.get(key), modifiers.shift)
        if act is not None:
            act(self.settings, self)

    # What the keymap's actions call besides the settings.
    def reset_camera(self):
        self.renderer.camera = self.renderer.camera.from_scene(self.scene)

    def toggle_help(self):
        """Show or hide the shortcuts window; print them either way."""
        self.show_help = not self.show_help
        print("\n".join(help_lines()))

    def quit(self):
        self.wnd.close()

    def on_mouse_position_event(self, x, y, dx, dy):
        self.imgui.mouse_position_event(x, y, dx, dy)

    def on_mouse_drag_event(self, x, y, dx, dy):
        self.imgui.mouse_drag_event(x, y, dx, dy)
        if self._wants_mouse():
            return
        cam = self.renderer.camera
        h = max(1, self.wnd.size[1])
        if self.wnd.mouse_states.left:
            cam.orbit(dx * 0.3, dy * 0.3)
        elif self.wnd.mouse_states.right or self.wnd.mouse_states.middle:
            cam.pan(dx / h, dy / h)

    def on_mouse_scroll_event(self, x_offset, y_offset):
        self.imgui.mouse_scroll_event(x_offset, y_offset)
        if not self._wants_mouse():
            self.renderer.camera.zoom(y_offset)

    def on_mouse_press_event(self, x, y, button):
        self.imgui.mouse_press_event(x, y, button)
        if not self._wants_mouse():
            REGISTRY[self.settings.mode].on_click(self, x, y, button)

    def on_mouse_release_event(self, x, y, button):
        self.imgui.mouse_release_event(x, y, button)

    def on_unicode_char_entered(self, char):
        self.imgui.unicode_char_entered(char)

    def on_close(self):
        if self.progressive is not None:
            self.progressive.cancel()
        if self.hot is not None:
            self.hot.close()


def _window_class(scene, brickmap, settings, size, smoke=None, hot=None, script=None):
    attrs = {"scene": scene, "brickmap": brickmap, "initial": settings, "smoke": smoke,
             "hot_reload": hot, "script": staticmethod(script) if script else None}
    if size is not None:
        attrs["window_size"] = tuple(size)
    return type("PreviewWindow", (ViewerWindow,), attrs)


def run(scene, brickmap, settings=None, size=None, backend="pyglet", hot=None):
    """Open the window (blocks until it closes); hot: its `HotReload`, or None."""

    cls = _window_class(scene, brickmap, settings or Settings(), size, hot=hot)
    try:
        mglw.run_window_config(cls, args=["--window", backend])
    except Exception as e:
        if "display" in f"{type(e).__name__} {e}".lower():
            raise ViewerError(f"cannot open a window ({e}): set DISPLAY, or use `preview shot`"
                              " for offscreen frames") from None
        raise


def check_display():
    """A clear error before any work when no window system is reachable (Linux, X11)."""
    import os
    import sys


    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        raise ViewerError("no display to open a window on (DISPLAY is not set): run it in a "
                          "desktop session or under Xvfb (Debian: xvfb), or render frames "
                          "offscreen with `preview shot`")


def smoke(scene_path, screenshot, frames=4, rate=0.02, mode="bricks", size=(640, 360),
          orbit=0.0):
    """Open the window, draw `frames` frames, write a screenshot, close (the Xvfb test).
    orbit: degrees the camera turns each frame (a drag: every frame is redrawn)."""

    scene = load_scene(scene_path)
    bm = bake_scene(scene, rate=rate).brickmap
    settings = Settings(mode=mode, cache_read="auto")  # as `preview view` starts
    cls = _window_class(scene, bm, settings, size, smoke=(str(screenshot), frames, orbit))
    mglw.run_window_config(cls, args=["--window", "pyglet"])


def scripted(hot, script, mode="beauty", size=(640, 360)):
    """Open the window on `hot`'s session (started), run `script(app)` before each frame
    until it returns False, then close (the Xvfb test of hot reload and panel saves)."""

    session = hot.session
    bm = session.bake.brickmap if session.bake is not None else None
    cls = _window_class(session.scene, bm, Settings(mode=mode), size, hot=hot, script=script)
    mglw.run_window_config(cls, args=["--window", "pyglet"])
