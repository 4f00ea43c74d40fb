"""`preview export CACHE --vtk OUT`: the brickmap for ParaView.

A vtkMultiBlockDataSet (pyvista.MultiBlock, written as ``OUT.vtm`` plus a folder of
``.vti`` pieces) with one block per level, each a MultiBlock of one vtkImageData per brick:
8x8x8 cells of the brick's voxels (origin at the brick corner, spacing = voxel size), with
cell data ``radiance`` (sums / weight, 0 where the weight is 0), ``weight`` (coverage as
stored), ``covered`` (weight > 0) and ``level``. Blocks are named ``level{l}`` and
``brick{bx}_{by}_{bz}``; a map with normal bins adds a block ``normal_bins`` holding
``bin+X`` ... ``bin-Z``, each laid out the same way (`bake.cache.normal_bins`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bake.cache.grid import unpack_keys
from bake.cache.normal_bins import BIN_NAMES
from bake.errors import BakeError


def brick_image(bm, level, b):
    """A pyvista.ImageData of brick b of `level`, its voxels as cells."""
    import pyvista as pv

    lv = bm.levels[level]
    key = int(lv.keys[b])
    idx = unpack_keys(key)[0]
    v = bm.voxel_size(level)
    img = pv.ImageData(dimensions=(9, 9, 9), spacing=(v, v, v),
                       origin=tuple(bm.origin + idx * 8 * v))
    d = lv.data[b]  # (z, y, x, C+1); VTK cell order is x fastest, which is C order here
    w = d[..., -1].reshape(-1)
    S = d[..., :-1].reshape(-1, d.shape[-1] - 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rad = np.where(w[:, None] > 0, S / w[:, None], 0.0).astype(np.float32)
    img.cell_data["radiance"] = rad
    img.cell_data["weight"] = w.astype(np.float32)
    img.cell_data["covered"] = (w > 0).astype(np.uint8)
    img.cell_data["level"] = np.full(w.shape, level, np.int32)
    return img


def export_vtk(bm, out, levels=None):
    import pyvista as pv

    out = Path(out)
    if out.suffix.lower() != ".vtm":
        out = out.with_suffix(".vtm")
    levels = list(range(bm.depth + 1)) if levels is None else list(levels)
    for lvl in levels:
        if not 0 <= lvl <= bm.depth:
            raise BakeError(f"{out}: level {lvl} outside 0..{bm.depth}")
    root, blocks = _levels_block(bm, levels)
    if bm.bins:

        bins = pv.MultiBlock()
        for name, m in zip(BIN_NAMES, bm.bins, strict=True):
            block, n = _levels_block(m, levels)
            bins.append(block, f"bin{name}")
            blocks += n
        root.append(bins, "normal_bins")
    out.parent.mkdir(parents=True, exist_ok=True)
    root.save(str(out))
    return {"path": str(out), "blocks": blocks, "levels": levels,
            "brick_counts": [len(bm.levels[lv].keys) for lv in levels],
            "bins": len(bm.bins or ())}


def _levels_block(bm, levels):
    """(MultiBlock of `level{l}` blocks of brick images, number of bricks) of one map."""
    import pyvista as pv

    root = pv.MultiBlock()
    blocks = 0
    for lvl in levels:
        mb = pv.MultiBlock()
        keys = bm.levels[lvl].keys
        for b in range(len(keys)):
            k = int(keys[b])
            mb.append(brick_image(bm, lvl, b), "brick{}_{}_{}".format(*unpack_keys(k)[0]))
            blocks += 1
        root.append(mb, f"level{lvl}")
    return root, blocks
