"""Reflections: the ray-traced reference and the cached pass, over the same reflection rays.

For every pixel whose primary hit is a reflector:
    L = L_own + reflectivity * (1/s) sum_j L_j,
L_own shaded with `bake.render.shade` (identical in both methods: same seed), and L_j the radiance
arriving along the j-th of `s` directions drawn from the lobe:
- cone: uniform over the solid angle of the cone of half-angle theta around the mirror
  direction R of the (dented, scratched) shading normal;
- ggx: half vectors importance-sampled from D(h)(n.h); the lobe is the sampling density
  itself (no Fresnel or masking), so the estimator is a plain mean as for the cone.
Samples are a per-pixel rotated rank-1 lattice (stratified), seeded: same seed, same image.
s is the pixel's own: `samples` for every pixel (traced), or at most that, fewer for a
reflector a pilot finds quiet (the cache method's default, `preview.allocate`); the pass
then runs the pixels in order of their counts and puts them back.

L_j, traced: shade the hit with `bake.render.shade` (one light and one AO sample per hit,
stratified across the pixel's s samples). L_j, cached: read the brickmap at the hit with the
kernel's filter radius, each read taking one of the two MIP levels the radius falls between
at random with the blend's weights (stochastic level selection, `brickmap.lookup`). How
lobes are sampled (and samples under the surface mirrored) and the kernels are written once,
in `bake.render.lobes`.
Reflection rays see only `reflected` objects (what the cache holds); misses see the
environment.

The pass runs over chunks of reflector pixels (`RAYS_PER_BATCH` rays, each chunk seeded by
its number, so the chunking is part of the image, and which thread runs it is not), each
chunk on one of the tracer's workers (`Tracer.map_workers`: its kernels and embree calls
there alone: the glue between stages ran on one core while the other waited, and the traced
reference's pass kept 1.7 of 2 cores busy). In a chunk every stage writes into arrays
allocated once per render and worker (`_Buffers`) and the next reads them: one kernel makes
the lattice points, lobe directions and keep-above of all samples
(`bake.render.lobes.sample_lobe`), embree traces them, one kernel sorts the rays into
misses, cache reads (their filter radius and view footprint computed on the way) and shaded
hits, the reads' hit surfaces are interpolated into a reused `Surface`, and one kernel
averages each pixel's samples (`bake.render.reflect_kernels`). Numpy glue between the
stages (owner and index arrays repeated per sample, `Surface.subset` copies, per-sample
passes for h, r and the footprint) used to cost more than the cache read;
`tests/test_reflect_fused.py` keeps that implementation as the reference the images must
equal.

After the pass the cache method reuses each pixel's neighbours' samples (`preview.reuse`)
and smooths what that leaves over the pixels whose lobes see the same reflection
(`preview.smoothing`); the traced reference does neither unless asked.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace

import numpy as np

from bake.cache.brickmap import lookup
from bake.digest import digest
from bake.render.curvature import Footprints
from bake.render.geometry import Geometry, Surface, reflection_geometry, take_rows
from bake.render.hit_lighting import at_hit, cache_rung, pattern_seed
from bake.render.lobes import (
    Lobe,
    LobeBuffers,
    camera_rays,
    face_forward,
    reflection_lobe,
    trace_lobe,
)
from bake.render.reflect_kernels import (
    ALWAYS,
    BY_SAMPLE,
    KERNEL_CODES,
    NEVER,
    keep_samples,
    pixel_means,
    split_hits,
)
from bake.render.shade import environment_radiance, filtered_detail, shade, with_detail
from bake.scene.types import Scene
from preview.allocate import MODES as ALLOCATIONS
from preview.allocate import (
    PILOT_SAMPLES,
    Allocation,
    allocate,
    ladder,
    pilot_rows,
    pixel_variance,
    ray_cost,
)
from preview.reuse import NEIGHBOURS, SharedSamples, reuse
from preview.smoothing import LEVELS, smooth

# Rays per chunk of the pass. On the workers (one chunk each at a time) 2^16: the kitchen's
# 320x180 s = 4 pass (the viewer's first progressive steps) 0.15 s against 0.24 s at 2^18,
# which made one chunk (one worker, the other core idle) and 0.21 s for chunks run one after
# another with their kernels split over the threads; at 640x360 s = 16 2^16 and 2^18 are
# within the noise (cache 1.29-1.49 / 1.17-1.58 s, traced 1.12-1.42 / 1.14-1.48), 2^14
# slower (1.56-1.93 / 1.43-1.91: per-chunk costs).
RAYS_PER_BATCH = 1 << 16
PILOT_STREAM = 0x7FFF5117  # the pilot's random stream: no batch has this number
# Material fields only the reflection pass reads: the camera pass (own shading) never does.
REFLECTION_ONLY_FIELDS = ("reflectivity", "lobe", "cone", "roughness", "trace_below")
OWN_LIGHT_SAMPLES = 8  # samples for the reflectors' own (non-reflected) shading
OWN_AO_SAMPLES = 8


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def camera_pass_key(scene: Scene) -> str:
    """The digest of what a camera pass reads: the scene less its materials'
    `REFLECTION_ONLY_FIELDS`, so a reflector's lobe edit (the lookdev loop) keeps the pass."""
    blank = {k: None for k in REFLECTION_ONLY_FIELDS}
    mats = {id(m): replace(m, **blank) for m in
            [*scene.materials.values(), *(o.material for o in scene.objects)]}
    return digest(replace(scene, objects=[replace(o, material=mats[id(o.material)])
                                          for o in scene.objects],
                          materials={k: mats[id(m)] for k, m in scene.materials.items()}))


@dataclass
class CameraPass:
    """The camera pass of one view: primary hits and every pixel's own shading (the
    environment where nothing is hit). The same for both methods, every sample count and
    every reflection seed, so a `Context` computes it once per scene content and size and
    every later render reuses it; its cost is recorded to be reported with each render."""

    image: np.ndarray  # (w*h, 3) float64: own shading, environment on misses
    pix: np.ndarray  # pixels with a primary hit
    surf: Surface  # their surface points (dents and scratches applied)
    wo: np.ndarray  # their directions towards the camera
    seconds: float  # what computing it cost (wall)
    rays: int
    seconds_in_embree: float


@dataclass
class Context:
    """What both methods share for one scene: the camera-visible geometry (also the
    occluders for shading), the reflection rays' geometry (the `reflected` objects, with
    coarse stand-ins such as a groom's reflection strands, whose look the cache supplies),
    the traced reference's (`reflected_full`: the same objects at full detail; None: the
    same as `reflected`), and the camera passes computed so far (keyed by the scene's
    content and the image size)."""

    scene: Scene
    visible: Geometry
    reflected: Geometry
    camera_passes: dict = field(default_factory=dict, repr=False)
    reflected_full: Geometry | None = None

    @classmethod
    def build(cls, scene, threads=None):
        visible = Geometry(scene, threads=threads)
        reflected = reflection_geometry(scene, visible, threads)
        full = reflection_geometry(scene, visible, threads, full=True)
        if full.object_ids == reflected.object_ids:
            full = reflected
        return cls(scene, visible, reflected, reflected_full=full)

    def reflection_rays(self, method) -> Geometry:
        """What `method`'s reflection rays trace: the stand-ins for the cache, which reads
        their hits; the full objects for the traced reference, which shades them."""
        if method == "traced" and self.reflected_full is not None:
            return self.reflected_full
        return self.reflected

    def _geometries(self):
        out = []
        for g in (self.visible, self.reflected, self.reflected_full):
            if g is not None and all(g is not o for o in out):
                out.append(g)
        return out

    def rays(self):
        return sum(g.tracer.rays for g in self._geometries())

    def embree_seconds(self):
        """Wall seconds spent inside embree calls so far (every visibility set)."""
        return sum(g.tracer.seconds for g in self._geometries())

    def camera_pass(self, w, h) -> tuple[CameraPass, bool]:
        """The camera pass at w x h, and whether it was reused (computed by an earlier
        render of the same scene content). An edited scene (a material, a light) has another
        key, so it is never served a stale pass; a lobe edit keeps it (`camera_pass_key`)."""
        key = (camera_pass_key(self.scene), w, h)
        if key in self.camera_passes:
            return self.camera_passes[key], True
        scene = self.scene
        start, rays0, embree0 = time.perf_counter(), self.rays(), self.embree_seconds()
        O, D = camera_rays(scene.camera, w, h)
        hits = self.visible.tracer.intersect(O, D)
        image = np.zeros((w * h, 3))
        image[~hits.hit] = environment_radiance(scene.environment, D[~hits.hit])
        pix = np.flatnonzero(hits.hit)
        surf = with_detail(scene, self.visible.hits_surface(hits))
        wo = -take_rows(D, pix)
        # Own shading is seeded apart from the reflection samples: identical for both methods.
        own_rng = np.random.default_rng([scene.seed, 0x5EED])
        image[pix] = shade(scene, self.visible, surf, wo, own_rng,
                           light_samples=OWN_LIGHT_SAMPLES, ao_samples=OWN_AO_SAMPLES)
        cp = CameraPass(image, pix, surf, wo, time.perf_counter() - start,
                        self.rays() - rays0, self.embree_seconds() - embree0)
        self.camera_passes = {k: v for k, v in self.camera_passes.items() if k[0] == key[0]}
        self.camera_passes[key] = cp
        return cp, False


@dataclass
class Render:
    image: np.ndarray  # (H, W, 3) float32 linear
    reflector: np.ndarray  # (H, W) bool: pixels that show a reflection
    seconds: float
    rays: int
    stats: dict = field(default_factory=dict)
    # (H, W, 3) float32: reflectivity times the mean reflected radiance (0 off the reflectors),
    # the term the methods differ in, without the reflectors' own shading
    reflected: np.ndarray | None = None

    def component(self, name: str) -> np.ndarray:
        """COMPONENTS: the whole image, the reflection term alone, or the own shading alone."""
        if name == "all":
            return self.image
        if name == "reflected":
            return self.reflected
        if name == "own":
            return self.image - self.reflected
        raise ValueError(f"component must be one of {COMPONENTS}, got {name!r}")


COMPONENTS = ("all", "reflected", "own")


def compose(cp: CameraPass, w, h, rpix, reflectivity, reflected, *, seconds, rays,
            stats) -> Render:
    """A method's Render: the camera pass's own shading plus reflectivity x the mean reflected
    radiance on the reflector pixels `rpix`; `seconds` and `rays` are the reflection pass's,
    to which the camera pass's recorded cost is added (what a single render costs, reused or
    not)."""
    term = np.zeros((w * h, 3))
    term[rpix] = reflectivity[:, None] * reflected
    mask = np.zeros(w * h, bool)
    mask[rpix] = True
    return Render(image=(cp.image + term).reshape(h, w, 3).astype(np.float32),
                  reflector=mask.reshape(h, w),
                  reflected=term.reshape(h, w, 3).astype(np.float32),
                  seconds=cp.seconds + seconds, rays=cp.rays + rays, stats=stats)


def default_allocation(method: str) -> str:
    """How a method shares its samples out unless told (`preview.allocate`): the cache
    method by object; the traced reference uniformly."""
    return "objects" if method == "cache" else "uniform"


def _batches(counts: np.ndarray) -> list[tuple[int, int]]:
    """The reflection pass's chunks (first, stop) of pixels whose sample counts `counts` are
    sorted: per count, its pixels in chunks of RAYS_PER_BATCH rays (one count: the chunks
    the pass always had)."""
    out = []
    values, starts = np.unique(counts, return_index=True)
    ends = [*starts[1:], len(counts)] if len(counts) else []
    for s, a, e in zip(values, starts, ends, strict=True):
        per_batch = max(1, RAYS_PER_BATCH // int(s))
        out += [(int(f), int(min(f + per_batch, e))) for f in range(int(a), int(e), per_batch)]
    return out


def _clock() -> dict:
    """A pass's (or a chunk's) tally: wall seconds turning hits into radiance, in spatial
    reuse and in smoothing, and the hits read and shaded."""
    return {"lookup": 0.0, "reuse": 0.0, "smoothing": 0.0, "hits_read": 0,
            "hits_shaded": 0}


def _run_batches(ctx, method, brickmap, kernel, rs, rwo, lobe: Lobe, sharp, below, counts,
                 streams, clock, out, kept, progress=None):
    """The reflection pass over pixels whose sample counts `counts` are sorted: each of
    `_batches`' chunks through `_reflect_batch` on the tracer's workers
    (`Tracer.map_workers`: a chunk's kernels and embree calls on one worker), with that
    worker's buffers for the chunk's count (each count's sized for its largest chunk) and
    `streams(b)`, chunk b's (rng, at-hit pattern seed), so no chunk's numbers depend on
    which worker ran it or when; the pixels' means into out, their kept samples into kept,
    the chunks' tallies summed into `clock` (seconds over the workers: wall time)."""
    batches = _batches(counts)
    largest = {}
    for first, stop in batches:
        s = int(counts[first])
        largest[s] = max(largest.get(s, 0), stop - first)
    local = threading.local()
    tallies = [_clock() for _ in batches]

    def run(b):
        first, stop = batches[b]
        sl, s = slice(first, stop), int(counts[first])
        buffers = getattr(local, "buffers", None)
        if buffers is None or buffers.samples != s:
            buffers = local.buffers = _Buffers.empty(largest[s], s)
        rng, pattern = streams(b)
        _reflect_batch(ctx, method, s, brickmap, kernel, rs.subset(sl), rwo[sl],
                       lobe.subset(sl), sharp[sl], below[sl], rng, tallies[b], buffers,
                       out[sl], kept, first, pattern)

    threads = ctx.reflection_rays(method).tracer.map_workers(
        run, range(len(batches)),
        done=None if progress is None else lambda i: progress(i + 1, len(batches)))
    # seconds: each worker's summed over the workers (wall time); hits: counted
    clock["lookup"] += sum(t["lookup"] for t in tallies) / threads
    for key in ("hits_read", "hits_shaded"):
        clock[key] += sum(t[key] for t in tallies)


def _pilot(ctx, method, samples, brickmap, kernel, rs, rwo, lobe: Lobe, sharp, below,
           seed) -> Allocation:
    """Each reflector pixel's sample count (`preview.allocate`), from a pilot: PILOT_SAMPLES
    rays of `method` at each pilot pixel (`pilot_rows`), every one kept for its radiance,
    on a random stream of its own (`PILOT_STREAM`), none of them in the image."""
    t0 = time.perf_counter()
    rows = pilot_rows(len(rs))
    k, sp = len(rows), PILOT_SAMPLES
    kept = SharedSamples(k, sp, shared=sp, origin=rs.P[rows].mean(axis=0))
    pattern = pattern_seed(seed, PILOT_STREAM)
    _run_batches(ctx, method, brickmap, kernel, rs.subset(rows), take_rows(rwo, rows),
                 lobe.subset(rows), sharp[rows], below[rows], np.full(k, sp),
                 lambda b: (np.random.default_rng([seed, PILOT_STREAM, b]), pattern), _clock(),
                 np.zeros((k, 3)), kept)
    var = pixel_variance(kept.L.reshape(k, sp, 3), lobe.reflectivity[rows])
    cost = ray_cost(1.0 - kept.miss.reshape(k, sp).mean(axis=1))
    return allocate(rs.obj, samples, rows, var, cost, time.perf_counter() - t0)


def default_reuse(method: str) -> int:
    """Neighbours whose samples each pixel reuses (`preview.reuse`) unless told: the cache
    method's default; none for the traced reference."""
    return NEIGHBOURS if method == "cache" else 0


def default_smoothing(method: str) -> int:
    """A-trous levels of lobe-guided smoothing (`preview.smoothing`) unless told: the cache
    method's default; none for the traced reference."""
    return LEVELS if method == "cache" else 0


def render(ctx: Context, method: str, samples: int, *, brickmap=None, cone_deg=None,
           kernel=None, size=None, seed=0, progress=None, reuse_neighbours=None,
           allocation=None, smoothing=None) -> Render:
    """Render the scene's camera view with reflections traced ('traced') or cached ('cache').
    `reuse_neighbours`: how many neighbouring pixels' samples each pixel reuses (None: the
    method's `default_reuse`; 0: none). `allocation`: 'uniform' (`samples` rays for every
    reflector pixel) or 'objects' (at most `samples`, fewer for a reflector object whose
    reflection a pilot finds quiet: `preview.allocate`); None: the method's
    `default_allocation`. `smoothing`: a-trous levels of lobe-guided smoothing after reuse
    (`preview.smoothing`; None: the method's `default_smoothing`; 0: none)."""
    if method not in ("traced", "cache"):
        raise ValueError(f"method must be 'traced' or 'cache', got {method!r}")
    if samples < 1:
        raise ValueError(f"samples must be positive, got {samples}")
    if method == "cache" and brickmap is None:
        raise ValueError("the cache method needs a brickmap")
    scene = ctx.scene
    kernel = kernel or scene.kernel
    w, h = size or (scene.camera.width, scene.camera.height)
    if w < 1 or h < 1:
        raise ValueError(f"image size must be positive, got {w}x{h}")
    cp, reused = ctx.camera_pass(w, h)
    clock = _clock()
    start, rays0, embree0 = time.perf_counter(), ctx.rays(), ctx.embree_seconds()
    pix, surf, wo = cp.pix, cp.surf, cp.wo
    is_refl = scene.reflector_mask()[surf.obj]
    rpix = pix[is_refl]
    rwo = take_rows(wo, is_refl)
    rs = face_forward(surf.subset(is_refl), rwo)
    lobe = reflection_lobe(scene, rs, rwo, cone_deg)
    sharp, below = _sharpness(scene, method, rs, lobe)
    neighbours = default_reuse(method) if reuse_neighbours is None else int(reuse_neighbours)
    levels = default_smoothing(method) if smoothing is None else int(smoothing)
    if levels < 0:
        raise ValueError(f"smoothing must be 0 or more levels, got {levels}")
    mode = default_allocation(method) if allocation is None else allocation
    if mode not in ALLOCATIONS:
        raise ValueError(f"allocation must be one of {ALLOCATIONS}, got {allocation!r}")
    # (no pilot where no count can be lower: s at or under the ladder's floor)
    alloc = (_pilot(ctx, method, samples, brickmap, kernel, rs, rwo, lobe, sharp, below, seed)
             if mode == "objects" and len(rpix) and len(ladder(samples)) > 1
             else Allocation.uniform(len(rpix), samples))
    # the pixels in order of their counts (`preview.allocate`; none moves when uniform), so
    # each count's pixels are consecutive batches and their kept samples consecutive rows
    robj = rs.obj  # the camera pass's order, as alloc.samples is
    order = np.argsort(alloc.samples, kind="stable")
    moved = not np.array_equal(order, np.arange(len(rpix)))
    if moved:
        rpix, rwo, rs, lobe = rpix[order], take_rows(rwo, order), rs.subset(order), \
            lobe.subset(order)
        sharp, below = sharp[order], below[order]
    counts = alloc.samples[order]
    reflected = np.zeros((len(rpix), 3))
    kept = SharedSamples(len(rpix), counts, origin=rs.P.mean(axis=0) if len(rpix) else
                         (0.0, 0.0, 0.0)) if neighbours > 0 or levels > 0 else None
    _run_batches(ctx, method, brickmap, kernel, rs, rwo, lobe, sharp, below, counts,
                 lambda b: (np.random.default_rng([seed, b]), pattern_seed(seed, b)), clock,
                 reflected, kept, progress)
    # cached pixels whose every ray is shaded (lobes sharper than trace_below) stay as the
    # traced reference has them (asked of the traced method, every pixel takes part)
    eligible = sharp != ALWAYS if method == "cache" else None
    # what reuse and smoothing both weigh by, made once
    nearest = kept.nearest(rs.P) if kept is not None else None
    spread = lobe.spread()
    if neighbours > 0:
        t0 = time.perf_counter()
        reflected = reuse(reflected, kept, counts, rpix, w, h, rs, rwo, lobe,
                          neighbours=neighbours, seed=seed, eligible=eligible, nearest=nearest,
                          spread=spread)
        clock["reuse"] = time.perf_counter() - t0
    if levels > 0:
        t0 = time.perf_counter()
        reflected = smooth(reflected, rpix, w, h, rs, lobe, nearest, levels=levels,
                           eligible=eligible, spread=spread)
        clock["smoothing"] = time.perf_counter() - t0
    if moved:  # back to the camera pass's order
        back = np.empty_like(order)
        back[order] = np.arange(len(order))
        rpix, lobe, reflected = rpix[back], lobe.subset(back), take_rows(reflected, back)
    reflect_seconds = time.perf_counter() - start
    return compose(cp, w, h, rpix, lobe.reflectivity, reflected, seconds=reflect_seconds,
                   rays=ctx.rays() - rays0,
                   stats={"method": method, "samples": samples, "kernel": kernel,
                          "hit_lighting": cache_rung(brickmap) if method == "cache" else None,
                          "reflector_pixels": int(len(rpix)),
                          "reuse_neighbours": neighbours, "smoothing_levels": levels,
                          # how the samples were shared out over the reflectors, their
                          # realised mean per pixel and each object's count (by name)
                          "allocation": mode, "samples_mean": alloc.mean,
                          "samples_per_object": {
                              scene.objects[o].name: {"least": a, "mean": round(m, 2),
                                                      "most": b}
                              for o, (a, m, b) in alloc.per_object(robj).items()},
                          "seconds_reflect_in_pilot": alloc.seconds,
                          "allocation_saving": alloc.saving,
                          # the camera pass (primary rays and every pixel's own shading) is
                          # the same work for both methods; the reflection pass is what differs
                          "seconds_primary": cp.seconds, "camera_pass_reused": reused,
                          "seconds_reflect": reflect_seconds,
                          # Wall seconds inside embree calls (their worker threads run in
                          # parallel: a call's wall time is their summed time over the threads)
                          # and in turning hits into radiance (the cache read and the rung's
                          # at-hit evaluation; for traced, the shading, its shadow and AO rays
                          # included, so it overlaps the embree figure).
                          "seconds_primary_in_embree": cp.seconds_in_embree,
                          "seconds_reflect_in_embree": ctx.embree_seconds() - embree0,
                          "seconds_reflect_in_lookup": clock["lookup"],
                          # spatial reuse of the samples (`preview.reuse`), after the pass
                          "seconds_reflect_in_reuse": clock["reuse"],
                          # lobe-guided smoothing (`preview.smoothing`), after the reuse
                          "seconds_reflect_in_smoothing": clock["smoothing"],
                          # reflection hits read from the cache and shaded (traced: all)
                          "hits_read": clock["hits_read"], "hits_shaded": clock["hits_shaded"],
                          "seconds_in_embree": cp.seconds_in_embree + ctx.embree_seconds()
                          - embree0})


@dataclass
class _Buffers:
    """The fused pass's arrays for a chunk of up to `points` reflector pixels of `samples`
    samples, allocated once per render and handed from stage to stage in every chunk: the
    lobe samples (`LobeBuffers`), then `split_hits`'s buckets (`reflect_kernels`) and the
    read hits' surface (`Geometry.surface_at`'s `out`). Each stage takes views of the first
    rows it needs; nothing per sample is allocated between the trace and the cache read."""

    lobe: LobeBuffers
    bucket: np.ndarray  # (n,) uint8 scratch
    moff: np.ndarray  # (points + 1,) int64: pixel j's misses, reads, shaded at [off[j], off[j+1])
    roff: np.ndarray
    soff: np.ndarray
    miss_d: np.ndarray  # (n, 3) the misses' directions
    read_prim: np.ndarray  # (n,) int64, read_u, read_v (n,) float32: the reads' hits
    read_u: np.ndarray
    read_v: np.ndarray
    read_r: np.ndarray  # (n,) filter radius
    read_tan_view: np.ndarray  # (n,) the ray's angular footprint r / h
    read_wo: np.ndarray  # (n, 3) -d
    read_surf: Surface  # (n,) the reads' hit points
    shade_rows: np.ndarray  # (n,) int64 rows of the shaded samples
    samples: int = 0  # what they are sized for: chunks of this many samples a pixel

    @classmethod
    def empty(cls, points, samples):
        n = points * samples
        return cls(LobeBuffers.empty(points, samples), np.empty(n, np.uint8),
                   *(np.empty(points + 1, np.int64) for _ in range(3)), np.empty((n, 3)),
                   np.empty(n, np.int64), np.empty(n, np.float32), np.empty(n, np.float32),
                   np.empty(n), np.empty(n), np.empty((n, 3)), Surface.empty(n),
                   np.empty(n, np.int64), int(samples))


def level_seed(seed) -> int:
    """A batch's seed for the cache reads' stochastic level selection (`brickmap.lookup`),
    from its at-hit pattern seed `seed`, as a stream of its own: the at-hit patterns hash the
    read's index with seed + light, so the same seed would tie each read's level to its
    light pattern."""
    return (int(seed) * 0x85EBCA6B + 0x2545F491) & 0xFFFFFFFF


def near_field_radius(scene, brickmap) -> float:
    """The footprint under which a cached pass shades a hit instead of reading it
    (`Scene.near_field` finest voxels): there the reflection is sharper than the cache holds."""
    return scene.near_field * brickmap.voxel_size(len(brickmap.levels) - 1)


def read_at_hits(scene, brickmap, hs: Surface, wo, r, tan_view, seed, prim=None,
                 geometry: Geometry | None = None):
    """Radiance (n, 3) the cache returns at reflection hits `hs` seen along -`wo`: the read
    with filter radius `r`, then on the ``material`` rung the hit's material for the ray's
    own direction (`hit_lighting.at_hit`; `seed`: the batch's light patterns). The ray
    stands for a cone of directions, as wide (`tan_view` = r / h) as the read's filter,
    whose hits spread over the filter's footprint: relief finer than it is averaged into a
    spread of normals, and where the hits' triangles `prim` of `geometry` are given, so is
    the surface's own curvature over it (`bake.render.curvature`)."""
    values, _coverage = lookup(brickmap, hs.P, r, N=hs.N, level_seed=level_seed(seed))
    if cache_rung(brickmap) != "material":
        return values
    detailed = filtered_detail(scene, hs, r)
    footprints = None if prim is None else Footprints(geometry.shape_operators, prim, r)
    return at_hit(scene, detailed.surface, wo, values, tan_view=tan_view,
                  slope_var=detailed.slope_var, footprints=footprints, seed=seed)


def _sharpness(scene, method, surf, lobe: Lobe):
    """Per reflector point, which of its hits are traced and shaded instead of read
    (`reflect_kernels.split_hits`' NEVER / ALWAYS / BY_SAMPLE), and its trace_below (deg).
    Traced: all. Cached: lobes narrower than the reflector's trace_below. A cone's samples
    all have its own tan(theta), so its points are decided here, with the same numpy
    arithmetic the samples' test always used (a cone exactly at trace_below stays on its
    side); a GGX sample's equivalent cone is its own, so `split_hits` decides per sample."""
    below = np.array([o.material.trace_below for o in scene.objects], np.float64)[surf.obj]
    if method == "traced":
        return np.full(len(surf), ALWAYS, np.int8), below
    cone_sharp = np.degrees(np.arctan(np.tan(lobe.theta))) < below
    sharp = np.where(lobe.is_ggx, BY_SAMPLE, np.where(cone_sharp, ALWAYS, NEVER))
    return sharp.astype(np.int8), below


def _reflect_batch(ctx, method, s, brickmap, kernel, surf, wo, lobe: Lobe, sharp, below,
                   rng, clock, buf: _Buffers, out, kept: SharedSamples | None = None, first=0,
                   seed=0):
    """out (k,3) = the mean incoming radiance over s lobe samples for each point of a chunk;
    `sharp`, `below`: the chunk's rows of `_sharpness` (computed once per render).
    Misses see the environment; hits are shaded (traced; cached lobes sharper than
    trace_below and hits in the near field, with the same strata and rng draws as the traced
    method) or read from the cache (cached). `clock` sums the wall seconds spent turning hits
    into radiance (`clock["lookup"]`) and counts the hits read and shaded. `kept`: where the
    first samples of each point are kept for spatial reuse (the chunk's points start at row
    `first` of it). `seed`: the batch's at-hit light patterns (`hit_lighting.pattern_seed`)."""
    k = len(surf)
    n = k * s
    geometry = ctx.reflection_rays(method)
    ls = trace_lobe(geometry, surf, wo, lobe, s, rng.random((k, 2)), buf.lobe)
    hits, d = ls.hits, ls.d
    moff, roff, soff = buf.moff[: k + 1], buf.roff[: k + 1], buf.soff[: k + 1]
    # the near field (`Scene.near_field`) is shaded: there the lobe's footprint is narrower
    # than the cache's finest voxel
    near = near_field_radius(ctx.scene, brickmap) if method == "cache" else 0.0
    split_hits(s, hits.prim, hits.u, hits.v, hits.t, d, lobe.R, ls.tan_theta, sharp, below,
               KERNEL_CODES[kernel], near, geometry.tri_stand_in, buf.bucket[:n], moff, roff,
               soff, buf.miss_d, buf.read_prim, buf.read_u, buf.read_v, buf.read_r,
               buf.read_tan_view, buf.read_wo, buf.shade_rows)
    n_miss, n_read, n_shade = int(moff[k]), int(roff[k]), int(soff[k])
    # The buckets' radiance as one type per bucket whatever the environment or the rung
    # returns (C-ordered float64 misses and reads, float32 shading): each other type of
    # them compiles the two kernels below again.
    miss_L = np.ascontiguousarray(environment_radiance(ctx.scene.environment,
                                                       buf.miss_d[:n_miss]), np.float64)
    t0 = time.perf_counter()
    shade_L = np.zeros((0, 3), np.float32)
    if n_shade:
        # shaded as the bake shades its micropolygons: dents and scratches included
        rows = buf.shade_rows[:n_shade]
        hs = geometry.surface_at(hits.prim[rows], hits.u[rows], hits.v[rows])
        shade_L = shade(ctx.scene, ctx.visible, with_detail(ctx.scene, hs), -d[rows], rng,
                        strata=(rows % s, s, rows // s, k))
    read_L = np.zeros((0, 3))
    if n_read:
        hs = geometry.surface_at(buf.read_prim[:n_read], buf.read_u[:n_read],
                                      buf.read_v[:n_read], out=buf.read_surf)
        read_L = np.ascontiguousarray(read_at_hits(
            ctx.scene, brickmap, hs, buf.read_wo[:n_read], buf.read_r[:n_read],
            buf.read_tan_view[:n_read], seed, buf.read_prim[:n_read], geometry), np.float64)
    clock["lookup"] += time.perf_counter() - t0
    clock["hits_read"] += n_read
    clock["hits_shaded"] += n_shade
    pixel_means(s, moff, miss_L, roff, read_L, soff, shade_L, out)
    if kept is not None:
        keep_samples(s, int(kept.kept[first]), buf.bucket[:n], moff, miss_L, roff, read_L, soff,
                     shade_L, np.ascontiguousarray(surf.P - kept.origin), d, hits.t,
                     kept.X, kept.miss, kept.L, kept.rows(first, first + k).start)
