"""`preview export`: the brickmap as VTK, read back with pyvista."""

from __future__ import annotations

import numpy as np
import pytest

from bake.brickmap import build_brickmap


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

    from bake.cachefile import save_brickmap
    from preview.cli import main

    save_brickmap(tmp_path / "m.rcache", small_map)
    assert main(["export", str(tmp_path / "m.rcache"), "--vtk", str(tmp_path / "out.vtm"),
                 "--levels", "0,1", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["levels"] == [0, 1] and (tmp_path / "out.vtm").exists()
    assert main(["export", str(tmp_path / "m.rcache"), "--vtk", str(tmp_path / "o.vtm"),
                 "--levels", "99"]) == 2
