"""Typed access to TOML tables: every problem is a `SceneError` naming the file and the key."""

from __future__ import annotations

import math

import numpy as np

from bake.errors import SceneError
from bake.scene.types import Material


class TableReader:
    """Typed access to one TOML table, with errors naming file and key; rejects unknown keys."""

    def __init__(self, table, file, prefix):
        if not isinstance(table, dict):
            raise SceneError("must be a table", file, prefix)
        self.table, self.file, self.prefix, self.used = table, file, prefix, set()

    def key(self, k):
        return f"{self.prefix}.{k}" if self.prefix else k

    def error(self, k, problem):
        return SceneError(problem, self.file, self.key(k))

    def get(self, k, default=None, kind=None):
        self.used.add(k)
        if k not in self.table:
            return default
        value = self.table[k]
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self.error(k, f"expected a number, got {type(value).__name__}")
            if not math.isfinite(value):
                raise self.error(k, "must be finite")
            return float(value)
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.error(k, f"expected an integer, got {type(value).__name__}")
            return value
        if kind is bool and not isinstance(value, bool):
            raise self.error(k, f"expected true or false, got {type(value).__name__}")
        if kind is str and not isinstance(value, str):
            raise self.error(k, f"expected a string, got {type(value).__name__}")
        return value

    def vec(self, k, default=None, n=3):
        value = self.get(k)
        if value is None:
            return None if default is None else np.array(default, dtype=np.float64)
        ok = isinstance(value, list) and len(value) == n and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
        if not ok:
            raise self.error(k, f"expected a list of {n} numbers, got {value!r}")
        arr = np.array(value, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            raise self.error(k, "must be finite")
        return arr

    def positive(self, k, default, kind=float):
        value = self.get(k, default, kind)
        if value is not None and value <= 0:
            raise self.error(k, f"must be positive, got {value}")
        return value

    def required(self, k):
        if self.table.get(k) is None:  # None: only from a dict given to scene_from_dict
            raise self.error(k, "is required")

    def sub(self, k):
        self.used.add(k)
        return TableReader(self.table.get(k, {}), self.file, self.key(k))

    def finish(self):
        extra = sorted(set(self.table) - self.used)
        if extra:
            raise self.error(extra[0], f"unknown key (known: {', '.join(sorted(self.used))})")


def check_params(params: dict, defaults: dict, file, key):
    """Validate a generator's or texture's parameters against its defaults, by type."""
    out = dict(defaults)
    for k, v in params.items():
        if k not in defaults:
            known = ", ".join(sorted(defaults)) or "none"
            raise SceneError(f"unknown parameter (known: {known})", file, f"{key}.{k}")
        want = defaults[k]
        if isinstance(want, bool) or isinstance(v, bool):
            ok = isinstance(v, bool) == isinstance(want, bool)
        elif isinstance(want, (int, float)):
            ok = isinstance(v, (int, float)) and (isinstance(want, float) or isinstance(v, int))
            ok = ok and math.isfinite(v)
        elif isinstance(want, (list, tuple)):
            ok = isinstance(v, list)
        else:
            ok = isinstance(v, type(want)) or want is None
        if not ok:
            raise SceneError(f"expected {type(want).__name__}, got {v!r}", file, f"{key}.{k}")
        out[k] = v
    return out



def material_named(r: TableReader, owner: str, materials: dict) -> Material:
    """The material an entry's `material` key names (a default one when absent)."""
    mat_name = r.get("material", None, str)
    if mat_name is None:
        return Material(name=f"{owner}.default")
    if mat_name not in materials:
        raise r.error("material", f"no material named {mat_name!r} (known: "
                                  f"{', '.join(materials) or 'none'})")
    return materials[mat_name]

