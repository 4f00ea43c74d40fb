"""Edits written back into a TOML scene file, keeping the artist's comments and layout.

The window's panel edits a material or a light; "save" writes the edit into the scene file
with tomlkit, which keeps every comment, blank line, key order and number format that the
edit does not touch (a value replaced in place keeps its trailing comment). Plain functions
over the file's text, so they are tested without a window:

- `edit_material(text, name, values)`: keys of ``[materials.NAME]`` set (a value of None
  removes the key, e.g. ``texture`` when a colour replaces it);
- `edit_object_material(text, object, values)`: the same for the material an ``[[objects]]``
  entry names;
- `edit_light(text, light, values)`: keys of a ``[[lights]]`` entry, by name or index;
- `save_scene(path, text)`: the file replaced whole or not at all (`bake.files`).

Only what the file itself writes can be edited there. An object made by a ``[[grooms]]``
entry (its strands are generated from the groom's parameters), one read from the USD stage
or glTF file that ``[scene] usd`` / ``gltf`` names (an included file), an object without a
``material`` of its own, or a light that is not a ``[[lights]]`` entry of this file is
refused with a `SceneError` saying where the value lives instead: a silent write of a key
the loader would ignore, or into the wrong file, would lose the artist's edit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import tomlkit

from bake.errors import SceneError
from bake.files import atomic_write

INCLUDE_KEYS = ("usd", "gltf")  # [scene] keys naming a file whose objects join the scene


def _plain(value):
    """A value as TOML holds it: numpy arrays and scalars to lists, floats and ints."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _set(table, values: dict):
    for key, value in values.items():
        if value is None:
            if key in table:
                del table[key]
        else:
            table[key] = _plain(value)


def _doc(text):
    try:
        return tomlkit.parse(text)
    except tomlkit.exceptions.ParseError as e:
        raise SceneError(f"not valid TOML: {e}") from None


def _material_table(doc, name, path=None):
    mats = doc.get("materials")
    if not isinstance(mats, dict) or name not in mats or not isinstance(mats[name], dict):
        raise SceneError(f"material {name!r} is not a [materials.{name}] table of this file",
                         path, f"materials.{name}")
    return mats[name]


def edit_material(text: str, name: str, values: dict, path=None) -> str:
    """The scene text with keys of ``[materials.NAME]`` set to `values` (None: removed)."""
    doc = _doc(text)
    _set(_material_table(doc, name, path), values)
    return tomlkit.dumps(doc)


def object_material(text: str, obj: str, path=None) -> str:
    """The name of the ``[materials]`` table the object `obj` takes its material from,
    or a SceneError saying why it cannot be edited in this file."""
    doc = _doc(text)
    for i, entry in enumerate(doc.get("objects", [])):
        if isinstance(entry, dict) and entry.get("name", f"objects[{i}]") == obj:
            material = entry.get("material")
            if material is None:
                raise SceneError(f"object {obj!r} has the default material: give it a "
                                 "[materials] table and a `material` key first", path,
                                 f"objects[{i}].material")
            _material_table(doc, str(material), path)
            return str(material)
    for i, groom in enumerate(doc.get("grooms", [])):
        name = groom.get("name", f"grooms[{i}]") if isinstance(groom, dict) else None
        if name is not None and (obj == name or obj.startswith(f"{name}@")):
            raise SceneError(f"object {obj!r} is made by the groom generator [[grooms]] "
                             f"{name!r}: edit that entry (its `material`) instead", path,
                             f"grooms[{i}]")
    scene = doc.get("scene", {})
    for key in INCLUDE_KEYS:
        if isinstance(scene, dict) and key in scene:
            raise SceneError(f"object {obj!r} is not an [[objects]] entry of this file: it "
                             f"comes from the included file {scene[key]!r} ([scene] {key}); "
                             "edit it there, or override its material with a [[prims]] "
                             "entry", path, f"scene.{key}")
    raise SceneError(f"no [[objects]] entry named {obj!r} in this file", path, "objects")


def edit_object_material(text: str, obj: str, values: dict, path=None) -> str:
    """`edit_material` on the material the object `obj` names (see `object_material`)."""
    return edit_material(text, object_material(text, obj, path), values, path)


def light_entries(text: str) -> list[str]:
    """The labels of the file's ``[[lights]]`` entries, in order: their name, or
    ``lights[i]`` for an unnamed one."""
    lights = _doc(text).get("lights", [])
    return [(entry.get("name") or f"lights[{i}]") for i, entry in enumerate(lights)]


def edit_light(text: str, light, values: dict, path=None) -> str:
    """The scene text with keys of the ``[[lights]]`` entry `light` (its label in
    `light_entries`, or its index) set to `values` (None: removed)."""
    doc = _doc(text)
    labels = light_entries(text)
    index = light if isinstance(light, int) else (labels.index(light) if light in labels
                                                  else None)
    if index is None or not 0 <= index < len(labels):
        raise SceneError(f"no [[lights]] entry {light!r} in this file (it has: "
                         f"{', '.join(labels) or 'none'})", path, "lights")
    _set(doc["lights"][index], values)
    return tomlkit.dumps(doc)


def save_scene(path, text: str) -> None:
    """Replace the scene file with `text`, whole or not at all."""
    atomic_write(Path(path), lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
