"""Bakes refused before any work, in one line with exit status 2 and no file written: a scene
with nothing reflected, and one whose dicing rate asks for more micropolygons than the budget."""

import copy
import json
import time

import numpy as np
import pytest
import tomli_w

from bake.cli import main as bake_main
from bake.errors import BakeError, SceneError
from bake.pipeline.bakery import bake_scene
from bake.pipeline.dice import dice_scene, micropolygon_counts, object_rates
from bake.scene.load import scene_from_dict
from preview.cli import main as preview_main
from preview.viewer.commands import load_or_bake
from tests.conftest import BASE


def write_scene(tmp_path, rate, reflected=True, width=3.0):
    """A plane of two triangles (longest edge width * sqrt 2) under the conftest's lights."""
    d = copy.deepcopy(BASE)
    d["scene"]["rate"] = rate
    d["objects"] = [{"name": "floor", "generator": "plane", "material": "floor",
                     "params": {"width": width, "depth": width}, "reflected": reflected}]
    path = tmp_path / "scene.toml"
    path.write_text(tomli_w.dumps(d))
    return path


def one_line_error(capsys, prog):
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert err.startswith(f"{prog}: error: "), err
    return err


def test_nothing_reflected_is_one_scene_error(tmp_path, capsys):
    """Before: dice_scene's ValueError('no reflected objects to dice') as a traceback."""
    path = write_scene(tmp_path, 0.5, reflected=False)
    cache = tmp_path / "scene.rcache"
    assert bake_main([str(path)]) == 2
    err = one_line_error(capsys, "bake")
    assert str(path) in err and "[objects]" in err and "reflected = true" in err
    assert not cache.exists() and list(tmp_path.iterdir()) == [path]
    assert bake_main([str(path), "--need", "auto"]) == 2  # refused before the pre-trace
    assert "reflected = true" in one_line_error(capsys, "bake")
    # preview's implicit bake says the same; the traced method renders the environment
    image = tmp_path / "r.png"
    assert preview_main(["render", str(path), "--method", "cache", "--samples", "2",
                         "-o", str(image)]) == 2
    assert "reflected = true" in one_line_error(capsys, "preview")
    assert not image.exists()
    assert preview_main(["render", str(path), "--method", "traced", "--samples", "2",
                         "-o", str(image)]) == 0
    assert image.exists()


def test_a_tiny_rate_is_refused_before_dicing(tmp_path, capsys):
    """rate 1e-5 on a 3 m plane: 2 * ceil(3 sqrt(2) / 1e-5)^2 = 3.6e11 micropolygons. Before,
    dicing asked numpy for 1.31 TiB and died with _ArrayMemoryError."""
    path = write_scene(tmp_path, 1e-5)
    t0 = time.perf_counter()
    assert bake_main([str(path), "--json"]) == 2
    assert time.perf_counter() - t0 < 30  # no dicing, no embree scene, no numba kernel
    err = one_line_error(capsys, "bake")
    n = np.ceil(3.0 * np.sqrt(2.0) / 1e-5)
    assert f"{2 * n * n:.3g} micropolygons" in err and "'floor'" in err
    assert "TiB" in err and "--max-points" in err and "--need auto" in err and "--rate" in err
    assert list(tmp_path.iterdir()) == [path]
    assert bake_main([str(path), "--rate", "1e-300"]) == 2  # n^2 past int64 and float: inf
    assert "inf micropolygons" in one_line_error(capsys, "bake")


def test_max_points_raises_the_budget_and_the_count_is_exact(tmp_path, capsys):
    path = write_scene(tmp_path, 0.1, width=1.0)  # 2 triangles, n = ceil(1.414 / 0.1) = 15
    want = 2 * 15 * 15
    assert bake_main([str(path), "--max-points", str(want - 1)]) == 2
    assert f"{want} micropolygons" in one_line_error(capsys, "bake")
    assert not path.with_suffix(".rcache").exists()
    assert bake_main([str(path), "--max-points", "4.5e2", "--json"]) == 0  # = want
    assert json.loads(capsys.readouterr().out)["points"] == want
    assert path.with_suffix(".rcache").exists()
    for bad in ("0", "-3", "2.5", "many", "inf"):
        with pytest.raises(SystemExit):
            bake_main([str(path), "--max-points", bad])
    capsys.readouterr()


def test_estimate_equals_what_dicing_makes(ball_scene):
    rates = object_rates(ball_scene, 0.03)
    counts = micropolygon_counts(ball_scene, rates)
    assert sum(counts.values()) == len(dice_scene(ball_scene, 0.03))
    # per-triangle rates (a need estimate's) too
    r = {i: np.linspace(0.02, 0.2, len(ball_scene.objects[i].faces)) for i in rates}
    assert sum(micropolygon_counts(ball_scene, r).values()) == len(
        dice_scene(ball_scene, rates=r))


def test_every_bake_path_checks_the_budget(tmp_path, capsys):
    """preview render's implicit bake and the viewer's (load_or_bake) call bake_scene, whose
    default budget refuses the same scene."""
    path = write_scene(tmp_path, 1e-5)
    assert preview_main(["render", str(path), "--method", "cache", "--samples", "2",
                         "-o", str(tmp_path / "r.png")]) == 2
    assert "--max-points" in one_line_error(capsys, "preview")
    scene = scene_from_dict({**copy.deepcopy(BASE), "objects": [
        {"generator": "plane", "params": {"width": 3.0, "depth": 3.0}, "material": "floor"}]},
        tmp_path / "s.toml")
    scene.rate = 1e-5
    with pytest.raises(BakeError, match="micropolygons"):
        load_or_bake(scene, None, quiet=True)
    with pytest.raises(BakeError, match="micropolygons"):
        bake_scene(scene, max_points=10**9)
    scene.objects[0].reflected = False
    with pytest.raises(SceneError, match="reflected"):
        load_or_bake(scene, None, quiet=True)
