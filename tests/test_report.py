"""The report on the tiny scene: every field, the files, the cached reference, the CLI.

No timing asserts: only the structure, the errors' behaviour and the bookkeeping.
"""

from __future__ import annotations

import json
import math

import pytest

from preview import report as R

SIZE = (48, 27)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One report on the ball scene, shared by the tests (it bakes and renders)."""
    import trimesh

    from bake.scene.load import scene_from_dict
    from tests.conftest import ball_on_floor

    d = tmp_path_factory.mktemp("tiny")
    trimesh.creation.box(extents=[4.0, 0.1, 4.0]).export(d / "floor.obj")
    trimesh.creation.icosphere(subdivisions=3, radius=0.5).export(d / "ball.obj")
    scene = scene_from_dict(ball_on_floor(d), d / "scene.toml")
    out = d / "out"
    rep = R.run_report(scene, out, size=SIZE, samples=(1, 4), reference_samples=16)
    return scene, out, rep


def test_report_has_every_field(tiny):
    _scene, out, rep = tiny
    for key in R.REPORT_FIELDS:
        assert key in rep, key
    on_disk = json.loads((out / "report.json").read_text())
    assert set(R.REPORT_FIELDS) <= set(on_disk)
    assert on_disk["rows"] == json.loads(json.dumps(rep["rows"]))
    for row in rep["rows"]:
        for key in R.ROW_FIELDS:
            assert key in row, key
        assert row["seconds"] > 0 and row["rays"] > 0
        assert math.isfinite(row["rmse"]) and 0 <= row["flip"] <= 1
        assert len(row["seconds_runs"]) == rep["repeats"]
        if row["method"] == "cache":
            assert row["seconds_with_bake"] == pytest.approx(
                row["seconds"] + rep["bake"]["seconds"]["total"])
    assert rep["size"] == list(SIZE)
    for key in ("platform", "cpu", "cores", "python", "numpy"):
        assert rep["machine"][key]
    for key in ("dice", "shade", "build", "total"):
        assert key in rep["bake"]["seconds"]
    assert rep["bake"]["bytes"] > 0 and rep["bake"]["points"] > 0
    assert rep["reference"]["samples"] == 16


def test_sweep_covers_methods_kernels_and_the_papers_pair(tiny):
    _s, _o, rep = tiny
    have = {(r["method"], r["kernel"], r["samples"]) for r in rep["rows"]}
    for s in (1, 4):
        assert ("traced", None, s) in have
        for k in R.KERNELS:
            assert ("cache", k, s) in have
    assert ("traced", None, R.TRACED_SAMPLES) in have
    for k in R.KERNELS:
        assert ("cache", k, R.CACHE_SAMPLES) in have


def test_traced_error_falls_with_samples(tiny):
    _s, _o, rep = tiny
    traced = sorted((r for r in rep["rows"] if r["method"] == "traced"),
                    key=lambda r: r["samples"])
    errors = [r["rmse"] for r in traced]
    assert all(a > b for a, b in zip(errors, errors[1:], strict=False)), errors
    assert traced[0]["flip"] > traced[-1]["flip"]


def test_claim_speedup_and_kernels_are_consistent(tiny):
    _s, _o, rep = tiny
    c, sp, kv = rep["claim"], rep["speedup"], rep["kernels"]
    assert c["holds"] == (c["error_at_most_traced_rmse"] and c["faster_with_bake"])
    assert c["error_at_most_traced_rmse"] == (c["cache_rmse"] <= c["traced_rmse"])
    assert c["cache_seconds_with_bake"] > c["cache_seconds"]
    for metric in ("rmse", "flip"):
        s = sp[metric]
        assert s["traced_seconds_at_equal_error"] > 0
        assert s["bake_reused"] > s["with_bake"] > 0
    assert sp["with_bake"] == sp["rmse"]["with_bake"]
    assert kv["closer"] in R.KERNELS
    assert len(kv["per_samples"]) == 3  # 1, 4 and the claim's 16


def test_files_written(tiny):
    _s, out, rep = tiny
    for name in ("report.md", "report.json", "error_vs_time.png", "side_by_side.png"):
        assert (out / name).stat().st_size > 0
    md = (out / "report.md").read_text()
    assert "| method | kernel | samples |" in md
    assert "Claim holds" in md and "closer to the reference" in md
    assert rep["machine"]["cpu"] in md
    from PIL import Image

    w, h = Image.open(out / "side_by_side.png").size
    assert w >= 4 * SIZE[0] and w > 3 * h


def test_reference_is_cached_and_keyed(tiny, monkeypatch):
    scene, out, rep = tiny
    path = rep["reference"]["path"]
    assert rep["reference"]["cached"] is False
    from preview import reflect

    calls = []
    real = reflect.render

    def counting(ctx, method, samples, **kw):
        calls.append((method, samples))
        return real(ctx, method, samples, **kw)

    monkeypatch.setattr(R, "render", counting)
    ctx = reflect.Context.build(scene)
    digest = rep["scene_hash"]  # (not recomputed: the shading code may change under us)
    info, image, mask = R.reference_image(ctx, scene, SIZE, 16, 0, out, digest)
    assert info["cached"] is True and info["path"] == path and not calls
    assert image.shape == (SIZE[1], SIZE[0], 3) and mask.any()
    # Another seed (or size, or sample count) is another reference.
    info2, _i, _m = R.reference_image(ctx, scene, SIZE, 16, 1, out, digest)
    assert info2["cached"] is False and info2["path"] != path and calls == [("traced", 16)]


def test_scene_hash_follows_content(ball_scene_dict, mesh_dir):
    from bake.scene.load import scene_from_dict

    a = scene_from_dict(ball_scene_dict, mesh_dir / "scene.toml")
    b = scene_from_dict(ball_scene_dict, mesh_dir / "elsewhere.toml")
    assert R.scene_hash(a) == R.scene_hash(b)  # the path is not the content
    ball_scene_dict["materials"]["ball"]["color"] = [0.1, 0.9, 0.1]
    c = scene_from_dict(ball_scene_dict, mesh_dir / "scene.toml")
    assert R.scene_hash(c) != R.scene_hash(a)


def test_interpolate_time():
    pts = [(1.0, 0.1), (4.0, 0.05), (16.0, 0.025)]  # error ~ t^-1/2
    t, extra = R.interpolate_time(pts, 0.05)
    assert t == pytest.approx(4.0) and not extra
    t, extra = R.interpolate_time(pts, 0.1 / math.sqrt(2))
    assert t == pytest.approx(2.0) and not extra
    t, extra = R.interpolate_time(pts, 0.0125)  # beyond the last point: extrapolated
    assert t == pytest.approx(64.0) and extra
    t, extra = R.interpolate_time(pts, 0.2)
    assert t == pytest.approx(0.25) and extra


def test_cli_report_json(mesh_dir, ball_scene_dict, tmp_path, capsys):
    """`preview report --json` prints exactly one JSON object with every field."""
    from preview.cli import main

    toml = mesh_dir / "scene.toml"
    toml.write_text(_to_toml(ball_scene_dict))
    code = main(["report", str(toml), "-o", str(tmp_path / "r"), "--json", "--size", "32x18",
                 "--samples", "1", "--reference-samples", "4"])
    assert code == 0
    out = capsys.readouterr().out
    rep = json.loads(out)
    assert set(R.REPORT_FIELDS) <= set(rep)


def test_cli_bad_input(tmp_path, capsys):
    from preview.cli import main

    assert main(["report", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "r")]) == 2
    assert "missing.toml" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["report", "x.toml", "--samples", "1,-4"])


def _to_toml(d):
    """A small TOML writer for the test scene's dict (strings, numbers, lists, tables)."""

    def value(v):
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + " }"
        return repr(v)

    lines = []
    for key, v in d.items():
        if isinstance(v, dict) and key != "materials":
            lines.append(f"[{key}]")
            lines += [f"{k} = {value(x)}" for k, x in v.items()]
        elif key == "materials":
            for name, m in v.items():
                lines.append(f"[materials.{name}]")
                lines += [f"{k} = {value(x)}" for k, x in m.items()]
        elif isinstance(v, list):
            for item in v:
                lines.append(f"[[{key}]]")
                lines += [f"{k} = {value(x)}" for k, x in item.items()]
    return "\n".join(lines) + "\n"
