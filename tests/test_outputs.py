"""Output files are ordinary files: their mode is 0666 less the umask, like any tool's.

Regression: images were written through `tempfile.mkstemp`, whose 0600 survived the rename,
so every PNG and EXR (renders, the report's figures and reference) was private to its owner
whatever the umask. Every writer now goes through `bake.files.atomic_write`; this runs the
command-line tools that write (`bake`, `preview render` with both methods, both image
formats) under a given umask and checks the mode of every file they leave. The report's
files are checked in tests/test_report.py (`test_every_output_honours_the_umask`).
"""

from __future__ import annotations

import os
import stat

import pytest
import tomli_w

from bake.cli import main as bake_main
from preview.cli import main as preview_main


@pytest.fixture
def umask():
    """Set the process umask for one test (and put it back)."""
    old = os.umask(0o022)
    os.umask(old)
    yield os.umask
    os.umask(old)


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o027, 0o640)],
                         ids=["umask022", "umask027"])
def test_bake_and_render_outputs_honour_the_umask(mesh_dir, ball_scene_dict, tmp_path, umask,
                                                 mask, mode):
    scene = mesh_dir / "scene.toml"
    scene.write_text(tomli_w.dumps(ball_scene_dict))
    out = tmp_path / "out"
    out.mkdir()
    umask(mask)
    cache = out / "ball.rcache"
    assert bake_main([str(scene), "-o", str(cache), "--rate", "0.1", "--json"]) == 0
    common = ["--samples", "1", "--size", "16x9", "--json"]
    assert preview_main(["render", str(scene), "--method", "traced", *common,
                         "-o", str(out / "traced.png")]) == 0
    assert preview_main(["render", str(scene), "--method", "cache", "--cache", str(cache),
                         *common, "-o", str(out / "cached.exr")]) == 0
    written = sorted(p.name for p in out.iterdir())
    assert written == ["ball.rcache", "cached.exr", "cached.png", "traced.exr", "traced.png"]
    modes = {p.name: oct(stat.S_IMODE(p.stat().st_mode)) for p in out.iterdir()}
    assert set(modes.values()) == {oct(mode)}, modes
