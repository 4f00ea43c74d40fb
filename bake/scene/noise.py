"""Seeded, vectorized lattice noise: gradient (Perlin-style) noise, fBm and Worley noise.

Every function takes points as an array of shape (..., d) and returns float64 arrays of
shape (...); the `*_at` functions are the same noise at one point, for numba kernels that
evaluate a whole texture per point (`bake.scene.textures`). Randomness comes from an
integer hash of (lattice cell, seed), never from a global RNG, so results depend only on the
inputs and are identical across runs, batch sizes and machines.

Ranges (guaranteed, not just typical):
- `noise2`, `noise3`, `fbm2`, `fbm3`: [-1, 1]; 0 at every lattice point. Typical standard
  deviation is about 0.25 for the single-octave noise.
- `worley2`, `worley3`: F1 <= F2, both >= 0 (distances in lattice units), and a per-cell
  uniform random number in [0, 1) for the nearest feature point.
"""

import math

import numpy as np
from numba import njit, prange
from numba.extending import register_jitable

_MASK = (1 << 64) - 1
# Large odd constants: multiplying lattice coordinates by distinct ones before XOR-ing them
# keeps neighbouring cells from sharing hash inputs; splitmix64's finalizer then avalanches.
HASH_PRIMES = (0x9E3779B97F4A7C15, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9)
_P = tuple(np.uint64(p) for p in HASH_PRIMES)
_CHUNK = 1 << 17  # points per batch: bounds temporary memory (Worley makes (n, 27, 3) arrays)

# Fixed gradient tables (unit vectors), indexed by the low hash bits. Unit length gives the
# strict bound |noise_d| <= sqrt(d)/2 (weighted mean of |g.d| <= rms corner distance <= that),
# which the 2/sqrt(d) factor below turns into [-1, 1].
_rng = np.random.default_rng(0x5EED)
_G3 = _rng.normal(size=(256, 3))
_G3 /= np.linalg.norm(_G3, axis=1, keepdims=True)
_a = _rng.permutation(256) * (2.0 * np.pi / 256.0)
_G2 = np.stack([np.cos(_a), np.sin(_a)], axis=1)
del _rng, _a
GRADIENTS_3D, GRADIENTS_2D = _G3, _G2  # public names: the viewer's GLSL reads the same tables
PRIMES = np.array(HASH_PRIMES, np.uint64)
# noise_d's scale to [-1, 1] (see the tables above)
_SCALE = {d: 2.0 / np.sqrt(d) for d in (1, 2, 3)}
SCALE2, SCALE3 = _SCALE[2], _SCALE[3]


# splitmix64's finalizer: xor-shift by SHIFTS[k], then multiply by MULTIPLIERS[k] (k = 0, 1),
# then a last xor-shift. Module constants so the viewer's GLSL copy is generated from them.
SPLITMIX_SHIFTS = (30, 27, 31)
SPLITMIX_MULTIPLIERS = (0xBF58476D1CE4E5B9, 0x94D049BB133111EB)
_S0, _S1, _S2 = (np.uint64(s) for s in SPLITMIX_SHIFTS)
_M0, _M1 = (np.uint64(m) for m in SPLITMIX_MULTIPLIERS)
SUB_SEED_MULTIPLIER = 0x632BE59BD9B4E019  # sub_seed's stream step (a large odd constant)


@register_jitable
def splitmix64(h):
    """splitmix64's finalizer (Steele, Lea, Flood 2014): avalanches uint64 bits. The one
    definition: numpy uint64 arrays from Python, uint64 scalars inside numba kernels."""
    h = (h ^ (h >> _S0)) * _M0
    h = (h ^ (h >> _S1)) * _M1
    return h ^ (h >> _S2)


@register_jitable
def unit_float(h):
    """A uint64 hash as a float in [0, 1): its top 53 bits."""
    return np.float64(h >> np.uint64(11)) * (1.0 / (1 << 53))


def _mix_py(x: int) -> int:
    """splitmix64 of a Python int (for seeds; an array, so uint64 wrap-around does not warn)."""
    return int(splitmix64(np.array([int(x) & _MASK], np.uint64))[0])


def sub_seed(seed: int, k: int) -> int:
    """A derived seed for the k-th independent stream of `seed` (octaves, texture layers)."""
    return _mix_py(_mix_py(int(seed)) + SUB_SEED_MULTIPLIER * (int(k) + 1))


_CHANNEL1 = np.uint64(_mix_py(1))  # to_unit's channel 1 (Worley's cell random)


def mixed_seed(seed: int) -> int:
    """A seed as the kernels take it (splitmix64 of it); hash_cells and to_unit's channels
    start from it."""
    return _mix_py(int(seed))


@register_jitable
def cell_hash2(cx, cy, s):
    """`hash_cells` of one 2D cell (int64 coordinates), s: the seed's `mixed_seed`."""
    return splitmix64((s ^ (np.uint64(cx) * _P[0])) ^ (np.uint64(cy) * _P[1]))


def _mix(h: np.ndarray) -> np.ndarray:
    return splitmix64(np.asarray(h, np.uint64))


def _u(c: np.ndarray) -> np.ndarray:
    """int64 lattice coordinate -> uint64 with wrap-around (negative coordinates are fine)."""
    return np.ascontiguousarray(c, dtype=np.int64).view(np.uint64)


def hash_cells(cells, seed: int = 0) -> np.ndarray:
    """uint64 hash of integer lattice cells, shape (..., d) with d <= 3."""
    cells = np.asarray(cells, dtype=np.int64)
    h = np.full(cells.shape[:-1], np.uint64(_mix_py(int(seed))), dtype=np.uint64)
    for k in range(cells.shape[-1]):
        h = h ^ (_u(cells[..., k]) * _P[k])
    return _mix(h)


def to_unit(h: np.ndarray, channel: int = 0) -> np.ndarray:
    """Uniform float64 in [0, 1) from a hash; different channels are independent draws."""
    if channel:
        h = _mix(h ^ np.uint64(_mix_py(channel)))
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def cell_random(cells, seed: int = 0, channel: int = 0) -> np.ndarray:
    """Uniform [0, 1) random number per integer cell (e.g. per-tile colour jitter)."""
    return to_unit(hash_cells(cells, seed), channel)


def _points(p, d: int) -> tuple[np.ndarray, tuple]:
    p = np.asarray(p, dtype=np.float64)
    if p.shape[-1] != d:
        raise ValueError(f"expected points of shape (..., {d}), got {p.shape}")
    return p.reshape(-1, d), p.shape[:-1]


def _chunked(fn, p: np.ndarray, n_out: int):
    """Apply fn to row batches of p and concatenate its n_out outputs."""
    if len(p) <= _CHUNK:
        return fn(p)
    parts = [fn(p[i : i + _CHUNK]) for i in range(0, len(p), _CHUNK)]
    return tuple(np.concatenate([q[k] for q in parts]) for k in range(n_out))


def _fade(t):  # quintic: C2 continuous noise (no creases in bump-mapped normals)
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def _dfade(t):
    return 30.0 * t * t * (t * (t - 2.0) + 1.0)


def _gradient_noise(p: np.ndarray, seed: int, want_grad: bool):
    """Gradient noise of any dimension d <= 3: a numba loop over points (the shading hot
    path: textures, dents and scratches evaluate it at every shaded point)."""
    d = p.shape[1]
    table = _G3 if d == 3 else _G2
    val = np.empty(len(p))
    grad = np.empty((len(p), d)) if want_grad else np.empty((0, d))
    s = np.uint64(_mix_py(int(seed)))
    p = np.ascontiguousarray(p, dtype=np.float64)
    if d == 2 and not want_grad:
        _gradient_kernel2(p, s, val)
    else:
        kernel = _gradient_kernel3 if d == 3 else _gradient_kernel
        kernel(p, s, table, np.array(_P, dtype=np.uint64), want_grad, val, grad)
    scale = _SCALE[d]
    return (val * scale, grad * scale) if want_grad else (val * scale,)


@njit(parallel=True, cache=True, error_model="numpy")
def _gradient_kernel(p, s, table, primes, want_grad, val, grad):
    n, d = p.shape
    for i in prange(n):
        cell = np.empty(3, np.int64)
        f = np.empty(3)
        u = np.empty(3)
        du = np.empty(3)
        for k in range(d):
            b = math.floor(p[i, k])
            cell[k] = np.int64(b)
            f[k] = p[i, k] - b
            t = f[k]
            u[k] = t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
            du[k] = 30.0 * t * t * (t * (t - 2.0) + 1.0)
        v = 0.0
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        for corner in range(1 << d):
            h = s
            for k in range(d):
                o = (corner >> k) & 1
                h = h ^ (np.uint64(cell[k] + o) * primes[k])
            h = splitmix64(h)
            gi = np.int64(h & np.uint64(255))
            dot = 0.0
            w = 1.0
            for k in range(d):
                o = (corner >> k) & 1
                dot += table[gi, k] * (f[k] - o)
                w *= u[k] if o else 1.0 - u[k]
            v += w * dot
            if want_grad:
                for k in range(d):
                    o = (corner >> k) & 1
                    dw = du[k] if o else -du[k]
                    for j in range(d):
                        if j != k:
                            oj = (corner >> j) & 1
                            dw *= u[j] if oj else 1.0 - u[j]
                    gk = table[gi, k] * w + dot * dw
                    if k == 0:
                        g0 += gk
                    elif k == 1:
                        g1 += gk
                    else:
                        g2 += gk
        val[i] = v
        if want_grad:
            grad[i, 0] = g0
            if d > 1:
                grad[i, 1] = g1
            if d > 2:
                grad[i, 2] = g2


@njit(parallel=True, cache=True, error_model="numpy")
def _gradient_kernel3(p, s, table, primes, want_grad, val, grad):
    """`_gradient_kernel` written out for d = 3 (dents, scratches and textures evaluate it
    at every shaded point): the same operations in the same order, so the same bits, at a
    third of the time (the general loops over d neither unroll nor keep their small arrays
    in registers). One point is `noise3_at`."""
    for i in prange(p.shape[0]):
        v, g0, g1, g2 = noise3_at(p[i, 0], p[i, 1], p[i, 2], s, table, primes, want_grad)
        val[i] = v
        if want_grad:
            grad[i, 0] = g0
            grad[i, 1] = g1
            grad[i, 2] = g2


@njit(cache=True, inline="always")
def noise3_at(x, y, z, s, table, primes, want_grad):
    """Gradient noise at one point (before the 2 / sqrt(3) scale of `_gradient_noise`) and,
    with want_grad, its gradient: (value, d/dx, d/dy, d/dz). s: the seed's splitmix64."""
    bx, by, bz = math.floor(x), math.floor(y), math.floor(z)
    cx, cy, cz = np.int64(bx), np.int64(by), np.int64(bz)
    fx, fy, fz = x - bx, y - by, z - bz
    ux = fx * fx * fx * (fx * (fx * 6.0 - 15.0) + 10.0)
    uy = fy * fy * fy * (fy * (fy * 6.0 - 15.0) + 10.0)
    uz = fz * fz * fz * (fz * (fz * 6.0 - 15.0) + 10.0)
    dux = 30.0 * fx * fx * (fx * (fx - 2.0) + 1.0)
    duy = 30.0 * fy * fy * (fy * (fy - 2.0) + 1.0)
    duz = 30.0 * fz * fz * (fz * (fz - 2.0) + 1.0)
    v = 0.0
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    for corner in range(8):
        ox, oy, oz = corner & 1, (corner >> 1) & 1, (corner >> 2) & 1
        h = s ^ (np.uint64(cx + ox) * primes[0])
        h = h ^ (np.uint64(cy + oy) * primes[1])
        h = splitmix64(h ^ (np.uint64(cz + oz) * primes[2]))
        gi = np.int64(h & np.uint64(255))
        tx, ty, tz = table[gi, 0], table[gi, 1], table[gi, 2]
        dot = 0.0 + tx * (fx - ox)
        dot += ty * (fy - oy)
        dot += tz * (fz - oz)
        wx = ux if ox else 1.0 - ux
        wy = uy if oy else 1.0 - uy
        wz = uz if oz else 1.0 - uz
        w = 1.0 * wx * wy * wz
        v += w * dot
        if want_grad:
            g0 += tx * w + dot * ((dux if ox else -dux) * wy * wz)
            g1 += ty * w + dot * ((duy if oy else -duy) * wx * wz)
            g2 += tz * w + dot * ((duz if oz else -duz) * wx * wy)
    return v, g0, g1, g2


@njit(parallel=True, cache=True, error_model="numpy")
def _gradient_kernel2(p, s, val):
    """`_gradient_kernel` written out for d = 2, values only (the tile texture's glaze and
    grout evaluate it at every shaded point): one point is `noise2_at`."""
    for i in prange(p.shape[0]):
        val[i] = noise2_at(p[i, 0], p[i, 1], s)


@njit(cache=True, inline="always")
def noise2_at(x, y, s):
    """2D gradient noise at one point (before the 2 / sqrt(2) scale), `_gradient_kernel`'s
    operations for d = 2 in the same order (the same bits). s: the seed's splitmix64."""
    bx, by = math.floor(x), math.floor(y)
    cx, cy = np.int64(bx), np.int64(by)
    fx, fy = x - bx, y - by
    ux = fx * fx * fx * (fx * (fx * 6.0 - 15.0) + 10.0)
    uy = fy * fy * fy * (fy * (fy * 6.0 - 15.0) + 10.0)
    v = 0.0
    for corner in range(4):
        ox, oy = corner & 1, (corner >> 1) & 1
        h = s ^ (np.uint64(cx + ox) * _P[0])
        h = splitmix64(h ^ (np.uint64(cy + oy) * _P[1]))
        gi = np.int64(h & np.uint64(255))
        dot = 0.0 + _G2[gi, 0] * (fx - ox)
        dot += _G2[gi, 1] * (fy - oy)
        w = 1.0 * (ux if ox else 1.0 - ux) * (uy if oy else 1.0 - uy)
        v += w * dot
    return v


@njit(cache=True, inline="always")
def fbm2_at(x, y, seeds, lacunarity, gain):
    """`fbm2` at one point: seeds[o] is octave o's mixed seed (`octave_seeds`); the same
    operations as `_fbm` in the same order (the same bits)."""
    val, amp, freq, total = 0.0, 1.0, 1.0, 0.0
    for o in range(seeds.shape[0]):
        val += amp * (noise2_at(x * freq, y * freq, seeds[o]) * SCALE2)
        total += amp
        amp *= gain
        freq *= lacunarity
    return val / max(total, 1e-300)


@njit(cache=True, inline="always")
def fbm3_at(x, y, z, seeds, lacunarity, gain):
    """`fbm3` at one point (`fbm2_at` in 3D)."""
    val, amp, freq, total = 0.0, 1.0, 1.0, 0.0
    for o in range(seeds.shape[0]):
        n = noise3_at(x * freq, y * freq, z * freq, seeds[o], _G3, PRIMES, False)[0]
        val += amp * (n * SCALE3)
        total += amp
        amp *= gain
        freq *= lacunarity
    return val / max(total, 1e-300)


@njit(parallel=True, cache=True, error_model="numpy")
def _fbm_kernel(p, seeds, lacunarity, gain, out):
    """fBm (values only) at every point of p (n, 2) or (n, 3)."""
    for i in prange(p.shape[0]):
        if p.shape[1] == 2:
            out[i] = fbm2_at(p[i, 0], p[i, 1], seeds, lacunarity, gain)
        else:
            out[i] = fbm3_at(p[i, 0], p[i, 1], p[i, 2], seeds, lacunarity, gain)


def octave_seeds(seed: int, octaves: int) -> np.ndarray:
    """Each fBm octave's seed, mixed as the kernels take it: octave o uses sub_seed(seed, o)
    (independent octaves never line up on a shared lattice point)."""
    return np.array([_mix_py(sub_seed(seed, o)) for o in range(int(octaves))], np.uint64)


def _gradient_noise_numpy(p: np.ndarray, seed: int, want_grad: bool):
    """The numpy definition of `_gradient_noise` (the tests hold the kernel to it)."""
    d = p.shape[1]
    table = _G3 if d == 3 else _G2
    base = np.floor(p)
    f = p - base
    cell = base.astype(np.int64)
    u, du = _fade(f), _dfade(f)
    s = np.uint64(_mix_py(int(seed)))
    # per-axis hash terms for offsets 0 and 1, combined per corner by XOR
    terms = [[_u(cell[:, k] + o) * _P[k] for o in (0, 1)] for k in range(d)]
    val = np.zeros(len(p))
    grad = np.zeros((len(p), d)) if want_grad else None
    for corner in range(1 << d):
        offs = [(corner >> k) & 1 for k in range(d)]
        h = s
        for k in range(d):
            h = h ^ terms[k][offs[k]]
        g = table[(_mix(h) & np.uint64(255)).astype(np.intp)]
        dist = f - np.asarray(offs, dtype=np.float64)
        n = np.einsum("ij,ij->i", g, dist)
        w_axes = [u[:, k] if offs[k] else 1.0 - u[:, k] for k in range(d)]
        w = np.prod(w_axes, axis=0)
        val += w * n
        if want_grad:
            grad += w[:, None] * g
            for k in range(d):
                dw = du[:, k] if offs[k] else -du[:, k]
                for j in range(d):
                    if j != k:
                        dw = dw * w_axes[j]
                grad[:, k] += n * dw
    scale = 2.0 / np.sqrt(d)
    return (val * scale, grad * scale) if want_grad else (val * scale,)


def noise2(p, seed: int = 0) -> np.ndarray:
    """2D gradient noise in [-1, 1]; p (..., 2) in lattice units (feature size ~1)."""
    q, shape = _points(p, 2)
    return _chunked(lambda x: _gradient_noise(x, seed, False), q, 1)[0].reshape(shape)


def noise3(p, seed: int = 0) -> np.ndarray:
    """3D gradient noise in [-1, 1]; p (..., 3) in lattice units."""
    q, shape = _points(p, 3)
    return _chunked(lambda x: _gradient_noise(x, seed, False), q, 1)[0].reshape(shape)


def noise3_grad(p, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """3D gradient noise and its analytic gradient d noise / d p: ((...), (..., 3))."""
    q, shape = _points(p, 3)
    v, g = _chunked(lambda x: _gradient_noise(x, seed, True), q, 2)
    return v.reshape(shape), g.reshape(shape + (3,))


def _fbm(p, d, octaves, lacunarity, gain, seed, want_grad, weights=None):
    q, shape = _points(p, d)
    if not want_grad and d in (2, 3):  # values alone: every octave in one pass
        out = np.empty(len(q))
        _fbm_kernel(np.ascontiguousarray(q), octave_seeds(seed, octaves), float(lacunarity),
                    float(gain), out)
        return out.reshape(shape)
    val = np.zeros(len(q))
    grad = np.zeros((len(q), d)) if want_grad else None
    amp, freq, total = 1.0, 1.0, 0.0
    for o in range(int(octaves)):
        # independent seed per octave: octaves never line up on a shared lattice point
        def noise_at(x, o=o):
            return _gradient_noise(x, sub_seed(seed, o), want_grad)

        if weights is None:
            out = _chunked(noise_at, q * freq, 2 if want_grad else 1)
            val += amp * out[0]
            if want_grad:
                grad += (amp * freq) * out[1]
        else:  # octave o only where it is wanted, scaled by how much (`fbm3_grad`)
            rows = np.flatnonzero(weights[:, o] > 0)
            if len(rows):
                out = _chunked(noise_at, q[rows] * freq, 2 if want_grad else 1)
                w = weights[rows, o]
                val[rows] += (amp * w) * out[0]
                if want_grad:
                    grad[rows] += (amp * freq * w)[:, None] * out[1]
        total += amp
        amp *= gain
        freq *= lacunarity
    total = max(total, 1e-300)
    if want_grad:
        return (val / total).reshape(shape), (grad / total).reshape(shape + (d,))
    return (val / total).reshape(shape)


def fbm2(p, octaves: int = 5, lacunarity: float = 2.0, gain: float = 0.5, seed: int = 0):
    """Fractal sum of 2D noise, normalized by the amplitude sum so it stays in [-1, 1]."""
    return _fbm(p, 2, octaves, lacunarity, gain, seed, False)


def fbm3(p, octaves: int = 5, lacunarity: float = 2.0, gain: float = 0.5, seed: int = 0):
    """Fractal sum of 3D noise in [-1, 1]."""
    return _fbm(p, 3, octaves, lacunarity, gain, seed, False)


def fbm3_grad(p, octaves: int = 5, lacunarity: float = 2.0, gain: float = 0.5, seed: int = 0,
              weights=None):
    """fbm3 and its analytic gradient: ((...), (..., 3)). weights (n, octaves) in [0, 1]:
    each point's share of each octave (0: not evaluated there), for detail filtered by a
    footprint (`bake.scene.detail.filtered_normal`); None: every octave whole."""
    return _fbm(p, 3, octaves, lacunarity, gain, seed, True, weights)


def _worley(p: np.ndarray, seed: int, jitter: float):
    """F1, F2 and the nearest feature's cell random: a numba loop over points and their
    3^d neighbour cells (the potato-skin and tile textures evaluate it at every hit)."""
    n = len(p)
    f1, f2, rnd = np.empty(n), np.empty(n), np.empty(n)
    kernel = _worley_kernel3 if p.shape[1] == 3 else _worley_kernel
    kernel(np.ascontiguousarray(p, dtype=np.float64), np.uint64(_mix_py(int(seed))),
           np.array(_P, dtype=np.uint64), float(jitter), _CHANNEL1, f1, f2, rnd)
    return f1, f2, rnd


@njit(parallel=True, cache=True, error_model="numpy")
def _worley_kernel(p, s, primes, jitter, channel1, f1, f2, rnd):
    n, d = p.shape
    cells = 3**d
    for i in prange(n):
        base = np.empty(3, np.int64)
        f = np.empty(3)
        for k in range(d):
            b = math.floor(p[i, k])
            base[k] = np.int64(b)
            f[k] = p[i, k] - b
        best, second = np.inf, np.inf
        best_h = np.uint64(0)
        for c in range(cells):  # offsets in meshgrid 'ij' order: axis 0 varies slowest
            h = s
            rem = c
            offs = np.empty(3)
            for k in range(d - 1, -1, -1):
                o = rem % 3 - 1
                rem //= 3
                offs[k] = o
                h = h ^ (np.uint64(base[k] + o) * primes[k])
            h = splitmix64(h)
            dist2 = 0.0
            for k in range(d):
                jit = np.float64((h >> np.uint64(21 * k)) & np.uint64(0x1FFFFF)) / (1 << 21)
                delta = (offs[k] + 0.5) + jitter * (jit - 0.5) - f[k]
                dist2 += delta * delta
            best, second, best_h = _two_nearest(dist2, h, best, second, best_h)
        _worley_write(i, best, second, best_h, channel1, f1, f2, rnd)


@njit(cache=True, inline="always")
def _two_nearest(dist2, h, best, second, best_h):
    """A cell's squared distance into the two nearest so far (ties keep the first found)."""
    if dist2 < best:
        return dist2, best, h
    if dist2 < second:
        return best, dist2, best_h
    return best, second, best_h


@njit(cache=True, inline="always")
def _worley_result(best, second, best_h, channel1):
    """(F1, F2, cell random) from the two nearest squared distances and the nearest's hash."""
    return math.sqrt(best), math.sqrt(second), unit_float(splitmix64(best_h ^ channel1))


@njit(cache=True, inline="always")
def _worley_write(i, best, second, best_h, channel1, f1, f2, rnd):
    f1[i], f2[i], rnd[i] = _worley_result(best, second, best_h, channel1)


@njit(parallel=True, cache=True, error_model="numpy")
def _worley_kernel3(p, s, primes, jitter, channel1, f1, f2, rnd):
    """`_worley_kernel` written out for d = 3 (textures at every shaded point): one point is
    `worley3_at` (which reads the primes and channel 1 as module constants; the arguments
    keep the general kernel's signature)."""
    for i in prange(p.shape[0]):
        f1[i], f2[i], rnd[i] = worley3_at(p[i, 0], p[i, 1], p[i, 2], s, jitter)


@njit(cache=True, inline="always")
def worley3_at(x, y, z, s, jitter):
    """F1, F2 and the nearest feature's cell random at one 3D point: `_worley_kernel`'s cells
    in the same order and its arithmetic (the same bits), with no array made per cell (the
    general loop made 27 a point). s: the seed's `mixed_seed`."""
    bx, by, bz = math.floor(x), math.floor(y), math.floor(z)
    cx, cy, cz = np.int64(bx), np.int64(by), np.int64(bz)
    fx, fy, fz = x - bx, y - by, z - bz
    best, second = np.inf, np.inf
    best_h = np.uint64(0)
    for ox in range(-1, 2):  # meshgrid 'ij' order: axis 0 varies slowest
        for oy in range(-1, 2):
            for oz in range(-1, 2):
                h = s ^ (np.uint64(cz + oz) * _P[2])
                h = h ^ (np.uint64(cy + oy) * _P[1])
                h = splitmix64(h ^ (np.uint64(cx + ox) * _P[0]))
                jx = np.float64(h & np.uint64(0x1FFFFF)) / (1 << 21)
                jy = np.float64((h >> np.uint64(21)) & np.uint64(0x1FFFFF)) / (1 << 21)
                jz = np.float64((h >> np.uint64(42)) & np.uint64(0x1FFFFF)) / (1 << 21)
                dx = (ox + 0.5) + jitter * (jx - 0.5) - fx
                dy = (oy + 0.5) + jitter * (jy - 0.5) - fy
                dz = (oz + 0.5) + jitter * (jz - 0.5) - fz
                dist2 = 0.0 + dx * dx
                dist2 += dy * dy
                dist2 += dz * dz
                best, second, best_h = _two_nearest(dist2, h, best, second, best_h)
    return _worley_result(best, second, best_h, _CHANNEL1)


def _worley_numpy(p: np.ndarray, seed: int, jitter: float):
    """The numpy definition of `_worley` (the tests hold the kernel to it)."""
    n, d = p.shape
    base = np.floor(p)
    f = p - base
    cell = base.astype(np.int64)
    # hash per axis and offset (-1, 0, 1), combined by broadcasting XOR into (n, 3, ..., 3):
    # the same hash as hash_cells, without materializing the (n, 3^d, d) cell array
    h = np.full((n,) + (1,) * d, np.uint64(_mix_py(int(seed))), dtype=np.uint64)
    for k in range(d):
        shape = [n] + [1] * d
        shape[k + 1] = 3
        t = _u(cell[:, k, None] + np.arange(-1, 2)) * _P[k]
        h = h ^ t.reshape(shape)
    h = _mix(h).reshape(n, -1)
    offs = np.stack(np.meshgrid(*[np.arange(-1.0, 2.0)] * d, indexing="ij"), -1).reshape(-1, d)
    dist2 = np.zeros(h.shape)
    for k in range(d):
        # jitter from disjoint 21-bit fields of the one hash per cell
        jit = ((h >> np.uint64(21 * k)) & np.uint64(0x1FFFFF)).astype(np.float64) / (1 << 21)
        # feature minus point relative to the base cell (no cancellation at large coordinates)
        delta = (offs[:, k] + 0.5)[None] + jitter * (jit - 0.5) - f[:, k, None]
        dist2 += delta * delta
    two = np.sqrt(np.partition(dist2, 1, axis=1)[:, :2])
    nearest = np.argmin(dist2, axis=1)
    rnd = to_unit(np.take_along_axis(h, nearest[:, None], axis=1)[:, 0], channel=1)
    return two[:, 0], two[:, 1], rnd


def worley2(p, seed: int = 0, jitter: float = 1.0):
    """Cellular noise (one jittered feature point per unit cell, 3x3 neighbourhood).

    Returns (F1, F2, cell_rand): distances to the nearest and second-nearest feature point
    and a uniform [0, 1) number owned by the nearest point's cell (for choosing per-cell
    features such as which cells get a spot).
    """
    q, shape = _points(p, 2)
    out = _chunked(lambda x: _worley(x, seed, float(jitter)), q, 3)
    return tuple(o.reshape(shape) for o in out)


def worley3(p, seed: int = 0, jitter: float = 1.0):
    """3D cellular noise over the 3x3x3 neighbourhood; returns (F1, F2, cell_rand)."""
    q, shape = _points(p, 3)
    out = _chunked(lambda x: _worley(x, seed, float(jitter)), q, 3)
    return tuple(o.reshape(shape) for o in out)


def stretch(p, axis, factor: float) -> np.ndarray:
    """Scale points by 1/factor along a unit `axis` (per point (..., 3) or one (3,)).

    Evaluating isotropic noise on stretched points gives streaks `factor` times longer
    along the axis: wood grain, brushed metal.
    """
    p = np.asarray(p, dtype=np.float64)
    a = np.broadcast_to(np.asarray(axis, dtype=np.float64), p.shape)
    along = np.einsum("...i,...i->...", p, a)
    return p + ((1.0 / factor) - 1.0) * along[..., None] * a
