"""Smoke tests of the benchmarks (preview/bench): each one's `main` run end to end on tiny
scenes and sizes, checking what it prints (or returns) has the rows, columns and machine
line it should, with finite figures. Benchmarks are not tests: nothing here checks a time."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from preview.bench import ab as bench_ab
from preview.bench import allocate as bench_allocate
from preview.bench import bake as bench_bake
from preview.bench import bake_memory as bench_bake_memory
from preview.bench import brickmap as bench_brickmap
from preview.bench import hair as bench_hair
from preview.bench import hits as bench_hits
from preview.bench import kernels as bench_kernels
from preview.bench import noise as bench_noise
from preview.bench import scaling as bench_scaling
from preview.bench import tiles as bench_tiles
from preview.bench import trace as bench_trace
from preview.bench import viewer as bench_viewer

ROOT = Path(__file__).resolve().parents[1]
NUMBER = r"[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|nan|inf)"


def tiny(name, folder, **values):
    """assets/NAME.toml with top-level `key = value` lines replaced (each must exist, so a
    renamed key fails here instead of making the test slow), written into `folder`."""
    text = (ROOT / "assets" / f"{name}.toml").read_text()
    for key, value in values.items():
        text, n = re.subn(rf"^{key} = [^#\n]*", f"{key} = {value}", text, flags=re.M)
        assert n, f"assets/{name}.toml has no {key!r} line"
    path = Path(folder) / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def potato(tmp_path_factory):
    """The potato scene, coarse (a few thousand micropolygons) and 48x27."""
    return tiny("potato", tmp_path_factory.mktemp("potato"), rate=0.03,
                resolution="[48, 27]")


def numbers(line):
    return [float(x) for x in re.findall(NUMBER, line)]


def finite_positive(values):
    return bool(values) and all(math.isfinite(v) and v > 0 for v in values)


def finite(values):
    """Finite and not negative (figures printed rounded, such as seconds, may show 0)."""
    return bool(values) and all(math.isfinite(v) and v >= 0 for v in values)


def machine_line(out):
    lines = [ln for ln in out.splitlines() if ln.lower().startswith("machine:")]
    assert len(lines) == 1, out
    assert "cores" in lines[0], lines[0]
    return lines[0]


def rows(out, names):
    """{name: that row's numbers} for the table rows of each name: the name, then numbers
    only (a speedup's trailing x allowed)."""
    found = {}
    for ln in out.splitlines():
        head, *cells = ln.split() or [""]
        if head in names and cells and all(re.fullmatch(NUMBER + "x?", c) for c in cells):
            assert head not in found, out
            found[head] = [float(c.rstrip("x")) for c in cells]
    assert set(found) == set(names), out
    return found


def interleaved(results, rounds, methods=("cache", "traced")):
    """Every run of a two-tree benchmark (`ab`, `kernels`): both trees, each with `rounds`
    runs of every method."""
    assert set(results) == {"other", "this"}
    for tree in results.values():
        assert {m: len(r) for m, r in tree.items()} == {m: rounds for m in methods}
    return [r for tree in results.values() for m in tree.values() for r in m]


def range_table(out):
    """The markdown table's lines (header first, the |---| rule left out): a label column
    and one per method and tree."""
    table = [ln for ln in out.splitlines() if ln.startswith("| ")]
    assert table[0].count("|") == 6, table[0]
    return table


def ranges(lines):
    """Each line's cells (after its label) are low-high ranges."""
    for ln in lines:
        cells = [c.strip() for c in ln.strip("|").split("|")[1:]]
        assert all(re.fullmatch(rf"{NUMBER}-{NUMBER}", c) for c in cells), ln


def test_trace(potato, capsys):
    bench_trace.main([str(potato), "--rays", "3000", "--repeats", "1"])
    out = capsys.readouterr().out
    machine_line(out)
    assert re.search(r"triangles; 3000 incoherent rays, median of 1", out), out
    for name, values in rows(out, ["intersect", "occluded"]).items():
        # plain Mrays/s, ours, speedup, ours on one thread, its scaling
        assert len(values) == 5 and finite_positive(values), (name, values)


def test_brickmap(capsys):
    bench_brickmap.main(["3000", "--lookups", "2000"])
    out = capsys.readouterr().out
    assert "numba" in machine_line(out)
    assert re.search(r"^points: [1-9][\d,]*, micropolygon edge", out, re.M), out
    build = next(ln for ln in out.splitlines() if ln.startswith("build:"))
    assert len(numbers(build.split(";")[0])) == 3 and finite(numbers(build.split(";")[0]))
    assert re.search(r"bricks per level \[1, [1-9]", build), build
    look = next(ln for ln in out.splitlines() if ln.startswith("lookup"))
    assert "2,000 surface points" in look, look
    coverage = float(look.rsplit("mean coverage", 1)[1])
    assert 0 < coverage <= 1, look
    memory = next(ln for ln in out.splitlines() if ln.startswith("memory:"))
    assert finite_positive(numbers(memory.split("(")[0])), memory
    assert "dense finest grid" in out and "load average after" in out


def test_bake(potato, capsys):
    bench_bake.main([str(potato), "--size", "32x18", "--samples", "2",
                     "--reference-samples", "4"])
    out = capsys.readouterr().out
    machine_line(out)
    assert re.search(r"^uniform bake: \d+ points", out, re.M), out
    assert re.search(r"lookups: " + NUMBER + r" M/s", out), out
    assert re.search(r"^need estimate: \d+ rays", out, re.M), out
    table = rows(out, ["uniform", "need"])
    for name, (points, mib, seconds, err) in table.items():
        assert points >= 1000 and finite([mib, seconds]) and finite_positive([err]), (name, table)
    ratio = next(ln for ln in out.splitlines() if ln.startswith("need/uniform"))
    assert len(numbers(ratio)) == 4 and finite(numbers(ratio)), ratio


def test_hair(tmp_path, capsys):
    fur = tiny("fur", tmp_path, rate=0.03, resolution="[64, 36]", count=300, ao_samples=2)
    bench_hair.main(["--scene", str(fur), "--samples", "2", "--repeats", "1"])
    out = capsys.readouterr().out
    machine_line(out)
    assert "bake (full groom, 300 strands)" in out, out
    table = {}
    for ln in out.splitlines():
        m = re.match(r"\s*(1\.00|0\.50|0\.10)\s", ln)
        if m:
            table[float(m.group(1))] = numbers(ln)[1:]
    assert set(table) == {1.0, 0.5, 0.1}, out
    for g, (tris, mb, embree, render_s, err, err_all) in table.items():
        assert tris > 0 and finite([mb, embree, render_s, err, err_all]), (g, table)
    assert table[1.0][4] == 0 and table[1.0][5] == 0  # g = 1 against itself
    assert table[1.0][0] > table[0.5][0] > table[0.1][0]  # coarser grooms, fewer triangles
    scale = next(ln for ln in out.splitlines() if ln.startswith("for scale"))
    pixels, noise, bare = numbers(scale)[0], *numbers(scale)[-2:]
    assert pixels > 0 and finite_positive([noise, bare]), scale


def test_scaling(tmp_path, capsys):
    assert bench_scaling.main(["-o", str(tmp_path), "--spheres", "1,2", "--rate", "0.1",
                               "--rates", "0.1,0.05", "--sizes", "16x9,32x18",
                               "--lookups", "2000"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"^Machine: .+; \d+ cores; Python", out, re.M), out
    res = json.loads((tmp_path / "scaling.json").read_text())
    assert (tmp_path / "scaling.md").read_text() in out
    assert (tmp_path / "scaling.png").stat().st_size > 0
    assert res["machine"]["cores"] >= 1 and res["lookups"] == 2000
    assert [p["spheres"] for p in res["objects"]] == [1, 2]
    assert [p["rate"] for p in res["dicing"]] == [0.1, 0.05]
    for p in res["objects"] + res["dicing"]:
        assert finite_positive([p["micropolygons"], p["bake_seconds"], p["bytes"],
                                p["bricks"], p["lookup_ns"]]), p
    assert res["dicing"][1]["micropolygons"] > res["dicing"][0]["micropolygons"]
    assert [(r["width"], r["height"]) for r in res["resolution"]] == [(16, 9), (32, 18)]
    for r in res["resolution"]:
        assert r["reflector_pixels"] > 0 and finite_positive([r["render_seconds"]]), r
    for key, fit in res["fits"].items():
        assert fit is not None and math.isfinite(fit["exponent"]), (key, fit)
    assert out.count("| objects |") == 2 and out.count("| dicing |") == 2


def test_viewer(gl, potato, capsys):
    res = bench_viewer.main(["--scene", str(potato), "--size", "96x54", "--frames", "1",
                             "--samples", "1", "--refine-depth", "3", "--json"], ctx=gl)
    printed = json.loads(capsys.readouterr().out)
    assert printed["frame_seconds"] == res["frame_seconds"]
    assert res["machine"]["cores"] >= 1 and res["machine"]["gl"]
    assert res["size"] == [96, 54] and res["refine_depth"] == 3 and res["refine_seconds"] > 0
    assert len(res["bricks"]) == 4 and all(n > 0 for n in res["bricks"]), res["bricks"]
    modes = res["frame_seconds"]
    assert len(modes) == 15 and finite_positive(list(modes.values())), modes
    assert {"beauty", "cache, moving", "cache, still", "spheres, moving",
            "bricks + voxels in slab"} <= set(modes)
    assert sum(res["voxels"]) > 0 and res["lattice"]["points"] > 0
    assert len(res["outline_segments"]) == len(res["bricks"])
    sb = res["side_by_side"]
    assert 0 < sb["first_frame_seconds"] <= sb["final_seconds"], sb
    assert bench_viewer.report(res) is res  # the text report of the same figures
    text = capsys.readouterr().out
    assert machine_line(text).endswith(res["machine"]["gl"])
    for name in modes:
        assert re.search(rf"^  {re.escape(name)}\s+{NUMBER} ms\s+{NUMBER} fps$", text,
                         re.M), (name, text)
    assert "cache refined to depth 3" in text and "side-by-side 32x" in text, text


def test_viewer_reflections(gl, potato, capsys):
    """`--reflections`: every case of `reflection_cases` timed (wall and CPU per frame), the
    scales each drew at (the fixed ones theirs, the adaptive one from its panel's up), and
    the text report's rows."""
    res = bench_viewer.main(["--scene", str(potato), "--size", "48x27", "--frames", "1",
                             "--repeat", "1", "--reflections", "--json"], ctx=gl)
    assert json.loads(capsys.readouterr().out)["frame_seconds"] == res["frame_seconds"]
    cases = bench_viewer.reflection_cases()
    frames, cpu = res["frame_seconds"], res["frame_cpu_seconds"]
    assert set(frames) == set(cases) == set(cpu), frames
    assert finite_positive(list(frames.values())) and finite(list(cpu.values()))
    for name, (s, _) in cases.items():
        assert len(res["frame_seconds_runs"][name]) == 1
        scales = res["frame_scales"][name]
        if name.startswith("reflections"):
            fixed = s.vct_budget_ms == 0
            assert scales and all(x == s.vct_scale if fixed else x >= s.vct_scale
                                  for x in scales), (name, scales)
    assert len(res["load_before"]) == len(res["load_after"]) == 3
    bench_viewer.reflections_report(res)
    text = capsys.readouterr().out
    machine_line(text)
    for name in cases:
        assert re.search(rf"^  {re.escape(name)}\s+{NUMBER} ms\s+{NUMBER} fps\s+cpu\s+"
                         rf"{NUMBER} ms", text, re.M), (name, text)


def test_lookdev_bench_smoke(capsys):
    from preview.bench import lookdev

    assert lookdev.main(["--size", "32x18", "--samples", "2"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("machine: ")
    assert "reflector table: cone x1.5: render, rebaked []" in out
    line = next(x for x in out.splitlines() if x.startswith("material of potato"))
    assert "rebaked ['potato']" in line and "of the full bake" in line
    err = float(line.rsplit(" ", 1)[1])
    assert err <= 1e-3


def test_bake_memory(potato, capsys):
    res = bench_bake_memory.main([str(potato), "--rates", "0.03", "--chunk", "2000"])
    out = capsys.readouterr().out
    machine_line(out)
    assert "streaming chunk 2000 micropolygons" in out, out
    assert [r["mode"] for r in res] == ["one-shot", "streaming"], res
    assert res[0]["points"] == res[1]["points"] > 2000, res  # the streaming one streamed
    for r in res:
        assert finite_positive([r["peak_bytes"], r["seconds"], r["cache_bytes"]]), r
        line = next(ln for ln in out.splitlines() if ln.startswith(r["mode"]))
        assert len(numbers(line.split(None, 1)[1])) == 10, line  # (with the warm peak)


def test_ab(potato, tmp_path, capsys):
    """Two trees interleaved (this one against itself here): every round of both methods
    ran in each tree, and the table has every stage with a range per method and tree."""
    results = bench_ab.main([str(ROOT), str(potato), "--rounds", "2", "--size", "24x14",
                             "--samples", "2"])
    out = capsys.readouterr().out
    machine_line(out)
    runs = interleaved(results, 2)
    for r in runs:
        assert r["seconds"] >= r["seconds_reflect"] > 0
    assert results["this"]["traced"][0]["seconds_reflect_in_reuse"] == 0.0
    # the header, a row per stage, the steal share (the |---| rule starts otherwise)
    table = range_table(out)
    assert len(table) == 1 + len(bench_ab.STAGES) + 1
    ranges(table[1:-1])
    with pytest.raises(SystemExit):
        bench_ab.main([str(tmp_path)])  # not a source tree: a usage error


def test_kernels(potato, capsys):
    """One thread's functions of a render, this tree against itself: every round ran in
    each tree, and the table has the pass's wall time and the top functions with a range
    per tree; the pass holds more than any one function."""
    # the cache method alone: each run is a fresh process (the suite's time, not the tool's)
    results = bench_kernels.main([str(potato), "--method", "cache", "--other", str(ROOT),
                                  "--rounds", "1", "--size", "24x14", "--samples", "2",
                                  "--top", "5"])
    out = capsys.readouterr().out
    machine_line(out)
    for run in interleaved(results, 1, ("cache",)):
        own = [v for k, v in run.items() if k != bench_kernels.PASS]
        assert run[bench_kernels.PASS] > 0 and max(own) <= run[bench_kernels.PASS] * 1.5
    assert any("lookup_bins_kernel" in k for k in results["this"]["cache"][0])
    table = [ln for ln in out.splitlines() if ln.startswith("| ")]
    assert table[0].count("|") == 4 and len(table) == 2 + 5  # header, the pass, 5 functions
    ranges(table[1:])
    with pytest.raises(SystemExit):
        bench_kernels.main([str(potato), "--rounds", "0"])


def test_allocate(potato, tmp_path, capsys):
    """Both allocations on every seed, against a reference kept in --out (the second run
    reads it back), and a table row per allocation of positive figures."""
    args = [str(potato), "--size", "48x27", "--samples", "4", "--seeds", "2",
            "--reference-samples", "8", "--out", str(tmp_path / "ref")]
    rows = bench_allocate.main(args)
    out = capsys.readouterr().out
    machine_line(out)
    assert {m: len(r) for m, r in rows.items()} == {"objects": 2, "uniform": 2}
    for e, t, pilot, n in rows["objects"] + rows["uniform"]:
        assert e > 0 and t > 0 and pilot >= 0 and 0 < n <= 4
    assert all(pilot == 0 and n == 4 for _e, _t, pilot, n in rows["uniform"])
    table = [ln for ln in out.splitlines() if ln.startswith("| ")]
    assert len(table) == 1 + 2 and all(len(numbers(ln)) >= 5 for ln in table[1:])
    assert len(list((tmp_path / "ref").glob("reference-*.npz"))) == 1
    bench_allocate.main(args)
    assert len(list((tmp_path / "ref").glob("reference-*.npz"))) == 1


def test_tiles(potato, capsys):
    """The per-tile prediction: one row per pair of seeds, each allocation within its
    budget (twice --low rays a reflector pixel, on the ladder), a variance ratio to the
    uniform count that is positive, and the machine named."""
    rows = bench_tiles.main([str(potato), "--size", "48x27", "--low", "2", "--seeds", "4",
                             "--tile", "4"])
    out = capsys.readouterr().out
    machine_line(out)
    assert len(rows) == 2
    for corr, p10, p50, p90, ratio, rays in rows:
        assert -1.0 <= corr <= 1.0 and p10 <= p50 <= p90
        assert ratio > 0 and 2.0 <= rays <= 4.0 + 1e-9
    assert "oracle allocation" in out


def test_tile_allocation_spends_its_budget_where_variance_falls_most():
    """`bench.tiles.allocate_tiles` on three tiles of one pixel: the tile whose variance falls
    most per added ray is upgraded first, the mean stays within budget."""
    count = np.array([[1.0, 1.0, 1.0]])
    ladder = [1, 2, 4, 8]
    predicted = {n: np.array([[1.0, 10.0, 0.1]]) / n for n in ladder}
    choice = bench_tiles.allocate_tiles(predicted, count, ladder, 2)
    assert choice == {(0, 0): 0, (0, 1): 2, (0, 2): 0}  # 1 + 4 + 1 = 6 rays: a mean of 2
    v, rays = bench_tiles.variance_of(choice, predicted, count, ladder)
    assert rays == 2.0 and v == 1.0 + 2.5 + 0.1


def test_hits(potato, tmp_path, capsys):
    """Reads against shading at the table's reflection hits on the potato scene: a row per
    object hit, each with positive means; the flat wall, lit evenly, reads within 15% of its
    shading (the counter and backsplash of the kitchen: within 1.2%); the hits and the
    near-field ones are at most the rays traced; a wrong object, band or a missing cache is
    a usage error."""
    from bake.cli import main as bake_main

    cache = tmp_path / "potato.rcache"
    assert bake_main([str(potato), "-o", str(cache), "--rate", "0.03"]) == 0
    args = [str(potato), "--cache", str(cache), "--size", "48x27", "--object", "table",
            "--samples", "4", "--shade-samples", "8"]
    got, near = bench_hits.main(args)
    out = capsys.readouterr().out
    machine_line(out)
    assert "wall" in got  # (at 48x27 and 4 rays the table's other hits are near field)
    for n, shaded, read, _share in got.values():
        assert n > 0 and shaded > 0 and read > 0
    n, shaded, read, _ = got["wall"]
    assert abs(read / shaded - 1) < 0.15, (read, shaded)
    table = [ln for ln in out.splitlines() if ln.startswith("| ")]
    assert len(table) == 1 + len(got)
    pixels = int(re.search(r"\((\d+) pixels\)", out).group(1))
    assert sum(v[0] for v in got.values()) + near <= pixels * 4
    for bad in (["--object", "nothing"], ["--rows", "0.5,0.2"]):
        with pytest.raises(SystemExit):
            bench_hits.main(args + bad)
    with pytest.raises(SystemExit):
        bench_hits.main([str(potato), "--object", "table", "--size", "48x27"])


def test_noise(potato, tmp_path, capsys):
    """The error split: MSE = variance + the rest to rounding, every object's row, the
    noisiest pixels' shares rising with their fraction, the machine named; the reference
    kept in --out for the next run."""
    args = [str(potato), "--size", "48x27", "--samples", "4", "--seeds", "3",
            "--reference-samples", "8", "--area-samples", "2",
            "--out", str(tmp_path / "ref")]
    got = bench_noise.main(args)
    out = capsys.readouterr().out
    machine_line(out)
    assert got["mse"] > 0 and got["variance"] > 0 and got["reference_noise"] > 0
    assert got["mse"] == pytest.approx(got["variance"] + got["rest"], rel=1e-9)
    assert sum(share for *_, share in got["objects"].values()) == pytest.approx(1.0)
    held = got["concentration"]
    assert all(0 < a <= b <= 1 for a, b in zip(held, held[1:], strict=False))
    assert "(area points 2)" in out
    assert len(list((tmp_path / "ref").glob("reference-*.npz"))) == 1


def test_noise_split_is_the_seeds_variance_and_their_mean_against_the_reference():
    """`bench.noise.decompose` on made-up renders: a reference of zeros, three seeds of one
    pixel at 0, 1, 2: MSE (0 + 1 + 4) / 3, variance 1 (unbiased), the rest the mean's squared
    error 1 less the noise expected in a mean of three, 1/3; MSE their sum. And
    `concentration` of one large and three small variances."""
    ref = np.zeros((1, 1, 3))
    mask = np.ones((1, 1), bool)
    images = np.array([[[[b, b, b]]] for b in (0.0, 1.0, 2.0)])
    mse, var, rest = bench_noise.decompose(images, ref, mask)
    assert var[0] == pytest.approx(1.0) and rest[0] == pytest.approx(1.0 - 1.0 / 3.0)
    assert mse[0] == pytest.approx((0.0 + 1.0 + 4.0) / 3.0)
    assert mse[0] == pytest.approx(var[0] + rest[0])
    assert bench_noise.concentration([97.0, 1.0, 1.0, 1.0], (0.25, 0.5)) == \
        pytest.approx([0.97, 0.98])
