"""`preview export`: the brickmap as VTK, read back with pyvista."""

from __future__ import annotations

import numpy as np
import pytest

from bake.cache.brickmap import build_brickmap


@pytest.fixture
def small_map():
    rng = np.random.default_rng(2)
    P = rng.random((3000, 3)) * [1.0, 0.02, 1.0]  # a thin slab: bricks only where points are
    rad = np.c_[P[:, 0], np.full(len(P), 0.5), 1 - P[:, 2]]
    return build_brickmap(P, np.full(len(P), 1e-4), rad, 1.0 / 16)


def test_export_reads_back(small_map, tmp_path):
    import pyvista as pv

    from preview.export import export_vtk

    bm = small_map
    rep = export_vtk(bm, tmp_path / "map.vtm")
    assert rep["brick_counts"] == bm.brick_counts()
    mb = pv.read(rep["path"])
    assert len(mb) == bm.depth + 1
    for lvl in range(bm.depth + 1):
        level = mb[f"level{lvl}"]
        lv = bm.levels[lvl]
        assert len(level) == len(lv.keys)
        for b, key in enumerate(lv.keys):
            key = int(key)
            m = (1 << 21) - 1
            img = level[f"brick{key & m}_{(key >> 21) & m}_{key >> 42}"]
            v = bm.voxel_size(lvl)
            np.testing.assert_allclose(img.spacing, [v] * 3)
            np.testing.assert_allclose(img.origin, bm.origin + 8 * v * np.array(
                [key & m, (key >> 21) & m, key >> 42]), rtol=1e-12, atol=1e-12)
            w = lv.data[b][..., 3]
            np.testing.assert_array_equal(img.cell_data["weight"], w.reshape(-1))
            assert np.all(img.cell_data["level"] == lvl)
            # Cell centres: voxel (ix, iy, iz) -> data[b, iz, iy, ix]; radiance = sum / weight.
            iz, iy, ix = np.unravel_index(np.argmax(w), w.shape)
            cell = img.find_containing_cell(bm.origin + v * (8 * np.array(
                [key & m, (key >> 21) & m, key >> 42]) + [ix + 0.5, iy + 0.5, iz + 0.5]))
            want = lv.data[b][iz, iy, ix, :3] / w[iz, iy, ix]
            np.testing.assert_allclose(img.cell_data["radiance"][cell], want, rtol=1e-6)


def test_export_command(small_map, tmp_path, capsys):
    import json

    from bake.cache.cachefile import save_brickmap
    from preview.cli import main

    save_brickmap(tmp_path / "m.rcache", small_map)
    assert main(["export", str(tmp_path / "m.rcache"), "--vtk", str(tmp_path / "out.vtm"),
                 "--levels", "0,1", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["levels"] == [0, 1] and (tmp_path / "out.vtm").exists()
    assert main(["export", str(tmp_path / "m.rcache"), "--vtk", str(tmp_path / "o.vtm"),
                 "--levels", "99"]) == 2


def test_export_writes_the_normal_bins(tmp_path):
    import pyvista as pv

    from bake.cache.normal_bins import BIN_NAMES
    from preview.export import export_vtk

    rng = np.random.default_rng(4)
    P = rng.random((3000, 3)) * [1.0, 0.02, 1.0]
    N = np.tile([0.0, 1.0, 0.0], (3000, 1))
    N[::3] = [0.6, -0.8, 0.0]  # some points in +X and -Y too
    bm = build_brickmap(P, np.full(3000, 1e-4), np.ones((3000, 3)), 1.0 / 16, normals=N,
                        normal_bins=6)
    rep = export_vtk(bm, tmp_path / "bins.vtm")
    assert rep["bins"] == 6
    assert rep["blocks"] == sum(bm.brick_counts()) + sum(sum(b.brick_counts()) for b in bm.bins)
    mb = pv.read(rep["path"])
    bins = mb["normal_bins"]
    assert [bins.get_block_name(i) for i in range(len(bins))] == [f"bin{n}" for n in BIN_NAMES]
    for name, m in zip(BIN_NAMES, bm.bins, strict=True):
        for lvl in range(m.depth + 1):
            assert len(bins[f"bin{name}"][f"level{lvl}"]) == len(m.levels[lvl].keys)
    # Each bin's exported weights sum to its share of the area: +Y 2000 points x 1e-4, -Y
    # and +X the rest's 0.8^2 and 0.6^2 (every level holds all the area once).
    for name, want in (("+Y", 0.2), ("-Y", 0.064), ("+X", 0.036)):
        level = bins[f"bin{name}"][f"level{bm.depth}"]
        got = sum(float(level[i].cell_data["weight"].sum()) for i in range(len(level)))
        assert got == pytest.approx(want, rel=1e-5), name
    m = bm.bins[2]
    lv = m.levels[m.depth]
    key = int(lv.keys[0])
    mask = (1 << 21) - 1
    img = bins["bin+Y"][f"level{m.depth}"][f"brick{key & mask}_{(key >> 21) & mask}_{key >> 42}"]
    np.testing.assert_array_equal(img.cell_data["weight"], lv.data[0][..., 3].reshape(-1))
    assert sum(bm.bins[4].brick_counts()) == 0  # nothing faces +Z: an empty bin, still written
