"""A cached kernel is recompiled when a module it inlines from changes (`bake.kernel_cache`).

Numba stamps a cached kernel with its own file only: an inlined helper or a constant edited
in another module kept the old machine code. Two fresh processes over a kernel module that
inlines a helper and reads a constant from another: between them only the other module
changes, and the second must compute with it. Both where numba keeps the kernel: the
package's __pycache__, and the user-wide cache a package folder that is not writable falls
back to.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

KERNEL = """
from numba import njit

from kcpkg.helper import OFFSET, helper


@njit(cache=True)
def kernel(x):
    return helper(x) + OFFSET
"""

HELPER = """
from numba import njit

OFFSET = {offset}


@njit(inline="always")
def helper(x):
    return x * {scale}
"""

RUN = """
import sys
from pathlib import Path
from numba.core import caching
import bake.kernel_cache as kc
if sys.argv[2] == "user-wide":  # the package's folder not writable: an install of another user's
    def refuse(self):
        raise OSError("read-only")
    caching.InTreeCacheLocator.ensure_cache_path = refuse
kc.register()  # as the packages that define kernels do
kc.PACKAGES.append(Path(sys.argv[1]) / "kcpkg")
sys.path.insert(0, sys.argv[1])
from kcpkg import kernel
locator = kernel.kernel._cache._impl._locator
print(kernel.kernel(1.0), len(kernel.kernel.stats.cache_hits), type(locator).__name__,
      locator.get_cache_path())
"""

LOCATORS = {"in-tree": "DependenciesInTreeCacheLocator",
            "user-wide": "DependenciesUserWideCacheLocator"}


def _run(folder, env, where):
    out = subprocess.run([sys.executable, "-c", RUN, str(folder), where], capture_output=True,
                         text=True, cwd=ROOT, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    value, hits, locator, path = out.stdout.split()
    assert locator == LOCATORS[where]
    assert Path(path).is_relative_to(folder)  # (the user-wide cache: XDG_CACHE_HOME below)
    return float(value), int(hits)


@pytest.mark.parametrize("where", sorted(LOCATORS))
def test_a_kernel_recompiles_when_a_module_it_inlines_from_changes(tmp_path, where):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "user-cache")
    package = tmp_path / "kcpkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "kernel.py").write_text(KERNEL)
    (package / "helper.py").write_text(HELPER.format(offset=1.0, scale=2.0))
    assert _run(tmp_path, env, where) == (3.0, 0)  # compiled and saved
    assert _run(tmp_path, env, where) == (3.0, 1)  # the same sources: read back from the cache
    cache = package / "__pycache__" if where == "in-tree" else tmp_path / "user-cache"
    assert list(cache.rglob("kernel.kernel-*.nbi"))
    (package / "helper.py").write_text(HELPER.format(offset=1.0, scale=5.0))
    assert _run(tmp_path, env, where) == (6.0, 0)  # the inlined helper changed: compiled again
    (package / "helper.py").write_text(HELPER.format(offset=10.0, scale=5.0))
    assert _run(tmp_path, env, where) == (15.0, 0)  # a constant it froze changed
    assert _run(tmp_path, env, where) == (15.0, 1)
