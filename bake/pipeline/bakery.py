"""The bake: dice the reflected objects, shade the micropolygons, build the brickmap.

Two paths give the same cache (up to summation order). In process (`keep_points`, or a bake
of at most `STREAM_ABOVE` micropolygons): every micropolygon is diced, shaded and splatted at
once. Streaming (larger bakes): the brickmap's bricks are found first, dicing chunk by chunk
and keeping only each level's brick keys (`bake.cache.brickmap.StreamingBuild.mark`); the map
is allocated from them; then each chunk is diced again, shaded and splatted into it, so the
bake holds the map plus one chunk instead of every micropolygon (kitchen at 2.5 mm, 5.5M
micropolygons: see `preview.bench.bake_memory`). Both use the root cube of what dicing can
reach (`diced_bounds`, known before dicing) and shade each triangle range of `stream_blocks`
from its own stream (`chunk_seed`), so no point's radiance depends on the chunking."""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass, field

import numpy as np

from bake.cache.brickmap import (
    Brickmap,
    StreamingBuild,
    bounding_cube,
    build_brickmap,
    replace_points,
)
from bake.errors import BakeError
from bake.pipeline.dice import (
    Micropolygons,
    baked_objects,
    chunk_blocks,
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

SHADE_BATCH = 1 << 17  # micropolygons shaded per call: bounds the shadow-ray arrays
# Peak memory per micropolygon of a bake, measured as peak RSS (/usr/bin/time -v, "Maximum
# resident set size") over points: `bake assets/kitchen.toml --rate R` gave 494 B at 1.45M
# points (R 0.005), 364 B at 5.5M (0.0025), 357 B at 8.6M (0.002), and 345 B a point between
# the last two (the diced arrays held twice while they are concatenated, radiance, build); a
# 3 m plane of two triangles at 8.0M points 369 B (denser bricks); `normal_bins = 6` more
# (kitchen, 5.5M points: 434 B). Rounded up from the plain bakes.
BYTES_PER_POINT = 400
# The default budget: 2^25 points, 12.5 GiB at that figure (13.6 with normal bins), so a
# bake stays well inside a 24 GiB workstation (the rest for the system, a viewer, the
# artist's other programs). `bake --max-points` raises it.
MAX_POINTS = 1 << 25
# What the commands that bake for the scene's camera (`bake`, `preview render`, `report`, `demo`)
# bake by default: only what the camera's reflections ask for (bake.pipeline.need). Measured
# at 320x180 with the material rung and normal bins: 0.59x the bake time and 0.62x the bytes
# on the kitchen (0.7x and 0.8x on potato and shiny) at 1.00-1.06x the RMSE. The viewer bakes
# uniformly (need=None): its camera goes where the scene camera's reflections never looked.
DEFAULT_NEED = "auto"
# Micropolygons a streaming bake holds at once, and the size above which `bake_scene` streams
# (module docstring). A chunk costs about 250 B a micropolygon while it is shaded and splatted
# (its arrays, radiance, the sorted copies a splat makes), so 2^20 is ~0.25 GiB besides the map.
CHUNK_POINTS = 1 << 20
# Streaming is about 20% slower (a second dicing pass, merging keys: kitchen 5 mm 13.2 against
# 11.3 s, 2.5 mm 51 against 40 s), so it starts only where the one-shot bake's memory becomes
# the problem: 2^23 micropolygons, about 4 GiB at the one-shot's 500 B a point.
STREAM_ABOVE = 1 << 23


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
            sl = mine[s:s + SHADE_BATCH]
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
            done += len(sl)
            if update:
                update(done, len(rows))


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


def check_budget(scene, per_object, max_points=MAX_POINTS) -> int:
    """Refuse, before anything is diced, a bake whose micropolygons (`per_object`: an
    `object_rates` result) exceed `max_points`: a rate of 1e-5 on a 3 m plane used to ask
    numpy for 1.31 TiB and die with a traceback. Returns the count."""
    counts = micropolygon_counts(scene, per_object)
    total = sum(counts.values())
    if total <= max_points:
        return int(total)
    worst = scene.objects[max(counts, key=counts.get)].name
    where = str(scene.path) if scene.path is not None else "<scene>"
    raise BakeError(
        f"{where}: these dicing rates make {total:.3g} micropolygons (most in {worst!r}), "
        f"about {_size(total * BYTES_PER_POINT)} at {BYTES_PER_POINT} bytes each, over the "
        f"budget of {max_points} points ({_size(max_points * BYTES_PER_POINT)}): use a coarser "
        f"rate (bake --rate, [scene] rate, an object's rate), bake --need auto (only what "
        f"reflections ask for), or raise the budget with bake --max-points N")


def _size(nbytes):
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if nbytes < 1024 or unit == "TiB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1024


def bake_scene(scene, rate=None, geometry=None, progress=None, need=None,
               max_points=MAX_POINTS, keep_points=False) -> BakeResult:
    """Dice, shade and build. `need`: a `bake.pipeline.need.Need` (dice only its objects, at its
    rates) or "auto" (estimate it first; its time counts in the bake's total). A bake of more
    than `max_points` micropolygons is refused (`check_budget`), as is a scene with nothing
    reflected (`baked_objects`), both before the slow steps."""

    t0 = time.perf_counter()
    rate_override, rate = rate, rate or scene.rate
    stage = progress.stage if progress else (lambda label: None)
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
    total = check_budget(scene, rates, max_points)
    geometry = geometry or Geometry(scene)
    blocks = stream_blocks(scene, rates)
    finest = min(float(np.min(r)) for r in rates.values())
    cube = bounding_cube(*diced_bounds(scene, rates), finest)
    eye = radiance_camera_position(scene)
    rung = scene.hit_lighting
    # Only the seed's rung bakes a view-dependent term, so only it needs a radiance camera.
    ta = time.perf_counter()
    arrivals = (estimate_arrivals(scene, geometry, seed=scene.seed)
                if rung == "radiance" and scene.radiance_camera.mode == "auto" else None)
    ta = time.perf_counter() - ta  # (counted as shading, which it is for)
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
    channels_ = channels(rung, len(scene.lights))
    if keep_points or total <= STREAM_ABOVE:
        mp = dice_blocks(scene, rates, blocks, stage("dice"))
        t2 = time.perf_counter()
        radiance = np.zeros((len(mp), channels_), np.float32)
        shade_points(scene, geometry, mp, np.arange(len(mp)), arrivals, radiance,
                     stage("shade"))
        t3 = time.perf_counter()
        bm = build_brickmap(mp.surface.P, mp.area, radiance, finest, meta=meta,
                            point_size=mp.size, normals=mp.surface.N,
                            normal_bins=scene.normal_bins, cube=cube)
        seconds = {"dice": t2 - t0 - ta, "shade": t3 - t2 + ta,
                   "build": time.perf_counter() - t3}
        baked = BakedPoints(mp, radiance, arrivals) if keep_points else None
    else:
        bm, seconds = _bake_streaming(scene, geometry, rates, blocks, cube, finest, arrivals,
                                      channels_, meta, stage)
        seconds["shade"] += ta
        seconds["dice"] += time.perf_counter() - t0 - sum(seconds.values())
        baked = None
    seconds["total"] = time.perf_counter() - t0
    return BakeResult(brickmap=bm, points=total, need=need, seconds=seconds, baked=baked)


def _bake_streaming(scene, geometry, rates, blocks, cube, finest, arrivals, nchannels, meta,
                    stage):
    """The streaming path (module docstring): two passes over chunks of at most `CHUNK_POINTS`
    micropolygons (whole `stream_blocks` ranges), the map allocated between them. Returns the
    map and its seconds: dice (both passes), shade, build (marks, allocation, splats)."""
    chunks = chunk_blocks(blocks, CHUNK_POINTS)
    build = StreamingBuild(cube, finest, scene.normal_bins)
    sec = {"dice": 0.0, "shade": 0.0, "build": 0.0}
    clock = [time.perf_counter()]

    def lap(name):
        now = time.perf_counter()
        sec[name] += now - clock[0]
        clock[0] = now

    update = stage("dice")
    for k, chunk in enumerate(chunks):
        mp = dice_blocks(scene, rates, chunk)
        lap("dice")
        build.mark(mp.surface.P, mp.area, mp.size, mp.surface.N)
        del mp
        lap("build")
        if update:
            update(k + 1, len(chunks))
    bm = build.allocate(nchannels, meta)
    lap("build")
    update, done, total = stage("shade"), 0, sum(b.count for b in blocks)
    for chunk in chunks:
        mp = dice_blocks(scene, rates, chunk)
        lap("dice")
        radiance = np.zeros((len(mp), nchannels), np.float32)
        at = done
        shade_points(scene, geometry, mp, np.arange(len(mp)), arrivals, radiance,
                     update and (lambda d, _n, at=at: update(at + d, total)))
        done += len(mp)
        lap("shade")
        build.splat(mp.surface.P, mp.area, radiance, mp.size, mp.surface.N)
        del mp, radiance
        lap("build")
    return bm, sec
