"""`bake --dask local:2` (bake.pipeline.distributed) against the in-process bake.

The Dask bake runs the streaming bake's chunks as tasks on worker processes and adds their
partial sums, so its cache must hold the in-process cache's bricks exactly, with the same sums
up to summation order, and render the same image. The chunk and stream sizes are set small in
this process (the client cuts the chunks), so the small scene makes several tasks. The task
function is replaced here by wrappers that fail, once or always: cloudpickle ships them to
the workers by value."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest
import tomli_w

from bake.cache.cachefile import load_brickmap
from bake.cli import main as bake_main
from bake.pipeline import bakery, dice
from bake.pipeline.bakery import bake_scene
from bake.scene.load import load_scene
from preview.reflect import Context, render
from tests.conftest import ball_on_floor

distributed = pytest.importorskip("dask.distributed")
cloudpickle = pytest.importorskip("cloudpickle")
from bake.pipeline import distributed as bake_dask  # noqa: E402  (needs dask: after the skip)

RATE = "0.08"


@pytest.fixture
def scene_file(mesh_dir, monkeypatch):
    monkeypatch.setattr(dice, "STREAM_BLOCK", 700)
    monkeypatch.setattr(bakery, "CHUNK_POINTS", 4000)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield _write(mesh_dir)
    cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def _write(mesh_dir):
    d = ball_on_floor(mesh_dir)
    d["scene"]["normal_bins"] = 6
    d["materials"]["ball"]["dents"] = {"amplitude": 0.01, "scale": 0.2}
    path = mesh_dir / "scene.toml"
    path.write_text(tomli_w.dumps(d))
    return path


def _fails_once(marker):
    """The task, failing on its first run for a chunk that starts inside an object (a marker
    file says it has failed: the retry runs on whichever worker, in another process)."""
    original = bake_dask._chunk_sums

    def task(shipped, chunk):
        if chunk[0].start > 0 and not marker.exists():
            marker.write_text("failed once")
            raise RuntimeError("worker lost its chunk")
        return original(shipped, chunk)

    return task


def _always_fails(shipped, chunk):
    if chunk[0].start > 0:
        raise RuntimeError("this chunk always fails")
    return bake_dask._chunk_sums(shipped, chunk)


# what a local cluster must not change in the client's process: the nanny writes its
# workers' environment there too, and numba refuses a NUMBA_NUM_THREADS changed after its
# threads started (every later parallel kernel of the process raised)
CLIENT_ENVIRON = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                  "OPENBLAS_NUM_THREADS", "MALLOC_TRIM_THRESHOLD_")


def test_dask_local2_equals_in_process(scene_file, tmp_path, monkeypatch, capsys):
    environ = {k: os.environ.get(k) for k in CLIENT_ENVIRON}
    marker = tmp_path / "failed"
    monkeypatch.setattr(bake_dask, "_chunk_sums", _fails_once(marker))
    addresses = []
    original = bake_dask.bake_on_dask

    def spy(scene, client, **kwargs):
        addresses.append(client.scheduler.address)
        addresses.extend(client.scheduler_info()["workers"])
        return original(scene, client, **kwargs)

    monkeypatch.setattr(bake_dask, "bake_on_dask", spy)
    out = tmp_path / "dask.rcache"
    assert bake_main([str(scene_file), "-o", str(out), "--rate", RATE, "--need", "all",
                      "--dask", "local:2", "--json"]) == 0, capsys.readouterr().err
    assert marker.exists()  # a task failed and Dask ran it again
    # local: the scheduler and both workers on the loopback interface only
    assert len(addresses) == 3 and all(a.startswith("tcp://127.0.0.1:") for a in addresses)
    scene = load_scene(scene_file)
    chunks = dice.chunk_blocks(dice.stream_blocks(scene, dice.object_rates(scene, 0.08)),
                               bakery.CHUNK_POINTS)
    assert len(chunks) >= 4
    ours = load_brickmap(out)
    ref = bake_scene(scene, rate=float(RATE)).brickmap  # small: the in-process path
    for a, b in zip([ref, *ref.bins], [ours, *ours.bins], strict=True):
        np.testing.assert_array_equal(a.origin, b.origin)
        assert a.size == b.size and a.depth == b.depth
        scale = max(float(np.abs(lv.data).max()) for lv in a.levels)
        for la, lb in zip(a.levels, b.levels, strict=True):
            np.testing.assert_array_equal(la.keys, lb.keys)
            np.testing.assert_allclose(lb.data, la.data, rtol=2e-5, atol=2e-6 * scale)
    ctx = Context.build(scene)
    img = [render(ctx, "cache", 4, brickmap=m, size=(64, 36)).image for m in (ref, ours)]
    assert float(np.abs(img[0]).max()) > 0.01
    assert float(np.sqrt(np.mean((img[0] - img[1]) ** 2))) <= 1e-4
    assert {k: os.environ.get(k) for k in CLIENT_ENVIRON} == environ


def test_a_task_failing_for_good_leaves_the_old_cache(scene_file, tmp_path, monkeypatch,
                                                      capsys):
    out = tmp_path / "old.rcache"
    out.write_bytes(b"the old cache")
    monkeypatch.setattr(bake_dask, "_chunk_sums", _always_fails)
    code = bake_main([str(scene_file), "-o", str(out), "--rate", RATE, "--need", "all",
                      "--dask", "local:2"])
    err = capsys.readouterr().err
    assert code == 2
    assert "this chunk always fails" in err and "Traceback" not in err
    assert len([line for line in err.splitlines() if line.startswith("bake: error")]) == 1
    assert out.read_bytes() == b"the old cache"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.endswith(".rcache")) == [
        "old.rcache"]  # no temporary file left beside it


@pytest.mark.parametrize("address", ["local:0", "local:two", "local:-1"])
def test_bad_dask_address_is_one_line(scene_file, tmp_path, address, capsys):
    code = bake_main([str(scene_file), "-o", str(tmp_path / "x.rcache"), "--dask", address])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("bake: error: --dask") and "\n" not in err
