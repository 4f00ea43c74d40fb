"""`bake --dask ADDRESS|local[:N]`: the streaming bake's chunks as Dask tasks.

The brickmap's sums are linear in the micropolygons, so a bake splits into tasks whose
partial maps add up. The client plans the bake (`bake.pipeline.bakery.plan_bake`: the need,
the rates, the shading streams, the root cube) and covers the candidate bricks from the
triangles (`covered_build`); the plan, scene included, is scattered to every worker once.
Each task dices and shades one chunk (`chunk_radiance`, the streaming bake's own chunks and
seeded streams), splats it into a map covered by its own triangles and returns the bricks
that received weight (`StreamingBuild.partial`), which the client adds into its map as they
arrive and drops. The
cache is therefore the streaming bake's up to summation order. Embree's scene cannot be
pickled, so each worker builds its `Geometry` from the scattered scene once and keeps it for
every later task of the bake.

Dask retries a task whose worker fails or raises (`RETRIES` times); a task that still fails
raises `BakeError` here before any file is written, so the cache on disk stays as it was.
`local[:N]` starts a `LocalCluster` of N worker processes (default: one per core) on
127.0.0.1 without a dashboard; anything else is a scheduler address (`tcp://host:8786`,
`tls://...`), reached with the security settings of dask's configuration (README).
"""

from __future__ import annotations

import logging
import os
import secrets
import time
from contextlib import contextmanager
from dataclasses import replace

import numba

from bake.errors import BakeError
from bake.pipeline import bakery
from bake.pipeline.bakery import BakeResult, chunk_radiance, covered_build, plan_bake
from bake.pipeline.dice import chunk_blocks
from bake.render.geometry import Geometry

RETRIES = 2  # extra tries of a failed task (a worker lost or raising) before the bake fails
_WORKER = {}  # on a worker: the bake's token -> its plan with a Geometry (built once)


def parse_address(text):
    """("local", N or None) or ("address", text); a malformed `local:N` is a BakeError."""
    text = str(text).strip()
    if text == "local" or text.startswith("local:"):
        n = text[6:] if text != "local" else ""
        if n and not (n.isdigit() and int(n) >= 1):
            raise BakeError(f"--dask {text}: local:N needs a worker count N >= 1")
        return "local", int(n) if n else None
    if not text:
        raise BakeError("--dask needs a scheduler address or local[:N]")
    return "address", text


@contextmanager
def dask_client(address):
    """A dask.distributed Client for `address` (`parse_address`), closed on exit."""
    try:
        import dask
        from dask.distributed import Client, LocalCluster
    except ImportError as e:
        raise BakeError(f"bake --dask needs dask.distributed (pip install -e '.[dask]'): "
                        f"{e}") from None
    kind, value = parse_address(address)
    if kind == "local":
        workers = value or os.cpu_count() or 1
        # The workers' environment, before they start: no MALLOC_TRIM_THRESHOLD_ (Dask sets
        # one, which also turns off glibc's adaptive mmap threshold, so every large numpy
        # temporary is mapped and faulted in afresh: the same chunk diced and shaded 2x
        # slower in a worker). No thread counts either (Dask sets OMP, MKL and OpenBLAS's to
        # 1): the nanny writes this environment into the client's own process too, where a
        # changed NUMBA_NUM_THREADS stops numba once its threads run and the others outlive
        # the bake; the tasks set their threads themselves (`_worker_threads`).
        environ = "distributed.nanny.pre-spawn-environ."
        spawn = {environ + k: None for k in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS",
                                             "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        # Every listening socket on the loopback interface: the scheduler and workers, and
        # the HTTP servers (health, metrics) each starts even without a dashboard, which
        # otherwise listen on every interface.
        with dask.config.set(spawn):
            cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                worker_dashboard_address="127.0.0.1:0",
                # a failed task's exception reaches this client, which names it in one
                # line: no worker log (with its traceback) besides
                silence_logs=logging.CRITICAL)
        with cluster, Client(cluster) as client:
            yield client
        return
    try:
        client = Client(value, timeout="20s")
    except (OSError, TimeoutError, ValueError) as e:
        raise BakeError(f"--dask {value}: cannot reach the Dask scheduler: {e}") from None
    with client:
        yield client


def bake_on_dask(scene, client, rate=None, geometry=None, progress=None, need=None,
                 max_points=bakery.MAX_POINTS, retries=RETRIES) -> BakeResult:
    """`bake_scene`'s result, its chunks run as tasks on `client` (module docstring)."""
    from dask.distributed import as_completed

    t0 = time.perf_counter()
    plan = plan_bake(scene, rate, geometry, progress, need, max_points, streamed=True)
    build = covered_build(plan)
    t1 = time.perf_counter()
    token = secrets.token_hex(8)
    shipped = client.scatter((token, replace(plan, geometry=None), _worker_threads(client)),
                             broadcast=True)
    chunks = chunk_blocks(plan.blocks, bakery.CHUNK_POINTS)
    futures = [client.submit(_chunk_sums, shipped, chunk, key=f"bake-chunk-{k}-{token}",
                             retries=retries, pure=False) for k, chunk in enumerate(chunks)]
    update = progress.stage("bake (dask)") if progress else None
    done, add, work = 0, 0.0, {"dice": 0.0, "shade": 0.0, "sums": 0.0}
    try:
        for future, (count, partial, sec) in as_completed(futures, with_results=True):
            ta = time.perf_counter()
            build.add(partial)
            add += time.perf_counter() - ta
            del partial
            future.release()
            done += count
            for k in work:
                work[k] += sec.get(k, 0.0)
            if update:
                update(done, plan.points)
    except Exception as e:  # a task failed for good: nothing is written
        client.cancel(futures)
        raise BakeError(f"the Dask bake failed (a chunk task, after {retries} retries): "
                        f"{type(e).__name__}: {e}") from None
    finally:
        client.cancel(shipped)
    t2 = time.perf_counter()
    bm = build.finish()
    t3 = time.perf_counter()
    # dice and shade ran on the workers: their seconds summed over the tasks, not wall clock
    # (sums: the tasks' partial maps; tasks: wall clock from the first submit to the last add)
    seconds = {"dice": work["dice"], "shade": work["shade"] + plan.seconds_arrivals,
               "sums": work["sums"], "build": t1 - t0 + add + t3 - t2, "tasks": t2 - t1,
               "total": t3 - t0}
    return BakeResult(brickmap=bm, points=plan.points, need=plan.need, seconds=seconds)


def _worker_threads(client):
    """Threads each worker shades and traces with: a local cluster's workers share this
    machine's cores; a remote cluster's use their own machine's (None)."""
    cluster = getattr(client, "cluster", None)
    if cluster is None or not getattr(cluster, "workers", None):
        return None
    return max(1, (os.cpu_count() or 1) // len(cluster.workers))


def _chunk_sums(shipped, chunk):
    """A task, on a worker: (micropolygons, partial brick sums, seconds) of one chunk."""
    token, plan, threads = shipped
    if token not in _WORKER:
        _WORKER.clear()  # a worker keeps one bake's Geometry at a time
        if threads:
            numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        _WORKER[token] = replace(plan, geometry=Geometry(plan.scene, threads=threads))
    plan = _WORKER[token]
    sec = {}
    shaded = chunk_radiance(plan, chunk, seconds=sec)
    t0 = time.perf_counter()
    build = covered_build(plan, chunk)  # the chunk's own bricks, as the client covers them
    shaded.splat_into(build)
    count = len(shaded)
    del shaded
    partial = build.partial()
    sec["sums"] = time.perf_counter() - t0
    return count, partial, sec
