"""Numba's on-disk kernel cache, keyed on every source a kernel is compiled from.

Numba stamps a cached kernel with its own file's contents (a SHA-256) and nothing else. The
kernels here inline helpers and freeze constants from other modules (`vector_math`'s log and
exp, `curvature.footprint_normals`, `normal_bins.READ_FLOOR`), so a change to one of those
alone kept the old machine code: after a `git pull` into the README's editable install that
touched only a helper, renders ran the stale kernel, silently (the fourteenth session's
experiments met it: two settings of a cap in `curvature.py` gave images equal to the digit).

So a kernel of the project's own files gets a locator whose stamp is numba's together with
the contents of every project module its module imports, transitively. The imports are read
from the sources, not executed; a module counts where it is one of `PACKAGES`' own. A
change to any of them recompiles the kernels downstream of it, and only those: a fresh
clone has no cache to go stale, and libraries' kernels keep numba's own locators.

Registered by the packages that define kernels (`bake.scene`, `bake.render`, `bake.cache`,
`preview`: their `__init__`, which runs before any of their modules' decorators; numba picks
a kernel's locator when the kernel is decorated), not by `bake` itself, so that `bake --help`
still loads no numba.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
from pathlib import Path

import numpy as np
from numba.core import caching

# The project's top-level packages (a test adds one of its own). Only their files get these
# locators and only their modules are followed: installed outside a checkout, the folder
# above them is site-packages, whose other libraries keep numba's own stamps.
PACKAGES = [Path(__file__).resolve().parents[1] / name for name in ("bake", "preview")]


@functools.cache
def _contents(path: str, mtime_ns: int, size: int) -> bytes:
    """A file's SHA-256 (memoized on its stamp, so an edit while running is read again)."""
    return hashlib.sha256(Path(path).read_bytes()).digest()


def _module_file(name: str) -> Path | None:
    """The file of module `name` of one of PACKAGES (a module or a package), or None."""
    return _find_module(name, tuple(PACKAGES))


@functools.cache
def _find_module(name: str, packages: tuple[Path, ...]) -> Path | None:
    """(`_module_file`, once per name: the same few names recur in every module.)"""
    top, *rest = name.split(".")
    for package in packages:
        if package.name != top:
            continue
        for candidate in (package.joinpath(*rest).with_suffix(".py") if rest else None,
                          package.joinpath(*rest, "__init__.py")):
            if candidate is not None and candidate.is_file():
                return candidate.resolve()
    return None


def _stamp(path: Path) -> tuple[str, int, int]:
    st = os.stat(path)
    return str(path), st.st_mtime_ns, st.st_size


def _imports(path: Path) -> frozenset[str]:
    return _parsed_imports(*_stamp(path))


# A top-level import statement (at the start of a line): `from m import a, b` (parenthesised
# over several lines or not) or `import m, n`. Imports inside functions are left out: they
# are the optional dependencies, and a kernel compiles against its module's globals only.
_IMPORT = re.compile(r"^(?:from[ \t]+([\w.]+)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)"
                     r"|import[ \t]+([^\n]*))", re.MULTILINE)


@functools.cache
def _parsed_imports(path: str, mtime_ns: int, size: int) -> frozenset[str]:
    """The absolute names a file imports at its top level, and for `from m import x` also
    m.x (x may be a submodule); read once per process and version of the file (a regular
    expression: `ast` took 0.3 s over the project's kernel modules at every start)."""
    names = set()
    for m in _IMPORT.finditer(Path(path).read_text()):
        module, listed = (m.group(1), m.group(2)) if m.group(1) else (None, m.group(3))
        listed = re.sub(r"#[^\n]*", "", listed).strip("() \t\n")
        items = [w.split()[0] for w in listed.split(",") if w.strip()]
        if module is None:
            names.update(items)
        elif not module.startswith("."):
            names.add(module)
            names.update(f"{module}.{x}" for x in items)
    return frozenset(names)


def dependency_stamp(py_file) -> bytes:
    """One digest of the contents of every project file that `py_file` imports, directly or
    through others (itself excluded: numba's stamp has it). Once per file and process, as
    the modules are imported once: each of a module's kernels asks when it is decorated."""
    return _dependency_stamp(str(py_file))


@functools.cache
def _dependency_stamp(py_file: str) -> bytes:
    start = Path(py_file).resolve()
    seen, todo = {start}, [start]
    while todo:
        for name in _imports(todo.pop()):
            found = _module_file(name)
            if found is not None and found not in seen:
                seen.add(found)
                todo.append(found)
    h = hashlib.sha256()
    for f in sorted(seen - {start}):
        h.update(str(f).encode() + b"\0" + _contents(*_stamp(f)))
    return h.digest()


def _safe_dependency_stamp(py_file) -> bytes:
    """`dependency_stamp`, or a marker where a source cannot be read or decoded: the kernel
    is then keyed on its own file as numba keys it, rather than an import failing."""
    try:
        return dependency_stamp(py_file)
    except (OSError, UnicodeDecodeError):
        return b"unreadable"


def _in_project(py_file) -> bool:
    path = Path(py_file).resolve()
    return any(path.is_relative_to(package) for package in PACKAGES)


def _with_dependencies(base):
    """numba's locator `base`, for project files only, stamped with their dependencies."""

    class Locator(base):
        def get_source_stamp(self):
            return base.get_source_stamp(self), _safe_dependency_stamp(self._py_file)

        @classmethod
        def from_function(cls, py_func, py_file):
            if not _in_project(py_file):
                return None
            return super().from_function(py_func, py_file)

    Locator.__name__ = Locator.__qualname__ = f"Dependencies{base.__name__}"
    return Locator


def kernel_array(x, shape=None, dtype=np.float64) -> np.ndarray:
    """x as a kernel takes it, one compiled type whatever the caller holds: C-contiguous,
    writable, of `dtype`, broadcast to `shape` if given (copied only where x is not already
    all that). numba compiles a kernel again for every other type of an argument, and a
    read-only array (any `np.broadcast_to` view, a mapped file) is another type: the at-hit
    kernel compiled three times and the cache reads two or three (README, "Compiled
    kernels")."""
    x = np.asarray(x)
    if shape is not None and x.shape != tuple(shape):
        x = np.broadcast_to(x, shape)
    return np.require(x, dtype, "CW")


def register() -> None:
    """Put the project's locators first, in numba's own order: NUMBA_CACHE_DIR's, then
    __pycache__'s, then the user-wide cache's (where the package's folder is not writable,
    an install owned by another user); idempotent."""
    classes = caching.CacheImpl._locator_classes
    if any(c.__name__.startswith("Dependencies") for c in classes):
        return
    classes[:0] = [_with_dependencies(caching.UserProvidedCacheLocator),
                   _with_dependencies(caching.InTreeCacheLocator),
                   _with_dependencies(caching.UserWideCacheLocator)]
