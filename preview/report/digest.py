"""The key of a cached reference: the scene's content and the code that renders it.

The traced reference takes minutes at 1024 samples, so the report keeps it on disk and
reuses it while nothing it depends on has changed. That is the scene's content (every mesh
array, material, light, camera and setting; not where the scene file lives) and the source
of every module a traced render runs: change the shading, a lobe, a texture, hair's
Kajiya-Kay or the tracer, and the old reference is a different image.

The code is found by package, not by a list of file names: every ``.py`` file of ``bake``
(a traced render runs much of it, and a module added there later is covered without anyone
remembering to list it; the bake-only modules in it cost at most a needless re-render), plus
the ``preview`` modules the traced render imports, found by following the imports of
`TRACED_RENDER` through the source. A list of names goes stale silently: the one this
replaces missed ``bake/render/kajiya_kay.py`` and, once ``bake`` grew subpackages, every
module in them.
"""

from __future__ import annotations

import ast
import hashlib
from dataclasses import replace
from pathlib import Path

from bake.digest import feed

ROOT = Path(__file__).resolve().parents[2]  # the folder holding bake/ and preview/
TRACED_RENDER = "preview.reflect"  # the module whose render() makes the reference


def _module_file(root: Path, name: str) -> Path | None:
    """The source of module `name` under `root`, or None (not a module of ours)."""
    base = root.joinpath(*name.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _imported_names(path: Path):
    """Every absolute name `path` imports, anywhere in it; for ``from a import b`` both
    ``a`` and ``a.b`` (b may be a module)."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module
            yield from (f"{node.module}.{a.name}" for a in node.names)


def imported_modules(root: Path, start: str, package: str) -> list[Path]:
    """The sources of `start` and of every module of `package` it imports, directly or
    through others of them (their parent packages' ``__init__`` included: importing a
    module runs them)."""
    found, todo = {}, [start]
    while todo:
        name = todo.pop()
        parts = name.split(".")
        if parts[0] != package or name in found:
            continue
        path = _module_file(root, name)
        if path is None:
            continue  # a name imported from a module, not a module
        found[name] = path
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        todo += list(_imported_names(path))
    return sorted(found.values())


def reference_sources(root: Path = ROOT) -> list[Path]:
    """Every source file a traced reference depends on (see the module's docstring)."""
    bake = sorted((root / "bake").rglob("*.py"))
    return bake + imported_modules(root, TRACED_RENDER, "preview")


def scene_hash(scene, root: Path = ROOT) -> str:
    """Hex digest of the scene's content and of the code its reference image depends on. The
    cache's settings (hit-lighting rung, kernel, normal bins) do not change a traced image, so
    they are left out: a scene file that switches rung keeps its reference."""
    h = hashlib.sha256()
    feed(h, replace(scene, hit_lighting=None, kernel=None, normal_bins=None))
    for p in reference_sources(root):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()
