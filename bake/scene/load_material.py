"""The material tables of a TOML scene: `[materials.NAME]`, and the material keys of a
`[[prims]]` entry (`bake.scene.load_file`), which override a file's material.

Every key is checked here once, for both: wrong types and impossible values are
`SceneError`s naming the file and the key.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from bake.errors import SceneError
from bake.scene import detail
from bake.scene.fields import TableReader, check_params
from bake.scene.textures import TEXTURES, texture_defaults
from bake.scene.types import LOBES, Material


def read_material(name: str, r: TableReader, base: Material | None = None) -> Material:
    """A `[materials.NAME]` table; with `base`, the table overrides a copy of that material
    (a `[[prims]]` entry over a USD or glTF file's material) and the rest stays."""
    m = Material(name=name) if base is None else replace(base, name=name)
    m.color = r.vec("color", m.color)
    tex = r.get("texture")
    if tex is not None:
        m.texture = _texture(tex, r)
    m.emission = r.vec("emission", m.emission)
    m.diffuse = r.get("diffuse", m.diffuse, float)
    m.specular = r.get("specular", m.specular, float)
    m.shininess = r.positive("shininess", m.shininess)
    m.reflectivity = r.get("reflectivity", m.reflectivity, float)
    for k in ("diffuse", "specular", "reflectivity"):
        if getattr(m, k) < 0:
            raise r.error(k, "must not be negative")
    m.lobe = r.get("lobe", m.lobe, str)
    if m.lobe not in LOBES:
        raise r.error("lobe", f"must be one of {LOBES}, got {m.lobe!r}")
    m.cone = r.get("cone", m.cone, float)
    if not 0 <= m.cone < 90:
        raise r.error("cone", f"half-angle must be in [0, 90) degrees, got {m.cone}")
    m.roughness = r.get("roughness", m.roughness, float)
    if not 0 <= m.roughness <= 1:
        raise r.error("roughness", f"must be in [0, 1], got {m.roughness}")
    m.trace_below = r.get("trace_below", m.trace_below, float)
    if not 0 <= m.trace_below <= 90:
        raise r.error("trace_below", f"must be in [0, 90] degrees, got {m.trace_below}")
    for k in ("dents", "scratches"):
        value = r.get(k)
        if value is not None:

            if not isinstance(value, dict):
                raise r.error(k, "must be a table")
            defaults = detail.DENT_DEFAULTS if k == "dents" else detail.SCRATCH_DEFAULTS
            setattr(m, k, check_params(value, defaults, r.file, r.key(k)))
    r.finish()
    return m


def _texture(tex, r: TableReader) -> dict:

    key = r.key("texture")
    if not isinstance(tex, dict) or "kind" not in tex:
        raise SceneError("must be a table with a 'kind'", r.file, key)
    kind = tex["kind"]
    if not isinstance(kind, str) or kind not in TEXTURES:
        raise SceneError(f"unknown texture kind {kind!r} (known: {', '.join(TEXTURES)})",
                         r.file, f"{key}.kind")
    params = {k: v for k, v in tex.items() if k != "kind"}
    out = check_params(params, texture_defaults(kind), r.file, key)
    if kind == "image":
        base = Path(r.file).parent if r.file else Path.cwd()
        out["file"] = str(base / out["file"])
        if not Path(out["file"]).is_file():
            raise SceneError(f"image {out['file']} does not exist", r.file, f"{key}.file")
    out["kind"] = kind
    return out
