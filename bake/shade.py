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

import numpy as np

from bake.geometry import Surface
from bake.sampling import cosine_hemisphere, lattice, reflect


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
    """Per-point albedo, emission, specular weight and shininess, textures evaluated."""
    n = len(surf)
    albedo, emission = np.zeros((n, 3)), np.zeros((n, 3))
    spec, shin = np.zeros(n), np.ones(n)
    for i in np.unique(surf.obj):
        m = scene.objects[i].material
        sel = surf.obj == i
        if m.texture is not None:
            from bake.textures import evaluate_texture

            params = {k: v for k, v in m.texture.items() if k != "kind"}
            color = evaluate_texture(m.texture["kind"], params, surf.uv[sel], surf.P[sel])
        else:
            color = m.color
        albedo[sel] = np.asarray(color, np.float64) * m.diffuse
        emission[sel] = m.emission
        spec[sel], shin[sel] = m.specular, m.shininess
    return albedo, emission, spec, shin


def with_detail(scene, surf: Surface) -> Surface:
    """The surface with each material's dents and scratches applied to its shading normal."""
    N = surf.N.copy()
    for i in np.unique(surf.obj):
        m = scene.objects[i].material
        if m.dents is None and m.scratches is None:
            continue
        from bake.detail import perturb_normal

        sel = surf.obj == i
        N[sel] = perturb_normal(surf.P[sel], surf.N[sel], m.dents, m.scratches)
    return Surface(surf.P, surf.Ng, N, surf.uv, surf.obj)


def _sample_points(k, count, rng, strata):
    """(k*count, 2) stratified points: `count` lattice points per shaded point, or one point
    per shaded point taken from stratum strata=(index, of) of a per-pixel lattice."""
    if strata is not None:
        index, of, shift = strata
        # One Cranley-Patterson rotation per use keeps the pixel's strata and decorrelates
        # the lights and the AO from each other.
        return lattice(index, of, shift + rng.random(2))
    shift = np.repeat(rng.random((k, 2)), count, axis=0)
    index = np.tile(np.arange(count), k)
    return lattice(index, count, shift)


def shade(scene, geometry, surf: Surface, wo, rng, *, light_samples=None, ao_samples=None,
          strata=None, face_forward=True):
    """Radiance (k,3) float32 leaving `surf` towards unit directions `wo` (k,3).

    geometry: the occluders (a `Geometry`). light_samples: samples per area light (default:
    each light's own count); ao_samples: AO rays (default: the scene's). strata: (index, of,
    shift) to stratify one sample per point across a pixel (the reference). face_forward:
    shade the side facing `wo` (hits); the bake passes False and shades the outward side.
    """
    k = len(surf)
    out = np.zeros((k, 3))
    if k == 0:
        return out.astype(np.float32)
    N, Ng = surf.N, surf.Ng
    if face_forward:
        flip = np.where(_dot(Ng, wo) < 0, -1.0, 1.0)[:, None]
        N, Ng = N * flip, Ng * flip
    albedo, emission, spec, shin = material_arrays(scene, surf)
    out += emission
    tracer = geometry.tracer
    for light in scene.lights:
        single = light.type != "area" or strata is not None
        count = 1 if single else (light_samples or light.samples)
        xi = _sample_points(k, count, rng, strata)
        idx = np.repeat(np.arange(k), count)
        E, l, dist = _light_irradiance(light, surf.P[idx], N[idx], xi)
        lit = np.flatnonzero(np.any(E > 0, axis=1))
        if len(lit):
            blocked = tracer.occluded(surf.P[idx[lit]], l[lit], dist[lit], normals=Ng[idx[lit]])
            E[lit[blocked]] = 0.0
        E /= count
        h = l + wo[idx]
        h /= np.maximum(np.linalg.norm(h, axis=1, keepdims=True), 1e-12)
        nh = np.maximum(_dot(N[idx], h), 0.0)
        brdf = (albedo[idx] / np.pi
                + (spec[idx] * (shin[idx] + 8) / (8 * np.pi) * nh ** shin[idx])[:, None])
        out += (brdf * E).reshape(k, count, 3).sum(axis=1)
    if scene.environment.color.any() or scene.environment.image is not None:
        count = 1 if strata is not None else (ao_samples or scene.ao_samples)
        xi = _sample_points(k, count, rng, strata)
        idx = np.repeat(np.arange(k), count)
        d = cosine_hemisphere(N[idx], xi)
        # A direction around the shading normal can fall under the geometric surface; it is
        # mirrored above it (as reflection samples are) so that an unoccluded smooth-shaded
        # surface sees the whole sky (the furnace test holds exactly).
        under = _dot(d, Ng[idx]) < 0
        d[under] = reflect(d[under], Ng[idx[under]])
        visible = ~tracer.occluded(surf.P[idx], d, scene.ao_distance, normals=Ng[idx])
        env = environment_radiance(scene.environment, d) * visible[:, None]
        out += albedo * env.reshape(k, count, 3).mean(axis=1)
    return np.nan_to_num(out, nan=0.0, posinf=0.0).astype(np.float32)


def _light_irradiance(light, P, N, xi):
    """Unshadowed irradiance (k,3) at P from one sample of `light`, the unit direction to it
    and the distance (for the shadow ray)."""
    k = len(P)
    if light.type == "directional":
        l = np.broadcast_to(-light.direction, (k, 3)).copy()
        dist = np.full(k, np.inf)
        E = light.intensity * light.color * np.maximum(_dot(N, l), 0.0)[:, None]
        return E, l, dist
    if light.type == "area":
        y = light.position + xi[:, :1] * light.u + xi[:, 1:] * light.v
        n_l = np.cross(light.u, light.v)
        area = np.linalg.norm(n_l)
        n_l = n_l / area
    else:
        y = np.broadcast_to(light.position, (k, 3))
    L = y - P
    dist = np.linalg.norm(L, axis=1)
    dist = np.maximum(dist, np.finfo(np.float64).tiny)
    l = L / dist[:, None]
    cos_r = np.maximum(_dot(N, l), 0.0)
    if light.type == "area":
        # intensity = emitted radiance of the one-sided rectangle (it emits along u x v).
        cos_l = np.maximum(-(l @ n_l), 0.0)
        g = cos_r * cos_l * area / dist**2
    else:
        g = cos_r / dist**2  # intensity = radiant intensity (W/sr) of the point
        if light.type == "spot":
            c = -(l @ light.direction)
            outer, inner = np.cos(np.radians(light.cone + light.penumbra)), np.cos(
                np.radians(light.cone))
            t = np.clip((c - outer) / max(inner - outer, 1e-9), 0.0, 1.0)
            g = g * t * t * (3 - 2 * t)
    return light.intensity * light.color * g[:, None], l, dist
