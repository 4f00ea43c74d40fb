"""What a cache was baked from, so every command that reads one can tell it is stale.

A cache holds the radiance of the reflected objects' micropolygons. That radiance depends on
exactly these inputs of the scene, each hashed by content (`bake.digest`) into its own named
part, stored in the cache's metadata (``meta["inputs"]``):

- ``object NAME``: each baked object's triangles, normals and uvs in world space (so its
  transform and mesh file) and its dicing rate;
- ``material NAME``: the material fields the bake reads for it (colour or texture, with an
  image texture's file content, emission, diffuse, specular, shininess, dents and scratches;
  a groom's colour ramp). An edit that changes only these parts re-shades those objects alone
  (`preview watch`: the micropolygons are the same, their radiance is swapped in the map);
- ``occluders``: the triangles of everything that casts shadows or occludes ambient light
  (the camera-visible objects: shading traces against them);
- ``lights``, ``environment`` (with its image);
- ``settings``: the scene's rate (or the bake's `--rate`), AO samples and distance, seed,
  normal bins, and the radiance camera's mode (and position, or the scene camera's for
  ``scene``).

Every part is hashed from the scene as loaded, so for a USD stage it covers what the
composed stage reads from its sublayers, references and payloads, and an image texture's
file by content (a UsdUVTexture's, a glTF's, an embedded one's): an edit there that changes
what the bake reads makes the cache stale, one that does not (a comment) leaves it current.

A reflector's lobe, cone, roughness, reflectivity or `trace_below`, and the camera, are not
among them: the cache does not change with them. Two bake options do read them, through a
low-sample pre-trace from the camera (the auto radiance camera's arrival directions and
``--need auto``'s rates). For those caches a separate part, ``view``, hashes the camera, the
reflectors' triangles and lobes and the kernel; a change there is reported as a note (the
estimate was made for another view, the cache is still right to read), never as stale.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from bake.digest import digest
from bake.scene.types import Scene, SceneObject

# Material fields the bake's shading reads; the rest (reflectivity, lobe, cone, roughness,
# trace_below) only shape the reflection pass. The `material` hit-lighting rung evaluates the
# specular at each hit, so its caches do not depend on specular and shininess either.
BAKED_MATERIAL_FIELDS = ("color", "texture", "emission", "diffuse", "specular", "shininess",
                         "dents", "scratches")
EVALUATED_AT_HIT = {"radiance": (), "material": ("specular", "shininess")}
LOBE_FIELDS = ("reflectivity", "lobe", "cone", "roughness")


def _file_content(path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError:
        return b"<unreadable>"


def _material(m, rung) -> dict:
    out = {k: getattr(m, k) for k in BAKED_MATERIAL_FIELDS if k not in EVALUATED_AT_HIT[rung]}
    if m.texture and m.texture.get("kind") == "image":
        out["texture_file"] = _file_content(m.texture["file"])
    return out


def _triangles(o: SceneObject) -> tuple:
    return (o.vertices, o.faces, o.normals, o.uv)


def cache_inputs(scene: Scene, rate=None, need=False) -> dict[str, str]:
    """The named digests of everything a bake of `scene` reads (see the module docstring).
    `rate`: the bake's rate override; `need`: whether a need estimate chose what to dice."""
    parts = {}
    for o in scene.objects:
        if o.reflected and "bake" in o.visibility:
            ramp = (o.hair.root_color, o.hair.tip_color) if o.hair is not None else None
            parts[f"object {o.name}"] = digest((_triangles(o), o.rate))
            parts[f"material {o.name}"] = digest((_material(o.material, scene.hit_lighting),
                                                  ramp))
    parts["occluders"] = digest([_triangles(o) for o in scene.objects
                                 if "camera" in o.visibility])
    parts["lights"] = digest(scene.lights)
    parts["environment"] = digest(scene.environment)
    rc = scene.radiance_camera
    baked_view = scene.hit_lighting == "radiance"  # only that rung bakes for a direction
    eye = rc.position if rc.mode == "explicit" else (
        scene.camera.position if rc.mode == "scene" else None)
    parts["settings"] = digest((rate or scene.rate, scene.ao_samples, scene.ao_distance,
                                scene.seed, scene.normal_bins, scene.hit_lighting,
                                (rc.mode, eye) if baked_view else None))
    if need or (baked_view and rc.mode == "auto"):
        parts["view"] = digest((scene.camera, scene.kernel,
                                [(_triangles(o), [getattr(o.material, k) for k in LOBE_FIELDS])
                                 for o in scene.objects if o.shows_reflections]))
    return parts


@dataclass(frozen=True)
class Staleness:
    """How a cache's stored inputs compare with a scene's."""

    changed: tuple[str, ...]  # parts whose content differs (the cache is stale)
    view_changed: bool  # only the pre-trace's view differs (a note, not stale)
    unknown: bool  # the cache records no inputs (baked before they were stored)

    @property
    def stale(self) -> bool:
        return bool(self.changed)

    def describe(self) -> str:
        if self.unknown:
            return "it records no scene inputs (baked by an older version): cannot tell"
        if self.changed:
            return "changed since the bake: " + ", ".join(self.changed)
        if self.view_changed:
            return ("the camera or a reflector's lobe changed since the bake; its radiance "
                    "camera or need estimate was made for the old view (rebake to refresh)")
        return "up to date"


def compare(stored: dict | None, scene: Scene, rate=None, need=False) -> Staleness:
    """Compare a cache's ``meta["inputs"]`` with what baking `scene` now would read. The
    cache's own rate and need choice are the ones to compare under: pass them."""
    if not stored:
        return Staleness((), False, True)
    now = cache_inputs(scene, rate, need)
    names = sorted((set(stored) | set(now)) - {"view"})
    changed = []
    for name in names:
        if name not in now:
            changed.append(f"{name} (no longer baked)")
        elif name not in stored:
            changed.append(f"{name} (new)")
        elif stored[name] != now[name]:
            changed.append(name)
    view = "view" in stored and stored.get("view") != now.get("view")
    return Staleness(tuple(changed), view, False)
