"""Reading a cache for a scene: load it, and refuse it when the scene has changed since.

A cache baked from another scene, or before its scene was edited, would otherwise be used
without a word (move a reflected object, render: the old reflection). Every command that
reads a cache file for a scene (`preview render`, `shot`, `view`) goes through
`load_cache_for`, which compares the inputs the cache recorded at bake time with the scene's
(`bake.pipeline.fingerprint`) and names what changed. A stale cache is refused (a user error:
one line, exit 2) unless the user passes `--allow-stale`, which turns the refusal into a
warning. A cache from before inputs were recorded, or one whose only difference is the view its
pre-trace saw, gets a note and is read.
"""

from __future__ import annotations

import sys
from dataclasses import replace

from bake.cache.brickmap import Brickmap
from bake.cache.cachefile import load_brickmap
from bake.errors import BakeError
from bake.pipeline.fingerprint import compare
from bake.render.hit_lighting import cache_rung
from bake.scene.types import HIT_LIGHTING, Scene


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)


def add_hit_lighting_option(parser) -> None:
    """`--hit-lighting NAME`: the rung a command reads (and bakes, when it bakes)."""
    parser.add_argument("--hit-lighting", choices=HIT_LIGHTING, default=None,
                        help="what a cached read returns at a reflection hit (default: the "
                             "scene's [scene] hit_lighting)")


def with_hit_lighting(scene: Scene, rung: str | None) -> Scene:
    """The scene with its rung overridden from the command line (None: as the file says)."""
    return scene if rung is None else replace(scene, hit_lighting=rung)


def check_cache(bm: Brickmap, scene: Scene, where: str, *, allow_stale=False, note=_stderr):
    """Raise BakeError if `bm` is stale for `scene` (unless allow_stale: then warn), or holds
    another hit-lighting rung than the scene asks for (always: it cannot be read as that)."""
    meta = bm.meta or {}
    if cache_rung(bm) != scene.hit_lighting:
        raise BakeError(f"{where}: the cache holds the {cache_rung(bm)!r} hit-lighting rung, "
                        f"the scene asks for {scene.hit_lighting!r} (rebake it, or pass "
                        f"--hit-lighting {cache_rung(bm)})")
    state = compare(meta.get("inputs"), scene, meta.get("rate_override"),
                    meta.get("need") is not None)
    if state.stale and not allow_stale:
        raise BakeError(f"{where}: stale cache for {scene.path or 'this scene'}: "
                        f"{state.describe()} (rebake it with `bake`, or pass --allow-stale)")
    if state.stale or state.unknown or state.view_changed:
        note(f"warning: {where}: {state.describe()}")
    return state


def load_cache_for(path, scene: Scene, *, allow_stale=False, note=_stderr) -> Brickmap:
    """Load the cache at `path` and check it against `scene` (see `check_cache`)."""
    bm = load_brickmap(path)
    check_cache(bm, scene, str(path), allow_stale=allow_stale, note=note)
    return bm
