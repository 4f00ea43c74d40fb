"""log and exp that LLVM can vectorize: the at-hit read's transcendentals in a SIMD loop.

numba lowers `math.log` and `math.exp` to calls into libm, and a loop that calls a function
stays scalar: without Intel's SVML (which numba's llvmlite wheels no longer link) no
vector version exists. Written out as polynomials over bit fields they are plain
arithmetic, selects and bit casts, which LLVM turns into AVX2 lanes (4 doubles at once).
`bake.render.hit_lighting`'s area-light loop runs through them.

    exp(x) = 2^k exp(r),   k = round(x / ln 2), r = x - k ln 2 in [-ln2/2, ln2/2]
             exp(r) by its Taylor series to r^13 (|r|^14 / 14! < 3e-18 there), 2^k by
             writing k + 1023 into the exponent field;
    log(x) = e ln 2 + log(m),   x = m 2^e with m in [sqrt(1/2), sqrt(2))
             log(m) = 2 atanh(z), z = (m - 1) / (m + 1), |z| <= 0.1716, by its series to
             z^23 (|z|^25 / 25 < 3e-21).
Both are within a few units in the last place of libm's (tested against numpy over the
ranges they are used on). Their domains are the at-hit read's: exp's argument is clamped to
[-708, 709] (below, where libm's result is subnormal or 0, this returns about 3e-308);
log takes positive normal numbers (callers clamp at 1e-300).
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

_LN2_HI = 6.93147180369123816490e-01  # ln 2 split so that k * _LN2_HI is exact (fdlibm)
_LN2_LO = 1.90821492927058770002e-10
_LOG2E = 1.4426950408889634
_EXP_MIN, _EXP_MAX = -708.0, 709.0
_MANTISSA = 0x000FFFFFFFFFFFFF
_ONE_BITS = 0x3FF0000000000000  # the exponent field of 1.0
_SQRT2 = 1.4142135623730951


@intrinsic
def float32_bits(typingctx, x):
    """The int32 whose bits are float32 x's (a register move, unlike an array view; the
    tracer's ray offsets add to them). The bit casts are all here."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))
    return types.int32(types.float32), codegen


@intrinsic
def _as_float(typingctx, bits):
    """The float64 whose bits are the int64 `bits` (an LLVM bitcast: no instruction)."""
    sig = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@intrinsic
def _as_int(typingctx, x):
    """The int64 bits of the float64 `x`."""
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def vexp(x):
    """exp(x) for x clamped to [-708, 709] (module docstring)."""
    x = min(max(x, _EXP_MIN), _EXP_MAX)
    k = math.floor(x * _LOG2E + 0.5)
    r = (x - k * _LN2_HI) - k * _LN2_LO
    p = 1.0 + r * (1.0 + r * (1.0 / 2 + r * (1.0 / 6 + r * (1.0 / 24 + r * (
        1.0 / 120 + r * (1.0 / 720 + r * (1.0 / 5040 + r * (1.0 / 40320 + r * (
            1.0 / 362880 + r * (1.0 / 3628800 + r * (1.0 / 39916800 + r * (
                1.0 / 479001600 + r * (1.0 / 6227020800)))))))))))))
    return p * _as_float((np.int64(k) + 1023) << 52)


@njit(cache=True, inline="always", error_model="numpy", fastmath={"contract"})
def vlog(x):
    """log(x) for a positive normal x (module docstring)."""
    bits = _as_int(x)
    e = (bits >> 52) - 1023
    m = _as_float((bits & _MANTISSA) | _ONE_BITS)  # in [1, 2)
    big = m > _SQRT2
    m = m * 0.5 if big else m
    e = e + 1 if big else e
    z = (m - 1.0) / (m + 1.0)
    z2 = z * z
    s = 1.0 + z2 * (1.0 / 3 + z2 * (1.0 / 5 + z2 * (1.0 / 7 + z2 * (1.0 / 9 + z2 * (
        1.0 / 11 + z2 * (1.0 / 13 + z2 * (1.0 / 15 + z2 * (1.0 / 17 + z2 * (
            1.0 / 19 + z2 * (1.0 / 21 + z2 * (1.0 / 23)))))))))))
    return e * _LN2_HI + (2.0 * z * s + e * _LN2_LO)

