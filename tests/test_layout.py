"""The package layout's rules: no import cycles, project imports at the top of modules."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CYCLES = ROOT.parent / "shared" / "tools" / "import_cycles.py"
# Only `bake`'s entry point defers its imports, so `bake --help` loads neither numba nor embree.
DEFERRED_OK = {"bake/cli.py"}
# The order data flows in: a package may import only from those before it (and itself).
ORDER = ["bake.errors", "bake.progress", "bake.machine", "bake.files", "bake.scene",
         "bake.render", "bake.cache", "bake.pipeline", "bake.cli", "preview"]


def _modules():
    for pkg in ("bake", "preview"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            yield path, ".".join(path.relative_to(ROOT).with_suffix("").parts)


def _project_imports(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        names = [n for n in names if n.split(".")[0] in ("bake", "preview")]
        if names:
            yield node, names


def _rank(module):
    best = None
    for i, prefix in enumerate(ORDER):
        if module == prefix or module.startswith(prefix + "."):
            best = i
    return best


def test_no_import_cycles():
    if not CYCLES.is_file():
        pytest.skip(f"{CYCLES} is not beside this checkout")
    out = subprocess.run([sys.executable, str(CYCLES), str(ROOT), "bake", "preview"],
                         capture_output=True, text=True, check=False)
    assert out.returncode == 0 and "no import cycles" in out.stdout, out.stdout + out.stderr


def test_project_imports_at_module_top():
    late = []
    for path, _mod in _modules():
        rel = path.relative_to(ROOT).as_posix()
        tree = ast.parse(path.read_text())
        top = {id(n) for n in tree.body}
        top |= {id(n) for t in tree.body if isinstance(t, ast.If) for n in t.body}  # TYPE_CHECKING
        for node, _names in _project_imports(tree):
            if id(node) not in top and rel not in DEFERRED_OK:
                late.append(f"{rel}:{node.lineno}")
    assert not late, "project imports inside functions: " + ", ".join(late)


def test_imports_follow_the_data_flow():
    upward = []
    for path, mod in _modules():
        me = _rank(mod)
        for node, names in _project_imports(ast.parse(path.read_text())):
            ranks = [r for r in (_rank(n) for n in names) if r is not None]
            if ranks and max(ranks) > me:
                upward.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {names[0]}")
    assert not upward, "imports against the data flow: " + "; ".join(upward)
