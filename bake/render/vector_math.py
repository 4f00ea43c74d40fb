"""log and exp that LLVM can vectorize: the at-hit read's transcendentals in a SIMD loop.

numba lowers `math.log` and `math.exp` to calls into libm, and a loop that calls a function
stays scalar: without Intel's SVML (which numba's llvmlite wheels no longer link) no
vector version exists. Written out as polynomials over bit fields they are plain
arithmetic, selects and bit casts, which LLVM turns into AVX2 lanes. They are float32, 8
lanes to a register (`bake.render.specular_kernels`' area-light loop runs through them;
in float64, 4 lanes, the loop took 2.4 times as long):

    exp(x) = 2^k exp(r),   k = round(x / ln 2), r = x - k ln 2 in [-ln2/2, ln2/2]
             exp(r) by its Taylor series to r^7 (|r|^8 / 8! < 6e-9 there), 2^k by
             writing k + 127 into the exponent field;
    log(x) = e ln 2 + log(m),   x = m 2^e with m in [sqrt(1/2), sqrt(2))
             log(m) = 2 atanh(z), z = (m - 1) / (m + 1), |z| <= 0.1716, by its series to
             z^9 (|z|^11 / 11 < 3e-10).
Both are within one unit in the last place of float32 (tested against numpy's float64 over
the ranges they are used on; ln 2 is split in two so that e ln 2 loses nothing). Their
domains are the at-hit read's: exp's argument is clamped to [-87.3, 88.3] (below, where
the result would be subnormal or 0, this returns about 1.2e-38; above, 2^k would be inf);
log takes positive normal float32s (callers clamp at 1.2e-38).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def float32_bits(typingctx, x):
    """The int32 whose bits are float32 x's (a register move, unlike an array view; the
    tracer's ray offsets add to them). The bit casts are all here."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))
    return types.int32(types.float32), codegen


# Every constant is a float32: a Python float would promote the arithmetic to float64 and
# halve the lanes.
_F = np.float32
_LN2_HI_F = _F(0.693359375)  # ln 2 split so that k * _LN2_HI_F is exact for |k| < 2^15
_LN2_LO_F = _F(-2.12194440e-4)
_LOG2E_F = _F(1.44269504)
_EXPF_MIN, _EXPF_MAX = _F(-87.3), _F(88.3)  # 2^k stays a normal float32
_HALF_F, _ONE_F, _TWO_F = _F(0.5), _F(1.0), _F(2.0)
_SQRT2_F = _F(1.41421356)
_EXPF_C = tuple(_F(1.0 / math.factorial(i)) for i in range(8))  # Taylor to r^7
_LOGF_C = tuple(_F(1.0 / (2 * i + 1)) for i in range(5))  # atanh's series to z^9


@intrinsic
def _as_float32(typingctx, bits):
    """The float32 whose bits are the int32 `bits`."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.FloatType())
    return types.float32(types.int32), codegen


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def vexpf(x):
    """exp(x) in float32 for x clamped to [-87.3, 88.3] (module docstring)."""
    x = min(max(x, _EXPF_MIN), _EXPF_MAX)
    k = np.floor(x * _LOG2E_F + _HALF_F)
    r = (x - k * _LN2_HI_F) - k * _LN2_LO_F
    c = _EXPF_C
    p = c[0] + r * (c[1] + r * (c[2] + r * (c[3] + r * (c[4] + r * (c[5] + r * (
        c[6] + r * c[7]))))))
    return p * _as_float32((np.int32(k) + np.int32(127)) << np.int32(23))


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def vlogf(x):
    """log(x) in float32 for a positive normal float32 x (module docstring)."""
    bits = float32_bits(x)
    e = (bits >> np.int32(23)) - np.int32(127)
    m = _as_float32((bits & np.int32(0x007FFFFF)) | np.int32(0x3F800000))  # in [1, 2)
    big = m > _SQRT2_F
    m = m * _HALF_F if big else m
    e = e + np.int32(1) if big else e
    z = (m - _ONE_F) / (m + _ONE_F)
    z2 = z * z
    c = _LOGF_C
    s = c[0] + z2 * (c[1] + z2 * (c[2] + z2 * (c[3] + z2 * c[4])))
    ef = _F(e)
    return ef * _LN2_HI_F + (_TWO_F * z * s + ef * _LN2_LO_F)
