"""The frame: one `Renderer` draws any mode into a float framebuffer (linear radiance,
alpha = coverage in cache mode) and presents it (exposure, channel, sRGB) into a target,
or, for opaque content (`Renderer.direct`), draws it straight into the 8-bit display frame
with each fragment encoded by the present pass's own code (shaders/encode.glsl). The window
shows `display` (or presents the float frame into its screen); `shot` reads `display` back,
so a shot is the frame the window shows.

What a frame holds is the mode's business (`preview.viewer.modes.REGISTRY`): the renderer
owns the GL state and the pieces a mode draws with (the scene's surfaces, the overlays,
text, the side-by-side panels) and asks the settings' mode for the rest.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np

from bake.digest import digest
from preview.images import srgb_encode
from preview.viewer import glsl, mesh
from preview.viewer.beauty import BeautySurfaces
from preview.viewer.camera import OrbitCamera
from preview.viewer.gpu_brickmap import GpuBrickmap
from preview.viewer.gpu_vct import MovingScale, ReflectionPass, vertex_array
from preview.viewer.lattice import Lattice
from preview.viewer.modes import CHANNELS, REGISTRY, Frame, Settings
from preview.viewer.overlays import (
    BrickOutlines,
    ImageLayer,
    ProbeOverlay,
    VoxelPoints,
    slab_range,
    text_image,
)
from preview.viewer.sidebyside import CAPTION_HEIGHT

SCENE_PROGRAMS = {"cache": ("scene.vert.glsl", "cache.frag.glsl"),
                  "depth": ("scene.vert.glsl", "depth.frag.glsl"),
                  "lattice": ("cache_lattice.vert.glsl", "cache_lattice.frag.glsl")}


class Renderer:
    def __init__(self, ctx, scene, brickmap=None):

        self.ctx = ctx
        self.scene = self.brickmap = None
        self.vbo = self.beauty = None
        self._scene_programs = {}  # (name, encoded) -> (program, vertex array)
        self._reflections = None  # gpu_vct.ReflectionPass (for one cone override)
        self.gpu_bm = self.outlines = self.lattice = self._voxels = None
        self.load(scene, brickmap)
        self.camera = OrbitCamera.from_scene(scene)
        # the window sets it while the camera moves ("auto" cache read, `fragment_detail`,
        # `vct_frame`)
        self.moving = False
        self.moving_scale = MovingScale()  # the reflections mode's moving pixels per cone
        self._timed_scale = None  # the moving cone frame drawn last, for `frame_timed`
        self.probe_overlay = ProbeOverlay(ctx)
        self.images = ImageLayer(ctx)
        self.present_prog = glsl.program(ctx, "present.vert.glsl", "present.frag.glsl")
        self.present_vao = ctx.vertex_array(self.present_prog, [])
        self.probe = None  # preview.viewer.probe.Probe shown by the spheres mode
        self.comparison = None  # sidebyside.Comparison shown by side-by-side
        self._panels = None  # (comparison, textures) uploaded
        self._fbo = None
        self._display_fbo = None
        self.frames_drawn = 0  # draws that did not reuse the frame

    def load(self, scene, brickmap=None, brickmap_changed=True):
        """Show `scene` and `brickmap` (the lookdev loop's reload: `hot_reload`): the
        triangles and their material values, the lights, the reflectors' lobes are made
        again; the map's textures, outlines, lattice and voxel points only when the map
        changed (`brickmap_changed`: a re-shade edits it in place). The camera is kept unless
        the scene's own camera changed (an edit of the file's camera is a move to it)."""
        old = self.scene
        for prog, vao in self._scene_programs.values():
            vao.release()
            prog.release()
        self._scene_programs = {}
        if self._reflections is not None:
            self._reflections.release()
            self._reflections = None
        if self.vbo is not None:
            self.beauty.release()
            self.vbo.release()
        if brickmap_changed or brickmap is not self.brickmap:
            for x in (self.gpu_bm, self.outlines, self.lattice, self._voxels):
                if x is not None:
                    x.release()
            self.gpu_bm = self.outlines = self.lattice = self._voxels = None
        self.scene, self.brickmap = scene, brickmap
        rows, objs = mesh.scene_vertices(scene)
        self.vbo = self.ctx.buffer(rows.tobytes())
        self._rows_obj = objs  # each vertex's object (the reflections mode's lobes)
        self.beauty = BeautySurfaces(self.ctx, scene, self.vbo, objs)
        self.n_vertices = len(rows)
        if brickmap is not None and self.gpu_bm is None:
            self.gpu_bm = GpuBrickmap(self.ctx, brickmap)
            self.outlines = BrickOutlines(self.ctx, brickmap)
            self.lattice = Lattice(self.ctx, brickmap, rows[:, :3], rows[:, 3:6])
        if old is not None and digest(old.camera) != digest(scene.camera):
            self.camera = OrbitCamera.from_scene(scene)
        self._drawn = self._displayed = None  # what the frames hold is out of date

    def voxel_points(self):
        """The voxel points (built on first use: a pass over every brick's weights)."""
        if self._voxels is None and self.brickmap is not None:
            self._voxels = VoxelPoints(self.ctx, self.brickmap, self.gpu_bm)
        return self._voxels

    def scene_program(self, name, encoded=False):
        """(program, vertex array) drawing the scene's triangles with SCENE_PROGRAMS[name];
        encoded: its fragments write display values (`glsl.ENCODE`), built on first use."""
        key = (name, encoded)
        if key not in self._scene_programs:
            defines = {**(glsl.ENCODE if encoded else {}),
                       **(self.gpu_bm.defines if self.gpu_bm is not None else {})}
            prog = glsl.program(self.ctx, *SCENE_PROGRAMS[name], defines=defines)
            self._scene_programs[key] = (prog, self._scene_vao(prog))
        return self._scene_programs[key]

    def _scene_vao(self, prog):
        return vertex_array(self.ctx, prog, self.vbo, mesh.LAYOUT, mesh.ATTRIBUTES)

    # Frame ----------------------------------------------------------------------------
    def frame_size(self, settings: Settings, size):
        """Pixel size of the frame drawn at `size` (the mode's `frame_size`)."""
        return REGISTRY[settings.mode].frame_size(size)

    def _target(self, size):
        if self._fbo is None or self._fbo.size != tuple(size):
            if self._fbo is not None:
                self._fbo.release()
                self._color.release()
                self._depth.release()
            self._color = self.ctx.texture(size, 4, dtype="f4")
            self._color.filter = (self.ctx.NEAREST, self.ctx.NEAREST)
            self._depth = self.ctx.depth_renderbuffer(size)
            self._fbo = self.ctx.framebuffer([self._color], self._depth)
        return self._fbo

    def hud_lines(self, settings):
        """The frame's text labels (the mode's `hud_lines`)."""
        return REGISTRY[settings.mode].hud_lines(self, settings)

    # The overlays' slab range, for the modes' HUD lines (modes.py, which overlays.py
    # imports, cannot import it).
    slab_range = staticmethod(slab_range)

    def cache_radius(self, settings):
        if settings.radius is not None:
            return settings.radius
        return self.brickmap.voxel_size(self.brickmap.depth)

    def level(self, settings):
        """The one level a read or an overlay is limited to: `settings.level` clamped to the
        brickmap's levels (None: every level, or the radius read)."""
        if settings.level is None:
            return None
        return int(np.clip(settings.level, 0, self.brickmap.depth))

    def cache_read_args(self, settings):
        """(fixed level or None, filter radius) of the cache read."""
        return self.level(settings), float(self.cache_radius(settings))

    def uses_lattice(self, settings):
        """"lattice", or "auto" while moving once the lattice for this read is loaded (a
        prefetch still running: the exact read meanwhile, rather than a pause)."""
        read = settings.cache_read
        if read == "lattice":
            return True
        if read != "auto" or not self.moving or self.lattice is None:
            return False
        lvl, radius = self.cache_read_args(settings)
        self.lattice.prefetch(lvl, radius)
        return self.lattice.ready(lvl, radius)

    def fragment_detail(self, settings):
        """Whether beauty surfaces get textures and bump per fragment: `settings.fragment_detail`,
        and while moving only with `settings.moving_detail` (the moving frame is the cheap one:
        on llvmpipe at 640x360 the kitchen's beauty pass 273-335 -> 39-46 ms without; the
        still frame, drawn once the camera stops, has them)."""
        return settings.fragment_detail and (settings.moving_detail or not self.moving)

    def vct_frame(self, settings):
        """(pixels per cone, fallback) of the reflections mode's cone pass: still, the
        panel's `settings.vct_scale` with the fallback trace (`gpu_vct.ReflectionPass`);
        moving, no fallback (its fragments take the texels around them) and the scale
        `moving_scale` settled on for `settings.vct_budget_ms` (the panel's with 0). On
        llvmpipe at 640x360 the kitchen's fallback pass costs ~20 ms CPU with no fragment
        taking it (README, "Cone tracing")."""
        if not self.moving:
            return settings.vct_scale, True
        if settings.vct_budget_ms > 0:
            return self.moving_scale.current(settings.vct_scale), False
        return settings.vct_scale, False

    def frame_timed(self, settings, ms):
        """The window's frame took `ms` (drawn and shown): a moving cone frame drawn since
        the last call feeds `moving_scale` (frames reused, still or of other modes do not)."""
        scale, self._timed_scale = self._timed_scale, None
        if scale is not None and settings.vct_budget_ms > 0:
            self.moving_scale.record(settings.vct_scale, scale, ms, settings.vct_budget_ms)

    def frame_key(self, settings: Settings, size):
        """Everything a frame depends on: equal keys, equal frames (with the mode's own
        `Mode.frame_key`)."""
        mode = REGISTRY[settings.mode]
        return (repr(settings), tuple(size), self.camera.state(), self.uses_lattice(settings),
                self.fragment_detail(settings), id(self.probe), id(self.comparison),
                mode.frame_key(self, settings))

    def draw(self, settings: Settings, size, reuse=False):
        """Draw the linear frame into the float framebuffer; returns its colour texture.
        reuse: keep the frame already there if nothing it depends on changed (the window's
        idle frames)."""
        settings.check()
        key = self.frame_key(settings, size)
        if reuse and key == self._drawn and self._fbo is not None:
            return self._color
        self._drawn = None
        self.frames_drawn += 1
        fsize = self.frame_size(settings, size)
        self._draw_frame(settings, size, self._target(fsize), fsize, None)
        self._drawn = key
        return self._color

    def direct(self, settings: Settings):
        """Whether the display frame is drawn encoded per fragment, skipping the float frame
        and the present pass (the mode's `direct`: opaque content only)."""
        return REGISTRY[settings.mode].direct(settings)

    def display(self, settings: Settings, size, reuse=False):
        """The 8-bit display frame (sRGB) as a colour-only framebuffer: the window copies it
        to the screen (colour only: a depth blit between unlike depth formats is an error on
        strict drivers) and `shot` reads it back. Drawn directly (`direct`) or as float
        frame + `present`."""
        settings.check()
        key = self.frame_key(settings, size)
        fsize = self.frame_size(settings, size)
        fbo = self._display_target(fsize)
        if reuse and key == self._displayed:
            return self._display_color
        self._displayed = None
        if self.direct(settings):
            self.frames_drawn += 1
            self._drawn = None  # the float frame is not updated
            self._draw_frame(settings, size, fbo, fsize, self._encoding(settings))
        else:
            self.draw(settings, size, reuse=reuse)
            self.ctx.viewport = (0, 0, *fsize)
            self.present(fbo, settings)
        self._displayed = key
        return self._display_color

    @staticmethod
    def _encoding(settings):
        return float(settings.exposure), CHANNELS.index(settings.channel)

    def _display_target(self, size):
        """The display frame's framebuffer with depth (drawn into); `_display_color` wraps
        the same colour texture alone (copied and read)."""
        if self._display_fbo is None or self._display_fbo.size != tuple(size):
            if self._display_fbo is not None:
                for x in (self._display_color, self._display_fbo,
                          *self._display_fbo.color_attachments,
                          self._display_fbo.depth_attachment):
                    x.release()
            color = self.ctx.texture(size, 4)
            self._display_fbo = self.ctx.framebuffer([color], self.ctx.depth_renderbuffer(size))
            self._display_color = self.ctx.framebuffer([color])
        return self._display_fbo

    def _clear(self, fbo, linear, encoding):
        """Clear to a linear value, encoded for a display frame exactly as encode.glsl."""
        if encoding is None:
            fbo.clear(*linear, depth=1.0)
            return

        v = np.asarray(linear, np.float32)
        exposure, channel = encoding
        c = {0: v[:3], 1: v[[0, 0, 0]], 2: v[[1, 1, 1]], 3: v[[2, 2, 2]],
             4: np.repeat(np.float32(v[:3] @ np.float32([0.2126, 0.7152, 0.0722])), 3),
             5: v[[3, 3, 3]]}[channel]
        c = srgb_encode(np.nan_to_num(c, nan=0.0) * np.float32(2.0**exposure))
        fbo.clear(*(float(x) for x in c), 1.0, depth=1.0)

    def _draw_frame(self, settings, size, fbo, fsize, encoding):
        """One frame into fbo: linear values (encoding None) or display values, drawn by the
        settings' mode."""
        fbo.use()
        self.ctx.viewport = (0, 0, *fsize)
        frame = Frame(settings, tuple(size), tuple(fsize), fbo, encoding,
                      self.camera.view_projection(*fsize))
        REGISTRY[settings.mode].draw(self, frame)

    # What modes draw with ---------------------------------------------------------------
    def draw_surfaces(self, frame, surface):
        """Clear the frame to the background and draw the scene's triangles, depth-tested,
        coloured by `surface`: "beauty" (shaded; the environment behind) or "cache" (the
        lattice or the exact read, as `uses_lattice` says; transparent behind). Without a
        brickmap, cache surfaces are beauty ones."""
        ctx, settings, encoding = self.ctx, frame.settings, frame.encoding
        encoded = encoding is not None
        vpb = frame.vp.T.astype("f4").tobytes()
        if self.brickmap is None:
            surface = "beauty"
        env = tuple(float(x) for x in self.scene.environment.color)
        self._clear(frame.fbo, (*env, 1.0) if surface == "beauty" else (0.0, 0.0, 0.0, 0.0),
                    encoding)
        ctx.enable(ctx.DEPTH_TEST)
        ctx.disable(ctx.CULL_FACE | ctx.BLEND)
        if surface == "beauty":
            self.beauty.draw(frame.vp, self.camera.position, encoding,
                             self.fragment_detail(settings))
        elif self.uses_lattice(settings):
            lvl, radius = self.cache_read_args(settings)
            self.lattice.update(lvl, radius)
            prog, vao = self.scene_program("lattice", encoded)
            self.lattice.bind(prog)
            prog["view_projection"].write(vpb)
            glsl.set_encoding(prog, encoding)
            vao.render(ctx.TRIANGLES)
        else:
            # A depth pre-pass, so the expensive read runs once per pixel, not per layer.
            depth, depth_vao = self.scene_program("depth")
            depth["view_projection"].write(vpb)
            frame.fbo.color_mask = (False, False, False, False)
            depth_vao.render(ctx.TRIANGLES)
            frame.fbo.color_mask = (True, True, True, True)
            ctx.depth_func = "<="
            prog, vao = self.scene_program("cache", encoded)
            self.gpu_bm.bind(prog)
            prog["view_projection"].write(vpb)
            lvl, radius = self.cache_read_args(settings)
            prog["level"].value = -1 if lvl is None else lvl
            prog["radius"].value = radius
            glsl.set_encoding(prog, encoding)
            vao.render(ctx.TRIANGLES)
            ctx.depth_func = "<"
        ctx.disable(ctx.DEPTH_TEST)

    def draw_reflections(self, frame):
        """Add reflectivity times the cone-traced radiance (shaders/vct.glsl) over the
        reflector fragments already drawn (beauty): the same triangles, depth equal, blended
        ONE, ONE into the float frame's rgb, its alpha kept; one cone per `vct_frame`'s
        pixels squared (`gpu_vct.ReflectionPass`)."""
        if self.brickmap is None:
            return
        s = frame.settings
        if self._reflections is None or self._reflections.cone != s.cone:
            if self._reflections is not None:
                self._reflections.release()
            rows = np.frombuffer(self.vbo.read(), np.float32).reshape(-1, 14)
            self._reflections = ReflectionPass(self.ctx, self.gpu_bm, self.scene, rows,
                                               self._rows_obj, s.cone)
        depth, depth_vao = self.scene_program("depth")
        scale, fallback = self.vct_frame(s)
        self._reflections.draw(frame.fbo, frame.vp, self.camera.position, s.vct_step,
                               scale, depth_vao, depth, fallback=fallback)
        self._timed_scale = scale if self.moving else None

    @contextmanager
    def overlay_pass(self, frame):
        """Drawing over the surfaces: blended into a float frame, keeping its alpha
        (coverage) untouched; a display frame holds opaque overlays only (`direct`)."""
        ctx = self.ctx
        if frame.encoding is None:
            ctx.enable(ctx.BLEND)
            ctx.blend_func = ctx.SRC_ALPHA, ctx.ONE_MINUS_SRC_ALPHA, ctx.ZERO, ctx.ONE
        try:
            yield
        finally:
            ctx.disable(ctx.BLEND)

    def draw_text(self, lines, x, top, width):
        """Text lines (`overlays.text_image`), their top left corner at (x, top), at most
        `width` (and 560 px) wide."""
        img = text_image(lines, min(width, 560))
        tex = self.images.texture(img)
        self.images.draw(tex, x, top - img.shape[0])
        tex.release()

    def draw_panels(self, size):
        """The side-by-side comparison's three panels of `size` and their captions."""
        cmp = self.comparison
        if cmp is None:
            self.draw_text(["side-by-side: no comparison yet"], 0, size[1], size[0])
            return
        if self._panels is None or self._panels[0] is not cmp:
            if self._panels is not None:
                for t in self._panels[1]:
                    t.release()
            texs = [self.images.texture(a) for a in (cmp.cached.image, cmp.traced.image,
                                                     cmp.diff)]
            texs += [self.images.texture(text_image([c], size[0], CAPTION_HEIGHT, size=13,
                                                    background=1.0)) for c in cmp.captions()]
            self._panels = (cmp, texs)
        texs = self._panels[1]
        for i in range(3):
            self.images.draw(texs[i], i * size[0], CAPTION_HEIGHT)
            self.images.draw(texs[3 + i], i * size[0], 0)

    def read_linear(self):
        """The float frame last drawn, (h, w, 4) with row 0 at the top."""
        w, h = self._color.size
        data = np.frombuffer(self._color.read(), np.float32).reshape(h, w, 4)
        return data[::-1].copy()

    def present(self, target, settings: Settings, offset=(0, 0)):
        """Encode the float frame into `target` (a framebuffer) at `offset`."""
        ctx = self.ctx
        target.use()
        ctx.disable(ctx.DEPTH_TEST | ctx.BLEND)
        self._color.use(0)
        p = self.present_prog
        p["frame"].value = 0
        p["offset"].value = tuple(int(v) for v in offset)
        glsl.set_encoding(p, self._encoding(settings))
        self.present_vao.render(ctx.TRIANGLES, vertices=3)

    def shot(self, settings: Settings, size):
        """The frame as the window would show it: (h, w, 3) uint8 sRGB, row 0 at the top."""
        fbo = self.display(settings, size)
        w, h = fbo.size
        data = np.frombuffer(fbo.read(components=3), np.uint8).reshape(h, w, 3)
        return data[::-1].copy()
