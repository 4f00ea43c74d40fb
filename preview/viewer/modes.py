"""What the viewer shows: the modes, the display channels and the settings both the window
and `preview shot` draw from, and the keys the window edits them with.

Each mode is one object in `REGISTRY` (after Polyscope's structures: a thing the viewer
can show draws itself and lists its own controls). It declares what the code around it
asks of a mode: whether its frame may be drawn straight into the display frame (`opaque`),
the frame's size, whether `preview shot` needs a cache for it; and it draws its frame,
lists its HUD lines and panel lines, prepares a shot (a probe, a comparison) and answers
the window's clicks. The renderer, the window and `preview shot` only ask the mode, so a
new mode is one new class in `REGISTRY`: `Settings.check`, the `--mode` choices, the
window's mode menu and its number keys (and their help) all read the registry.

A mode is handed the renderer (`preview.viewer.renderer.Renderer`) and, in the window, the
application (`preview.viewer.app.ViewerWindow`); it imports neither (both import this
module, and so does `overlays`, which is why the slab's range is asked of the renderer).

`KEYMAP` is the one table of the window's keys: each binding's help line and, per key,
the action on the settings (or the window) it runs. `ViewerWindow.on_key_event` looks
keys up in it and `h` prints and shows `help_lines()`, made from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bake.errors import BakeError
from bake.scene.types import KERNELS
from preview.reflect import COMPONENTS, Context
from preview.vct import STEP
from preview.viewer.gpu_vct import MOVING_BUDGET_MS
from preview.viewer.probe import auto_probe, probe_pixel
from preview.viewer.sidebyside import CAPTION_HEIGHT, compare

CHANNELS = ("rgb", "r", "g", "b", "luminance", "coverage")
VOXEL_COLORS = ("radiance", "coverage", "level")  # bricks: what colours the voxel points
VOXEL_CHOICES = ("off",) + VOXEL_COLORS  # the window's menu and `v` key (off: None)
# How cache-coloured surfaces are read: "exact" runs the GLSL brickmap read per fragment;
# "lattice" interpolates reads stored on a display lattice (preview/viewer/lattice.py), the
# window's choice while the camera moves; "auto" is lattice while moving, exact when still.
CACHE_READS = ("auto", "exact", "lattice")
AXES = "xyz"


@dataclass
class Frame:
    """What a mode's `draw` is given: the settings, the size asked for (`size`; one panel
    in side-by-side) and the frame's own (`fsize`, `Mode.frame_size`), the framebuffer,
    bound, with its viewport set, the encoding (None: linear values into the float frame;
    (exposure, channel index): display values, `Renderer.direct`) and the camera's
    view-projection for the frame's aspect."""

    settings: Settings
    size: tuple
    fsize: tuple
    fbo: object
    encoding: tuple | None
    vp: np.ndarray


def default_slice(bm, axis, previous=None):
    """A slab along `axis` through the root cube's middle, as thick as the previous slab (or
    an eighth of the cube)."""
    mid = float(bm.origin[axis]) + 0.5 * bm.size
    if previous is not None:
        return axis, mid, previous[2]
    return axis, mid, bm.size / 8


def counts_text(counts):
    """Bricks per level as the HUD and the panel print them: `L0:1  L1:8 ...`."""
    return "  ".join(f"L{i}:{n}" for i, n in enumerate(counts))


# The modes ------------------------------------------------------------------------------
class Mode:
    """A thing the viewer shows. The defaults are those of a 3D view of the scene: the
    scene's surfaces (`surface`), this mode's overlays over them (`draw_overlays`) and,
    when `Settings.hud`, its HUD lines as text in the frame."""

    name = ""
    needs_cache = True  # `preview shot` loads or bakes a cache for it
    # Every fragment it draws is opaque and written by a program that can encode display
    # values itself (`glsl.ENCODE`), so the frame may skip the float frame and the present
    # pass (`direct`).
    opaque = True
    hud_in_frame = True  # its HUD lines are drawn into the frame when `Settings.hud`
    reads_cache = False  # its surfaces may be cache reads: the window says which read
    click_help = None  # what a click in the window does in this mode (the `h` help)

    def surface(self, settings):
        """What colours the scene's surfaces: "beauty" (shading) or "cache" (the read; the
        renderer falls back to beauty without a brickmap)."""
        return "cache"

    def frame_size(self, size):
        """Pixel size of the frame drawn at `size`."""
        return tuple(size)

    def size_to_fill(self, window):
        """The size to draw at so the frame fills `window` (the inverse of `frame_size`)."""
        return tuple(window)

    def direct(self, settings):
        """Whether the display frame is drawn encoded per fragment, skipping the float frame
        and the present pass (a full-frame pass: ~9 ms at 1280x720 on llvmpipe): only for
        opaque content, where blending in linear or display values cannot differ, so not
        with the HUD's text or the coverage channel (alpha)."""
        return self.opaque and not settings.hud and settings.channel != "coverage"

    def draw(self, r, frame):
        """The frame: the surfaces, then the overlays and the HUD blended over them."""
        r.draw_surfaces(frame, self.surface(frame.settings))
        with r.overlay_pass(frame):
            self.draw_overlays(r, frame)
            if frame.settings.hud and self.hud_in_frame:
                r.draw_text(self.hud_lines(r, frame.settings), 0, frame.fsize[1],
                            frame.fsize[0])

    def draw_overlays(self, r, frame):
        """What this mode draws over the surfaces (nothing)."""

    def hud_lines(self, r, settings):
        """The frame's text labels: the mode's name, then its `status_lines`."""
        return [f"mode {self.name}", *self.status_lines(r, settings)]

    def status_lines(self, r, settings):
        """What this mode reports about what it shows (nothing)."""
        return []

    def frame_key(self, r, settings):
        """What else its frame depends on, beyond `Renderer.frame_key`'s (nothing)."""
        return ()

    # `preview shot` ---------------------------------------------------------------------
    def prepare_shot(self, r, settings, size, report, reflect_ctx=None):
        """Compute what the frame shows besides the cache (a probe, a comparison) on `r`
        and add it to the shot's report; reflect_ctx: a `preview.reflect.Context` of r's
        scene, or None to build one where needed. Raises BakeError for a shot that cannot
        be made."""

    def finish_report(self, r, settings, report):
        """Add what drawing the frame counted to the shot's report."""

    # The window -------------------------------------------------------------------------
    def before_frame(self, app):
        """Bring the window's state up to date before its frame is drawn."""

    def controls(self, app, imgui):
        """This mode's own widgets in the window's panel (drawn when there is a cache)."""

    def panel_lines(self, app):
        """Text lines the window's panel shows for this mode."""
        return []

    def on_click(self, app, x, y, button):
        """A click at window point (x, y) that imgui did not take (`click_help`)."""


def _cache_status(r, settings, own):
    """The cache and bricks modes' status: bricks per level, the mode's own lines, and the
    lattice when the surfaces read it."""
    lines = ["bricks " + counts_text(r.brickmap.brick_counts()), *own]
    if r.uses_lattice(settings) and r.lattice.key is not None:
        lat = r.lattice
        lines.append(f"lattice: {lat.n_points} reads, spacing {lat.spacing_voxels:.2g} voxel")
    return lines


class Beauty(Mode):
    """The scene shaded by its lights (no cache: the reference for the eye), its textures and
    dents per fragment unless `Settings.fragment_detail` is off (the corners' material: a
    cheaper frame on a software rasteriser), or while the camera moves unless
    `Settings.moving_detail` (`Renderer.fragment_detail`)."""

    name = "beauty"
    needs_cache = False
    hud_in_frame = False

    def surface(self, settings):
        return "beauty"

    def controls(self, app, imgui):
        detail_controls(app.settings, imgui)


def detail_controls(s, imgui):
    """The beauty surfaces' per-fragment switches (the beauty and reflections modes' panels):
    `Settings.fragment_detail`, and `Settings.moving_detail` under it."""
    _, s.fragment_detail = imgui.checkbox("textures and bump per fragment", s.fragment_detail)
    if s.fragment_detail:
        _, s.moving_detail = imgui.checkbox("... also while the camera moves", s.moving_detail)


class Cache(Mode):
    """The surfaces coloured by the cache read at each fragment (one level, or the radius
    read)."""

    name = "cache"
    reads_cache = True

    def status_lines(self, r, settings):
        if r.brickmap is None:
            return []
        read = (f"read: level {settings.level}" if settings.level is not None
                else f"read: r = {r.cache_radius(settings):.4g}")
        return _cache_status(r, settings, [read])


class Bricks(Mode):
    """The brickmap's structure over the surfaces (`Settings.over`): one level's brick
    outlines (or all, coloured by level), the voxel centres with weight as points, both
    limited to a slab to see inside."""

    name = "bricks"
    reads_cache = True

    def surface(self, settings):
        return settings.over

    def draw_overlays(self, r, frame):
        if r.outlines is None:
            return
        s = frame.settings
        lvl = r.level(s)
        if s.outlines:
            r.outlines.draw(frame.vp, lvl, s.slice, frame.encoding)
        if s.voxel_color is not None:
            r.voxel_points().draw(frame.vp, lvl, s.voxel_color, s.slice, s.voxel_px,
                                  frame.encoding)

    @staticmethod
    def _shown(settings):
        return "all levels" if settings.level is None else f"level {settings.level}"

    def voxel_line(self, r, settings):
        """How many voxel points are drawn (None: none are)."""
        if settings.voxel_color is None:
            return None
        counts = r.voxel_points().counts
        n = sum(counts) if settings.level is None else counts[r.level(settings)]
        return (f"voxels: {self._shown(settings)}, {n} with weight > 0, "
                f"by {settings.voxel_color}")

    def slice_line(self, r, settings):
        """The slab the outlines and points are limited to (None: no slab)."""
        if settings.slice is None:
            return None
        axis, lo, hi = r.slab_range(settings.slice)
        return f"slice: {lo:.4g} <= {AXES[axis]} <= {hi:.4g}"

    def status_lines(self, r, settings):
        if r.brickmap is None:
            return []
        own = [f"outlines: {self._shown(settings)}"] if settings.outlines else []
        own += [x for x in (self.voxel_line(r, settings), self.slice_line(r, settings)) if x]
        return _cache_status(r, settings, own)

    def finish_report(self, r, settings, report):
        if settings.voxel_color is not None and r.brickmap is not None:
            report["voxel_counts"] = r.voxel_points().counts  # weight > 0, per level
        if settings.slice is not None:
            report["slice"] = list(settings.slice)

    def controls(self, app, imgui):
        """Outlines, voxel points and the slice."""
        s, bm = app.settings, app.brickmap
        _, s.outlines = imgui.checkbox("outlines", s.outlines)
        v = VOXEL_CHOICES.index(s.voxel_color or "off")
        _, v = imgui.combo("voxels", v, list(VOXEL_CHOICES))
        s.voxel_color = None if v == 0 else VOXEL_CHOICES[v]
        if s.voxel_color is not None:
            _, s.voxel_px = imgui.slider_float("voxel px", s.voxel_px, 1.0, 16.0)
        changed, sliced = imgui.checkbox("slice", s.slice is not None)
        if changed:
            s.slice = default_slice(bm, 0) if sliced else None
        if s.slice is not None:
            axis, pos, thickness = s.slice
            _, axis = imgui.combo("slice axis", axis, list(AXES))
            lo = float(bm.origin[axis])
            _, pos = imgui.slider_float("slice position", pos, lo, lo + bm.size, "%.4g")
            _, thickness = imgui.slider_float("slice thickness", thickness,
                                              bm.voxel_size(bm.depth), bm.size, "%.4g",
                                              imgui.SliderFlags_.logarithmic)
            s.slice = (axis, pos, max(thickness, bm.voxel_size(bm.depth) / 8))
        for line in (self.voxel_line(app.renderer, s), self.slice_line(app.renderer, s)):
            if line:
                imgui.text(line)


class Spheres(Mode):
    """One reflector pixel's reflection rays, their hits and the filter sphere of each read
    (h, r and the level) over the surfaces (`Settings.over`)."""

    name = "spheres"
    opaque = False  # the probe's spheres are translucent
    reads_cache = True
    click_help = "probe that pixel"

    def surface(self, settings):
        return settings.over

    def draw_overlays(self, r, frame):
        r.probe_overlay.draw(frame.vp, r.probe)

    def status_lines(self, r, settings):
        p = r.probe
        if p is None:
            return []
        lines = [f"probe {p.pixel}: {int(p.hit.sum())}/{len(p.hit)} rays hit"]
        for row in p.table()[:6]:
            lines.append("  miss" if row.get("miss") else
                         f"  h={row['h']:.4g} r={row['r']:.4g} level={row['level']:.2f}")
        return lines

    def prepare_shot(self, r, settings, size, report, reflect_ctx=None):
        reflect_ctx = reflect_ctx or Context.build(r.scene)
        pixel = settings.probe or auto_probe(reflect_ctx, size)
        if pixel is None:
            raise BakeError("no reflector pixel in view to probe")
        try:
            r.probe = probe_pixel(reflect_ctx, pixel, size, settings.samples,
                                  brickmap=r.brickmap, cone_deg=settings.cone,
                                  kernel=settings.kernel, seed=settings.seed)
        except ValueError as e:
            raise BakeError(str(e)) from None
        if not r.probe.hit_surface:
            raise BakeError(f"--probe {pixel[0]},{pixel[1]} does not see a reflector")
        report["probe"] = {"pixel": list(pixel), "rays": r.probe.table()}

    def before_frame(self, app):
        """A probe set before the window opened (`--probe`) is traced on the first frame."""
        if app.renderer.probe is None and app.settings.probe is not None:
            app.probe_at(*app.settings.probe)

    def panel_lines(self, app):
        return self.status_lines(app.renderer, app.settings)

    def on_click(self, app, x, y, button):
        if button == 1:
            ratio = app.wnd.pixel_ratio
            app.probe_at(x * ratio, y * ratio)


class SideBySide(Mode):
    """Cached | traced | difference images (`preview.reflect.render`'s own), a caption
    under each: three panels of the size asked for, side by side."""

    name = "side-by-side"
    opaque = False  # the panels are float images for the present pass to encode

    def frame_size(self, size):
        return 3 * size[0], size[1] + CAPTION_HEIGHT

    def size_to_fill(self, window):
        w, h = window
        return max(1, w // 3), max(1, h - CAPTION_HEIGHT)

    def draw(self, r, frame):
        frame.fbo.clear(0.0, 0.0, 0.0, 1.0)
        r.draw_panels(frame.size)

    def prepare_shot(self, r, settings, size, report, reflect_ctx=None):
        reflect_ctx = reflect_ctx or Context.build(r.scene)
        r.comparison = compare(reflect_ctx, r.brickmap, settings.samples, size,
                               cone_deg=settings.cone, kernel=settings.kernel,
                               seed=settings.seed)
        report["comparison"] = r.comparison.summary()

    def before_frame(self, app):
        """The window's comparison refines in a worker; show its latest images."""
        app.update_comparison(self.size_to_fill(app.wnd.buffer_size))

    def panel_lines(self, app):
        c = app.renderer.comparison
        if c is None:
            return []
        lines = [f"{'final' if c.final else 'refining'}: s={c.samples}"]
        if app.progressive and app.progressive.first_seconds is not None:
            lines.append(f"first frame after {app.progressive.first_seconds:.2f} s")
        return lines


class Reflections(Mode):
    """The scene shaded as beauty shades it, plus on reflector fragments reflectivity times
    the radiance cone traced through the brickmap along the mirror direction
    (`shaders/vct.glsl`, the copy of `preview.vct.cone_trace`): the cone of the material (or
    `Settings.cone`), marched in steps of `Settings.vct_step` cone diameters, one cone per
    `Settings.vct_scale` squared pixels (`preview view` opens at VIEW_VCT_SCALE); while the
    camera moves, at more pixels per cone while frames run over `Settings.vct_budget_ms`
    (`Renderer.vct_frame`)."""

    name = "reflections"
    opaque = False  # the reflection term is added (blended) in linear values

    def surface(self, settings):
        return "beauty"

    def draw(self, r, frame):
        r.draw_surfaces(frame, "beauty")
        r.draw_reflections(frame)
        with r.overlay_pass(frame):
            if frame.settings.hud:
                r.draw_text(self.hud_lines(r, frame.settings), 0, frame.fsize[1],
                            frame.fsize[0])

    def status_lines(self, r, settings):
        if r.brickmap is None:
            return ["no cache: beauty only"]
        cone = "material cones" if settings.cone is None else f"cone {settings.cone:g} deg"
        scale = r.vct_frame(settings)[0]
        per = "" if scale == 1 else f", 1 cone per {scale}^2 px"
        moving = " (moving)" if scale != settings.vct_scale else ""
        return [f"cone traced: {cone}, step {settings.vct_step:g} diameter{per}{moving}"]

    def frame_key(self, r, settings):
        return r.vct_frame(settings)

    def controls(self, app, imgui):
        """The march's step, in cone diameters, the cone buffer's scale (the still frame's;
        a moving frame over the budget takes more pixels per cone) and the beauty surfaces'
        detail under the term (while moving, by default, the cheap frame)."""
        s = app.settings
        _, s.vct_step = imgui.slider_float("cone step", s.vct_step, 0.1, 2.0, "%.2f")
        _, s.vct_scale = imgui.slider_int("pixels per cone", s.vct_scale, 1, 8)
        _, s.vct_budget_ms = imgui.slider_float("moving frame budget (ms, 0: off)",
                                                s.vct_budget_ms, 0.0, 500.0, "%.0f")
        imgui.text(f"moving: 1 cone per {app.renderer.moving_scale.current(s.vct_scale)}^2 px")
        detail_controls(s, imgui)


VIEW_VCT_SCALE = 4  # `preview view`'s pixels per cone (README, "Cone tracing": frame times)

# Name -> mode, in the order of the window's mode menu, its number keys and `--mode`.
REGISTRY = {m.name: m for m in (Beauty(), Cache(), Bricks(), Spheres(), SideBySide(),
                                 Reflections())}


@dataclass
class Settings:
    mode: str = "beauty"  # a name in REGISTRY
    level: int | None = None  # bricks: that level's outlines (None: all); cache: fixed level
    radius: float | None = None  # cache read radius when level is None (None: finest level)
    cone: float | None = None  # override every cone half-angle (deg)
    samples: int = 16
    kernel: str | None = None  # None: the scene's
    exposure: float = 0.0
    channel: str = "rgb"
    probe: tuple | None = None  # (x, y) pixel for spheres
    over: str = "cache"  # what the bricks/spheres modes draw under their overlay
    hud: bool = True  # text labels in the frame (the window shows them in imgui instead)
    outlines: bool = True  # bricks: draw the brick outlines
    voxel_color: str | None = None  # bricks: voxel centres coloured by VOXEL_COLORS (None: off)
    voxel_px: float = 3.0  # bricks: voxel point size in pixels
    slice: tuple | None = None  # bricks: (axis 0|1|2, position, thickness), world units
    seed: int = 0
    cache_read: str = "exact"  # CACHE_READS; `preview shot` draws the still (exact) frame
    vct_step: float = STEP  # reflections: cone-march step, in cone diameters
    # reflections: one cone per vct_scale x vct_scale pixels, upsampled (1: every pixel)
    vct_scale: int = 1
    # reflections, while the camera moves: pixels per cone rise while frames run over this
    # many ms (gpu_vct.MovingScale; 0: the moving frame keeps vct_scale)
    vct_budget_ms: float = MOVING_BUDGET_MS
    component: str = "all"  # COMPONENTS (preview.reflect); reflections: the term alone or own
    # beauty surfaces: textures and bump per fragment (off: at the triangles' corners)
    fragment_detail: bool = True
    # ... and while the camera moves (off: the corners' until it stops; a window's moving
    # frame, `Renderer.fragment_detail`: shots are still frames)
    moving_detail: bool = False

    def check(self):
        if self.mode not in REGISTRY:
            raise ValueError(f"mode must be one of {tuple(REGISTRY)}, got {self.mode!r}")
        if self.channel not in CHANNELS:
            raise ValueError(f"channel must be one of {CHANNELS}, got {self.channel!r}")
        if self.kernel is not None and self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {KERNELS}, got {self.kernel!r}")
        if self.voxel_color is not None and self.voxel_color not in VOXEL_COLORS:
            raise ValueError(f"voxel colour must be one of {VOXEL_COLORS}, got "
                             f"{self.voxel_color!r}")
        if self.slice is not None:
            axis, _, thickness = self.slice
            if axis not in (0, 1, 2) or not thickness > 0:
                raise ValueError(f"slice must be (axis 0|1|2, position, thickness > 0), got "
                                 f"{self.slice!r}")
        if self.cache_read not in CACHE_READS:
            raise ValueError(f"cache read must be one of {CACHE_READS}, got {self.cache_read!r}")
        if self.samples < 1:
            raise ValueError(f"samples must be positive, got {self.samples}")
        if self.component not in COMPONENTS:
            raise ValueError(f"component must be one of {COMPONENTS}, got {self.component!r}")
        if self.component != "all" and self.mode != "reflections":
            raise ValueError("a component other than 'all' needs --mode reflections (the one "
                             "mode that draws a reflection term)")
        if not self.vct_step > 0:
            raise ValueError(f"cone step must be positive, got {self.vct_step}")
        if not self.vct_budget_ms >= 0:
            raise ValueError(f"moving frame budget must be >= 0 ms, got {self.vct_budget_ms}")
        if not (isinstance(self.vct_scale, int) and self.vct_scale >= 1):
            raise ValueError(f"cone buffer scale must be a positive integer, got "
                             f"{self.vct_scale!r}")
        return self


# The window's keys ----------------------------------------------------------------------
# An action is `action(settings, app)`: it edits the settings, or calls the window
# (`app.brickmap`, `app.scene`, `app.reset_camera()`, `app.toggle_help()`, `app.quit()`).
Action = Callable[["Settings", object], None]
# How the help writes a key (by its moderngl-window name; "shift+E" is E with shift).
GLYPHS = {"LEFT_BRACKET": "[", "RIGHT_BRACKET": "]", "MINUS": "-", "EQUAL": "=",
          "COMMA": ",", "PERIOD": ".", "ESCAPE": "Esc"}


def glyph(key):
    """A key name as the help writes it: NUMBER_9 -> 9, E -> e, shift+E -> E."""
    base = key.removeprefix("shift+")
    g = GLYPHS.get(base, base.removeprefix("NUMBER_").lower())
    return g.upper() if key.startswith("shift+") else g


@dataclass(frozen=True)
class Binding:
    """One help line and the keys it describes: key name (moderngl-window's, as in
    `wnd.keys`; "shift+" for the shifted key) -> action. label: how the help names the
    keys (default: their glyphs, "9 / 0")."""

    help: str
    actions: dict[str, Action]
    label: str = ""

    @property
    def keys_label(self):
        return self.label or " / ".join(glyph(k) for k in self.actions)


def _update(name, new):
    """The action setting `settings.<name>` to new(its value, app)."""
    return lambda s, app: setattr(s, name, new(getattr(s, name), app))


def _next(values, current):
    return values[(values.index(current) + 1) % len(values)]


def _depth(app):
    return app.brickmap.depth if app.brickmap is not None else 0


def _next_voxels(color, app):
    nxt = _next(VOXEL_CHOICES, color or "off")
    return None if nxt == "off" else nxt


def _next_slice(slice_, app):
    """Off, along x, y, z, off (unchanged without a cache)."""
    if app.brickmap is None:
        return slice_
    axis = -1 if slice_ is None else slice_[0]
    return None if axis == 2 else default_slice(app.brickmap, axis + 1, slice_)


def _move_slice(step):
    """The action moving the slab by `step` of its thickness (none: nothing)."""
    def move(slice_, app):
        if slice_ is None:
            return None
        axis, pos, thickness = slice_
        return axis, pos + step * thickness, thickness
    return _update("slice", move)


KEYMAP = (
    Binding("mode: " + ", ".join(REGISTRY),
            {f"NUMBER_{i + 1}": _update("mode", lambda _, app, name=name: name)
             for i, name in enumerate(REGISTRY)}, label=f"1..{len(REGISTRY)}"),
    Binding("level down / up (bricks, cache)", {
        "LEFT_BRACKET": _update("level", lambda lv, app: max(
            0, (_depth(app) if lv is None else lv) - 1)),
        "RIGHT_BRACKET": _update("level", lambda lv, app: min(
            _depth(app), 0 if lv is None else lv + 1))}),
    Binding("all levels / radius read", {"A": _update("level", lambda lv, app: None)}),
    Binding("cone angle -1 / +1 degree", {
        "MINUS": _update("cone", lambda c, app: max(0.5, (c or 10.0) - 1.0)),
        "EQUAL": _update("cone", lambda c, app: min(45.0, (c or 10.0) + 1.0))}),
    Binding("samples / 2, * 2", {
        "COMMA": _update("samples", lambda n, app: max(1, n // 2)),
        "PERIOD": _update("samples", lambda n, app: min(1024, n * 2))}),
    Binding("kernel: footprint <-> paper", {"K": _update("kernel", lambda k, app: (
        "paper" if (k or app.scene.kernel) == "footprint" else "footprint"))}),
    Binding("exposure -0.5 / +0.5 stop", {
        "E": _update("exposure", lambda e, app: e - 0.5),
        "shift+E": _update("exposure", lambda e, app: e + 0.5)}),
    Binding(f"next channel ({', '.join(CHANNELS)})",
            {"C": _update("channel", lambda c, app: _next(CHANNELS, c))}),
    Binding("cache read: auto (lattice while moving), exact, lattice",
            {"L": _update("cache_read", lambda c, app: _next(CACHE_READS, c))}),
    Binding("bricks: draw over beauty <-> over cache",
            {"B": _update("over", lambda o, app: "beauty" if o == "cache" else "cache")}),
    Binding(f"bricks: voxel points {', '.join(VOXEL_CHOICES)}",
            {"V": _update("voxel_color", _next_voxels)}),
    Binding("bricks: brick outlines on / off",
            {"O": _update("outlines", lambda on, app: not on)}),
    Binding("bricks: slice off, along x, y, z", {"S": _update("slice", _next_slice)}),
    Binding("bricks: move the slice by half its thickness",
            {"NUMBER_9": _move_slice(-0.5), "NUMBER_0": _move_slice(0.5)}),
    Binding("reset to the scene camera", {"R": lambda s, app: app.reset_camera()}),
    Binding("this help", {"H": lambda s, app: app.toggle_help()}),
    Binding("quit", {"ESCAPE": lambda s, app: app.quit()}),
)


def _key_actions():
    actions = {}
    for binding in KEYMAP:
        for key, action in binding.actions.items():
            if key in actions:
                raise ValueError(f"key {key} is bound twice in KEYMAP")
            actions[key] = action
    return actions


KEY_ACTIONS = _key_actions()  # key name -> action, every binding's keys
KEY_NAMES = tuple(dict.fromkeys(k.removeprefix("shift+") for k in KEY_ACTIONS))


def key_codes(keys):
    """A window backend's key codes (`wnd.keys`, a moderngl-window `BaseKeys`) -> the
    keymap's key names."""
    return {getattr(keys, name): name for name in KEY_NAMES}


def key_action(key, shift=False):
    """The action of key name `key` (None: unbound); with shift, its "shift+" action if it
    has one (e / E), else the key's own."""
    if key is None:
        return None
    return (shift and KEY_ACTIONS.get(f"shift+{key}")) or KEY_ACTIONS.get(key)


# The mouse is not in the keymap (the window's mouse handlers); its help is listed here,
# and each mode's click from the mode (`Mode.click_help`).
MOUSE_HELP = {"left drag / right drag / wheel": "orbit / pan / zoom",
              **{f"click ({m.name} mode)": m.click_help for m in REGISTRY.values()
                 if m.click_help}}
# Every help line, label -> text: the keymap's bindings, then the mouse.
SHORTCUTS = {**{b.keys_label: b.help for b in KEYMAP}, **MOUSE_HELP}


def help_lines():
    """The help `h` prints and shows."""
    return [f"{label:>32}  {what}" for label, what in SHORTCUTS.items()]
