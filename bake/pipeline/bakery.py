"""The bake: dice the reflected objects, shade the micropolygons, build the brickmap.

Two paths give the same cache (up to summation order). In process (`keep_points`, or a bake
of at most `STREAM_ABOVE` micropolygons): every micropolygon is diced, shaded and splatted at
once. Streaming (larger bakes): the candidate bricks are covered from the triangles at their
dicing rates before anything is diced (`bake.cache.streaming.StreamingBuild`), then each
chunk of `CHUNK_POINTS` is diced once, shaded and splatted, and the bricks no point reached
are dropped, so the bake holds the map plus one chunk instead of every micropolygon
(`preview.bench.bake_memory`). `bake.pipeline.distributed` runs the same chunks as Dask
tasks. All share `plan_bake`: the root cube of what dicing can reach (`diced_bounds`, known
before dicing) and a stream per triangle range of `stream_blocks` (`chunk_seed`), so no
point's radiance depends on the chunking."""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field

import numpy as np

from bake.cache.brickmap import (
    Brickmap,
    _depth_for,
    _point_levels,
    bounding_cube,
    build_brickmap,
    replace_points,
)
from bake.cache.streaming import StreamingBuild
from bake.errors import BakeError
from bake.pipeline.dice import (
    STREAM_BLOCK,
    Micropolygons,
    baked_objects,
    chunk_blocks,
    cover_triangles,
    dice_blocks,
    diced_bounds,
    micropolygon_counts,
    object_rates,
    stream_blocks,
)
from bake.pipeline.fingerprint import cache_inputs
from bake.pipeline.need import estimate_need, need_for_bake
from bake.pipeline.radiance_camera import estimate_arrivals, view_directions
from bake.render.geometry import Geometry, Surface
from bake.render.hit_lighting import LightMoments, channels
from bake.render.shade import shade, with_detail

# Micropolygons shaded per call: bounds the shadow-ray arrays. A range of `stream_blocks` is
# shaded in one call (only a triangle of more micropolygons than that is a range alone, and
# shaded in several), so which numbers a point draws depends on the ranges alone.
SHADE_BATCH = STREAM_BLOCK
# Peak memory per micropolygon of a bake, measured as peak RSS (/usr/bin/time -v, "Maximum
# resident set size") over points: `bake assets/kitchen.toml --rate R` gave 494 B at 1.45M
# points (R 0.005), 364 B at 5.5M (0.0025), 357 B at 8.6M (0.002), and 345 B a point between
# the last two (the diced arrays held twice while they are concatenated, radiance, build); a
# 3 m plane of two triangles at 8.0M points 369 B (denser bricks); `normal_bins = 6` more
# (kitchen, 5.5M points: 434 B). Rounded up from the plain bakes.
BYTES_PER_POINT = 400
# The default budget: 2^25 points, 12.5 GiB at that figure (13.6 with normal bins), so a
# bake stays well inside a 24 GiB workstation (the rest for the system, a viewer, the
# artist's other programs). `bake --max-points` raises it. The budget is memory, counted in
# the in-process bake's micropolygons (`check_budget`): a streaming bake's memory is its cache
# and one chunk, whatever its micropolygons, so it is held to the same bytes.
MAX_POINTS = 1 << 25
# A streaming bake's memory besides its cache: the process (numpy, numba and LLVM, trimesh,
# Embree, the scene, the loaded kernels: 230-250 MiB before the first chunk on the kitchen)
# and one chunk at its shading peak (~930 B a micropolygon measured, CHUNK_POINTS of them).
STREAM_PROCESS_BYTES = 256 << 20
STREAM_CHUNK_BYTES_PER_POINT = 1024
# What the commands that bake for the scene's camera (`bake`, `preview render`, `report`, `demo`)
# bake by default: only what the camera's reflections ask for (bake.pipeline.need). Measured
# at 320x180 with the material rung and normal bins: 0.59x the bake time and 0.62x the bytes
# on the kitchen (0.7x and 0.8x on potato and shiny) at 1.00-1.06x the RMSE. The viewer bakes
# uniformly (need=None): its camera goes where the scene camera's reflections never looked.
DEFAULT_NEED = "auto"
# Micropolygons a streaming bake (or a Dask task) holds at once: whole ranges of
# `stream_blocks`, so not less than one (`STREAM_BLOCK`). A chunk's peak is its shading: the
# chunk's arrays (112 B a micropolygon kept for the splat, as many again for shading), its
# radiance, and the shading's rays, ~900 B a micropolygon in all: ~55 MiB for 2^16 besides the
# map (README, "Streaming bake", for the measured peaks).
CHUNK_POINTS = 1 << 16
# The size above which `bake_scene` streams (module docstring): 2^20 micropolygons. Streaming
# costs the same time as the one-shot bake within a shared machine's noise (kitchen, 1.45M to
# 5.5M micropolygons: README, "Streaming bake") at a third of its peak, so it starts where
# the one-shot's dicing arrays begin to outweigh a typical cache (~0.5 GiB at 500 B a point).
STREAM_ABOVE = 1 << 20


@dataclass
class BakedPoints:
    """What a bake splatted, kept (`bake_scene(keep_points=True)`) for the lookdev loop: the
    micropolygons, their radiance and the radiance camera's arrivals, so one object's points
    can be re-shaded and swapped in the map (`reshade_objects`) without dicing anything."""

    micropolygons: Micropolygons
    radiance: np.ndarray  # (n, C) float32, as splatted
    arrivals: object  # the auto radiance camera's estimate (radiance rung), or None


@dataclass
class BakeResult:
    brickmap: Brickmap
    points: int
    need: object = None
    seconds: dict = field(default_factory=dict)
    baked: BakedPoints | None = None  # with keep_points=True


def object_seed(scene, i) -> list:
    """The shading seed of object i: its own, from the scene seed and its name, so re-shading
    one object alone gives what a fresh bake gives it (no stream shared across objects)."""
    return [scene.seed, 0xBA4E, zlib.crc32(scene.objects[i].name.encode())]


def chunk_seed(scene, i, first) -> list:
    """The stream of object i's triangle range starting at triangle `first`
    (`bake.pipeline.dice.stream_blocks`): the object's seed and that triangle, so a range's
    random numbers do not depend on which other ranges a bake shades with it."""
    return object_seed(scene, i) + [int(first)]


def shade_points(scene, geometry, mp: Micropolygons, rows, arrivals, out, update=None):
    """Shade micropolygons `rows` (indices in dice order, one object's or several) into
    out[rows], each triangle range (`mp.stream`) from its own seeded stream (`chunk_seed`), in
    batches that bound the shadow-ray arrays. The rows of a range must all be given together
    (a range shaded in two calls would draw the same numbers twice)."""
    rung = scene.hit_lighting
    rows = np.asarray(rows)
    obj = mp.surface.obj[rows].astype(np.int64)
    first = (mp.stream[rows] if mp.stream is not None else np.zeros(len(rows), np.int64))
    key = (obj << 32) | first.astype(np.int64)
    order = np.argsort(key, kind="stable")
    cuts = np.flatnonzero(np.diff(key[order])) + 1
    done = 0
    for group in np.split(order, cuts) if len(rows) else ():
        i, t0 = int(obj[group[0]]), int(first[group[0]])
        rng = np.random.default_rng(chunk_seed(scene, i, t0))
        mine = rows[group]
        for s in range(0, len(mine), SHADE_BATCH):
            batch = mine[s:s + SHADE_BATCH]
            sl = _as_run(batch)
            placed = mp.surface.subset(sl)
            # shaded where the rays trace it: the undisplaced point and face normal
            surf = with_detail(scene, Surface(mp.base[sl], mp.base_Ng[sl], placed.N,
                                              placed.uv, placed.obj))
            if rung == "radiance":
                wo = view_directions(scene, surf.P, surf.N, surf.obj, arrivals)
                out[sl] = shade(scene, geometry, surf, wo, rng, face_forward=False)
            else:  # material: the view-independent part, and the lights' moments
                moments = LightMoments.zeros(len(surf), len(scene.lights))
                out[sl, :3] = shade(scene, geometry, surf, surf.N, rng, face_forward=False,
                                    moments=moments)
                out[sl, 3:] = moments.channels()
            done += len(batch)
            if update:
                update(done, len(rows))


def _as_run(rows):
    """`rows` as a slice where they are consecutive (a range of a diced chunk always is), so
    the batch's arrays are views of the chunk's instead of copies; else `rows` itself."""
    if len(rows) and int(rows[-1]) - int(rows[0]) == len(rows) - 1 and np.all(np.diff(rows) == 1):
        return slice(int(rows[0]), int(rows[-1]) + 1)
    return rows


def reshade_objects(scene, geometry, result: BakeResult, names) -> float:
    """Re-shade the named objects' points with `scene` (their materials edited, nothing else)
    and swap them into the map in place (`bake.cache.brickmap.replace_points`); seconds."""
    t0 = time.perf_counter()
    baked = result.baked
    mp = baked.micropolygons
    ids = [i for i, o in enumerate(scene.objects) if o.name in set(names)]
    rows = np.flatnonzero(np.isin(mp.surface.obj, ids))
    new = baked.radiance.copy()
    shade_points(scene, geometry, mp, rows, baked.arrivals, new)
    replace_points(result.brickmap, mp.surface.P[rows], mp.area[rows], baked.radiance[rows],
                   new[rows], point_size=mp.size[rows], normals=mp.surface.N[rows])
    baked.radiance = new
    return time.perf_counter() - t0


def radiance_camera_position(scene):
    """Where view-dependent terms are baked from for 'explicit' and 'scene'. 'auto' shades
    each point for the predominant direction reflection rays arrive from instead
    (`bake.pipeline.radiance_camera`); this position is its fallback where none arrives."""
    rc = scene.radiance_camera
    if rc.mode == "explicit":
        return rc.position
    return scene.camera.position


def check_budget(scene, per_object, max_points=MAX_POINTS, streamed=None, cube=None,
                 channels=1) -> int:
    """Refuse, before anything is diced, a bake whose memory would exceed the budget:
    `max_points` micropolygons at `BYTES_PER_POINT` (a rate of 1e-5 on a 3 m plane used to ask
    numpy for 1.31 TiB and die with a traceback). In process the memory is the micropolygons'
    (`per_object`: an `object_rates` result), so more than `max_points` of them are refused.
    Streamed (`streamed`; None: above `STREAM_ABOVE` micropolygons) it is the cache's, as
    `estimate_cache_bytes` puts it from the triangles over the root `cube` with `channels`,
    plus one chunk and the process (`stream_bytes`); `covered_build` checks the bricks it
    allocates against the same bytes. Returns the micropolygon count."""
    counts = micropolygon_counts(scene, per_object)
    total = sum(counts.values())
    streamed = total > STREAM_ABOVE if streamed is None else streamed
    budget = max_points * BYTES_PER_POINT
    if np.isfinite(total) and not streamed and total <= max_points:
        return int(total)
    worst = scene.objects[max(counts, key=counts.get)].name
    made = f"these dicing rates make {total:.3g} micropolygons (most in {worst!r})"
    if not streamed:
        _refuse(scene, f"{made}, about {_size(total * BYTES_PER_POINT)} at {BYTES_PER_POINT} "
                f"bytes each", max_points)
    need = stream_bytes(estimate_cache_bytes(scene, per_object, cube, channels))
    if np.isfinite(total) and need <= budget:
        return int(total)
    _refuse(scene, f"{made}; streamed, the bake holds its cache and one chunk, about "
            f"{_size(need)}", max_points)


def stream_bytes(cache_bytes) -> float:
    """A streaming bake's peak for a cache of `cache_bytes`: with one chunk and the process."""
    return cache_bytes + STREAM_CHUNK_BYTES_PER_POINT * CHUNK_POINTS + STREAM_PROCESS_BYTES


def estimate_cache_bytes(scene, per_object, cube, channels) -> float:
    """About the bytes a streaming bake's map is allocated over, from the triangles alone (no
    cover, no dicing): at each level, the area of the triangles that feed it (their dicing
    rate reaches it) over the area of a brick's face, which is about the bricks a flat surface
    crosses there (at least one, at most the level's), times the maps: the plain one and, with
    normal bins, two more (a surface's points fall in two bins on average: `check_budget`'s
    test holds it below the bricks a cover finds)."""
    origin, size = cube
    depth = _depth_for(size, min(float(np.min(r)) for r in per_object.values()))
    fed = np.zeros(depth + 1)
    for i, rate in per_object.items():
        o = scene.objects[i]
        tri = o.vertices[o.faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                    axis=1)
        rate = np.broadcast_to(np.asarray(rate, np.float64), (len(o.faces),))
        fed += np.bincount(_point_levels(size, depth, len(rate), rate), area,
                           minlength=depth + 1)
    fed = np.cumsum(fed[::-1])[::-1]  # level l is fed by every triangle whose finest is >= l
    levels = np.arange(depth + 1, dtype=np.float64)
    bricks = np.clip(fed * 4.0**levels / size**2, fed > 0, 8.0**levels)
    maps = 1 + (2 if scene.normal_bins else 0)
    return float(bricks.sum()) * maps * 512 * (channels + 1) * 4


def _refuse(scene, what, max_points):
    where = str(scene.path) if scene.path is not None else "<scene>"
    raise BakeError(
        f"{where}: {what}, over the budget of {max_points} points "
        f"({_size(max_points * BYTES_PER_POINT)}): use a coarser rate (bake --rate, [scene] "
        f"rate, an object's rate), bake --need auto (only what reflections ask for), or raise "
        f"the budget with bake --max-points N")


def _size(nbytes):
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if nbytes < 1024 or unit == "TiB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1024


@dataclass
class BakePlan:
    """Everything a bake decides before dicing (`plan_bake`): what to dice at which rates
    (`rates`, cut into `blocks`, the shading streams), the root cube, the radiance camera's
    arrivals, the cache's channels and metadata. The streaming and Dask bakes share it."""

    scene: object
    geometry: Geometry
    need: object
    rates: dict
    blocks: list
    cube: tuple
    finest: float
    arrivals: object
    channels: int
    meta: dict
    points: int
    seconds_arrivals: float
    max_points: int = MAX_POINTS  # the budget (`check_budget`), which `covered_build` checks too


def plan_bake(scene, rate=None, geometry=None, progress=None, need=None,
              max_points=MAX_POINTS, streamed=None) -> BakePlan:
    """The bake's decisions (`BakePlan`). `need`: a `bake.pipeline.need.Need` (dice only its
    objects, at its rates) or "auto" (estimate it first). A bake of more than `max_points`
    micropolygons' memory is refused (`check_budget`; `streamed` as it takes it), as is a
    scene with nothing reflected (`baked_objects`), both before the slow steps."""
    rate_override, rate = rate, rate or scene.rate
    baked_objects(scene)
    estimated = need == "auto"
    if estimated:
        geometry = geometry or Geometry(scene)
        need = estimate_need(scene, geometry)
    if need is not None and any("bake" not in scene.objects[i].visibility for i in need.objects):
        need = need_for_bake(scene, need)
    if need is not None and not need.objects:
        if not estimated:
            raise BakeError("the need estimate found no reflection reaching a reflected "
                            "object: nothing to bake (is any object a reflector in view?)")
        # The camera's reflections reach nothing baked: bake everything, as --need all does
        # (the viewer's free camera, or a later edit, may look where this camera does not).
        if progress:
            progress.note("no reflection from this camera reaches a reflected object: "
                          "baking every reflected object (as --need all)")
        need = None
    ids = need.objects if need is not None else None
    rates = object_rates(scene, rate, ids, need.rates if need is not None else None)
    finest = min(float(np.min(r)) for r in rates.values())
    cube = bounding_cube(*diced_bounds(scene, rates), finest)
    total = check_budget(scene, rates, max_points, streamed, cube,
                         channels(scene.hit_lighting, len(scene.lights)))
    geometry = geometry or Geometry(scene)
    eye = radiance_camera_position(scene)
    rung = scene.hit_lighting
    # Only the seed's rung bakes a view-dependent term, so only it needs a radiance camera.
    ta = time.perf_counter()
    arrivals = (estimate_arrivals(scene, geometry, seed=scene.seed)
                if rung == "radiance" and scene.radiance_camera.mode == "auto" else None)
    ta = time.perf_counter() - ta
    meta = {"scene": str(scene.path) if scene.path else None, "rate": rate,
            "hit_lighting": rung, "lights": len(scene.lights),
            "radiance_camera": (None if rung != "radiance" else "auto" if arrivals is not None
                                else [float(x) for x in eye]),
            "normal_bins": scene.normal_bins, "points": total,
            "rates": {scene.objects[i].name: float(np.min(r)) for i, r in rates.items()},
            "need": need.summary(scene) if need is not None else None,
            # what the radiance depends on, for every reader's stale check (fingerprint)
            "rate_override": rate_override,
            "inputs": cache_inputs(scene, rate_override, need is not None)}
    return BakePlan(scene, geometry, need, rates, stream_blocks(scene, rates), cube, finest,
                    arrivals, channels(rung, len(scene.lights)), meta, total, ta, max_points)


def bake_scene(scene, rate=None, geometry=None, progress=None, need=None,
               max_points=MAX_POINTS, keep_points=False) -> BakeResult:
    """Dice, shade and build (`plan_bake` says what): in process, or streaming above
    `STREAM_ABOVE` micropolygons unless `keep_points` (module docstring)."""
    t0 = time.perf_counter()
    stage = progress.stage if progress else (lambda label: None)
    plan = plan_bake(scene, rate, geometry, progress, need, max_points,
                     streamed=False if keep_points else None)
    ta = plan.seconds_arrivals
    if keep_points or plan.points <= STREAM_ABOVE:
        mp = dice_blocks(scene, plan.rates, plan.blocks, stage("dice"))
        t2 = time.perf_counter()
        radiance = np.zeros((len(mp), plan.channels), np.float32)
        shade_points(scene, plan.geometry, mp, np.arange(len(mp)), plan.arrivals, radiance,
                     stage("shade"))
        t3 = time.perf_counter()
        bm = build_brickmap(mp.surface.P, mp.area, radiance, plan.finest, meta=plan.meta,
                            point_size=mp.size, normals=mp.surface.N,
                            normal_bins=scene.normal_bins, cube=plan.cube)
        seconds = {"dice": t2 - t0 - ta, "shade": t3 - t2 + ta,
                   "build": time.perf_counter() - t3}
        baked = BakedPoints(mp, radiance, plan.arrivals) if keep_points else None
    else:
        bm, seconds = _bake_streaming(plan, stage)
        seconds["shade"] += ta
        seconds["dice"] += time.perf_counter() - t0 - sum(seconds.values())
        baked = None
    seconds["total"] = time.perf_counter() - t0
    return BakeResult(brickmap=bm, points=plan.points, need=plan.need, seconds=seconds,
                      baked=baked)


def covered_build(plan: BakePlan, blocks=None) -> StreamingBuild:
    """A `StreamingBuild` over the plan's cube, covered by every triangle it dices (at its
    rate; or only those of `blocks`, `stream_blocks` ranges) and allocated: ready for its
    chunks' splats or partial sums."""
    build = StreamingBuild(plan.cube, plan.finest, plan.scene.normal_bins)
    ranges = [(i, slice(None)) for i in plan.rates] if blocks is None else [
        (b.obj, slice(b.start, b.stop)) for b in blocks]
    for i, rows in ranges:
        corners, grow, size, bins = (x[rows] for x in cover_triangles(plan.scene, i,
                                                                       plan.rates[i]))
        build.cover(corners, grow, size, bins if plan.scene.normal_bins else None)
    if blocks is None:  # the whole bake's map: its bricks are known now, before any dicing
        cache = build.candidate_bytes(plan.channels)
        if stream_bytes(cache) > plan.max_points * BYTES_PER_POINT:
            _refuse(plan.scene, f"streamed, this bake's cache is allocated over "
                    f"{_size(cache)} of bricks, about {_size(stream_bytes(cache))} with one "
                    f"chunk", plan.max_points)
    build.allocate(plan.channels, plan.meta)
    return build


@dataclass
class ShadedChunk:
    """A diced and shaded chunk, as its splat takes it: only that (the shading's inputs,
    the undisplaced points, uv and the rest, are dropped once it is shaded, before the splat
    makes its sorted copies)."""

    P: np.ndarray  # (n, 3) float64, displaced centroids
    area: np.ndarray  # (n,)
    size: np.ndarray  # (n,) dicing rates
    N: np.ndarray  # (n, 3) shading normals (the normal bins' shares)
    radiance: np.ndarray  # (n, C) float32

    def __len__(self):
        return len(self.area)

    def splat_into(self, build: StreamingBuild):
        build.splat(self.P, self.area, self.radiance, self.size, self.N)


def chunk_radiance(plan: BakePlan, chunk, update=None, seconds=None) -> ShadedChunk:
    """Dice and shade one chunk (a list of `stream_blocks` ranges); the time each took is
    added to `seconds` ("dice", "shade") when given."""
    t0 = time.perf_counter()
    mp = dice_blocks(plan.scene, plan.rates, chunk)
    t1 = time.perf_counter()
    radiance = np.zeros((len(mp), plan.channels), np.float32)
    shade_points(plan.scene, plan.geometry, mp, np.arange(len(mp)), plan.arrivals, radiance,
                 update)
    if seconds is not None:
        seconds["dice"] = seconds.get("dice", 0.0) + t1 - t0
        seconds["shade"] = seconds.get("shade", 0.0) + time.perf_counter() - t1
    return ShadedChunk(mp.surface.P, mp.area, mp.size, mp.surface.N, radiance)


def _bake_streaming(plan: BakePlan, stage):
    """The streaming path (module docstring): the bricks covered from the triangles, then
    each chunk of at most `CHUNK_POINTS` micropolygons (whole `stream_blocks` ranges) diced,
    shaded and splatted once. Returns the map and its seconds (build: cover, allocation,
    splats, compaction)."""
    t0 = time.perf_counter()
    build = covered_build(plan)
    sec = {"dice": 0.0, "shade": 0.0, "build": time.perf_counter() - t0}
    update, done = stage("bake"), 0
    for chunk in chunk_blocks(plan.blocks, CHUNK_POINTS):
        at = done
        shaded = chunk_radiance(
            plan, chunk, update and (lambda d, _n, at=at: update(at + d, plan.points)), sec)
        t2 = time.perf_counter()
        done += len(shaded)
        shaded.splat_into(build)
        del shaded
        sec["build"] += time.perf_counter() - t2
    t3 = time.perf_counter()
    bm = build.finish()
    sec["build"] += time.perf_counter() - t3
    return bm, sec
