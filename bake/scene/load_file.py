"""A TOML scene over a USD stage or a glTF file: `[scene] usd = "set.usdc"` (or `gltf`).

The file gives the geometry, materials, lights and camera (`bake.scene.usd`,
`bake.scene.gltf`); the TOML says what the file cannot (the dicing rate, the kernel, which
prims are reflected or show reflections, their lobes) and may replace or add the rest.
`bake.scene.load.scene_from_dict` reads every other table as it would for a plain TOML
scene; this module reads the file and applies the `[[prims]]` entries:

    [[prims]]
    path = "/set/counter*"   # a glob (fnmatch, case-sensitive; `*` also crosses `/`) on
                             # object names: USD prim paths, glTF node names
    reflected = false        # any of: reflected, reflector, rate, material (a TOML one)
    lobe = "cone"            # ... and any material key, over a copy of the prim's material
    cone = 8.0

Entries apply in order, each to every object it matches (later entries win); an entry
that matches nothing is an error (a typo must not pass in silence). `reflector` follows
the material's reflectivity unless an entry gives it.
"""

from __future__ import annotations

from fnmatch import fnmatchcase
from pathlib import Path

from bake.errors import SceneError
from bake.scene import gltf, usd
from bake.scene.fields import TableReader, material_named
from bake.scene.load_material import read_material
from bake.scene.types import Scene, SceneObject

OBJECT_KEYS = ("path", "reflected", "reflector", "rate", "material")


def file_scene(s: TableReader, base: Path, camera: str | None = None) -> Scene | None:
    """The scene of the file `[scene] usd` or `gltf` names (relative to the TOML's folder),
    or None when it names none. `camera`: a USD camera's prim path (`--camera`)."""
    given = [k for k in ("usd", "gltf") if k in s.table]
    if camera is not None and given != ["usd"]:
        raise SceneError(f"--camera {camera}: picks a camera of the USD stage `[scene] usd` "
                         "names, and this scene names none", s.file)
    if not given:
        return None
    if len(given) > 1:
        raise s.error("gltf", "give one of 'usd' or 'gltf', not both")
    key = given[0]
    name = s.get(key, None, str)
    path = base / name
    if key == "usd" and not usd.is_usd(path) or key == "gltf" and not gltf.is_gltf(path):
        kinds = usd.EXTENSIONS if key == "usd" else gltf.EXTENSIONS
        raise s.error(key, f"{name!r} is not a .{', .'.join(kinds)} file")
    if not path.is_file():
        raise s.error(key, f"{path} does not exist")
    return usd.load_usd(path, camera) if key == "usd" else gltf.load_gltf(path)


def apply_prims(raw, objects: list[SceneObject], materials: dict, file):
    """Apply the `[[prims]]` entries to `objects` in place (module docstring)."""
    if not isinstance(raw, list):
        raise SceneError("must be an array of tables ([[prims]])", file, "prims")
    told = set()  # objects an entry gave `reflector`: later material edits leave it
    for i, table in enumerate(raw):
        r = TableReader(table, file, f"prims[{i}]")
        r.required("path")
        pattern = r.get("path", None, str)
        hits = [o for o in objects if fnmatchcase(o.name, pattern)]
        if not hits:
            names = ", ".join(o.name for o in objects[:6]) + (", ..." if len(objects) > 6 else "")
            raise r.error("path", f"{pattern!r} matches no object (objects: {names})")
        reflected = r.get("reflected", None, bool)
        reflector = r.get("reflector", None, bool)
        rate = r.positive("rate", None)
        replaced = material_named(r, pattern, materials) if "material" in table else None
        # the other keys are material keys: checked once over a neutral material, so an
        # unknown key or a bad value is an error naming this entry
        fields = {k: v for k, v in table.items() if k not in OBJECT_KEYS}
        read_material("check", TableReader(fields, file, r.prefix))
        for o in hits:
            m = replaced if replaced is not None else o.material
            if fields:
                m = read_material(m.name, TableReader(fields, file, r.prefix), base=m)
            o.material = m
            if reflector is not None:
                o.reflector = reflector
                told.add(id(o))
            elif (fields or replaced is not None) and id(o) not in told:
                o.reflector = m.reflectivity > 0
            if reflected is not None:
                o.reflected = reflected
            if rate is not None:
                o.rate = rate
