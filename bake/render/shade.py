"""The one shading function. The bake shades micropolygons with it and the ray-traced
reference shades reflection hits with it, so the only difference between the cached and the
traced images is what the cache itself does.

Model (linear RGB, radiance leaving the surface towards `wo`):
    L = emission
      + sum_lights  (albedo / pi + specular * (n + 8) / (8 pi) * (N.h)^n) * E_light   (shadowed)
      + albedo * <environment * visibility>_cosine                                      (AO)
E_light is the irradiance from the light at the point (cos at the receiver included); the
environment term is the cosine-weighted mean of the environment over unoccluded directions,
which is exact single-bounce diffuse lighting from the environment. The specular lobe is the
only view-dependent term (the one the seed paper's radiance camera gets wrong).

Sample counts: the bake asks for many light and AO samples per point (a noise-free cache);
the reference asks for one of each per reflection sample and stratifies them across the
pixel's samples (`strata`), so its average over s reflection rays converges to the same value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bake.render.geometry import Surface
from bake.render.hit_lighting import LightMoments, accumulate_moments
from bake.render.kajiya_kay import HairPoints
from bake.render.kernels import (
    accumulate_light,
    cosine_directions_above,
    permuted_lattice_points,
    repeated_lattice_points,
)
from bake.render.kernels import light_samples as light_samples_kernel
from bake.scene.detail import bump_rows
from bake.scene.textures import evaluate_texture


def _dot(a, b):
    return np.einsum("ij,ij->i", a, b)


def environment_radiance(env, d):
    """Radiance of the environment seen along unit directions d (k,3)."""
    if env.image is None:
        return np.broadcast_to(env.color, d.shape).astype(np.float64)
    h, w = env.image.shape[:2]
    u = 0.5 + np.arctan2(d[:, 0], -d[:, 2]) / (2 * np.pi)
    v = np.arccos(np.clip(d[:, 1], -1, 1)) / np.pi
    x = np.clip((u * w).astype(np.int64), 0, w - 1)
    y = np.clip((v * h).astype(np.int64), 0, h - 1)
    return env.image[y, x, :3].astype(np.float64) * env.color


def material_arrays(scene, surf: Surface):
    """Per-point albedo, emission, specular weight and shininess, textures evaluated: each
    object's constants gathered per point, then the objects whose colour varies over them
    (a texture, a groom's ramp) evaluated at their own points."""
    mats = [o.material for o in scene.objects]
    varies = [i for i, o in enumerate(scene.objects)
              if o.material.texture is not None or o.hair is not None]
    colour = np.array([np.zeros(3) if i in varies else np.asarray(m.color, np.float64)
                       * m.diffuse for i, m in enumerate(mats)]).reshape(-1, 3)
    obj = surf.obj
    # (np.take gathers rows 4x faster than fancy indexing does)
    albedo = np.take(colour, obj, axis=0)  # float64, C-contiguous
    emission = np.take(np.array([np.broadcast_to(np.asarray(m.emission, np.float64), 3)
                                 for m in mats]).reshape(-1, 3), obj, axis=0)
    spec = np.array([m.specular for m in mats], np.float64)[obj]
    shin = np.array([m.shininess for m in mats], np.float64)[obj]
    for i, rows in surf.rows_of(varies):
        m = scene.objects[i].material
        if m.texture is not None:
            params = {k: v for k, v in m.texture.items() if k != "kind"}
            color = evaluate_texture(m.texture["kind"], params, surf.uv[rows], surf.P[rows])
        else:
            color = m.color
        if scene.objects[i].hair is not None:  # a groom's colour ramp
            color = scene.objects[i].hair.albedo(surf.uv[rows], color)
        albedo[rows] = np.asarray(color, np.float64) * m.diffuse
    return albedo, emission, spec, shin


def with_detail(scene, surf: Surface) -> Surface:
    """The surface with each material's dents and scratches applied to its shading normal."""
    return filtered_detail(scene, surf, None).surface


@dataclass(frozen=True)
class DetailedSurface:
    """`filtered_detail`'s answer: the surface with its relief applied, and the per-axis
    slope variance (k,) of the relief filtered out of it (`bake.scene.detail`)."""

    surface: Surface
    slope_var: np.ndarray


def filtered_detail(scene, surf: Surface, footprint) -> DetailedSurface:
    """`with_detail` for points that stand for a footprint of radius `footprint` (k,) metres
    (a cache read's filter radius): relief finer than it becomes slope variance (None: all
    relief applied, variance 0)."""
    N = np.array(surf.N, np.float64)  # a copy: rows without relief keep their normal
    slope_var = np.zeros(len(surf))
    relief = [i for i, o in enumerate(scene.objects)
              if o.material.dents is not None or o.material.scratches is not None]
    P = np.ascontiguousarray(surf.P, np.float64)
    fp = None if footprint is None else np.ascontiguousarray(footprint, np.float64)
    for i, rows in surf.rows_of(relief):
        m = scene.objects[i].material
        bump_rows(P, surf.N, rows, m.dents, m.scratches, fp, N, slope_var)
    return DetailedSurface(Surface(surf.P, surf.Ng, N.astype(surf.N.dtype, copy=False),
                                   surf.uv, surf.obj), slope_var)


@dataclass(frozen=True)
class _Draws:
    """One use's random numbers (a light's samples, or the AO's) for all k points of a
    `shade` call, drawn before any is used, so chunking the points changes no sample: per
    point a rotation (k, 2); or, with strata, per pixel the keys of its strata's permutation
    and a rotation."""

    shift: np.ndarray
    keys: np.ndarray | None = None

    @classmethod
    def draw(cls, k, rng, strata):
        if strata is None:
            return cls(rng.random((k, 2)))
        _, of, _, pixels = strata
        # Padding (Kollig and Keller 2002): every use (each light, the AO) takes its own
        # random permutation of the pixel's strata and its own rotation, so over a pixel's
        # samples it stays stratified but is independent of the reflection direction (which
        # uses the strata in order). Sharing the order would tie each light sample to its
        # direction sample and bias the pixel's mean.
        keys = rng.random((pixels, of))
        return cls(rng.random((pixels, 2)), keys)

    def points(self, count, strata, a, b):
        """((b-a)*count, 2) stratified points of points a..b: `count` lattice points each;
        or, with strata=(index, of, pixel, pixels), one each: stratum index[i] of `of` of
        pixel[i]'s permuted lattice."""
        if strata is None:
            out = np.empty(((b - a) * count, 2))
            repeated_lattice_points(int(count), self.shift[a:b], out)
            return out
        index, _, pixel, _ = strata
        out = np.empty((b - a, 2))
        permuted_lattice_points(self.keys, self.shift, pixel[a:b], index[a:b], out)
        return out


# Sample rows (points x samples) of a `shade` chunk: one worker's samples, trace and sums at a
# time (see `shade`). When the chunks ran one after another, each stage's kernel and embree
# call split over the threads, 2^19 rows did best (the kitchen's 640x360 camera pass, 8 light
# and 8 AO samples, later in a process: 0.56-0.64 s; 2^17: 0.60-0.62). On the workers 2^15
# (a chunk's arrays stay in cache; 54 chunks share out evenly): 0.46-0.56 s against the old
# way's 0.54-0.66 s, interleaved; swept alone, 2^13 0.51-0.67, 2^14 0.43-0.56, 2^15
# 0.41-0.45, 2^16 0.41-0.55, 2^17 0.53-0.55 s.
SAMPLE_ROWS = 1 << 15

_LIGHT_KIND = {"point": 0, "spot": 1, "directional": 2, "area": 3}


def _light_arrays(light):
    zero = np.zeros(3)
    pos = light.position if light.position is not None else zero
    direction = light.direction if light.direction is not None else zero
    eu = light.u if light.u is not None else zero
    ev = light.v if light.v is not None else zero
    cos_outer = np.cos(np.radians(light.cone + light.penumbra))
    cos_inner = np.cos(np.radians(light.cone))
    return (_LIGHT_KIND[light.type], np.asarray(pos, np.float64), np.asarray(eu, np.float64),
            np.asarray(ev, np.float64), np.asarray(direction, np.float64), float(cos_outer),
            float(cos_inner))


def shade(scene, geometry, surf: Surface, wo, rng, *, light_samples=None, ao_samples=None,
          strata=None, face_forward=True, moments: LightMoments | None = None):
    """Radiance (k,3) float32 leaving `surf` towards unit directions `wo` (k,3).

    geometry: the occluders (a `Geometry`). light_samples: samples per area light (default:
    each light's own count); ao_samples: AO rays (default: the scene's). strata: (index, of,
    pixel, pixels) to stratify one sample per point across a pixel (the reference). face_forward:
    shade the side facing `wo` (hits); the bake passes False and shades the outward side.
    moments: the ``material`` hit-lighting rung's bake (`bake.render.hit_lighting`): the
    specular term is left out of the result (it is evaluated at each reflection hit instead)
    and each light's shadowed samples are accumulated into `moments` (k points, L lights).
    The points are traced in chunks (`SAMPLE_ROWS`), each use's random numbers drawn for all
    of them first (`_Draws`): the result does not depend on the chunking, to the bit.
    """
    k = len(surf)
    out = np.zeros((k, 3))
    if k == 0:
        return out.astype(np.float32)
    N, Ng = surf.N, surf.Ng
    wo = np.ascontiguousarray(wo, dtype=np.float64)
    if face_forward:
        flip = np.where(_dot(Ng, wo) < 0, -1.0, 1.0)[:, None]
        N, Ng = N * flip, Ng * flip
    N, Ng = np.ascontiguousarray(N, np.float64), np.ascontiguousarray(Ng, np.float64)
    P = np.ascontiguousarray(surf.P, np.float64)
    albedo, emission, spec, shin = material_arrays(scene, surf)
    if moments is not None:
        spec = np.zeros_like(spec)  # the view-dependent term is the read's, not the bake's
    out += emission
    fur = HairPoints.of(scene, surf)  # groom points: Kajiya-Kay (bake.hair), else None
    if fur is not None:
        N, Ng = fur.normals(N, Ng)
    if strata is not None:
        index, of, pixel, pixels = strata
        strata = (np.asarray(index, np.int64), of, np.asarray(pixel, np.int64), pixels)
    env = scene.environment
    ao = env.color.any() or env.image is not None
    # each use (every light, then the AO): its samples per point and its random numbers,
    # all drawn now in that order; the chunks below only read them
    uses = [(light, 1 if light.type != "area" or strata is not None
             else (light_samples or light.samples)) for light in scene.lights]
    if ao:
        uses.append((None, 1 if strata is not None else (ao_samples or scene.ao_samples)))
    draws = [_Draws.draw(k, rng, strata) for _ in uses]
    facing = [N if fur is None or light is None else fur.facing(N, P, light)
              for light, _ in uses]
    # Points in chunks of about SAMPLE_ROWS sample rows, each a task for the tracer's workers
    # (`Tracer.map_workers`: its kernels and embree calls on that worker alone); a chunk
    # writes its points' rows of `out` (and of `moments`) only. Small chunks' arrays are
    # reused by the allocator (one 8-sample pass over a 640x360 view made ~40 MB arrays,
    # which a fresh process pays for in page faults, and glibc maps anew above 32 MB)
    step = max(1, SAMPLE_ROWS // max([c for _, c in uses], default=1))
    # (count, points) -> the point each sample row of a chunk belongs to; two workers may
    # both make one entry: the same array
    owners = {}

    def owner(count, m):
        if (count, m) not in owners:
            owners[count, m] = np.repeat(np.arange(m), count)
        return owners[count, m]

    def run(a):
        b = min(k, a + step)
        m, part = b - a, slice(a, b)
        hair = None if fur is None else fur.within(a, b)
        for j, ((light, count), drawn) in enumerate(zip(uses, draws, strict=True)):
            xi = drawn.points(count, strata, a, b)
            idx = owner(count, m)
            if light is None:
                _ao_chunk(geometry, scene, count, part, idx, xi, P, N, Ng, albedo, out)
            else:
                _light_chunk(geometry, light, j, count, part, idx, xi, P, facing[j], N, Ng, wo,
                             albedo, spec, shin, hair, out, moments)

    geometry.tracer.map_workers(run, range(0, k, step))
    return np.nan_to_num(out, nan=0.0, posinf=0.0).astype(np.float32)


def _ao_chunk(geometry, scene, count, part, idx, xi, P, N, Ng, albedo, out):
    """The environment's `count` AO samples per point of the chunk `part` (rows idx, lattice
    points xi), added to out[part]. Directions around the shading normal that fall under the
    geometric surface are mirrored above it (as reflection samples are), so an unoccluded
    smooth-shaded surface sees the whole sky (the furnace test holds exactly)."""
    env, m = scene.environment, part.stop - part.start
    d = np.empty((len(idx), 3))
    cosine_directions_above(N[part], Ng[part], idx, xi, d)
    visible = ~geometry.tracer.occluded(P[part], d, scene.ao_distance, normals=Ng[part],
                                        index=idx)
    if env.image is None:
        out[part] += albedo[part] * env.color * visible.reshape(m, count).mean(axis=1)[:, None]
    else:
        seen = environment_radiance(env, d) * visible[:, None]
        out[part] += albedo[part] * seen.reshape(m, count, 3).mean(axis=1)


def _light_chunk(geometry, light, j, count, part, idx, xi, P, Nl, N, Ng, wo, albedo, spec, shin,
                 hair, out, moments):
    """Light j's `count` samples per point of the chunk `part` (rows idx of its points,
    lattice points xi): shadow rays, then their shading added to out[part] (and their
    moments to `moments`); `hair`: the chunk's groom points (`HairPoints.within`)."""
    n = len(idx)
    l, dist, g = np.empty((n, 3)), np.empty(n), np.empty(n)
    Pc = P[part]
    light_samples_kernel(Pc, Nl[part], idx, xi, *_light_arrays(light), l, dist, g)
    lit = np.flatnonzero(g > 0)
    blocked = np.zeros(n, bool)
    if len(lit):
        blocked[lit] = geometry.tracer.occluded(Pc, np.take(l, lit, axis=0), dist[lit],
                                                normals=Ng[part], index=idx[lit])
    radiance = np.asarray(light.intensity * light.color, np.float64)
    g_spec = g  # the weight the specular takes: with the cosine on surfaces, not on hair
    if hair is not None:
        g, g_hair = hair.split(g, Nl[part], l, count)
        hair.accumulate(out[part], albedo[part], spec[part], shin[part], wo[part], l, g_hair,
                        blocked, count, radiance)
        g_spec = g + g_hair  # (disjoint rows)
    accumulate_light(out[part], albedo[part], spec[part], shin[part], N[part], wo[part], l, g,
                     blocked, count, radiance)
    if moments is not None:
        accumulate_moments(moments.E[part], moments.M[part], j, l, g_spec, blocked, count)
