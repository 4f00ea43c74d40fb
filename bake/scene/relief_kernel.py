"""`bake.scene.detail`'s bump in one compiled pass: a point's dents (fbm octaves, optionally
weighted by a footprint), its scratches (two groove layers along a tangent direction), the
tangential projection, the tilt clamp and the normalisation, with no array made between
them. `detail._bumped_numpy` is the definition; the tests hold this kernel to it (float
rounding: it sums in another order). Every shaded point passes through it: the bake's
micropolygons, the camera pass's reflectors, traced and cached reflection hits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from bake.scene.noise import noise3_at

_NOISE3_SCALE = 2.0 / math.sqrt(3.0)  # `noise._gradient_noise`'s scale to [-1, 1] for d = 3
# wavelength / footprint: a band is whole above FILTER_KEEP, dropped below FILTER_DROP
# (`bake.scene.detail`'s filtering; defined here, where the kernel reads them)
FILTER_KEEP, FILTER_DROP = 4.0, 1.0


@njit(parallel=True, cache=True, error_model="numpy")
def relief_kernel(P, N, rows, dents, dent_seeds, footprint, bands, scratches, scratch_dir,
                  layers, scratch_seeds, table, primes, max_slope, out, left_out):
    """out[i] = the bumped unit normal of point i (P[i], normal N[i]) for each i in `rows`,
    and left_out[i] the dents' slope variance filtered out there (the full arrays are read
    and written at those rows only, so a caller with several materials gathers nothing).

    dents: (amplitude, scale) or empty; dent_seeds (octaves,): each octave's splitmix64
    seed; footprint (n,): each point's filter radius, or empty for the whole relief; bands
    (2, octaves): each octave's wavelength and slope variance (`detail.dent_bands`), from
    which a point's share of an octave is `detail._kept`'s smoothstep. scratches: (depth x
    gain, density, stretch, groove half-width) or empty; scratch_dir (3,) unit; layers
    (L, 2): (frequency, amplitude); scratch_seeds (L,)."""
    has_dents, has_scratches = dents.shape[0] > 0, scratches.shape[0] > 0
    filtered = footprint.shape[0] > 0
    for q in prange(rows.shape[0]):
        i = rows[q]
        nx, ny, nz = N[i, 0], N[i, 1], N[i, 2]
        ln = max(math.sqrt(nx * nx + ny * ny + nz * nz), 1e-300)
        nx, ny, nz = nx / ln, ny / ln, nz / ln
        gx = gy = gz = 0.0
        if has_dents:
            amplitude, scale = dents[0], dents[1]
            ax = ay = az = 0.0
            amp, freq, total, lost = 1.0, 1.0, 0.0, 0.0
            for o in range(dent_seeds.shape[0]):
                w = 1.0
                if filtered:
                    w = _band_share(bands[0, o], footprint[i])
                    lost += (1.0 - w * w) * bands[1, o]
                if w > 0.0:
                    _v, g0, g1, g2 = noise3_at(P[i, 0] / scale * freq, P[i, 1] / scale * freq,
                                               P[i, 2] / scale * freq, dent_seeds[o], table,
                                               primes, True)
                    c = amp * freq * w * _NOISE3_SCALE
                    ax += c * g0
                    ay += c * g1
                    az += c * g2
                total += amp
                amp *= 0.5
                freq *= 2.0
            k = amplitude / scale / max(total, 1e-300)
            gx, gy, gz = ax * k, ay * k, az * k
            if filtered:
                left_out[i] = lost
        if has_scratches:
            gain_depth, density, stretch, width = scratches[0], scratches[1], scratches[2], \
                scratches[3]
            tx, ty, tz = _tangent(nx, ny, nz, scratch_dir)
            sx = sy = sz = 0.0
            shrink = 1.0 / stretch - 1.0
            for layer in range(layers.shape[0]):
                rho = density * layers[layer, 0]
                px, py, pz = P[i, 0] * rho, P[i, 1] * rho, P[i, 2] * rho
                along = px * tx + py * ty + pz * tz
                v, g0, g1, g2 = noise3_at(px + shrink * along * tx, py + shrink * along * ty,
                                          pz + shrink * along * tz, scratch_seeds[layer],
                                          table, primes, True)
                v *= _NOISE3_SCALE
                g0, g1, g2 = g0 * _NOISE3_SCALE, g1 * _NOISE3_SCALE, g2 * _NOISE3_SCALE
                # groove profile -(1 - |n|/w)^2 inside |n| < w: `detail.scratch_gradient`
                s = max(1.0 - abs(v) / width, 0.0)
                dh = 2.0 * s * (1.0 if v > 0 else (-1.0 if v < 0 else 0.0)) / width
                galong = g0 * tx + g1 * ty + g2 * tz
                c = layers[layer, 1] * dh
                sx += c * (g0 + shrink * galong * tx)
                sy += c * (g1 + shrink * galong * ty)
                sz += c * (g2 + shrink * galong * tz)
            gx += sx * gain_depth
            gy += sy * gain_depth
            gz += sz * gain_depth
        dn = gx * nx + gy * ny + gz * nz  # only the tangential part tilts N
        gx, gy, gz = gx - dn * nx, gy - dn * ny, gz - dn * nz
        slope = math.sqrt(gx * gx + gy * gy + gz * gz)
        c = min(1.0, max_slope / max(slope, 1e-300))
        gx, gy, gz = gx * c, gy * c, gz * c
        if not (math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)):
            gx = gy = gz = 0.0
        ox, oy, oz = nx - gx, ny - gy, nz - gz
        lo = math.sqrt(ox * ox + oy * oy + oz * oz)
        out[i, 0], out[i, 1], out[i, 2] = ox / lo, oy / lo, oz / lo


@njit(cache=True, inline="always")
def _band_share(wavelength, footprint):
    """`detail._kept`'s share of one band at one point, in its arithmetic (NaN stays NaN)."""
    f = footprint if not footprint < 1e-300 else 1e-300
    x = (wavelength / f - FILTER_DROP) / (FILTER_KEEP - FILTER_DROP)
    x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
    return x * x * (3.0 - 2.0 * x)


@njit(cache=True, inline="always")
def _tangent(nx, ny, nz, d):
    """`detail._tangent_direction` at one unit normal: d in its tangent plane, or (where d
    is parallel to it) N x the world axis least aligned with N."""
    dn = d[0] * nx + d[1] * ny + d[2] * nz
    tx, ty, tz = d[0] - dn * nx, d[1] - dn * ny, d[2] - dn * nz
    lt = math.sqrt(tx * tx + ty * ty + tz * tz)
    if lt < 1e-6:
        a = np.argmin(np.array([abs(nx), abs(ny), abs(nz)]))
        ex, ey, ez = (1.0, 0.0, 0.0) if a == 0 else ((0.0, 1.0, 0.0) if a == 1 else
                                                      (0.0, 0.0, 1.0))
        tx, ty, tz = ny * ez - nz * ey, nz * ex - nx * ez, nx * ey - ny * ex
        lt = math.sqrt(tx * tx + ty * ty + tz * tz)
    return tx / lt, ty / lt, tz / lt
