"""Scene description: the records every stage reads (no project imports but the groom model).

Units and conventions: metres (any unit works: nothing here assumes a scale), right-handed,
Y up, cameras look down -Z (glTF). Colours are linear RGB. Angles are stored in degrees as
the file gives them. `bake.scene.load` builds these from a TOML file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bake.scene.groom import Groom

KERNELS = ("footprint", "paper")
# What a cached read returns at a reflection hit, cheapest first (bake.render.hit_lighting).
HIT_LIGHTING = ("radiance", "material")
LOBES = ("cone", "ggx")
LIGHT_TYPES = ("point", "spot", "directional", "area")

# ---------------------------------------------------------------------------------------
# Dataclasses
# ---------------------------------------------------------------------------------------
@dataclass
class Camera:
    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    fov: float = 40.0  # vertical, degrees
    width: int = 640
    height: int = 360

    def basis(self):
        """Camera-to-world rotation columns (right, up, back): the camera looks down -back."""
        back = self.position - self.look_at
        back = back / np.linalg.norm(back)
        right = np.cross(self.up, back)
        right = right / np.linalg.norm(right)
        return right, np.cross(back, right), back


@dataclass
class RadianceCamera:
    """Where view-dependent terms are shaded from when baking ('scene', 'auto' or explicit)."""

    mode: str = "auto"
    position: np.ndarray | None = None


@dataclass
class Light:
    type: str
    color: np.ndarray
    intensity: float
    position: np.ndarray | None = None  # point, spot, area (a corner of the rectangle)
    direction: np.ndarray | None = None  # spot, directional: unit, the way light travels
    u: np.ndarray | None = None  # area: the rectangle's two edges from `position`
    v: np.ndarray | None = None
    cone: float = 30.0  # spot: half-angle of full intensity, degrees
    penumbra: float = 5.0  # spot: width of the fall-off beyond `cone`, degrees
    samples: int = 16  # area: shadow samples per shaded point when baking
    name: str = ""


@dataclass
class Environment:
    color: np.ndarray
    image: np.ndarray | None = None  # lat-long linear RGB (h, w, 3), +Y up, -Z at u=0.5


@dataclass
class Material:
    name: str
    color: np.ndarray = field(default_factory=lambda: np.array([0.8, 0.8, 0.8]))
    texture: dict | None = None  # {"kind": ..., params}; replaces `color` when given
    emission: np.ndarray = field(default_factory=lambda: np.zeros(3))
    diffuse: float = 1.0
    specular: float = 0.0  # Blinn-Phong weight: the view-dependent term
    shininess: float = 50.0
    reflectivity: float = 0.0  # > 0 makes the material a reflector
    lobe: str = "cone"
    cone: float = 10.0  # half-angle, degrees
    roughness: float = 0.2  # ggx alpha
    dents: dict | None = None
    scratches: dict | None = None
    # Cone half-angle (deg) under which reflections are traced, not cached; the default is
    # where tracing beats the cache at equal samples (preview.hard_cases.mirror_curve).
    trace_below: float = 3.0  # deg: where tracing wins on the measured curve (README)


@dataclass
class SceneObject:
    name: str
    vertices: np.ndarray  # (n,3) float64, world space
    faces: np.ndarray  # (m,3) int32
    normals: np.ndarray  # (n,3) float64 unit vertex normals, world space
    uv: np.ndarray  # (n,2) float64
    material: Material
    reflected: bool = True
    reflector: bool = False
    rate: float | None = None  # per-object dicing rate override
    # Which passes see it: 'camera' (camera rays and shading occluders), 'reflection'
    # (reflection rays), 'bake' (diced into the cache). Grooms split by granularity.
    visibility: frozenset = frozenset({"camera", "reflection", "bake"})
    hair: Groom | None = None  # a groom's objects: its strands (bake.scene.groom)

    @property
    def stand_in(self) -> bool:
        """Whether it is a coarse stand-in that reflection rays trace in place of what the
        cache holds (a groom's `reflection_granularity` strands): its look is the cache's,
        so a hit on it is read, never shaded (shading its few widened strands is brighter
        than the full groom), and the traced reference traces the full object instead."""
        return "reflection" in self.visibility and "bake" not in self.visibility

    @property
    def shows_reflections(self) -> bool:
        """Whether its pixels get a reflection pass: marked a reflector (the default when its
        material reflects) and its material's reflectivity is above 0."""
        return self.reflector and self.material.reflectivity > 0


@dataclass
class Scene:
    path: Path | None
    camera: Camera
    radiance_camera: RadianceCamera
    lights: list[Light]
    environment: Environment
    objects: list[SceneObject]
    materials: dict[str, Material]
    rate: float = 0.01  # dicing rate: micropolygon edge length, world units
    kernel: str = "footprint"
    ao_samples: int = 16  # ambient occlusion rays per baked point
    ao_distance: float = math.inf
    seed: int = 0
    # The defaults are the measured winners on kitchen, potato and shiny (README, "Hit
    # lighting"): the material rung and normal bins, together.
    normal_bins: int = 6  # normal-aware cache voxels: 0 (off) or 6 axis bins
    hit_lighting: str = "material"  # HIT_LIGHTING: what the cache holds, what a read evaluates
    # Reflection hits where the lobe's footprint (h tan theta, whatever the samples) is under
    # this many of the cache's finest voxels are shaded, not read (the near field: contacts, a
    # cup seen in the pot beside it): the reflection there is sharper than the cache holds.
    # 0: every hit read. README, "Near field".
    near_field: float = 2.0

    def reflector_mask(self) -> np.ndarray:
        """(objects,) bool: which objects show reflections (`SceneObject.shows_reflections`)."""
        return np.array([o.shows_reflections for o in self.objects], bool)

    @property
    def bounds(self):
        v = np.concatenate([o.vertices for o in self.objects])
        return v.min(0), v.max(0)

    @property
    def extent(self) -> float:
        lo, hi = self.bounds
        return float(np.max(hi - lo))


