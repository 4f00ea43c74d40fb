"""Surface detail: dents (a displacement height field) and scratches (bump only).

Both are defined in world space from the surface point P, so the same detail is seen by
the dicer (which displaces by `dent_height`) and by the shader (which bumps the normal
with `perturb_normal`); the bump uses the analytic gradient of the same height field, so
displaced geometry and bumped normals agree.
"""

import numpy as np

from bake.scene import noise

DENT_DEFAULTS = dict(amplitude=0.002, scale=0.05, seed=0)  # metres; scale = feature size
SCRATCH_DEFAULTS = dict(depth=0.3, density=400.0, direction=[1.0, 0.0, 0.0], seed=0)

MAX_TILT_DEG = 60.0  # bumped normals never tilt further from N than this
_DENT_OCTAVES = 3
_SCRATCH_STRETCH = 40.0  # scratch length / scratch spacing
_SCRATCH_WIDTH = 0.12  # groove half-width in noise units: the two layers cover ~2/3 of a surface
# Measured: unscaled grooves have RMS tangential slope ~4.37; this gain makes the RMS slope
# of the scratch bump about 0.5 * depth (default 0.3 -> ~8.5 degrees RMS tilt).
_SCRATCH_GAIN = 0.115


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


def dent_gradient(P, amplitude=0.002, scale=0.05, seed=0) -> np.ndarray:
    """World-space gradient of `dent_height` (dimensionless slope), shape (n, 3)."""
    P = np.asarray(P, dtype=np.float64)
    _, g = noise.fbm3_grad(P / float(scale), octaves=_DENT_OCTAVES, seed=seed)
    return g * (float(amplitude) / float(scale))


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
    for layer, (freq, amp) in enumerate(((1.0, 1.0), (2.7, 0.5))):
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
    dents = _merged(dents, DENT_DEFAULTS, "dent")
    scratches = _merged(scratches, SCRATCH_DEFAULTS, "scratch")
    N_in = np.asarray(N)
    out_dtype = np.result_type(N_in.dtype, np.float32)
    if dents is None and scratches is None:
        return N_in.astype(out_dtype, copy=True)
    P = np.asarray(P, dtype=np.float64).reshape(-1, 3)
    Nn = N_in.astype(np.float64).reshape(-1, 3)
    Nn = Nn / np.maximum(np.linalg.norm(Nn, axis=1, keepdims=True), 1e-300)
    g = np.zeros_like(P)
    if dents is not None:
        g += dent_gradient(P, **dents)
    if scratches is not None:
        g += scratch_gradient(P, Nn, **scratches)
    g -= np.einsum("ij,ij->i", g, Nn)[:, None] * Nn  # only the tangential part tilts N
    slope = np.linalg.norm(g, axis=1, keepdims=True)
    max_slope = np.tan(np.radians(MAX_TILT_DEG))
    g *= np.minimum(1.0, max_slope / np.maximum(slope, 1e-300))
    g[~np.isfinite(g).all(axis=1)] = 0.0
    out = Nn - g
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out.reshape(N_in.shape).astype(out_dtype)
