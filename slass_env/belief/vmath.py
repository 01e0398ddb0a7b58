"""exp and log that the compiler can vectorise, for the kernels' inner loops.

A call to the C library's ``exp``/``log`` keeps a numba loop scalar (about 6 ns an
element here, against 1.5 ns for numpy's vectorised ones); these are branch-free
polynomials on the bits of the float (Cody-Waite reduction), so a loop over a row
compiles to SIMD code and the likelihood, its normalisation and the resampling weights
run in one pass over data that stays in cache. Accuracy: within 2 ulp of numpy's
``np.exp`` / ``np.log`` on their domains here (``tests/test_kernels.py``):

* :func:`vexp` for x <= 709 (x = -inf gives 0; for NaN the result is unspecified: the
  normalisation passes the NaNs of a faulty row and discards what comes back);
* :func:`vlog` for normal positive x (callers fall back to ``math.log`` outside [1e-300, 1e300]).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..model.bits import as_float, as_int

LN2_HI = 6.93147180369123816490e-01  # ln 2 to 32 bits: k * LN2_HI is exact for |k| < 2**20
LN2_LO = 1.90821492927058770002e-10
INV_LN2 = 1.44269504088896338700e00
SQRT2 = 1.4142135623730951
#: 1.5 * 2**52 and its bits: for an integer-valued double |k| < 2**51, the bits of k + MAGIC
#: are MAGIC_BITS + k, a float <-> int64 conversion that vectorises (AVX2 has no packed one:
#: ``int(k)`` or ``float(i)`` in a loop leaves it scalar, a third of the cost of the exp).
MAGIC = 6755399441055744.0
MAGIC_BITS = 0x4338000000000000


@njit(inline="always")
def exp_taylor(r: float) -> float:  # pragma: no cover - compiled
    """exp(r) for |r| <= ln2 / 2 by its Taylor series to r**13, in Horner form (inlined into
    its callers, so it is compiled under their flags)."""
    p = 1.0 / 6227020800.0
    p = p * r + 1.0 / 479001600.0
    p = p * r + 1.0 / 39916800.0
    p = p * r + 1.0 / 3628800.0
    p = p * r + 1.0 / 362880.0
    p = p * r + 1.0 / 40320.0
    p = p * r + 1.0 / 5040.0
    p = p * r + 1.0 / 720.0
    p = p * r + 1.0 / 120.0
    p = p * r + 1.0 / 24.0
    p = p * r + 1.0 / 6.0
    p = p * r + 0.5
    p = p * r + 1.0
    return p * r + 1.0


@njit(cache=True, error_model="numpy")
def vexp(x: float) -> float:  # pragma: no cover - compiled
    """e**x: x = k ln2 + r, |r| <= ln2 / 2, exp(r) by its Taylor series to r**13, times 2**k
    built from the exponent bits in two halves (so results down to the subnormals are reached).

    x <= -746 gives 0 (what the formula gives there, its product rounding to zero), by a
    select on a result computed from x = 0: a product that underflows takes the CPU's slow
    subnormal path, three times the cost of the whole loop (and weights e**-1000 below the
    best are the common case in a filter)."""
    x = min(max(x, -746.0), 709.0)
    zero = x <= -746.0
    x = 0.0 if zero else x
    k = np.floor(x * INV_LN2 + 0.5)  # a float (math.floor's int would not vectorise)
    r = (x - k * LN2_HI) - k * LN2_LO
    p = exp_taylor(r)
    k1 = np.floor(k * 0.5)  # k >> 1
    k2 = k - k1
    e1 = (as_int(k1 + MAGIC) - MAGIC_BITS + 1023) << 52  # type: ignore[call-arg]  # a numba intrinsic
    e2 = (as_int(k2 + MAGIC) - MAGIC_BITS + 1023) << 52
    y = p * as_float(e1) * as_float(e2)
    return 0.0 if zero else y


@njit(cache=True, error_model="numpy")
def vlog(x: float) -> float:  # pragma: no cover - compiled
    """log x for normal x > 0: x = 2**e m, m in [sqrt(1/2), sqrt(2)), log m = 2 atanh(s),
    s = (m - 1) / (m + 1), by its series to s**21."""
    bits = as_int(x)  # type: ignore[call-arg,var-annotated]  # a numba intrinsic
    m = as_float((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)
    big = m > SQRT2
    m = m * 0.5 if big else m
    e = as_float(((bits >> 52) & 0x7FF) + MAGIC_BITS) - (MAGIC + 1023.0)  # the exponent, as a float
    e = e + 1.0 if big else e
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    q = 2.0 / 21.0
    q = q * z + 2.0 / 19.0
    q = q * z + 2.0 / 17.0
    q = q * z + 2.0 / 15.0
    q = q * z + 2.0 / 13.0
    q = q * z + 2.0 / 11.0
    q = q * z + 2.0 / 9.0
    q = q * z + 2.0 / 7.0
    q = q * z + 2.0 / 5.0
    q = q * z + 2.0 / 3.0
    hf = 0.5 * f * f
    log_m = f - (hf - s * (hf + q * z))
    return e * LN2_HI + (log_m + e * LN2_LO)
