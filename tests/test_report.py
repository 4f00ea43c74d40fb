"""The report on the tiny scene: every field, the files, the cached reference, the CLI;
the reference's key, the rows as records, the plot's time axis; every hit-lighting rung as
rows of its own, its bake, and the comparison of the rungs.

No timing asserts: only the structure, the errors' behaviour and the bookkeeping.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from bake.errors import BakeError
from preview import report as R
from preview.report import reference as reference_module
from preview.report.digest import ROOT
from preview.report.markdown import _allocation_line
from preview.report.run import _swept_rungs

SIZE = (48, 27)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One report on the ball scene, shared by the tests (it bakes and renders); run under
    umask 022, so every file it writes should be 0644 (test_every_output_honours_the_umask)."""
    import trimesh

    from bake.scene.load import scene_from_dict
    from tests.conftest import ball_on_floor

    d = tmp_path_factory.mktemp("tiny")
    trimesh.creation.box(extents=[4.0, 0.1, 4.0]).export(d / "floor.obj")
    trimesh.creation.icosphere(subdivisions=3, radius=0.5).export(d / "ball.obj")
    scene = scene_from_dict(ball_on_floor(d), d / "scene.toml")
    out = d / "out"
    old = os.umask(0o022)
    try:
        rep = R.run_report(scene, out, size=SIZE, samples=(1, 4), reference_samples=16)
    finally:
        os.umask(old)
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
        assert row["seconds"] > 0
        # every row counts the shared camera pass's rays; cones march, they cast no more
        extra = row["rays"] - rep["camera_pass"]["rays"]
        assert (extra == 0 if row["method"] == "vct" else extra > 0), row
        assert math.isfinite(row["rmse"]) and 0 <= row["flip"] <= 1
        assert len(row["seconds_runs"]) == rep["repeats"]
        if row["method"] != "traced":  # each rung's rows carry that rung's own bake
            assert row["hit_lighting"] in R.HIT_LIGHTING
            assert (row["kernel"] is None) == (row["method"] == "vct")
            assert row["seconds_with_bake"] == pytest.approx(
                row["seconds"] + rep["bake"]["by_rung"][row["hit_lighting"]]["seconds"]["total"])
        else:
            assert row["hit_lighting"] is None and row["kernel"] is None
    assert rep["size"] == list(SIZE)
    for key in ("platform", "cpu", "cores", "python", "numpy"):
        assert rep["machine"][key]
    for key in ("dice", "shade", "build", "total"):
        assert key in rep["bake"]["seconds"]
    assert rep["bake"]["bytes"] > 0 and rep["bake"]["points"] > 0
    assert rep["reference"]["samples"] == 16


def test_sweep_covers_methods_kernels_rungs_and_the_papers_pair(tiny):
    """Every rung with the default kernel, the other kernel on the default rung only."""
    scene, _o, rep = tiny
    default_kernel, default_rung = scene.kernel, scene.hit_lighting
    have = {(r["method"], r["kernel"], r["hit_lighting"], r["samples"]) for r in rep["rows"]}
    expected = {("traced", None, None, s) for s in (1, 4, R.TRACED_SAMPLES)}
    for s in (1, 4, R.CACHE_SAMPLES):
        expected |= {("cache", default_kernel, rung, s) for rung in R.HIT_LIGHTING}
        expected |= {("cache", k, default_rung, s) for k in R.KERNELS}
    # cone tracing on the claim's rung, at the asked sub-cone counts
    expected |= {("vct", None, default_rung, s) for s in (1, 4)}
    assert have == expected
    assert len(have) == len(rep["rows"])


def test_every_rung_is_baked_and_compared(tiny):
    scene, _o, rep = tiny
    b, rv = rep["bake"], rep["rungs"]
    assert list(b["by_rung"]) == list(R.HIT_LIGHTING)
    for rung, info in b["by_rung"].items():
        assert set(info) == {"seconds", "points", "bytes", "bricks", "levels"}, rung
        assert info["bytes"] > 0 and info["points"] > 0 and info["seconds"]["total"] > 0
    # The top-level bake is the default rung's (its keys as before rungs).
    assert {k: v for k, v in b.items() if k != "by_rung"} == b["by_rung"][scene.hit_lighting]
    # The material rung stores more per voxel (the lights' moments), from the same points.
    assert b["by_rung"]["material"]["bytes"] > b["by_rung"]["radiance"]["bytes"]
    assert b["by_rung"]["material"]["points"] == b["by_rung"]["radiance"]["points"]

    assert rv["default"] == scene.hit_lighting and rv["kernel"] == scene.kernel
    assert rv["swept"] == list(R.HIT_LIGHTING)
    rows = R.Rows.from_dicts(rep["rows"])
    assert [p["samples"] for p in rv["per_samples"]] == [1, 4, R.CACHE_SAMPLES]
    for p in rv["per_samples"]:
        by = {rung: rows["cache", scene.kernel, rung, p["samples"]] for rung in R.HIT_LIGHTING}
        assert p["rmse_by_rung"] == {rung: row.rmse for rung, row in by.items()}
        assert p["rmse"] == min(by, key=lambda rung: by[rung].rmse)
        assert p["flip"] == min(by, key=lambda rung: by[rung].flip)
    assert rv["closer"] in R.HIT_LIGHTING and rv["closer_flip"] in R.HIT_LIGHTING
    assert rv["of"] == 3 and sum(rv["rmse_wins"].values()) == 3
    assert rv["faster"] in R.HIT_LIGHTING and rv["faster_with_bake"] in R.HIT_LIGHTING
    # Each rung's speedup is the one the claim's speedup is: the default's is the same numbers.
    assert set(rv["speedup"]) == set(R.HIT_LIGHTING)
    for metric in ("rmse", "flip"):
        assert rv["speedup"][rv["default"]][metric] == rep["speedup"][metric]
    best = max(R.HIT_LIGHTING, key=lambda rung: rv["speedup"][rung]["rmse"]["bake_reused"])
    assert rv["faster"] == best


def test_cone_tracing_rows_measured_plotted_and_tabled(tiny):
    """vct rows: their error is that of a fresh cone-traced render against the reference
    (the same numbers, not just a number); they are a curve of the plot, rows of the table,
    and the "Cone tracing" section's ratios are theirs over cache@16's and traced@64's."""
    from bake.pipeline.bakery import DEFAULT_NEED, bake_scene
    from preview.metrics import rmse
    from preview.reflect import Context
    from preview.vct import render_vct

    scene, out, rep = tiny
    rows = R.Rows.from_dicts(rep["rows"])
    rung = rep["claim"]["hit_lighting"]
    vct = rows.curve("vct", None, rung)
    assert [v.samples for v in vct] == [1, 4]
    with np.load(rep["reference"]["path"]) as z:
        ref, mask = z["image"], z["reflector"]
    bm = bake_scene(scene, need=DEFAULT_NEED).brickmap  # as the report bakes it (deterministic)
    fresh = render_vct(Context.build(scene), 1, brickmap=bm, size=SIZE)
    assert vct[0].rmse == pytest.approx(rmse(ref, fresh.image, mask), rel=1e-6)
    assert vct[0].seconds_with_bake == pytest.approx(
        vct[0].seconds + rep["bake"]["by_rung"][rung]["seconds"]["total"])

    ct = rep["cone_tracing"]
    c = rows["cache", rep["claim"]["kernel"], rung, R.CACHE_SAMPLES]
    t = rows["traced", None, None, R.TRACED_SAMPLES]
    assert [e["samples"] for e in ct["rows"]] == [1, 4]
    for e, v in zip(ct["rows"], vct, strict=True):
        for name, o in (("cache", c), ("traced", t)):
            got = e["against"][name]
            assert got["ratio"]["rmse"] == pytest.approx(v.rmse / o.rmse)
            assert got["ratio"]["time"] == pytest.approx(v.seconds / o.seconds)
            assert ("rmse" in got["wins"]) == (v.rmse < o.rmse)

    md = (out / "report.md").read_text()
    assert f"| vct |  | {rung} | 1 |" in md and f"| vct |  | {rung} | 4 |" in md
    assert "## Cone tracing" in md
    assert (out / "cone_tracing.png").stat().st_size > 0 and "cone_tracing.png" in md
    fig = R.draw_error_vs_time(rep)
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert f"vct ({rung})" in lines and f"vct ({rung}) + bake" in lines
    x, y = lines[f"vct ({rung})"].get_data()
    assert list(x) == [v.seconds for v in vct] and list(y) == [v.rmse for v in vct]


def test_traced_error_falls_with_samples(tiny):
    _s, _o, rep = tiny
    traced = sorted((r for r in rep["rows"] if r["method"] == "traced"),
                    key=lambda r: r["samples"])
    errors = [r["rmse"] for r in traced]
    assert all(a > b for a, b in zip(errors, errors[1:], strict=False)), errors
    assert traced[0]["flip"] > traced[-1]["flip"]


def test_claim_speedup_and_kernels_are_consistent(tiny):
    scene, _o, rep = tiny
    c, sp, kv = rep["claim"], rep["speedup"], rep["kernels"]
    # The claim and the speedup name the rung (and kernel) they are made for: the scene's.
    assert c["hit_lighting"] == sp["hit_lighting"] == scene.hit_lighting == "material"
    assert c["kernel"] == sp["kernel"] == scene.kernel
    assert c["cache_seconds_with_bake"] == pytest.approx(
        c["cache_seconds"] + rep["bake"]["by_rung"]["material"]["seconds"]["total"])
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
    assert "| method | kernel | hit lighting | samples |" in md
    assert "Claim holds" in md and "closer to the reference" in md
    for rung in R.HIT_LIGHTING:  # each rung's rows, and the line saying which is closer
        assert f"| cache | footprint | {rung} | 16 |" in md
    assert "| cache | paper | radiance |" not in md  # the other kernel: the default rung only
    assert f"**{rep['rungs']['closer']}** is the closer rung to the reference" in md
    assert f"Cache (footprint kernel, {rep['claim']['hit_lighting']} hit lighting)" in md
    assert rep["machine"]["cpu"] in md
    from PIL import Image

    w, h = Image.open(out / "side_by_side.png").size
    assert w >= 4 * SIZE[0] and w > 3 * h


def test_reference_is_cached_and_keyed(tiny, monkeypatch, tmp_path):
    scene, out, rep = tiny
    path = Path(rep["reference"]["path"])
    assert rep["reference"]["cached"] is False
    from preview import reflect

    # In a folder of its own, so the report's folder keeps only what the report wrote.
    shutil.copy(path, tmp_path / path.name)
    calls = []
    real = reflect.render

    def counting(ctx, method, samples, **kw):
        calls.append((method, samples))
        return real(ctx, method, samples, **kw)

    monkeypatch.setattr(reference_module, "render", counting)
    ctx = reflect.Context.build(scene)
    digest = rep["scene_hash"]  # (not recomputed: the shading code may change under us)
    info, image, mask = R.reference_image(ctx, SIZE, 16, 0, tmp_path, digest)
    assert info["cached"] is True and info["path"] == str(tmp_path / path.name) and not calls
    assert image.shape == (SIZE[1], SIZE[0], 3) and mask.any()
    # Another seed (or size, or sample count) is another reference.
    info2, _i, _m = R.reference_image(ctx, SIZE, 16, 1, tmp_path, digest)
    assert info2["cached"] is False and Path(info2["path"]).name != path.name
    assert calls == [("traced", 8), ("traced", 8)]  # its two independent halves


def test_every_output_honours_the_umask(tiny):
    """Regression: PNG and EXR images were written 0600 (through tempfile.mkstemp) whatever
    the umask; every file of the report is an ordinary 0644 file under umask 022."""
    _s, out, rep = tiny
    written = sorted(p for p in out.rglob("*") if p.is_file())
    names = {p.name for p in written}
    assert {"report.md", "report.json", "error_vs_time.png", "side_by_side.png"} <= names
    assert {".npz", ".exr"} <= {p.suffix for p in written}  # the cached reference, its EXR
    modes = {p.name: oct(stat.S_IMODE(p.stat().st_mode)) for p in written}
    assert set(modes.values()) == {oct(0o644)}, modes


def test_rows_are_records_found_by_key(tiny):
    """report.json holds each row with exactly the record's fields, in its order; the
    records read back from it are the same rows, found directly by their key."""
    _s, out, rep = tiny
    on_disk = json.loads((out / "report.json").read_text())
    assert list(on_disk) == list(R.REPORT_FIELDS)
    assert all(list(row) == list(R.ROW_FIELDS) for row in on_disk["rows"])
    rows = R.Rows.from_dicts(on_disk["rows"])
    assert rows.to_dicts() == on_disk["rows"] and len(rows) == len(on_disk["rows"])
    kernel, rung = rep["claim"]["kernel"], rep["claim"]["hit_lighting"]
    c = rows["cache", kernel, rung, R.CACHE_SAMPLES]
    assert isinstance(c, R.ReportRow) and c.key == ("cache", kernel, rung, 16)
    assert c.rmse == rep["claim"]["cache_rmse"] and c.flip == rep["claim"]["cache_flip"]
    assert rows.find("traced", None, None, R.TRACED_SAMPLES).rmse == rep["claim"]["traced_rmse"]
    assert rows.find("traced", None, None, 3) is None
    with pytest.raises(KeyError, match="no row"):
        rows["traced", "paper", None, 1]
    with pytest.raises(KeyError, match="no row"):  # the other kernel runs on the default rung
        rows["cache", "paper", "radiance", R.CACHE_SAMPLES]
    assert [r.samples for r in rows.curve("traced", None, None)] == [1, 4, R.TRACED_SAMPLES]
    assert rows.rungs() == list(R.HIT_LIGHTING)
    for r in R.HIT_LIGHTING:
        assert [x.samples for x in rows.curve("cache", kernel, r)] == [1, 4, R.CACHE_SAMPLES]
        assert all(x.hit_lighting == r for x in rows.curve("cache", kernel, r))
    with pytest.raises(ValueError, match="two rows"):
        rows.add(c)
    # The text is made from the report's dict alone: report.json gives report.md again.
    assert R.markdown(on_disk) == (out / "report.md").read_text()


def _copy_sources(root):
    """The sources of bake/ and preview/ in a folder of their own (to edit them there)."""
    for pkg in ("bake", "preview"):
        shutil.copytree(ROOT / pkg, root / pkg, ignore=shutil.ignore_patterns("__pycache__"))


def test_reference_key_follows_every_source_a_traced_render_runs(ball_scene, tmp_path):
    """Regression: the key hashed the code by a list of names and missed hair shading
    (bake/render/kajiya_kay.py) and every module of bake's subpackages: an edited shader
    silently reused a stale reference. Any edit to any bake module, or to a preview module
    the traced render imports, now changes it; one it never imports does not."""
    _copy_sources(tmp_path)
    base = R.scene_hash(ball_scene, root=tmp_path)
    assert base == R.scene_hash(ball_scene)  # not where the checkout lives

    def edited(path, text=b"\n# edited\n"):
        original = path.read_bytes()
        path.write_bytes(original + text)
        try:
            return R.scene_hash(ball_scene, root=tmp_path)
        finally:
            path.write_bytes(original)

    bake_sources = sorted((tmp_path / "bake").rglob("*.py"))
    assert tmp_path / "bake" / "render" / "kajiya_kay.py" in bake_sources
    missed = [p.relative_to(tmp_path).as_posix() for p in bake_sources if edited(p) == base]
    assert not missed, f"edits that keep the key: {missed}"
    assert edited(tmp_path / "preview" / "reflect.py") != base
    # The report's own text is not what the reference is.
    assert edited(tmp_path / "preview" / "report" / "markdown.py") == base
    # preview modules are found by following the render's imports, not by a list: once
    # reflect.py imports one more (through another), that one is part of the key too.
    reflect = tmp_path / "preview" / "reflect.py"
    reflect.write_text(reflect.read_text() + "\nfrom preview import metrics  # noqa\n")
    with_metrics = R.scene_hash(ball_scene, root=tmp_path)
    assert with_metrics != base
    assert edited(tmp_path / "preview" / "images.py") != with_metrics  # metrics imports it


SYNTHETIC_CURVES = (("traced", None, None), ("cache", "footprint", "radiance"),
                    ("cache", "paper", "radiance"), ("cache", "footprint", "material"))


def _synthetic_rows(t0, span, bake, errors=None):
    """Made-up rows whose times run from t0 to t0 * span (no render); `errors` maps a curve
    to its RMSE scale (default 0.1 for every curve)."""
    rows = R.Rows()
    for method, kernel, rung in SYNTHETIC_CURVES:
        scale = (errors or {}).get((method, kernel, rung), 0.1)
        for i, s in enumerate((1, 4, 16, 64)):
            t = t0 * span ** (i / 3) * (0.5 if method == "cache" else 1.0)
            rows.add(R.ReportRow(method=method, kernel=kernel, hit_lighting=rung, samples=s,
                                 seconds=t, seconds_runs=[t], seconds_reflect=t / 2,
                                 seconds_with_bake=t + bake if method == "cache" else t,
                                 rays=1000, rmse=scale / math.sqrt(s),
                                 flip=scale / 2 / s**0.3, reflector_pixels=100))
    return rows


def _synthetic_report(t0, span, bake):
    """A report dict with made-up rows whose times run from t0 to t0 * span (no render)."""
    rows = _synthetic_rows(t0, span, bake)
    by_rung = {r: {"seconds": {"total": bake}} for r in R.HIT_LIGHTING}
    return {"rows": rows.to_dicts(), "bake": {"seconds": {"total": bake}, "by_rung": by_rung},
            "claim": {"cache_rmse": 0.03, "cache_flip": 0.02}, "scene": "kitchen.toml",
            "size": [640, 360], "reference": {"samples": 1024}}


def test_compare_rungs_on_made_up_rows():
    """The closer rung has the lower error; the faster one the larger speedup at equal RMSE
    (bake reused), each rung's computed as the claim's speedup is; one rung: no verdicts."""
    rows = _synthetic_rows(0.1, 10.0, 1.0, errors={("cache", "footprint", "material"): 0.05})
    bakes = {"radiance": 1.0, "material": 3.0}
    rv = R.compare_rungs(rows, "footprint", "radiance", bakes)
    assert rv["closer"] == rv["closer_flip"] == "material"
    assert rv["rmse_wins"] == {"radiance": 0, "material": 4} and rv["of"] == 4
    assert all(p["rmse"] == "material" for p in rv["per_samples"])
    assert rv["geometric_mean_rmse"]["material"] == pytest.approx(
        rv["geometric_mean_rmse"]["radiance"] / 2)
    # Same time, half the error: tracing needs longer to match it, so material is faster.
    assert rv["faster"] == "material"
    c = rows["cache", "footprint", "material", R.CACHE_SAMPLES]
    assert rv["speedup"]["material"]["rmse"] == R.speedup_at_equal_error(rows, c, 3.0)["rmse"]
    assert rv["speedup"]["material"]["bake_seconds"] == 3.0
    # The kernels are compared on the rung asked for, not across rungs.
    assert R.compare_kernels(rows, "radiance")["of"] == 4
    assert R.compare_kernels(rows, "material")["closer"] is None
    only = R.Rows(r for r in rows if r.hit_lighting != "material")
    one = R.compare_rungs(only, "footprint", "radiance", bakes)
    assert one["swept"] == ["radiance"] and one["closer"] is None and one["faster"] is None
    assert set(one["speedup"]) == {"radiance"}


def test_swept_rungs_and_the_default():
    assert _swept_rungs(("material", "radiance"), None, "radiance") == (
        ("radiance", "material"), "radiance")
    assert _swept_rungs(R.HIT_LIGHTING, "material", "radiance")[1] == "material"
    # The scene's rung not swept: the first swept is the default (as for kernels).
    assert _swept_rungs(("radiance",), None, "material") == (("radiance",), "radiance")
    with pytest.raises(BakeError, match="not among the swept"):
        _swept_rungs(("radiance",), "material", "radiance")
    with pytest.raises(BakeError, match="rungs must be some of"):
        _swept_rungs(("radiance", "glossy"), None, "radiance")


@pytest.mark.parametrize("t0, span, bake", [
    (0.4, 10.0, 5.0),  # the kitchen demo's range: was 2x10^-1 3x10^-1 4x10^-1 ... run together
    (0.05, 3.0, 0.3), (0.003, 1.5, 0.0), (2.0, 1.05, 0.0), (1e-4, 1e4, 2000.0),
    (0.003, 10.0, 0.5)])
def test_time_axis_labels_are_few_and_do_not_overlap(t0, span, bake):
    """Regression: on a time axis of about a decade matplotlib labelled the minor log ticks
    in scientific notation, which overlapped into one unreadable row."""
    import matplotlib.pyplot as plt

    fig = R.draw_error_vs_time(_synthetic_report(t0, span, bake))
    try:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            lo, hi = ax.get_xlim()
            shown = []
            for minor in (False, True):
                for loc, label in zip(ax.xaxis.get_ticklocs(minor=minor),
                                      ax.xaxis.get_ticklabels(minor=minor), strict=True):
                    if (lo * (1 - 1e-9) <= loc <= hi * (1 + 1e-9) and label.get_visible()
                            and label.get_text()):
                        shown.append(label)
            assert 2 <= len(shown) <= 8, [t.get_text() for t in shown]
            boxes = sorted((t.get_window_extent(renderer) for t in shown), key=lambda b: b.x0)
            for a, b in zip(boxes, boxes[1:], strict=False):
                assert a.x1 < b.x0, [t.get_text() for t in shown]
    finally:
        plt.close(fig)


def test_scene_hash_follows_content(ball_scene_dict, mesh_dir):
    from bake.scene.load import scene_from_dict

    a = scene_from_dict(ball_scene_dict, mesh_dir / "scene.toml")
    b = scene_from_dict(ball_scene_dict, mesh_dir / "elsewhere.toml")
    assert R.scene_hash(a) == R.scene_hash(b)  # the path is not the content
    ball_scene_dict["materials"]["ball"]["color"] = [0.1, 0.9, 0.1]
    c = scene_from_dict(ball_scene_dict, mesh_dir / "scene.toml")
    assert R.scene_hash(c) != R.scene_hash(a)


def test_reference_is_two_halves_whose_difference_is_its_noise(tiny, tmp_path):
    """The reference is the sample-weighted mean of two traced renders on seeds of their
    own (the rows' seed + 1 and + 2), and its noise (what it adds to every row's MSE) their
    difference's mean square over 1 / n1 + 1 / n2, times 1 / N: checked against the renders
    themselves, and on made-up halves of known variance (the mean of two halves of variance
    v each has v / 2)."""
    from preview import reflect
    from preview.report.reference import halves, noise_of_halves

    scene, _out, rep = tiny
    ref = rep["reference"]
    ctx = reflect.Context.build(scene)
    a, b = (reflect.render(ctx, "traced", 8, size=SIZE, seed=s) for s in (1, 2))
    with np.load(ref["path"]) as z:
        image, mask = z["image"], z["reflector"]
    assert np.allclose(image, (a.image.astype(np.float64) + b.image) / 2, atol=1e-6)
    d = a.image[mask].astype(np.float64) - b.image[mask]
    assert ref["noise_mse"] == pytest.approx((d * d).mean() / 4) and ref["noise_mse"] > 0
    assert rep["speedup"]["rmse_less_reference_noise"]["reference_noise_mse"] == \
        ref["noise_mse"]
    rng = np.random.default_rng(0)
    v, m = 0.04, np.ones(200_000, bool)
    x, y = (1.0 + rng.normal(0, math.sqrt(v), 200_000) for _ in range(2))
    assert noise_of_halves(x, y, 16, m) == pytest.approx(v / 2, rel=0.02)
    n1, n2 = halves(15)  # odd: 7 and 8 samples, variances c / 7 and c / 8, the mean's c / 15
    x = 1.0 + rng.normal(0, math.sqrt(1.0 / n1), 200_000)
    y = 1.0 + rng.normal(0, math.sqrt(1.0 / n2), 200_000)
    assert noise_of_halves(x, y, 15, m) == pytest.approx(1.0 / 15, rel=0.02)
    assert halves(1) == (0, 1) and noise_of_halves(x, y, 1, m) is None


def test_speedup_on_errors_less_the_reference_noise():
    """Every RMSE less the reference's noise (its mean square) is what the speedup is also
    given on: the same as the plain speedup on rows whose RMSE were those; a traced row
    whose error is within the noise drops out of the curve; no noise, no entry."""
    rows = _synthetic_rows(0.1, 10.0, 1.0, errors={("cache", "footprint", "material"): 0.08})
    c = rows["cache", "footprint", "material", R.CACHE_SAMPLES]  # RMSE 0.08 / 4 = 0.02
    assert "rmse_less_reference_noise" not in R.speedup_at_equal_error(rows, c, 3.0)
    noise = 0.01 ** 2  # traced@64's RMSE is 0.1 / 8 = 0.0125: resolved; none is within it
    got = R.speedup_at_equal_error(rows, c, 3.0, noise)["rmse_less_reference_noise"]
    less = R.Rows(dataclasses.replace(r, rmse=math.sqrt(r.rmse ** 2 - noise)) for r in rows)
    want = R.speedup_at_equal_error(less, less["cache", "footprint", "material", 16], 3.0)
    assert got["cache_error"] == pytest.approx(math.sqrt(c.rmse ** 2 - noise))
    assert got["bake_reused"] == pytest.approx(want["rmse"]["bake_reused"])
    assert got["reference_noise_mse"] == noise
    assert R.less_reference_noise(0.05, 0.03 ** 2) == pytest.approx(0.04)
    assert R.less_reference_noise(0.03, 0.03 ** 2) is None
    # traced@64 (0.0125) within the noise: its curve ends at traced@16 (0.025)
    loud = 0.013 ** 2
    got = R.speedup_at_equal_error(rows, c, 3.0, loud)["rmse_less_reference_noise"]
    kept = R.Rows(dataclasses.replace(r, rmse=math.sqrt(r.rmse ** 2 - loud)) for r in rows
                  if r.rmse ** 2 > loud)
    want = R.speedup_at_equal_error(kept, kept["cache", "footprint", "material", 16], 3.0)
    assert got["bake_reused"] == pytest.approx(want["rmse"]["bake_reused"])


def test_reference_key_is_the_same_in_every_process():
    """Regression: an object's visibility is a frozenset, whose iteration order (and repr,
    which the digest hashed) follows Python's per-process string hashing, so the kitchen's
    key changed from one run to the next and the report re-rendered a reference it had
    (minutes at 1024 samples). Four hash seeds, one key."""
    code = ("from bake.scene.load import load_scene; "
            "from preview.report.digest import scene_hash; "
            f"print(scene_hash(load_scene({str(ROOT / 'assets' / 'kitchen.toml')!r})))")
    keys = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, cwd=ROOT,
                           env={**os.environ, "PYTHONHASHSEED": str(seed)}).stdout.strip()
            for seed in range(4)}
    assert len(keys) == 1 and len(next(iter(keys))) == 64


def test_interpolate_time():
    pts = [(s, s, e) for s, e in ((1.0, 0.1), (4.0, 0.05), (16.0, 0.025))]  # error ~ t^-1/2
    t, extra = R.interpolate_time(pts, 0.05)
    assert t == pytest.approx(4.0) and not extra
    t, extra = R.interpolate_time(pts, 0.1 / math.sqrt(2))
    assert t == pytest.approx(2.0) and not extra
    t, extra = R.interpolate_time(pts, 0.0125)  # beyond the last point: extrapolated
    assert t == pytest.approx(64.0) and extra
    t, extra = R.interpolate_time(pts, 0.2)
    assert t == pytest.approx(0.25) and extra


def test_interpolate_time_extrapolates_in_samples_and_fits_the_times():
    """Past the curve, a render costing a fixed part plus the same per sample, whose error
    falls as a power of the samples, is extrapolated exactly; the time-error segment
    extended in log-log read 13.3 s for its 14.7 s, and with the last row's time 10% slow
    1.30x that; the fit moves 1.14x."""
    pts = [(s, 0.5 + 0.065 * s, 0.12 * s ** -0.53) for s in (16, 32, 64)]
    target = 0.12 * 219.0 ** -0.53
    t, extra = R.interpolate_time(pts, target)
    assert t == pytest.approx(0.5 + 0.065 * 219) and extra
    slow = [*pts[:2], (64, pts[2][1] * 1.1, pts[2][2])]
    assert R.interpolate_time(slow, target)[0] / t == pytest.approx(1.139, abs=0.001)
    t, extra = R.interpolate_time(pts, 0.12 * 8.0 ** -0.53)  # before the first row
    assert t == pytest.approx(0.5 + 0.065 * 8) and extra


def test_cli_report_json(mesh_dir, ball_scene_dict, tmp_path, capsys):
    """`preview report --json` prints exactly one JSON object with every field."""
    from preview.cli import main

    toml = mesh_dir / "scene.toml"
    toml.write_text(tomli_w.dumps(ball_scene_dict))
    code = main(["report", str(toml), "-o", str(tmp_path / "r"), "--json", "--size", "32x18",
                 "--samples", "1", "--reference-samples", "4", "--rungs", "radiance"])
    assert code == 0
    out = capsys.readouterr().out
    rep = json.loads(out)
    assert set(R.REPORT_FIELDS) <= set(rep)
    # --rungs radiance sweeps that rung alone: one bake, its rows, nothing to compare.
    assert {r["hit_lighting"] for r in rep["rows"] if r["method"] == "cache"} == {"radiance"}
    assert list(rep["bake"]["by_rung"]) == ["radiance"]
    assert rep["rungs"]["swept"] == ["radiance"] and rep["rungs"]["closer"] is None
    assert rep["claim"]["hit_lighting"] == "radiance"


def test_cli_bad_input(tmp_path, capsys):
    from preview.cli import main

    assert main(["report", str(tmp_path / "missing.toml"), "-o", str(tmp_path / "r")]) == 2
    assert "missing.toml" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["report", "x.toml", "--samples", "1,-4"])
    for bad in (["--rungs", "radiance,glossy"], ["--hit-lighting", "glossy"]):
        with pytest.raises(SystemExit):
            main(["report", "x.toml", *bad])


def test_cli_claim_rung_must_be_swept(mesh_dir, ball_scene_dict, tmp_path, capsys):
    """--hit-lighting names a rung --rungs leaves out: one line, exit 2, before any work."""
    from preview.cli import main

    toml = mesh_dir / "scene.toml"
    toml.write_text(tomli_w.dumps(ball_scene_dict))
    out = tmp_path / "r"
    assert main(["report", str(toml), "-o", str(out), "--hit-lighting", "material",
                 "--rungs", "radiance"]) == 2
    err = capsys.readouterr().err
    assert "'material' is not among the swept rungs (radiance)" in err
    assert not out.exists()


def test_reference_key_ignores_cache_settings(ball_scene):
    """The traced reference does not depend on the cache's rung, kernel or bins."""
    from dataclasses import replace

    from preview.report.digest import scene_hash

    key = scene_hash(ball_scene)
    for change in ({"hit_lighting": "material"}, {"kernel": "paper"}, {"normal_bins": 6}):
        assert scene_hash(replace(ball_scene, **change)) == key
    assert scene_hash(replace(ball_scene, ao_samples=ball_scene.ao_samples + 1)) != key


def test_rows_count_the_camera_pass_they_reuse(tiny):
    """Every row's time is what a single render costs: the shared camera pass included,
    timed once per round (the median of its runs is reported)."""
    _scene, _out, rep = tiny
    cp = rep["camera_pass"]
    assert cp["seconds"] > 0 and cp["rows_reusing_it"] == len(rep["rows"])
    assert len(cp["seconds_runs"]) == rep["repeats"]
    assert cp["seconds"] == pytest.approx(float(np.median(cp["seconds_runs"])))
    for row in rep["rows"]:
        assert row["seconds"] >= cp["seconds"] + 0.5 * row["seconds_reflect"]


def test_rows_carry_the_reflection_pass_shares_and_the_table_prints_them(tiny):
    """Each ray row keeps where its reflection pass went (embree, turning hits into radiance,
    reuse: `render --json`'s figures, medians over the runs) and the table prints them as
    shares; the cache's three parts are disjoint, so they fit inside the pass."""
    _scene, out, rep = tiny
    rows = R.Rows.from_dicts(rep["rows"])
    for r in rows:
        shares = r.reflect_shares()
        if r.method == "vct":
            assert shares is None
            continue
        embree, lookup, reused, smoothed = shares
        assert 0 < embree <= 1 and 0 < lookup <= 1
        if r.method == "cache":
            assert reused > 0 and smoothed > 0 and r.smoothing_levels > 0
            assert embree + lookup + reused + smoothed <= 1 + 1e-9, r
        else:
            assert reused == 0 and smoothed == 0 and r.smoothing_levels == 0
    table = (out / "report.md").read_text()
    assert "| of it: embree / lookup / reuse / smoothing |" in table
    assert "- Smoothing (cache rows): 3 a-trous level(s)" in table
    c16 = rows["cache", rep["claim"]["kernel"], rep["claim"]["hit_lighting"], 16]
    printed = " / ".join(f"{100 * x:.0f}%" for x in c16.reflect_shares())
    assert f"| {printed} |" in table


def test_summary_says_which_half_of_the_claim_fails():
    """Regression (the demo's line read "does not hold" with no reason: at the kitchen
    camera's 320x180 the bake outweighs the render): the terminal line names the size and,
    where the claim fails, which half and the two times."""
    import io

    from preview.report.markdown import _verdict

    base = {"holds": True, "error_at_most_traced_rmse": True, "faster_with_bake": True,
            "holds_bake_reused": True, "cache_seconds_with_bake": 6.44, "traced_seconds": 2.49}
    assert _verdict(base) == "holds"
    slow = {**base, "holds": False, "faster_with_bake": False}
    line = _verdict(slow)
    assert line.startswith("does not hold") and "faster with the bake: no" in line
    assert "6.44 s against 2.49 s" in line and "error: yes" in line
    assert "with the bake reused it holds" in line
    worse = {**slow, "error_at_most_traced_rmse": False, "holds_bake_reused": False}
    assert "error: no" in _verdict(worse) and "reused it does not hold" in _verdict(worse)
    out = io.StringIO()
    R.print_summary({"claim": {**slow, "cache_samples": 16, "traced_samples": 64,
                               "hit_lighting": "material"},
                     "speedup": {"with_bake": 0.64, "bake_reused": 4.6},
                     "rungs": {"closer": "material", "faster": "material"},
                     "bake": {"by_rung": {"material": {"seconds": {"total": 5.5}}}},
                     "kernels": {"closer": "footprint"}, "size": [320, 180], "rows": [],
                     "files": {k: k for k in ("markdown", "json", "plot", "side_by_side")}},
                    out)
    assert "claim at 320x180" in out.getvalue() and "6.44 s against 2.49 s" in out.getvalue()


def test_rows_are_timed_in_rounds():
    """`repeats` runs are taken in rounds, every row once per round (a drifting machine then
    slows all rows alike); each row keeps every run's time and its first render's error, and
    only the images asked for are held."""
    from types import SimpleNamespace

    from preview.report.run import _row, _timed_rounds

    order, count = [], {}
    ref = np.zeros((2, 2, 3), np.float32)
    mask = np.ones((2, 2), bool)

    def render_row(row):
        order.append(row)
        count[row] = count.get(row, 0) + 1
        image = np.full((2, 2, 3), 0.1 * count[row], np.float32)  # later runs differ
        stats = {"seconds_reflect": 0.5 * count[row], "reuse_neighbours": 3}
        return SimpleNamespace(image=image, rays=10, seconds=float(count[row] + len(row[0])),
                               stats=stats)

    plan = [("traced", None, None, 4), ("cache", "footprint", "material", 16)]
    timed, images = _timed_rounds(plan, 3, render_row, ref, mask, lambda row: row[0] == "cache",
                                  lambda: order.append("camera pass"))
    assert order == (["camera pass"] + plan) * 3  # each round's camera pass before its rows
    assert list(images) == [plan[1]] and np.allclose(images[plan[1]], 0.1)
    t = timed[plan[1]]
    assert t.runs == [6.0, 7.0, 8.0] and t.parts["seconds_reflect"] == [0.5, 1.0, 1.5]
    assert t.rmse == pytest.approx(0.1)  # the first round's image, not a later one's
    row = _row(*plan[1], t, 2.0, mask)
    assert (row.seconds, row.seconds_reflect, row.seconds_with_bake) == (7.0, 1.0, 9.0)
    assert row.reuse_neighbours == 3 and row.rays == 10


def test_the_report_says_where_the_cache_rows_took_fewer_samples():
    """A row's mean samples below its count (the allocation) is said once per count; rows
    at their count (uniform, traced) say nothing."""
    rows = _synthetic_rows(1.0, 10.0, 2.0)
    assert _allocation_line(rows) is None  # every row at its count (0: not reported)
    fewer = [dataclasses.replace(r, samples_mean=r.samples * 0.625 if r.samples >= 4
                                 else float(r.samples)) if r.method == "cache" else r
             for r in rows]
    line = _allocation_line(fewer)
    assert line.count("16 -> 10.0") == 1 and "4 -> 2.5" in line and "64 -> 40.0" in line
    assert "1 ->" not in line
