"""The at-hit specular in SIMD lanes (`bake.render.specular_kernels`, `bake.render.vector_math`).

Truth here: numpy's log and exp in float64, and the at-hit model written out again in numpy
from its definitions, in float64 (Blinn-Phong, the vMF widening `spread_ratio`, the area
light's points weighted by their unshadowed irradiance): the lanes, float32, must give the
same specular to float32's rounding, for
every case the kernel's selects stand for (a light behind the surface or behind itself,
(N.h)^n under the smallest double, no widening, no moments), in blocks of any size, and
strands mixed in must neither take nor give anything.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from bake.render.specular_kernels import BLOCK, specular_from_moments
from bake.render.vector_math import vexpf, vlogf
from bake.scene.noise import splitmix64, unit_float

RNG = np.random.default_rng(11)


@njit
def _vexpf_all(x, out):
    for i in range(x.shape[0]):
        out[i] = vexpf(x[i])


@njit
def _vlogf_all(x, out):
    for i in range(x.shape[0]):
        out[i] = vlogf(x[i])


ULP = 2.0 ** -23  # float32's unit in the last place at 1


def test_vexpf_is_exp_to_float32_rounding():
    x = np.concatenate([RNG.uniform(-87.3, 88.3, 200_000), RNG.uniform(-1, 1, 100_000),
                        [0.0, -87.3, 88.3, 1e-30, -1e-30, math.log(2) / 2]]).astype(np.float32)
    out = np.empty_like(x)
    _vexpf_all(x, out)
    exact = np.exp(x.astype(np.float64))
    assert np.max(np.abs(out / exact - 1)) < ULP  # within 2 half-ulps
    assert out[-6] == 1.0


def test_vexpf_clamps_where_float32_underflows():
    out = np.empty(3, np.float32)
    _vexpf_all(np.array([-100.0, -3e38, -np.inf], np.float32), out)
    assert np.all(out == out[0]) and 1e-38 < out[0] < 1.3e-38  # about exp(-87.3)


def test_vlogf_is_log_to_float32_rounding():
    x = np.concatenate([np.exp(RNG.uniform(-87, 88, 200_000)), RNG.uniform(1.2e-38, 1, 100_000),
                        RNG.uniform(0.5, 2, 100_000),
                        [1.0, 2.0, 0.5, 2.0 ** -126, math.sqrt(0.5), math.sqrt(2.0),
                         1 - 2 ** -24, 1 + 2 ** -23, 1.2e-38]]).astype(np.float32)
    out = np.empty_like(x)
    _vlogf_all(x, out)
    exact = np.log(x.astype(np.float64))
    assert np.max(np.abs(out - exact) / np.maximum(np.abs(exact), 1.0)) < ULP
    assert out[-9] == 0.0


# -- the kernel against the model in numpy -------------------------------------------------


def _kappa(rho):
    rho = np.clip(rho, 1e-6, 1 - 1e-7)
    return rho * (3 - rho * rho) / (1 - rho * rho)


def _lobe(N, wo, l, spec, n, kl, widen):
    """Blinn-Phong towards unit l, widened by a vMF of concentration kl (`spread_ratio`,
    and the spread lobe itself where (N.h)^n is 0 or underflows)."""
    h = l + wo
    nh = max(np.dot(N, h) / max(np.linalg.norm(h), 1e-12), 0.0)
    norm = spec * (n + 8) / (8 * np.pi)
    if not widen:
        return norm * nh ** n
    r = 2 * np.dot(N, wo) * N - wo
    rmu, ks = np.dot(r, l), n / 4
    K = math.sqrt(kl * kl + ks * ks + 2 * kl * ks * rmu)
    log_f = n * math.log(nh) if nh > 0 else -np.inf
    if log_f > math.log(5e-324):
        return norm * math.exp(log_f) * kl / K * math.exp(min(K - kl - ks * rmu, 700.0))
    return norm * kl / K * math.exp(K - kl - ks)


def _rotation(i, seed, j):
    """`specular_kernels._area_rotation`: the pattern's definition, not the model's."""
    with np.errstate(over="ignore"):  # uint64 arithmetic wraps, as the kernel's does
        h = splitmix64(np.uint64(i) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(seed)
                       + np.uint64(j))
        return unit_float(h), unit_float(splitmix64(h))


def _reference(case, i):
    """Hit i's specular by the model, light by light."""
    N, Ng, wo = case["N"][i], case["Ng"][i], case["wo"][i]
    N = -N if np.dot(Ng, wo) < 0 else N
    spread, spec, n = case["spread"], case["spec"][i], case["shin"][i]
    kv = np.inf
    if spread and case["tan_view"][i] > 0:
        tv = case["tan_view"][i]
        kv = _kappa(0.5 * (1 + 1 / math.sqrt(1 + tv * tv)))
    if spread and case["slope_var"][i] > 0:
        kv = 1 / (1 / kv + 4 * case["slope_var"][i])
    out = np.zeros(3)
    for j, rgb in enumerate(case["rgb"]):
        e, M = float(case["V"][i, 3 + 4 * j]), case["V"][i, 4 + 4 * j: 7 + 4 * j].astype(float)
        if not e > 0:
            continue
        if case["area"][j] and case["count"] > 0:
            sx, sy = _rotation(i, case["seed"], j)
            num = den = 0.0
            for k in range(case["count"]):
                x0 = ((k + 0.5) / case["count"] + sx) % 1.0
                x1 = (k * (math.sqrt(5) - 1) / 2 + sy) % 1.0
                l = case["pos"][j] + x0 * case["eu"][j] + x1 * case["ev"][j] - case["P"][i]
                d = np.linalg.norm(l)
                l = l / d
                w = max(-np.dot(l, case["nl"][j]), 0) / d ** 2 * max(np.dot(N, l), 0)
                if w > 0:
                    num += w * _lobe(N, wo, l, spec, n, kv, spread and kv < np.inf)
                    den += w
            f = num / den if den > 0 else 0.0
        else:
            ml = np.linalg.norm(M)
            if not ml > 0:
                continue
            kl = _kappa(ml / e)
            kl = kl if kv == np.inf else kl * kv / (kl + kv)
            f = _lobe(N, wo, M / ml, spec, n, kl, spread)
        out += f * e * rgb
    return out


def _unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def _case(k, count, spread, hair_share=0.0):
    """k hits around a floor, lit by an area light overhead and a moment light, with some
    lights behind them, some without moments, glancing views and tight lobes."""
    N = _unit(np.array([0, 1.0, 0]) + 0.3 * RNG.normal(size=(k, 3)))
    Ng = np.where(RNG.random((k, 1)) < 0.1, -N, N)  # some seen from behind
    wo = _unit(np.array([0.2, 1.0, 0.1]) + 0.8 * RNG.normal(size=(k, 3)))
    V = np.zeros((k, 11), np.float32)
    V[:, 3] = np.where(RNG.random(k) < 0.1, 0.0, RNG.uniform(0.1, 2, k))  # area light's E
    V[:, 4:7] = RNG.normal(size=(k, 3))
    V[:, 7] = np.where(RNG.random(k) < 0.1, 0.0, RNG.uniform(0.1, 2, k))  # moment light's E
    mu = _unit(np.array([0.5, 1.0, -0.2]) + 0.1 * RNG.normal(size=(k, 3)))
    rho = RNG.uniform(0.5, 0.999, k)
    V[:, 8:11] = (V[:, 7] * rho)[:, None] * mu
    V[RNG.random(k) < 0.05, 8:11] = 0.0  # no moment direction
    pos, eu, ev = np.array([[-0.4, 1.5, -0.3]]), np.array([[0.8, 0, 0]]), np.array([[0, 0, 0.6]])
    nl = _unit(np.cross(eu, ev))
    pos, eu, ev, nl = (np.concatenate([a, np.zeros((1, 3))]) for a in (pos, eu, ev, nl))
    hair = RNG.random(k) < hair_share
    return {"N": N, "Ng": Ng, "wo": wo, "V": V, "P": RNG.uniform(-1, 1, (k, 3)) * [1, 0.1, 1],
            "spec": RNG.uniform(0.1, 1, k),
            "shin": np.where(RNG.random(k) < 0.2, 5000.0, RNG.uniform(1, 200, k)),
            "tan_view": np.where(RNG.random(k) < 0.2, 0.0, RNG.uniform(0, 0.3, k)),
            "slope_var": np.where(RNG.random(k) < 0.5, 0.0, RNG.uniform(0, 0.01, k)),
            "rgb": np.array([[1.0, 0.9, 0.8], [0.3, 0.4, 0.5]]), "area": np.array([True, False]),
            "pos": pos, "eu": eu, "ev": ev, "nl": nl, "count": count, "spread": spread,
            "seed": 1234, "hair": hair, "T": _unit(RNG.normal(size=(k, 3)))}


def _kernel(case, rows):
    k = len(case["N"])
    out = np.zeros((k, 3))
    specular_from_moments(out, np.asarray(rows, np.int64), case["hair"], case["spec"],
                          case["shin"], case["N"], case["Ng"], case["T"], case["wo"], case["V"],
                          case["rgb"], case["spread"], case["tan_view"], case["slope_var"],
                          np.zeros((0, 6)), np.zeros(0, np.int64), np.zeros(0), case["P"],
                          case["area"], case["pos"], case["eu"], case["ev"], case["nl"],
                          case["count"], case["seed"])
    return out


def _assert_float32_close(out, truth, n):
    """The lanes (float32) against the model (float64), row by row: within 4e-5 of the
    row's largest term, and 2e-7 n more for the exponent n, which multiplies log(N.h), known
    to about 1e-7 (N.h of float32 unit vectors near 1); rows that are all but 0 within
    1e-9 of the largest row (the float64 model reaches 5e-324 where float32 stops at
    1.2e-38)."""
    scale = np.abs(truth).max(axis=1, keepdims=True)
    tol = (4e-5 + 2e-7 * n[:, None]) * scale + 1e-9 * np.abs(truth).max()
    bad = np.abs(out - truth) > tol
    assert not bad.any(), (f"{bad.any(axis=1).sum()} rows off; worst relative error "
                           f"{np.max(np.abs(out - truth) / np.maximum(scale, 1e-300)):.2e}")


@pytest.mark.parametrize("count, spread", [(4, True), (8, True), (1, True), (4, False),
                                           (0, True)])
def test_lanes_give_the_models_specular(count, spread):
    """Every hit's specular (area light over `count` points, or its vMF at 0; a moment
    light) as the model gives it, to float32's rounding (`_assert_float32_close`), in blocks
    not a multiple of the block size; rows the kernel is not given stay 0."""
    k = 2 * BLOCK + 37
    case = _case(k, count, spread)
    rows = np.sort(RNG.choice(k, k - 20, replace=False))
    out = _kernel(case, rows)
    truth = np.array([_reference(case, i) for i in rows])
    assert np.abs(truth).max() > 0 and (truth == 0).any()
    _assert_float32_close(out[rows], truth, case["shin"][rows])
    assert not np.delete(out, rows, axis=0).any()


def test_strands_in_a_block_take_and_give_nothing():
    """A block of surfaces and strands: each row's specular is what it is alone, and the
    order of the rows changes nothing."""
    k = BLOCK + 50
    case = _case(k, 4, True, hair_share=0.3)
    assert case["hair"].any() and not case["hair"].all()
    together = _kernel(case, np.arange(k))
    hair = case["hair"]
    apart = _kernel(case, np.flatnonzero(hair)) + _kernel(case, np.flatnonzero(~hair))
    np.testing.assert_array_equal(together, apart)
    shuffled = _kernel(case, RNG.permutation(k))
    np.testing.assert_array_equal(together, shuffled)
    surfaces = np.flatnonzero(~case["hair"])
    _assert_float32_close(together[surfaces], np.array([_reference(case, i) for i in surfaces]),
                          case["shin"][surfaces])


def test_far_from_the_origin_the_highlight_stays():
    """The lanes are float32, a scene's coordinates need not be small: the same hits and
    area light moved 10 km off the origin (a set modelled in centimetres far from its
    origin) give the specular the model gives there, as near the origin. A float32 position
    there is known to 1 mm, so the light's direction may not be made from two of them."""
    k = BLOCK + 9
    case = _case(k, 8, True)
    case["shin"] = np.where(case["shin"] > 1000, 1000.0, case["shin"])
    near = _kernel(case, np.arange(k))
    offset = np.array([1e4, -2e4, 1.5e4])
    case["P"] = case["P"] + offset
    case["pos"] = case["pos"] + offset
    far = _kernel(case, np.arange(k))
    truth = np.array([_reference(case, i) for i in range(k)])
    _assert_float32_close(far, truth, case["shin"])
    _assert_float32_close(far, near, case["shin"])
