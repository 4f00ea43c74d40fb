"""Surface detail: dents (a displacement height field) and scratches (bump only).

Both are defined in world space from the surface point P, so the same detail is seen by
the dicer (which displaces by `dent_height`) and by the shader (which bumps the normal
with `perturb_normal`); the bump uses the analytic gradient of the same height field, so
displaced geometry and bumped normals agree.

Filtering (`filtered_normal`). A reflection ray that reads the cache stands for a cone of
rays whose hits spread over a footprint of radius r (the read's filter radius). Relief much
finer than r is averaged away over that footprint: what stays of it is a spread of normals,
which widens the specular lobe (Toksvig 2005; LEAN mapping, Olano and Baker 2010). The
dents are a sum of bands (fbm's octaves) of known wavelength and slope variance; a band
whose wavelength is under `FILTER_DROP` r is not evaluated, one above `FILTER_KEEP` r is
kept whole, and in between it is faded out (smoothstep). What is left out is returned as a
slope variance, so the total slope variance is conserved. The dents' slopes are close to
Gaussian, as the vMF widening assumes: a sharp lobe's (n = 400) mean over a dented plane is
what the filtered dents give within 5% (tests/test_relief_filter.py). Scratches are always
applied whole: their slopes are far from Gaussian (flat between the grooves, steep in them),
and the Gaussian of their variance gave a third of that mean (2.8 against 8.0).
"""

import functools
from dataclasses import dataclass

import numpy as np

from bake.scene import noise
from bake.scene.relief_kernel import FILTER_DROP, FILTER_KEEP, relief_kernel

DENT_DEFAULTS = dict(amplitude=0.002, scale=0.05, seed=0)  # metres; scale = feature size
SCRATCH_DEFAULTS = dict(depth=0.3, density=400.0, direction=[1.0, 0.0, 0.0], seed=0)

MAX_TILT_DEG = 60.0  # bumped normals never tilt further from N than this
_DENT_OCTAVES = 3
_SCRATCH_STRETCH = 40.0  # scratch length / scratch spacing
_SCRATCH_WIDTH = 0.12  # groove half-width in noise units: the two layers cover ~2/3 of a surface
# Measured: unscaled grooves have RMS tangential slope ~4.37; this gain makes the RMS slope
# of the scratch bump about 0.5 * depth (default 0.3 -> ~8.5 degrees RMS tilt).
_SCRATCH_GAIN = 0.115
_SCRATCH_LAYERS = ((1.0, 1.0), (2.7, 0.5))  # (frequency, amplitude): grooves and hairlines
# Per-axis RMS of `noise.noise3_grad` (in lattice units), measured over 4e5 random points
# (0.585, 0.568, 0.570); tests/test_relief_filter.py holds every band's variance to a sample.
_NOISE_GRAD_RMS = 0.575


def _merged(params: dict | None, defaults: dict, what: str) -> dict | None:
    if params is None:
        return None
    unknown = set(params) - set(defaults)
    if unknown:
        raise ValueError(f"unknown {what} parameter(s): {sorted(unknown)}")
    return {**defaults, **params}


def dent_height(P, amplitude=0.002, scale=0.05, seed=0) -> np.ndarray:
    """Displacement along the normal (metres), |h| <= amplitude; features ~`scale` wide."""
    P = np.asarray(P, dtype=np.float64)
    return float(amplitude) * noise.fbm3(P / float(scale), octaves=_DENT_OCTAVES, seed=seed)


def dent_gradient(P, amplitude=0.002, scale=0.05, seed=0, weights=None) -> np.ndarray:
    """World-space gradient of `dent_height` (dimensionless slope), shape (n, 3); weights
    (n, octaves): each point's share of each octave (`filtered_normal`), None: all."""
    P = np.asarray(P, dtype=np.float64)
    _, g = noise.fbm3_grad(P / float(scale), octaves=_DENT_OCTAVES, seed=seed, weights=weights)
    return g * (float(amplitude) / float(scale))


@dataclass(frozen=True)
class ReliefBands:
    """The bands the dents are the sum of: wavelength (metres) and the per-axis variance
    of the tangent-plane slope each adds (`filtered_normal`)."""

    wavelength: np.ndarray  # (bands,)
    slope_var: np.ndarray  # (bands,)


def dent_bands(amplitude=0.002, scale=0.05, seed=0) -> ReliefBands:
    """fbm's octaves: wavelength scale / 2^o, amplitude 2^-o, so the same slope in each."""
    total = sum(0.5**o for o in range(_DENT_OCTAVES))
    rms = float(amplitude) / float(scale) / total * _NOISE_GRAD_RMS
    o = np.arange(_DENT_OCTAVES)
    return ReliefBands(float(scale) / 2.0**o, np.full(_DENT_OCTAVES, rms * rms))


def _tangent_direction(N: np.ndarray, direction) -> np.ndarray:
    """`direction` projected into each tangent plane; any tangent where it is parallel to N."""
    d = np.asarray(direction, dtype=np.float64)
    d = d / max(np.linalg.norm(d), 1e-300)
    t = d - np.einsum("ij,j->i", N, d)[:, None] * N
    bad = np.linalg.norm(t, axis=1) < 1e-6
    if bad.any():
        # the world axis least aligned with N is never parallel to it
        axis = np.eye(3)[np.argmin(np.abs(N[bad]), axis=1)]
        t[bad] = np.cross(N[bad], axis)
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def scratch_gradient(P, N, depth=0.3, density=400.0, direction=(1.0, 0.0, 0.0), seed=0):
    """Gradient (n, 3) of a scratch relief: thin V-grooves along `direction`.

    Grooves follow the zero set of noise stretched `_SCRATCH_STRETCH` times along the
    tangent direction; `density` is grooves per metre across it, with a second, finer
    layer of hairlines. The frame's dependence on N is ignored (a bump look, not geometry).
    """
    P = np.asarray(P, dtype=np.float64)
    t = _tangent_direction(N, direction)
    grad = np.zeros_like(P)
    for layer, (freq, amp) in enumerate(_SCRATCH_LAYERS):
        rho = float(density) * freq
        q = noise.stretch(P * rho, t, _SCRATCH_STRETCH)
        n, gq = noise.noise3_grad(q, seed=noise.sub_seed(seed, layer))
        # groove profile -(1 - |n|/w)^2 inside |n| < w: a crease at each zero crossing
        s = np.clip(1.0 - np.abs(n) / _SCRATCH_WIDTH, 0.0, None)
        dh_dn = 2.0 * s * np.sign(n) / _SCRATCH_WIDTH
        # chain rule through q = rho * S p with S symmetric: d/dp = rho * S grad_q;
        # height is scaled by 1/rho, so the slope is independent of density
        g = noise.stretch(gq, t, _SCRATCH_STRETCH)
        grad += (amp * dh_dn)[:, None] * g
    return grad * (float(depth) * _SCRATCH_GAIN)


def perturb_normal(P, N, dents: dict | None = None, scratches: dict | None = None):
    """Bumped unit normals N' = normalize(N - tangential gradient of the height field).

    `dents` / `scratches` are parameter dicts (missing keys take DENT_DEFAULTS /
    SCRATCH_DEFAULTS) or None. With both None, returns N unchanged (a copy, same values).
    The tilt from N is clamped to MAX_TILT_DEG so N' stays well inside N's hemisphere.
    """
    return filtered_normal(P, N, dents, scratches).N


@dataclass(frozen=True)
class FilteredNormals:
    """`filtered_normal`'s answer: the bumped normals N (n, 3) of the relief coarser than
    each point's footprint, and slope_var (n,): the per-axis variance of the slopes of the
    dents left out (0 where all of them are kept), for the shading to widen its lobe by."""

    N: np.ndarray
    slope_var: np.ndarray


def filtered_normal(P, N, dents: dict | None, scratches: dict | None,
                    footprint=None) -> FilteredNormals:
    """`perturb_normal` with the dents finer than `footprint` (n,) metres (a read's filter
    radius) left out and returned as a slope variance: the module docstring (None: the
    whole relief, variance 0)."""
    return _bumped(P, N, dents, scratches, footprint)


def _kept(footprint, bands: ReliefBands):
    """(n, bands) each point's share of each band: 1 above `FILTER_KEEP` footprints, 0
    under `FILTER_DROP`, smoothstep between; and (n,) the slope variance left out."""
    x = (bands.wavelength[None, :] / np.maximum(footprint[:, None], 1e-300) - FILTER_DROP)
    x = np.clip(x / (FILTER_KEEP - FILTER_DROP), 0.0, 1.0)
    w = x * x * (3.0 - 2.0 * x)
    return w, (1.0 - w * w) @ bands.slope_var


@dataclass(frozen=True)
class _Relief:
    """What both bumps start from (`_relief`): the merged parameters, unit normals (n, 3)
    float64, points, the dents' octave weights (None: whole) and the variance left out."""

    dents: dict | None
    scratches: dict | None
    P: np.ndarray
    N: np.ndarray
    weights: np.ndarray | None
    left_out: np.ndarray


def _relief(P, N, dents, scratches, footprint) -> _Relief | None:
    """The numpy bump's start; None where there is no relief (N comes back as it is)."""
    dents = _merged(dents, DENT_DEFAULTS, "dent")
    scratches = _merged(scratches, SCRATCH_DEFAULTS, "scratch")
    if dents is None and scratches is None:
        return None
    Nn = np.asarray(N, np.float64).reshape(-1, 3)
    Nn = Nn / np.maximum(np.linalg.norm(Nn, axis=1, keepdims=True), 1e-300)
    weights, left_out = None, np.zeros(len(Nn))
    if dents is not None and footprint is not None:
        weights, left_out = _kept(np.asarray(footprint, np.float64).reshape(-1),
                                  dent_bands(**dents))
    return _Relief(dents, scratches, np.ascontiguousarray(np.asarray(P, np.float64).reshape(-1, 3)),
                   np.ascontiguousarray(Nn), weights, left_out)


def _answer(N, normals, left_out) -> FilteredNormals:
    """Bumped `normals` (n, 3) in the shape and precision of the caller's `N`."""
    N_in = np.asarray(N)
    out_dtype = np.result_type(N_in.dtype, np.float32)
    return FilteredNormals(normals.reshape(N_in.shape).astype(out_dtype), left_out)


def _bumped(P, N, dents, scratches, footprint) -> FilteredNormals:
    """The bump of `_bumped_numpy` in one compiled pass (`relief_kernel`)."""
    P = np.ascontiguousarray(np.asarray(P, np.float64).reshape(-1, 3))
    Nf = np.ascontiguousarray(np.asarray(N, np.float64).reshape(-1, 3))
    fp = None if footprint is None else np.asarray(footprint, np.float64).reshape(-1)
    out, left_out = Nf.copy(), np.zeros(len(Nf))  # no relief: N comes back as it is
    bump_rows(P, Nf, np.arange(len(Nf)), dents, scratches, fp, out, left_out)
    return _answer(N, out, left_out)


def bump_rows(P, N, rows, dents, scratches, footprint, N_out, var_out) -> None:
    """`filtered_normal` of the points `rows` of P, N (n, 3) float64 (footprint (n,), None:
    the whole relief), written into N_out[rows] and var_out[rows]: the kernel reads and
    writes the full arrays at those rows, so a shading call with several relief materials
    (`shade.filtered_detail`) gathers and scatters nothing. Rows without relief are left."""
    dents = _merged(dents, DENT_DEFAULTS, "dent")
    scratches = _merged(scratches, SCRATCH_DEFAULTS, "scratch")
    if dents is not None or scratches is not None:
        _run_kernel(P, N, np.asarray(rows, np.int64), dents, scratches, footprint, N_out,
                    var_out)


def _run_kernel(P, N, rows, dents, scratches, footprint, out, left_out):
    """`relief_kernel` on merged parameters (`_merged`; either may be None)."""
    dent_args, dent_seeds, bands = np.zeros(0), np.zeros(0, np.uint64), np.zeros((2, 0))
    if dents is not None:
        dent_args = np.array([float(dents["amplitude"]), float(dents["scale"])])
        dent_seeds = _seeds(dents["seed"], _DENT_OCTAVES)
        b = dent_bands(**dents)
        bands = np.stack([b.wavelength, b.slope_var]).astype(np.float64)
    scratch_args, direction, scratch_seeds = np.zeros(0), np.zeros(3), np.zeros(0, np.uint64)
    if scratches is not None:
        scratch_args = np.array([float(scratches["depth"]) * _SCRATCH_GAIN,
                                 float(scratches["density"]), _SCRATCH_STRETCH,
                                 _SCRATCH_WIDTH])
        direction = np.asarray(scratches["direction"], np.float64).reshape(3)
        direction = direction / max(np.linalg.norm(direction), 1e-300)
        scratch_seeds = _seeds(scratches["seed"], len(_SCRATCH_LAYERS))
    footprint = np.zeros(0) if footprint is None or dents is None else footprint
    relief_kernel(P, N, rows, dent_args, dent_seeds, footprint, bands, scratch_args,
                  direction, np.array(_SCRATCH_LAYERS, np.float64), scratch_seeds,
                  noise.GRADIENTS_3D, np.array(noise.HASH_PRIMES, np.uint64),
                  float(np.tan(np.radians(MAX_TILT_DEG))), out, left_out)


def _seeds(seed, count):
    """The splitmix64 seeds of `count` sub-streams of `seed` (fbm's octaves, the layers)."""
    return np.array(_seed_list(int(seed), int(count)), np.uint64)


@functools.lru_cache(maxsize=256)
def _seed_list(seed, count):
    # every shading call of a relief object asks again (0.3 ms each; ~70 per render)
    return tuple(noise._mix_py(noise.sub_seed(seed, k)) for k in range(count))


def _bumped_numpy(P, N, dents, scratches, footprint) -> FilteredNormals:
    """The definition of the bump (`relief_kernel` is held to it): the gradient of the
    dents (filtered by `footprint`) and the scratches, its tangential part, clamped to
    MAX_TILT_DEG, subtracted from the unit normal."""
    r = _relief(P, N, dents, scratches, footprint)
    if r is None:
        return _answer(N, np.asarray(N), np.zeros(len(np.asarray(N).reshape(-1, 3))))
    g = np.zeros_like(r.P)
    if r.dents is not None:
        g += dent_gradient(r.P, **r.dents, weights=r.weights)
    if r.scratches is not None:  # always whole: the module docstring
        g += scratch_gradient(r.P, r.N, **r.scratches)
    g -= np.einsum("ij,ij->i", g, r.N)[:, None] * r.N  # only the tangential part tilts N
    slope = np.linalg.norm(g, axis=1, keepdims=True)
    max_slope = np.tan(np.radians(MAX_TILT_DEG))
    g *= np.minimum(1.0, max_slope / np.maximum(slope, 1e-300))
    g[~np.isfinite(g).all(axis=1)] = 0.0
    out = r.N - g
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return _answer(N, out, r.left_out)
