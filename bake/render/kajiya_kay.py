"""Kajiya-Kay hair shading, called from `bake.render.shade.shade` for groom points.

Diffuse albedo/pi * sin(T, L), specular spec * (p + 2)/(2 pi) * max(0, sin(T,L) sin(T,V) -
(T.L)(T.V))^p, with T the strand tangent; the normal a hair point uses for ambient occlusion
and ray offsets is the skin normal at its root (view-independent, so bake and reference agree;
ribbons' own normals mean nothing for a strand).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bake.render.kernels import kajiya_kay_specular


class HairPoints:
    """The hair points of a batch being shaded: their tangents and skin normals."""

    def __init__(self, rows, T, skin):
        self.rows, self.T, self.skin = rows, T, skin

    @classmethod
    def of(cls, scene, surf):
        grooms = list(surf.rows_of(i for i, o in enumerate(scene.objects)
                                   if o.hair is not None))
        if not grooms:
            return None
        T = np.zeros((len(surf), 3))
        skin = np.zeros((len(surf), 3))
        for i, sel in grooms:
            groom = scene.objects[i].hair
            T[sel] = groom.tangent(surf.uv[sel])
            skin[sel] = groom.skin_normal(surf.uv[sel])
        rows = np.sort(np.concatenate([sel for _, sel in grooms]))
        return cls(rows, T, skin)

    def within(self, a, b):
        """The hair points among points a..b, numbered from a (for a chunk of a shading
        call), or None if there are none."""
        lo, hi = np.searchsorted(self.rows, [a, b])
        if lo == hi:
            return None
        return HairPoints(self.rows[lo:hi] - a, self.T[a:b], self.skin[a:b])

    def normals(self, N, Ng):
        """Hair rows take the skin normal as both normals (AO hemisphere, ray offsets)."""
        N, Ng = N.copy(), Ng.copy()
        N[self.rows] = self.skin[self.rows]
        Ng[self.rows] = self.skin[self.rows]
        return np.ascontiguousarray(N), np.ascontiguousarray(Ng)

    def facing(self, N, P, light):
        """Normals for light sampling: hair rows face the light (so the sampler's cosine is
        positive and can be divided out: Kajiya-Kay has no normal cosine)."""
        N = N.copy()
        if light.type == "directional":
            d = np.broadcast_to(-np.asarray(light.direction, float), (len(self.rows), 3))
        else:
            centre = np.asarray(light.position, float)
            if light.type == "area":
                centre = centre + 0.5 * (light.u + light.v)
            d = centre - P[self.rows]
        ln = np.linalg.norm(d, axis=1, keepdims=True)
        N[self.rows] = np.where(ln > 0, d / np.maximum(ln, 1e-300), N[self.rows])
        return np.ascontiguousarray(N)

    def split(self, g, Nl, l, count):
        """(g for the surface rows with hair zeroed, g for the hair rows without cosine), for
        `count` samples per point (sample rows i*count .. i*count + count - 1 of point i);
        only the hair rows are touched."""
        hair = (self.rows[:, None] * count + np.arange(count)).ravel()
        cos = np.einsum("ij,ij->i", np.repeat(Nl[self.rows], count, axis=0), l[hair])
        g_hair = np.zeros_like(g)
        g_hair[hair] = np.where(cos > 1e-6, g[hair] / np.maximum(cos, 1e-6), 0.0)
        g = g.copy()
        g[hair] = 0.0
        return g, g_hair

    def accumulate(self, out, albedo, spec, shin, wo, l, g, blocked, count, radiance):
        _kajiya_kay(out, self.rows, albedo, spec, shin, self.T, wo, l, g, blocked, count,
                    radiance)


@njit(parallel=True, cache=True, error_model="numpy")
def _kajiya_kay(out, rows, albedo, spec, shin, T, wo, l, g, blocked, count, radiance):
    """out[i] += mean over samples of (albedo/pi sin(T,L) + spec (p+2)/(2pi)
    max(0, sin(T,L) sin(T,V) - (T.L)(T.V))^p) * radiance * g, for hair rows i."""
    for q in prange(rows.shape[0]):
        i = rows[q]
        tv = T[i, 0] * wo[i, 0] + T[i, 1] * wo[i, 1] + T[i, 2] * wo[i, 2]
        sv = math.sqrt(max(0.0, 1.0 - tv * tv))
        for s in range(count):
            r = i * count + s
            if blocked[r] or g[r] <= 0:
                continue
            tl = T[i, 0] * l[r, 0] + T[i, 1] * l[r, 1] + T[i, 2] * l[r, 2]
            sl = math.sqrt(max(0.0, 1.0 - tl * tl))
            sp = kajiya_kay_specular(spec[i], shin[i], sl, sv, tl, tv)
            for ch in range(3):
                out[i, ch] += (albedo[i, ch] / math.pi * sl + sp) * radiance[ch] * g[r] / count


def strand_of(uv):
    """Strand ids of points on groom triangles (floor of u)."""
    return np.floor(np.asarray(uv)[:, 0]).astype(np.int64)
