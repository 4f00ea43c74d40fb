"""What the viewer shows: the modes, the display channels and the settings both the window
and `preview shot` draw from (the window edits them with imgui and keys)."""

from __future__ import annotations

from dataclasses import dataclass

from bake.scene.types import KERNELS

MODES = ("beauty", "cache", "bricks", "spheres", "side-by-side")
CHANNELS = ("rgb", "r", "g", "b", "luminance", "coverage")
VOXEL_COLORS = ("radiance", "coverage", "level")  # bricks: what colours the voxel points
# How cache-coloured surfaces are read: "exact" runs the GLSL brickmap read per fragment;
# "lattice" interpolates reads stored on a display lattice (preview/viewer/lattice.py), the
# window's choice while the camera moves; "auto" is lattice while moving, exact when still.
CACHE_READS = ("auto", "exact", "lattice")
AXES = "xyz"

# Keyboard shortcuts of the window (`h` prints and shows them).
SHORTCUTS = {
    "1..5": "mode: beauty, cache, bricks, spheres, side-by-side",
    "[ / ]": "level down / up (bricks, cache); `a` all levels / radius read",
    "- / =": "cone angle -1 / +1 degree",
    ", / .": "samples / 2, * 2",
    "k": "kernel: footprint <-> paper",
    "e / E": "exposure -0.5 / +0.5 stop",
    "c": "next channel (rgb, r, g, b, luminance, coverage)",
    "l": "cache read: auto (lattice while moving), exact, lattice",
    "b": "bricks: draw over beauty <-> over cache",
    "v": "bricks: voxel points off, radiance, coverage, level",
    "o": "bricks: brick outlines on / off",
    "s": "bricks: slice off, along x, y, z",
    "9 / 0": "bricks: move the slice by half its thickness",
    "r": "reset to the scene camera",
    "left drag / right drag / wheel": "orbit / pan / zoom",
    "click (spheres mode)": "probe that pixel",
    "h": "this help",
    "Esc": "quit",
}


@dataclass
class Settings:
    mode: str = "beauty"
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

    def check(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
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
        return self
