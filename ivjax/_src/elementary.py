r"""Rigorous elementary functions of intervals, by construction.

No bound here trusts XLA's ``exp``/``sin``/``log``, whose accuracy is not
documented. Each function reduces its argument with interval constants whose
enclosures are computed exactly from rationals at import (``π``, ``ln 2``
from 70-digit decimal strings, Taylor coefficients ``1/k!`` from
``fractions.Fraction``), evaluates a polynomial by Horner's scheme in
interval arithmetic (every ``+ - * /`` rounded outward, see
:mod:`ivjax._rounding`), and adds a proven bound of the truncation error.
The only operations trusted are IEEE 754's correctly rounded
``+ - * / sqrt`` and exact bit manipulations.

Point enclosures ``f(x) ∈ [lo, hi]`` at the interval's end points then give
the hull of the image through monotonicity, and for ``sin``/``cos``/``tan``
through the location of the extrema/poles, decided from the reduced
arguments (an end point within rounding of an extremum counts the extremum
in, which costs nothing: ``sin`` is flat there).

================  =====================================================  ==================
function          method                                                 width excess (ulp)
================  =====================================================  ==================
exp               ``x = n ln2 + r``, ``|r| <= 0.347``, Taylor degree 15   <= 6
expm1             series ``x Σ x^k/(k+1)!`` for ``|x| <= 1.1``, else exp-1 <= 8
log               ``x = 2^e m``, ``m ∈ [√½, √2]``, ``2 atanh`` series      <= 8
log1p             ``2 atanh(x/(2+x))`` near 0, else log(1 + x)            <= 12
sin, cos          ``x = k π/2 + r`` (3-part π/2), Taylor in ``r²``        <= 7
tan               ``sin / cos`` at the end points                          <= 16
atan              ``1/x`` for ``|x|>1``, table ``atan(j/16)``, series     <= 5
tanh              ``E/(E+2)`` or ``1 - 2/(E+2)``, ``E = expm1(2|x|)``     <= 9
sinh              ``(E + E/(E+1))/2``, ``E = expm1(|x|)``                  <= 10
cosh              ``(e + 1/e)/2``, ``e = exp(|x|)``                        <= 7
asin, acos        via atan and sqrt                                      <= 9
asinh             ``log1p(|x| + x²/(1 + √(1 + x²)))``, odd                 <= 13
acosh             ``log1p(t + √(t (x + 1)))``, ``t = x - 1``               <= 14
atanh             ``log1p(2|x| / (1 - |x|)) / 2``, odd                     <= 13
erf               ``|x| < 1``: ``x Σ (-x²)^n/(n! (2n+1))``, else 1 - erfc  <= 8
erfc              ``x >= 1``: continued fraction, ``e^{-x²}`` (exact x²)  <= 15 (x >= 1)
                  below: ``1 - erf`` (absolute error)                    <= 30 (x < 1)
cbrt              XLA's guess, each bound proved by an outward cube       <= 4
sqrt              IEEE ``sqrt`` widened by one ulp (exact squares exact)  <= 2
pow(x, y)         ``exp(y log x)`` (one occurrence of each variable)      grows with ``|y log x|``
================  =====================================================  ==================

The last column is the largest excess over the true hull measured by the
test-suite on random well-conditioned intervals (``tests/test_fuzz.py``
asserts these bounds, ``tests/test_more_primitives.py`` those of asinh, acosh,
atanh, erf, erfc and cbrt), in ulps of the true bound. Every widening step
costs one ulp (see :mod:`ivjax._rounding`), so these are the sums of a few
such steps.
(ulps of the larger bound, for well-conditioned arguments; near zeros of
``sin``/``tan``/``log`` the error is absolute, of the order of the
reduction's ``1e-16·|k|·2^-66``.) The test-suite checks every function for
containment against mpmath at 50 digits and for these width bounds.

Domain rules (IEEE 1788): ``sqrt([-2, 4]) = [0, 2]``, ``log([-2, -1]) = ∅``,
``log([0, 1]) = [-∞, 0]``, ``asin`` / ``acos`` restrict to ``[-1, 1]``, ``acosh`` to
``[1, ∞]``, ``atanh`` to the open ``(-1, 1)`` (``atanh([0, 1]) = [0, ∞]``, ``atanh([1, 2]) = ∅``),
``pow`` to ``x >= 0``.

``cbrt`` is the one function that asks XLA for a value: XLA's ``cbrt`` is a guess, and each
bound is kept only once its cube, rounded outward, proves it (else a wider candidate, at last
``[1, 2]`` for the reduced argument): the bound rests on ``*`` alone. ``erf``'s series and
``erfc``'s continued fraction carry proven remainders, documented with their constants.

Large arguments: ``sin``/``cos``/``tan`` reduce exactly for ``|x| < 2^22·π/2``
(about 6.6e6), keep a rigorous but wider enclosure up to ``2^40``, and return
``[-1, 1]`` (tan: the whole line) beyond.
"""

from __future__ import annotations

import builtins
import math
from fractions import Fraction

import jax.numpy as jnp
import numpy as np
from jax import lax

from .cache import as_python_number
from .interval import (  # the algebraic functions live in the interval layer, re-exported here
    Interval,
    _broadcast,
    _with_empty,
    abs,
    add_bounds,
    as_interval,
    compiled_on_intervals,
    div,
    div_bounds,
    intersect,
    maximum,
    mig_mag_bounds,
    minimum,
    mul,
    mul_bounds,
    pown,
    sqr,
    sub,
)
from .loops import batched_fori_loop, read_row
from .rounding import (
    INF,
    MAX,
    TINY,
    down,
    down_finite,
    enclose_fraction,
    is_exact_square_root,
    product_equals,
    select,
    up,
    up_finite,
)

__all__ = [
    "sqr",
    "sqrt",
    "exp",
    "log",
    "sin",
    "cos",
    "sincos",
    "tan",
    "atan",
    "atan2",
    "tanh",
    "abs",
    "pown",
    "minimum",
    "maximum",
    "expm1",
    "log1p",
    "sinh",
    "cosh",
    "asin",
    "acos",
    "erf",
    "erfc",
    "cbrt",
    "asinh",
    "acosh",
    "atanh",
    "pow",
    "rsqrt",
    "PI",
    "HALF_PI",
    "LN2",
]

# --- exact constants -----------------------------------------------------------

_PI_STR = "3.14159265358979323846264338327950288419716939937510582097494459230781640628620899"
_LN2_STR = "0.69314718055994530941723212145817656807550013436025525412068000949339362196969472"
# The strings are truncations, so the true value lies in [q, q + 10^-80].
_PI_Q = Fraction(_PI_STR)
_LN2_Q = Fraction(_LN2_STR)
_ULP80 = Fraction(1, 10**80)


def _enclose_between(q_lo: Fraction, q_hi: Fraction) -> tuple[float, float]:
    return enclose_fraction(q_lo)[0], enclose_fraction(q_hi)[1]


PI = _enclose_between(_PI_Q, _PI_Q + _ULP80)
HALF_PI = _enclose_between(_PI_Q / 2, (_PI_Q + _ULP80) / 2)
LN2 = _enclose_between(_LN2_Q, _LN2_Q + _ULP80)


def _truncate(q: Fraction, bits: int) -> float:
    """``q`` truncated towards zero to ``bits`` significant bits (exact double)."""
    e = math.floor(math.log2(builtins.abs(q)))
    scale = Fraction(2) ** (bits - 1 - e)
    return float(Fraction(math.floor(q * scale)) / scale)


def _cody_waite(q_lo: Fraction, q_hi: Fraction, bits: int):
    """Split ``q`` into ``c1 + c2 + [c3]``: ``c1``, ``c2`` have ``bits`` bits (so
    ``k * c1`` is exact for ``|k| < 2^(53 - bits)``), ``[c3]`` encloses the rest."""
    c1 = _truncate(q_lo, bits)
    c2 = _truncate(q_lo - Fraction(c1), bits)
    rest_lo = q_lo - Fraction(c1) - Fraction(c2)
    rest_hi = q_hi - Fraction(c1) - Fraction(c2)
    return c1, c2, _enclose_between(rest_lo, rest_hi)


_HP1, _HP2, _HP3 = _cody_waite(_PI_Q / 2, (_PI_Q + _ULP80) / 2, 31)
_L2_1, _L2_2, _L2_3 = _cody_waite(_LN2_Q, _LN2_Q + _ULP80, 31)
_TWO_OVER_PI = float(2 / _PI_Q)
_INV_LN2 = float(1 / _LN2_Q)
_TRIG_EXACT_LIMIT = 2.0**22  # |k| below this: k*c1 and k*c2 are exact
_TRIG_LIMIT = 2.0**40  # beyond: [-1, 1]


def _series(terms, top):
    """Interval coefficients ``(lo[k], hi[k])`` of ``sum_k c_k z^k``.

    ``terms`` are exact rationals; ``top = (a, b)`` encloses the factor of the
    last power in the remainder (Lagrange form ``z^N θ``, ``θ ∈ [a, b]``),
    so the truncation error is part of the polynomial and costs no extra
    rounding.
    """
    pairs = [enclose_fraction(q) for q in terms]
    pairs.append((enclose_fraction(top[0])[0], enclose_fraction(top[1])[1]))
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


_F = Fraction
_fact = math.factorial
# exp r, |r| <= ln2/2 + tiny: sum_{k<16} r^k/k! + r^16 e^ξ/16!, e^ξ ∈ [0.70, 1.42]
_EXP_N = 16
_EXP_C = _series([_F(1, _fact(k)) for k in range(_EXP_N)], (_F(70, 100) / _fact(_EXP_N), _F(142, 100) / _fact(_EXP_N)))
# expm1 r = r (sum_{k<22} r^k/(k+1)! + r^22 e^ξ/23!), |r| <= 1.1, e^ξ ∈ [0.33, 3.01]
_EXPM1_N = 22
_EXPM1_MAX = 1.1
_EXPM1_C = _series(
    [_F(1, _fact(k + 1)) for k in range(_EXPM1_N)],
    (_F(33, 100) / _fact(_EXPM1_N + 1), _F(301, 100) / _fact(_EXPM1_N + 1)),
)
# log: 2 s (sum_{k<11} z^k/(2k+1) + z^11 θ), z = s^2 <= 0.02944,
# θ = sum_m z^m/(23 + 2m) ∈ [1/23, 1/(23 (1 - zmax))]
_LOG_N = 11
_LOG_ZMAX = _F(2944, 100000)
_LOG_C = _series(
    [_F(1, 2 * k + 1) for k in range(_LOG_N)], (_F(1, 2 * _LOG_N + 1), _F(1, 2 * _LOG_N + 1) / (1 - _LOG_ZMAX))
)
_SQRT2 = float(_F(14142135623730951, 10**16))  # a double just above √2 (split point)
# sin r = r (sum_{j<10} (-1)^j z^j/(2j+1)! + z^10 (-1)^10 cos(ξ)/21!), cos ξ ∈ [0, 1];
# cos r = sum_{j<10} (-1)^j z^j/(2j)! + z^10 cos(ξ)/20!.   z = r^2, |r| <= π/4 + tiny
_TRIG_N = 10
_SIN_C = _series([_F((-1) ** j, _fact(2 * j + 1)) for j in range(_TRIG_N)], (_F(0), _F(1, _fact(2 * _TRIG_N + 1))))
_COS_C = _series([_F((-1) ** j, _fact(2 * j)) for j in range(_TRIG_N)], (_F(0), _F(1, _fact(2 * _TRIG_N))))
# atan u = u (sum_{j<6} (-1)^j z^j/(2j+1) + z^6 θ), |u| <= 1/32 + tiny, alternating
# decreasing tail: θ ∈ [0, 1/13].
_ATAN_N = 6
_ATAN_C = _series([_F((-1) ** j, 2 * j + 1) for j in range(_ATAN_N)], (_F(0), _F(1, 2 * _ATAN_N + 1)))
# atan(j/16), j = 0..16, to 36 digits (checked against mpmath in the tests)
_ATAN_TABLE_STR = [
    "0",
    "0.0624188099959573484739791129855051136",
    "0.124354994546761435031354849163871026",
    "0.185347949995694764886025961228544645",
    "0.244978663126864154172082481211275811",
    "0.302884868374971405560556094505558213",
    "0.358770670270572220395920063926460500",
    "0.412410441597387306899791289667126937",
    "0.463647609000806116214256231461214402",
    "0.512389460310737706666601020584259254",
    "0.558599315343562435971508216401661270",
    "0.602287346134964181682122694204232910",
    "0.643501108793284386802809228717322638",
    "0.682316554874748078256429981711152993",
    "0.718829999621624505417014151525904654",
    "0.753151280962194389524739370269028882",
    "0.785398163397448309615660845819875721",
]
_ATAN_TABLE = (
    np.array([enclose_fraction(_F(t) - (_F(0) if t == "0" else _F(1, 10**37))) for t in _ATAN_TABLE_STR])[:, 0],
    np.array([enclose_fraction(_F(t) + (_F(0) if t == "0" else _F(1, 10**37))) for t in _ATAN_TABLE_STR])[:, 1],
)
_ATAN_TINY = 2.0**-30  # below: atan x in [x - |x|^3/3, x] ⊂ [down(x), x]


def _sqrt_fraction_bounds(q: Fraction, digits: int = 80) -> tuple[Fraction, Fraction]:
    """Rationals ``a <= sqrt(q) <= b`` (``q >= 0``), ``b - a = 10^-digits``, by integer square roots."""
    scale = 10 ** (2 * digits)
    r = math.isqrt(math.floor(q * scale))
    return Fraction(r, 10**digits), Fraction(r + 1, 10**digits)


# 2/√π from π's bounds: √π ∈ [s_lo, s_hi] with s_lo <= √(π_lo), s_hi >= √(π_hi)
_SQRT_PI_LO = _sqrt_fraction_bounds(_PI_Q)[0]
_SQRT_PI_HI = _sqrt_fraction_bounds(_PI_Q + _ULP80)[1]
TWO_OVER_SQRT_PI = _enclose_between(2 / _SQRT_PI_HI, 2 / _SQRT_PI_LO)


# erf x = (2/√π) Σ_n (-1)^n x^{2n+1}/(n! (2n+1)) (A&S 7.1.5) for |x| < 1: x P(w), w = -x², the
# factor 2/√π folded into the coefficients (each enclosed from the rational bounds of 2/√π and
# of 1/(n! (2n+1))). For w ∈ [-1.01, 0] the tail after N terms is w^N θ with
# θ = (2/√π) Σ_m a_{N+m} w^m, a_n = 1/(n! (2n+1)): an alternating series whose terms decrease
# (a_{n+1}/a_n < 1/2), so θ ∈ (2/√π) [0, a_N], a proven remainder, part of the polynomial;
# a_20 < 1e-20: the truncation is far below an ulp on the whole range.
_ERF_SERIES_MAX = 1.0
_ERF_N = 20
_TWO_OVER_SQRT_PI_Q = (2 / _SQRT_PI_HI, 2 / _SQRT_PI_LO)
_ERF_A = [_F(1, _fact(n) * (2 * n + 1)) for n in range(_ERF_N + 1)]
_ERF_C = (
    np.array([enclose_fraction(_TWO_OVER_SQRT_PI_Q[0] * a)[0] for a in _ERF_A[:-1]] + [0.0]),
    np.array([enclose_fraction(_TWO_OVER_SQRT_PI_Q[1] * a)[1] for a in _ERF_A]),
)
# erfc x = (2/√π) e^{-x²} r_0 for x > 0, where r_n = i^n erfc(x) / i^{n-1} erfc(x) > 0 (the
# repeated integrals i^n erfc(x) = (2/√π) ∫_x^∞ (t - x)^n/n! e^{-t²} dt are positive, and
# i^{-1} erfc(x) = (2/√π) e^{-x²}). Their recurrence 2n i^n erfc = i^{n-2} erfc - 2x i^{n-1} erfc
# (A&S 7.2.5) gives r_{n-1} = 1/(2x + 2n r_n): the continued fraction of erfc. Since r_N > 0,
# r_{N-1} ∈ (0, 1/(2x)]; running the recurrence down from that interval in outward-rounded
# interval arithmetic (each step decreasing in the one before, so the interval maps to an
# interval) encloses r_0 whatever N is: the enclosure is a proof at any depth, and N sets
# only its width (3e-18 relative at x = 1 for N = 240, far less beyond; computed with mpmath).
# Used for erfc on [1, 27) and erf = 1 - erfc on [1, 6).
_ERF_CF_N = 240
# the tails: erfc(x) = (2/√π) ∫_x^∞ e^{-t²} dt <= (2/√π) ∫_x^∞ (t/x) e^{-t²} dt = e^{-x²}/(x √π)
_ERF_ONE = 6.0  # erfc(x) <= e^{-x²}/(x √π) <= 2.2e-17 < 2^-53 for x >= 6: erf x ∈ [1 - 2^-53, 1]
_ERF_ONE_LO = 1.0 - 2.0**-53  # exactly representable (the double below 1)
_ERFC_ZERO = 27.0  # erfc(x) <= e^{-729}/(27 √π) < 1e-318 < 2^-1022 for x >= 27


# --- lean kernels on (lo, hi) pairs: finite values, no empties ------------------------


def _add(a, b):
    return down(a[0] + b[0]), up(a[1] + b[1])


def _sub(a, b):
    return down(a[0] - b[1]), up(a[1] - b[0])


def _mul_nonneg(p, q):
    """``[p] * [q]`` for ``p.lo >= 0``: two products instead of four."""
    pl = select(q[0] >= 0, p[0], p[1])
    ph = select(q[1] >= 0, p[1], p[0])
    lo, hi = pl * q[0], ph * q[1]
    # a zero factor makes the product exactly zero (keeps sin(0) = 0, expm1(0) = 0)
    lo = select((pl == 0) | (q[0] == 0), 0.0, down(lo))
    hi = select((ph == 0) | (q[1] == 0), 0.0, up(hi))
    return lo, hi


def _mul(a, b):
    return mul_bounds(a[0], a[1], b[0], b[1])


def _div(a, b):
    return div_bounds(a[0], a[1], b[0], b[1])


def _sqr_thin(a):
    """``[a]^2`` (non-negative result)."""
    m, M = mig_mag_bounds(a[0], a[1])
    return jnp.maximum(down(m * m), 0.0), up(M * M)


def _sqrt_pair(a):
    """IEEE sqrt is correctly rounded: widening by one ulp each side is a proof."""
    lo = jnp.maximum(a[0], 0.0)
    return jnp.maximum(down(jnp.sqrt(lo)), 0.0), up(jnp.sqrt(jnp.maximum(a[1], 0.0)))


def _horner(coeffs, z, nonneg_z: bool, choose=None, alt=None):
    """``sum_k c_k z^k`` in interval arithmetic; ``coeffs = (lo[k], hi[k])``.

    With ``choose`` (a boolean array) and ``alt`` (a second coefficient set
    of the same length), element ``i`` uses ``alt`` where ``choose[i]``: one
    polynomial pass serves two functions (sin/cos, exp/expm1), and the
    per-step coefficient choice stays a scalar select that XLA fuses.

    A loop over the coefficients, not unrolled: one copy of the multiply-add in the
    compiled program instead of one per degree (a rigorous sine is four polynomials of
    degree 10 in ``r^2``, and every compiled kernel of a model with ``sin`` has several).
    """
    tables = [jnp.asarray(np.asarray(t, np.float64)) for t in coeffs]
    if choose is not None:
        tables += [jnp.asarray(np.asarray(t, np.float64)) for t in alt]

    def coef(k):
        lo, hi = read_row(tables[0], k), read_row(tables[1], k)
        if choose is None:
            return lo, hi
        return select(choose, read_row(tables[2], k), lo), select(choose, read_row(tables[3], k), hi)

    n = len(coeffs[0])

    def body(j, acc):
        prod = _mul_nonneg_finite(z, acc) if nonneg_z else _mul_finite(z, acc)
        c = coef(n - 2 - j)
        return down_finite(c[0] + prod[0]), up_finite(c[1] + prod[1])

    acc0 = coef(n - 1)
    acc0 = tuple(jnp.broadcast_to(a, jnp.shape(z[0])) for a in acc0)
    return batched_fori_loop(0, n - 1, body, acc0, like=z[0])


def _mul_nonneg_finite(p, q):
    """``[p] * [q]``, ``p.lo >= 0``, finite operands (no zero/infinity special cases)."""
    lo = select(q[0] >= 0, p[0], p[1]) * q[0]
    hi = select(q[1] >= 0, p[1], p[0]) * q[1]
    return down_finite(lo), up_finite(hi)


def _mul_finite(a, b):
    """General ``[a] * [b]`` for finite operands: four products, no exactness tests."""
    p1, p2, p3, p4 = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
    lo = jnp.minimum(jnp.minimum(p1, p2), jnp.minimum(p3, p4))
    hi = jnp.maximum(jnp.maximum(p1, p2), jnp.maximum(p3, p4))
    return down_finite(lo), up_finite(hi)


def _pow2(n):
    """Exact ``2.0**n`` for integer-valued float ``n`` in [-1022, 1023], by bits."""
    bits = (n.astype(jnp.int64) + 1023) << 52
    return lax.bitcast_convert_type(bits, jnp.float64)


# --- point enclosures: x is an array of doubles, returns (lo, hi) ----------------------


def _pad(coeffs, n):
    lo, hi = coeffs
    z = np.zeros(n - len(lo))
    return np.concatenate([lo, z]), np.concatenate([hi, z])


_NCOEF = max(_EXP_N, _EXPM1_N) + 1
_EXP_CP = _pad(_EXP_C, _NCOEF)
_EXPM1_CP = _pad(_EXPM1_C, _NCOEF)


def _exp_family_point(x, minus_one: bool, low=None):
    """Enclosure of ``exp(x)`` (``minus_one=False``) or ``expm1(x)`` for every double.

    One polynomial per element: for ``expm1`` with ``|x| <= 1.1`` the series
    ``x Σ x^k/(k+1)!`` (no cancellation), otherwise ``x = n ln2 + r`` with
    ``|r| <= 0.347``, ``Σ r^k/k!``, an exact scaling by ``2^n`` and, for
    ``expm1``, a final ``- 1`` (no harmful cancellation once ``|x| > 1.1``).

    ``low`` (``exp`` only): an interval ``(lo, hi)`` with ``|low| <= 2^-10`` added to the
    argument, ``exp(x + low)``, after the reduction (``r + low``, ``|r + low| <= 0.348``, where
    ``e^ξ ∈ [0.70, 1.42]`` still bounds the remainder): the low part of an argument that
    one double cannot hold (``-x²`` in ``erf``) costs no rounding of the argument.
    """
    xc = jnp.clip(x, -746.0, 710.0)
    series = (jnp.abs(xc) <= _EXPM1_MAX) if minus_one else jnp.zeros(xc.shape, bool)
    n = select(series, 0.0, jnp.round(xc * _INV_LN2))
    # n c1 and n c2 are exact (|n| <= 1077 < 2^22, 31-bit parts); the rest is rounded out.
    t = xc - n * _L2_1
    r = (down(t), up(t))
    r = (select(n == 0, xc, r[0]), select(n == 0, xc, r[1]))
    c2 = n * _L2_2
    r = (down(r[0] - c2), up(r[1] - c2))
    c3 = (jnp.minimum(n * _L2_3[0], n * _L2_3[1]), jnp.maximum(n * _L2_3[0], n * _L2_3[1]))
    r = _sub(r, (down(c3[0]), up(c3[1])))
    r = (select(n == 0, xc, r[0]), select(n == 0, xc, r[1]))
    if low is not None:
        if minus_one:
            raise ValueError("_exp_family_point: a low part is for exp only")
        r = _add(r, low)
    if minus_one:
        p = _horner(_EXP_CP, r, nonneg_z=False, choose=series, alt=_EXPM1_CP)
    else:
        p = _horner(_EXP_C, r, nonneg_z=False)  # p > 0 in both cases
    # p * 2^n as (p * 2^n1) * 2^(n - n1): the first product is exact (p ~ 1, |n1| <= 539),
    # the second rounds only on under/overflow, and one outward step covers that. (Forming
    # 2^n first would overflow to inf for n = 1024, i.e. 709.09 < x < 709.78, and make the
    # lower bound MAX, above the true value; it also flushes 2^n for n < -1022.)
    n1 = jnp.floor(n / 2)
    s1, s2 = _pow2(n1), _pow2(n - n1)
    e_lo = jnp.maximum(down((p[0] * s1) * s2), 0.0)
    e_hi = up((p[1] * s1) * s2)
    if minus_one:
        near = _mul_nonneg(p, r)
        e_lo = jnp.maximum(down(e_lo - 1.0), -1.0)
        e_hi = up(e_hi - 1.0)
        lo = select(series, near[0], e_lo)
        hi = select(series, near[1], e_hi)
        at_neg_inf = -1.0
    else:
        lo, hi = e_lo, e_hi
        at_neg_inf = 0.0
    lo = select(x == -INF, at_neg_inf, select(x == INF, MAX, lo))
    hi = select(x == -INF, at_neg_inf, select(x == INF, INF, hi))
    return lo, hi


def _exp_point(x):
    return _exp_family_point(x, minus_one=False)


def _expm1_point(x):
    return _exp_family_point(x, minus_one=True)


def _split_exponent(x):
    """``x = m * 2^e`` with ``m ∈ [√½, √2]`` (exact, by bits; x normal positive)."""
    bits = lax.bitcast_convert_type(x, jnp.int64)
    e = ((bits >> 52) & 0x7FF) - 1023
    m = lax.bitcast_convert_type((bits & ((1 << 52) - 1)) | (1023 << 52), jnp.float64)
    big = m > _SQRT2
    m = select(big, m * 0.5, m)
    e = select(big, e + 1, e).astype(jnp.float64)
    return m, e


def _log_series(s):
    """``2 atanh(s) = log((1+s)/(1-s))`` for ``|s| <= 0.1716``, ``s`` an interval."""
    z = _sqr_thin(s)
    p = _horner(_LOG_C, z, nonneg_z=True)
    r = _mul_nonneg(p, s)
    return 2.0 * r[0], 2.0 * r[1]


def _log_reduce(x):
    """``x = 2^e m`` and ``s = (m - 1)/(m + 1)`` (an interval), ``log x = e ln2 + 2 atanh(s)``."""
    xs = select((x > 0) & (x < INF), x, 1.0)
    m, e = _split_exponent(xs)
    num = m - 1.0  # exact: m ∈ [0.7, 1.42] (Sterbenz)
    one = jnp.ones_like(m)
    den = add_bounds(m, m, one, one)
    return e, _div((num, num), den)


def _log_finish(x, e, lm):
    """``log x = e ln2 + lm`` (``lm`` the series' ``log m``), with the special values."""
    # e ln2 = e c1 + e c2 + e [c3]: e c1 and e c2 are exact (|e| <= 1024, 31-bit parts);
    # add the small parts first so that only the last sum rounds at full magnitude.
    ec1 = e * _L2_1
    small = _add(
        _mul((e, e), (jnp.full_like(e, _L2_2), jnp.full_like(e, _L2_2))),
        _mul((e, e), (jnp.full_like(e, _L2_3[0]), jnp.full_like(e, _L2_3[1]))),
    )
    rest = _add(small, lm)
    rest = (select(e == 0, lm[0], rest[0]), select(e == 0, lm[1], rest[1]))
    lo, hi = add_bounds(ec1, ec1, rest[0], rest[1])
    exact_zero = x == 1.0
    lo = select(exact_zero, 0.0, lo)
    hi = select(exact_zero, 0.0, hi)
    lo = select(x == INF, MAX, select(x == 0, -INF, lo))
    hi = select(x == INF, INF, select(x == 0, -MAX, hi))
    return lo, hi


def _log_point(x):
    """Enclosure of ``log(x)`` for doubles ``x > 0`` (``+inf`` -> ``[MAX, inf]``)."""
    e, s = _log_reduce(x)
    return _log_finish(x, e, _log_series(s))


def _trig_reduce(x, tight: bool = True):
    """``x = k π/2 + r``: integer-valued float ``k`` and an interval ``r``, ``|r| <~ π/4``.

    ``k c1`` and ``k c2`` are exact for ``|k| < 2^22`` and the first subtraction
    is exact by Sterbenz's lemma there; every step is nonetheless rounded out
    unless :func:`add_bounds` / :func:`mul_bounds` prove it exact, so the
    enclosure stays valid (only wider) beyond.
    """
    xc = select(jnp.abs(x) <= _TRIG_LIMIT, x, 0.0)
    k = jnp.round(xc * _TWO_OVER_PI)
    if tight:  # exact steps proved exact

        def times_k(c):
            return mul_bounds(k, k, jnp.full_like(k, c[0]), jnp.full_like(k, c[1]))

        def minus(r, t):
            return add_bounds(r[0], r[1], -t[1], -t[0])
    else:  # every step widened instead (see ``sincos``)

        def times_k(c):  # k is an exact point, [c] finite: two products
            a, b = k * c[0], k * c[1]
            return down(jnp.minimum(a, b)), up(jnp.maximum(a, b))

        minus = _sub
    r = minus(minus((xc, xc), times_k((_HP1, _HP1))), times_k((_HP2, _HP2)))
    return k, minus(r, times_k(_HP3))


def _sincos_reduced(k, r, shift):
    """Enclosure of ``sin(x + shift π/2)`` for ``x = k π/2 + r`` (one polynomial per element)."""
    q = jnp.mod(k + shift, 4.0)
    use_sin = (q == 0) | (q == 2)
    z = _sqr_thin(r)
    p = _horner(_COS_C, z, nonneg_z=True, choose=use_sin, alt=_SIN_C)
    s = _mul_nonneg(p, r)  # p ≈ 1 > 0
    lo = select(use_sin, s[0], p[0])
    hi = select(use_sin, s[1], p[1])
    negate = q >= 2
    lo, hi = select(negate, -hi, lo), select(negate, -lo, hi)
    return jnp.clip(lo, -1.0, 1.0), jnp.clip(hi, -1.0, 1.0)


def _join(*arrays):
    """Arrays of one shape as one array, along the first axis (0-d ones stacked): a point
    kernel evaluated once on it evaluates every part, elementwise, so with the same bits
    as part by part, in a program a fraction of the size (see :func:`_stacked`)."""
    if jnp.ndim(arrays[0]) == 0:
        return jnp.stack(arrays)
    return jnp.concatenate(arrays, axis=0)


def _parts(joined, like, count: int):
    """The ``count`` parts of :func:`_join`'s result, each of ``like``'s shape, in order."""
    if jnp.ndim(like) == 0:
        return [joined[i] for i in range(count)]
    m = jnp.shape(like)[0]
    return [joined[i * m : (i + 1) * m] for i in range(count)]


def _stacked(point_fn, x: Interval):
    """Run a point enclosure on both end points, as one evaluation on the two joined
    (:func:`_join`): ``((lo, hi) at x.lo, (lo, hi) at x.hi)``.

    One copy of the kernel in the program instead of two. Measured on this project's
    2-core machine (classic emitters, 64 elements): ``atan`` 1,624 StableHLO lines
    instead of 3,209 and a compile of 0.43 s instead of 0.87 s, ``tanh`` 1,470 against
    2,901 lines, the same run time and bit-identical bounds at 64 and 4,096 elements.
    (The bounds stacked on a new leading axis, ``(2, n)``, had made XLA CPU fuse the
    kernel badly: about 7 times slower, measured in an earlier version; concatenated
    on the existing axis they are one longer vector.)
    """
    a, b = jnp.broadcast_arrays(x.lo, x.hi)
    lo, hi = point_fn(_join(a, b))
    (alo, blo), (ahi, bhi) = _parts(lo, a, 2), _parts(hi, a, 2)
    return (alo, ahi), (blo, bhi)


def _index_range(x: Interval, tight: bool = True):
    """Integers ``j`` with possibly ``x.lo <= j π/2 <= x.hi``: ``(reduction, J_lo, J_hi,
    like)``, the reduction ``(k, [r])`` of both end points joined (:func:`_join`), and
    ``like`` an end point (the shape of the parts)."""
    lo, hi = jnp.broadcast_arrays(x.lo, x.hi)
    k, r = _trig_reduce(_join(lo, hi), tight)
    (ka, kb), (ra_lo, _), (_, rb_hi) = _parts(k, lo, 2), _parts(r[0], lo, 2), _parts(r[1], lo, 2)
    j_lo = ka + (ra_lo > 0)
    j_hi = kb - (rb_hi < 0)
    return (k, r), j_lo, j_hi, lo


def _shifted_end_values(reduced, shifts) -> dict:
    """``sin(x + s π/2)`` enclosed at both end points of ``[x]`` for each ``s`` in
    ``shifts``, by one polynomial evaluation on every case joined (:func:`_join`):
    ``{s: ((lo, hi) at x.lo, (lo, hi) at x.hi)}``. ``sincos`` and ``tan`` need four
    cases: one copy of the kernel in the program instead of four."""
    (k, r), _, _, like = reduced
    c = len(shifts)
    shift = _join(*[jnp.full(k.shape, float(s)) for s in shifts])
    lo, hi = _sincos_reduced(_join(*[k] * c), (_join(*[r[0]] * c), _join(*[r[1]] * c)), shift)
    los, his = _parts(lo, like, 2 * c), _parts(hi, like, 2 * c)
    return {s: ((los[2 * i], his[2 * i]), (los[2 * i + 1], his[2 * i + 1])) for i, s in enumerate(shifts)}


def _contains_residue(j_lo, j_hi, residue):
    """Whether some integer ``j ∈ [j_lo, j_hi]`` has ``j ≡ residue (mod 4)``."""
    first = j_lo + jnp.mod(residue - j_lo, 4.0)
    return first <= j_hi


def _sin_shifted(x: Interval, shift: int, reduced=None, values=None) -> Interval:
    """``sin([x] + shift π/2)`` (``reduced``: :func:`_index_range` of ``x``, and
    ``values``: :func:`_shifted_end_values` for ``shift``, if known)."""
    reduced = _index_range(x) if reduced is None else reduced
    _, j_lo, j_hi, _ = reduced
    a, b = (_shifted_end_values(reduced, (shift,)) if values is None else values)[shift]
    lo = jnp.minimum(a[0], b[0])
    hi = jnp.maximum(a[1], b[1])
    # g(x) = sin(x + shift π/2) has its maxima at j π/2 with j + shift ≡ 1 (mod 4)
    has_max = _contains_residue(j_lo, j_hi, float((1 - shift) % 4))
    has_min = _contains_residue(j_lo, j_hi, float((3 - shift) % 4))
    hi = select(has_max, 1.0, hi)
    lo = select(has_min, -1.0, lo)
    too_big = ~((jnp.abs(x.lo) <= _TRIG_LIMIT) & (jnp.abs(x.hi) <= _TRIG_LIMIT))
    lo = select(too_big, -1.0, lo)
    hi = select(too_big, 1.0, hi)
    return _with_empty(Interval._raw(lo, hi), x)


def _atan_point(x):
    """Enclosure of ``atan(x)`` for every double ``x``.

    ``|x| > 1``: ``π/2 - atan(1/|x|)``. Then with ``c = j/16`` nearest to
    ``y ∈ [0, 1]``: ``atan y = atan(c) + atan(u)``, ``u = (y - c)/(1 + y c)``,
    ``|u| <= 1/32``, with ``atan(c)`` from a 36-digit table.
    """
    ax = jnp.abs(x)
    big = ax > 1.0
    y0 = select(big, 1.0 / select(big, ax, 1.0), ax)
    y = (select(big, jnp.maximum(down(y0), 0.0), y0), select(big, up(y0), y0))
    y = (select(ax == INF, 0.0, y[0]), select(ax == INF, 0.0, y[1]))
    j = jnp.round(16.0 * y0)
    j = select(ax == INF, 0.0, jnp.clip(j, 0.0, 16.0))
    c = j * 0.0625
    num = add_bounds(y[0], y[1], -c, -c)
    yc = mul_bounds(y[0], y[1], c, c)
    den = add_bounds(yc[0], yc[1], jnp.ones_like(c), jnp.ones_like(c))
    u = _div(num, den)
    u = (select(j == 0, y[0], u[0]), select(j == 0, y[1], u[1]))
    z = _sqr_thin(u)
    p = _horner(_ATAN_C, z, nonneg_z=True)
    a = _mul_nonneg(p, u)
    ji = j.astype(jnp.int32)
    t = (jnp.asarray(_ATAN_TABLE[0])[ji], jnp.asarray(_ATAN_TABLE[1])[ji])
    a = (select(j == 0, a[0], down(t[0] + a[0])), select(j == 0, a[1], up(t[1] + a[1])))
    hp = (jnp.full_like(ax, HALF_PI[0]), jnp.full_like(ax, HALF_PI[1]))
    comp = _sub(hp, a)
    lo = select(big, comp[0], a[0])
    hi = select(big, comp[1], a[1])
    tiny = ax <= _ATAN_TINY
    lo = select(tiny, jnp.maximum(down(ax), 0.0), lo)
    hi = select(tiny, ax, hi)
    lo = jnp.maximum(lo, 0.0)
    hi = jnp.minimum(hi, HALF_PI[1])
    neg = x < 0
    return select(neg, -hi, lo), select(neg, -lo, hi)


def _tanh_point(x):
    """``tanh|x| = E/(E+2)`` with ``E = expm1(2|x|)`` near 0, ``1 - 2/(E+2)`` beyond
    (both forms are free of cancellation where used)."""
    ax = jnp.minimum(jnp.abs(x), 40.0)
    two = (jnp.full_like(ax, 2.0), jnp.full_like(ax, 2.0))
    e = _expm1_point(2.0 * ax)
    e2 = _add(e, two)
    near = _div(e, e2)
    far = _sub((jnp.ones_like(ax),) * 2, _div(two, e2))
    small = ax < 0.55
    lo = jnp.clip(select(small, near[0], far[0]), 0.0, 1.0)
    hi = jnp.clip(select(small, near[1], far[1]), 0.0, 1.0)
    neg = x < 0
    return select(neg, -hi, lo), select(neg, -lo, hi)


_SINH_CLAMP = 709.0  # expm1 below this does not overflow


def _sinh_point(x):
    """``sinh|x| = (E + E/(E+1))/2``, ``E = expm1(|x|)``: two non-negative terms."""
    ax = jnp.abs(x)
    a = jnp.minimum(ax, _SINH_CLAMP)
    e = _expm1_point(a)
    one = (jnp.ones_like(a),) * 2
    s = _add(e, _div(e, _add(e, one)))
    lo = jnp.maximum(s[0] * 0.5, 0.0)  # halving is exact (no underflow: s >= |x| or 0)
    hi = select(ax > _SINH_CLAMP, INF, s[1] * 0.5)
    neg = x < 0
    return select(neg, -hi, lo), select(neg, -lo, hi)


def _cosh_point(ax):
    """``cosh(ax) = (e + 1/e)/2``, ``e = exp(ax)``, for ``ax >= 0``: two positive terms."""
    a = jnp.minimum(ax, _SINH_CLAMP)
    e = _exp_point(a)
    one = (jnp.ones_like(a),) * 2
    s = _add(e, _div(one, e))
    lo = jnp.maximum(s[0] * 0.5, 1.0)
    hi = select(ax > _SINH_CLAMP, INF, s[1] * 0.5)
    return lo, hi


def _asin_point(x):
    """``asin`` at ``x ∈ [-1, 1]``: ``atan(x / sqrt((1-x)(1+x)))``."""
    one_minus = (down(1.0 - x), up(1.0 - x))
    one_plus = (down(1.0 + x), up(1.0 + x))
    rt = _sqrt_pair(_mul(one_minus, one_plus))
    inner = (select(jnp.abs(x) < 1, x, 0.0),) * 2
    q = _div(inner, (select(jnp.abs(x) < 1, rt[0], 1.0), select(jnp.abs(x) < 1, rt[1], 1.0)))
    lo, hi = _atan_point(q[0])[0], _atan_point(q[1])[1]
    end = jnp.abs(x) == 1
    lo = select(end, select(x > 0, HALF_PI[0], -HALF_PI[1]), lo)
    hi = select(end, select(x > 0, HALF_PI[1], -HALF_PI[0]), hi)
    return lo, hi


def _acos_point(x):
    """``acos`` at ``x ∈ [-1, 1]``: ``2 atan(sqrt((1-x)/(1+x)))``, ``acos(-1) = π``."""
    one_minus = (down(1.0 - x), up(1.0 - x))
    one_plus = (down(1.0 + x), up(1.0 + x))
    ok = x > -1
    q = _div(one_minus, (select(ok, one_plus[0], 1.0), select(ok, one_plus[1], 1.0)))
    rt = _sqrt_pair(q)
    lo, hi = 2.0 * _atan_point(rt[0])[0], 2.0 * _atan_point(rt[1])[1]
    lo = select(ok, jnp.maximum(lo, 0.0), PI[0])
    hi = select(ok, jnp.minimum(hi, PI[1]), PI[1])
    lo = select(x == 1, 0.0, lo)
    hi = select(x == 1, 0.0, hi)
    return lo, hi


def _log1p_point(v):
    """Enclosure of ``log(1 + v)`` for doubles ``v >= -1``: ``2 atanh(v/(2+v))`` near 0 (no
    cancellation), else ``log`` of ``1 + v`` rounded outward (its lower bound at ``down(1 + v)``,
    its upper one at ``up(1 + v)``). The three series, joined, are one polynomial evaluation
    (one copy of the kernel; the same bits as three)."""
    small = (v >= -0.29) & (v <= 0.41)
    vs = select(small, v, 0.0)
    den = (down(2.0 + vs), up(2.0 + vs))
    s = _div((vs, vs), den)
    one_plus = select(small, 2.0, v)
    a, b = jnp.maximum(down(1.0 + one_plus), 0.0), up(1.0 + one_plus)
    e, t = _log_reduce(_join(a, b))
    series = _log_series((_join(s[0], t[0]), _join(s[1], t[1])))
    near_lo, lo_a, _ = _parts(series[0], v, 3)
    near_hi, _, hi_b = _parts(series[1], v, 3)
    e_a, e_b = _parts(e, v, 2)
    lo1 = _log_finish(a, e_a, (lo_a, _parts(series[1], v, 3)[1]))[0]
    hi1 = _log_finish(b, e_b, (_parts(series[0], v, 3)[2], hi_b))[1]
    lo = select(small, near_lo, lo1)
    hi = select(small, near_hi, hi1)
    lo = select(v == -1, -INF, lo)
    lo = select(v == 0, 0.0, lo)
    hi = select(v == 0, 0.0, hi)
    return lo, hi


def _exp_minus_square(ax):
    """``e^{-x²}`` enclosed for ``ax = |x| ∈ [0, 27]``, with ``x²`` held exactly: ``ax = a + b``,
    ``a`` the leading 26 bits (by bits), ``b = ax - a`` (exact, at most 27 bits), so ``a²`` and
    ``2ab`` are exact doubles and only ``b² < 2^-50 x²`` is rounded. Then ``e^{-a²}`` with the
    low part ``-(2ab + b²)`` (``|2ab + b²| < 2^-24 x² < 2^-10``) added after exp's reduction: no
    rounding of the argument (``x²`` rounded outward to doubles would cost about ``x² 2^-51`` of
    relative width, hundreds of ulps at ``x = 25``). Below ``2^-20`` the argument is ``[x²]`` as
    the low part."""
    small = ax < 2.0**-20
    bits = lax.bitcast_convert_type(ax, jnp.int64)
    a = lax.bitcast_convert_type(bits & ~((1 << 27) - 1), jnp.float64)
    b = ax - a
    a2 = a * a  # exact: 52 bits, normal (ax >= 2^-20)
    ab2 = (2.0 * a) * b  # exact: 26 + 27 bits, normal or 0
    bb = _sqr_thin((b, b))
    low = (down_finite(-ab2 - bb[1]), up_finite(-ab2 - bb[0]))
    z = _sqr_thin((ax, ax))
    low = (select(small, -z[1], low[0]), select(small, -z[0], low[1]))
    lo, hi = _exp_family_point(select(small, 0.0, -a2), False, low)
    return jnp.maximum(lo, 0.0), hi


def _erfc_fraction(ax):
    """``r_0`` of the continued fraction of ``erfc`` (see ``_ERF_CF_N``) for ``ax >= 1``."""
    two_x = 2.0 * ax  # exact (ax <= 27)
    start = (jnp.zeros_like(ax), up(0.5 / ax))  # r_{N-1} ∈ (0, 1/(2x)]

    def body(j, r):
        k = 2.0 * (_ERF_CF_N - 1 - j).astype(jnp.float64)  # r_{n-1} = 1/(2x + 2n r_n), 2n = k
        den_lo = down_finite(two_x + down_finite(k * r[0]))
        den_hi = up_finite(two_x + up_finite(k * r[1]))
        return jnp.maximum(down_finite(1.0 / den_hi), 0.0), up_finite(1.0 / den_lo)

    return batched_fori_loop(0, _ERF_CF_N - 1, body, start, like=ax)


def _erf_parts(x):
    """``(erf|x|, erfc|x|)`` enclosed at every double ``x``: the series for ``|x| < 1`` (its
    ``erfc`` as ``1 - erf``), the continued fraction of ``erfc`` for ``1 <= |x| < 27`` (its
    ``erf`` as ``1 - erfc``, used below 6), and the tails' bounds beyond (``erf`` in
    ``[1 - 2^-53, 1]`` from 6 on, ``erfc`` in ``[0, 2^-1022]`` from 27 on)."""
    ax = jnp.abs(x)
    series = ax < _ERF_SERIES_MAX
    a_s = select(series, ax, 0.0)
    a_f = jnp.clip(ax, _ERF_SERIES_MAX, _ERFC_ZERO)
    z = _sqr_thin((a_s, a_s))
    p = _horner(_ERF_C, (-z[1], -z[0]), nonneg_z=False)
    near = _mul_nonneg((a_s, a_s), p)  # erf; exact 0 at x = 0
    c = (jnp.full_like(ax, TWO_OVER_SQRT_PI[0]), jnp.full_like(ax, TWO_OVER_SQRT_PI[1]))
    far = _mul_nonneg(_mul_nonneg(c, _exp_minus_square(a_f)), _erfc_fraction(a_f))  # erfc
    one = (jnp.ones_like(ax),) * 2
    erf_far, erfc_near = _sub(one, far), _sub(one, near)
    erf_lo = select(series, near[0], erf_far[0])
    erf_hi = select(series, near[1], erf_far[1])
    erfc_lo = select(series, erfc_near[0], far[0])
    erfc_hi = select(series, erfc_near[1], far[1])
    erf_lo = select(ax >= _ERF_ONE, _ERF_ONE_LO, jnp.clip(erf_lo, 0.0, 1.0))
    erf_hi = select(ax >= _ERF_ONE, 1.0, jnp.clip(erf_hi, 0.0, 1.0))
    erfc_lo = select(ax >= _ERFC_ZERO, 0.0, jnp.clip(erfc_lo, 0.0, 1.0))
    erfc_hi = select(ax >= _ERFC_ZERO, TINY, jnp.clip(erfc_hi, 0.0, 1.0))
    return (erf_lo, erf_hi), (erfc_lo, erfc_hi)


def _erf_point(x):
    """``erf`` at every double ``x``: odd, from :func:`_erf_parts`."""
    lo, hi = _erf_parts(x)[0]
    neg = x < 0
    return select(neg, -hi, lo), select(neg, -lo, hi)


def _erfc_point(x):
    """``erfc`` at every double ``x``: ``erfc|x|`` for ``x >= 0``, ``1 + erf|x|`` below."""
    (elo, ehi), (clo, chi) = _erf_parts(x)
    neg = x < 0
    lo = select(neg, down(1.0 + elo), clo)
    hi = select(neg, jnp.minimum(up(1.0 + ehi), 2.0), chi)
    return select(x == 0, 1.0, lo), select(x == 0, 1.0, hi)


def _cube_up(y):
    """A double ``>= y³`` (``y ∈ [1, 2]``: no overflow, no underflow)."""
    return up_finite(up_finite(y * y) * y)


def _cube_down(y):
    return down_finite(down_finite(y * y) * y)


def _cbrt_reduced(m, candidate):
    """``cbrt(m)`` enclosed for ``m ∈ [1, 8)``: ``candidate(m)`` (XLA's ``cbrt``) is only a
    guess. A lower bound ``l`` is proved by ``l³ <= up(up(l l) l) <= m``, an upper bound ``h``
    by ``h³ >= down(down(h h) h) >= m`` (cubing is increasing): the guess moved out by 1 to 4
    ulps (the cube's rounding costs up to about 3 ulps of ``m``, 1 of the root), else by a
    relative ``2^-40``, else the sure ``1 <= cbrt(m) < 2``. A root that is exact,
    ``y · y · y = m`` decided on the bits (:func:`product_equals`, never a floating product,
    which XLA may rewrite), is returned as the point it is."""
    y = jnp.clip(candidate(m), 1.0, 2.0)

    def candidates(step, far):
        out = [step(y)]
        for _ in range(3):
            out.append(step(out[-1]))
        return out + [step(far)]

    lo = jnp.ones_like(m)
    for c in reversed(candidates(down_finite, y * (1.0 - 2.0**-40))):  # the closest proved one wins
        lo = select(_cube_up(c) <= m, jnp.maximum(c, 1.0), lo)
    hi = jnp.full_like(m, 2.0)
    for c in reversed(candidates(up_finite, y * (1.0 + 2.0**-40))):
        hi = select(_cube_down(c) >= m, jnp.minimum(c, 2.0), hi)
    sq = y * y
    exact = product_equals(y, y, sq) & product_equals(sq, y, m)
    return select(exact, y, lo), select(exact, y, hi)


def _cbrt_point(x, candidate=None):
    """``cbrt`` at every double ``x`` (odd): ``|x| = m 2^{3k}`` with ``m ∈ [1, 8)`` (exact, by
    bits), ``cbrt|x| = cbrt(m) 2^k`` (an exact scaling, ``|k| <= 341``)."""
    candidate = jnp.cbrt if candidate is None else candidate
    ax = jnp.abs(x)
    normal = (ax > 0) & (ax < INF)
    xs = select(normal, ax, 1.0)
    bits = lax.bitcast_convert_type(xs, jnp.int64)
    e = ((bits >> 52) & 0x7FF) - 1023  # xs = 1.f 2^e
    k = jnp.floor_divide(e, 3)
    m = lax.bitcast_convert_type((bits & ((1 << 52) - 1)) | ((e - 3 * k + 1023) << 52), jnp.float64)
    lo, hi = _cbrt_reduced(m, candidate)
    s = _pow2(k.astype(jnp.float64))
    lo, hi = lo * s, hi * s  # exact: powers of two, normal results
    lo = select(ax == 0, 0.0, select(ax == INF, MAX, lo))
    hi = select(ax == 0, 0.0, select(ax == INF, INF, hi))
    neg = x < 0
    return select(neg, -hi, lo), select(neg, -lo, hi)


_ASINH_BIG = 2.0**60  # beyond: asinh x ∈ [log 2x, log 2x + 1/(4x²)], acosh x ∈ [log 2x - 1/x², log 2x]
_LN32 = _enclose_between(5 * _LN2_Q, 5 * (_LN2_Q + _ULP80))  # log 32


def _log_twice_from_log1p(v, big):
    """``log1p`` bounds ``v`` at ``ax/16`` (exact, and ``1 + ax/16`` does not overflow) turned
    into bounds of ``log(2 ax)`` where ``big`` (``ax >= 2^60``): ``log(ax/16) ∈
    [log1p(ax/16) - 16/ax, log1p(ax/16)]``, ``16/ax <= 2^-56``, then ``+ log 32``; the sums
    rounded outward and the lower bound moved down one ulp more (at least 2^-47, as
    ``log(2 ax) >= 42``), which covers ``16/ax`` and acosh's correction (below 2^-120)."""
    lo = down(down(v[0] + _LN32[0]))
    hi = up(v[1] + _LN32[1])
    return select(big, lo, v[0]), select(big, hi, v[1])


def _asinh_point(x):
    """``asinh|x| = log1p(|x| + x²/(1 + √(1 + x²)))`` (no cancellation), ``log(2|x|)`` plus
    ``[0, 1/(4x²)]`` for ``|x| >= 2^60``; odd. One ``log1p`` evaluation for both bounds."""
    ax = jnp.abs(x)
    big = ax >= _ASINH_BIG
    a = select(big, 1.0, ax)
    one = (jnp.ones_like(a),) * 2
    s = _sqr_thin((a, a))
    d = _add(_sqrt_pair(_add(s, one)), one)
    w = _add((a, a), _div(s, d))
    w = (select(a == 0, 0.0, jnp.maximum(w[0], 0.0)), select(a == 0, 0.0, w[1]))
    w = (select(big, ax * 0.0625, w[0]), select(big, ax * 0.0625, w[1]))
    v = _log1p_point(_join(w[0], w[1]))
    (lo, _), (_, hi) = _parts(v[0], a, 2), _parts(v[1], a, 2)
    lo, hi = _log_twice_from_log1p((lo, hi), big)
    lo = jnp.maximum(lo, 0.0)
    neg = x < 0
    return select(neg, -hi, lo), select(neg, -lo, hi)


def _acosh_point(x):
    """``acosh`` at ``x >= 1``: ``log1p(t + √(t (x + 1)))``, ``t = x - 1`` (exact for ``x <= 2``),
    ``log(2x)`` less ``[0, 1/x²]`` for ``x >= 2^60``."""
    big = x >= _ASINH_BIG
    a = select(big, 1.0, jnp.maximum(x, 1.0))
    t = (jnp.maximum(down(a - 1.0), 0.0), up(a - 1.0))
    t = (select(a <= 2.0, a - 1.0, t[0]), select(a <= 2.0, a - 1.0, t[1]))  # Sterbenz: exact
    one = (jnp.ones_like(a),) * 2
    root = _sqrt_pair(_mul_nonneg(t, _add((a, a), one)))
    w = _add(t, root)
    w = (select(a == 1, 0.0, w[0]), select(a == 1, 0.0, w[1]))
    w = (select(big, x * 0.0625, w[0]), select(big, x * 0.0625, w[1]))
    v = _log1p_point(_join(w[0], w[1]))
    (lo, _), (_, hi) = _parts(v[0], a, 2), _parts(v[1], a, 2)
    lo, hi = _log_twice_from_log1p((lo, hi), big)
    return jnp.maximum(lo, 0.0), hi


def _atanh_point(x):
    """``atanh`` at ``x ∈ [-1, 1]``: ``log1p(2|x| / (1 - |x|)) / 2`` (``1 - |x|`` exact for
    ``|x| >= 1/2``, Sterbenz), ``±inf`` at ``±1``; odd."""
    ax = jnp.minimum(jnp.abs(x), 1.0)
    inner = ax < 1.0
    a = select(inner, ax, 0.5)
    den = (down(1.0 - a), up(1.0 - a))
    den = (select(a >= 0.5, 1.0 - a, den[0]), select(a >= 0.5, 1.0 - a, den[1]))
    q = _div((2.0 * a, 2.0 * a), den)  # 2a exact
    q = (select(a == 0, 0.0, q[0]), select(a == 0, 0.0, q[1]))
    v = _log1p_point(_join(q[0], q[1]))
    (lo, _), (_, hi) = _parts(v[0], a, 2), _parts(v[1], a, 2)
    # halving: exact, or a flushed subnormal (then below 2^-1022, which bounds it above)
    lo, hi = jnp.maximum(lo * 0.5, 0.0), select(a == 0, 0.0, jnp.maximum(hi * 0.5, TINY))
    lo = select(inner, lo, MAX)
    hi = select(inner, hi, INF)
    neg = x < 0
    return select(neg, -hi, lo), select(neg, -lo, hi)


# --- public interval functions ------------------------------------------------------


def _increasing(point_fn, x) -> Interval:
    x = as_interval(x)
    (alo, _), (_, bhi) = _stacked(point_fn, x)
    return _with_empty(Interval._raw(alo, bhi), x)


def _restrict(x: Interval, lo, hi) -> Interval:
    return intersect(x, Interval._raw(jnp.full(x.shape, lo), jnp.full(x.shape, hi)))


@compiled_on_intervals(1)
def exp(x) -> Interval:
    """``exp([x])``: increasing; ``exp([-inf, 0]) = [0, 1]``."""
    return _increasing(_exp_point, x)


@compiled_on_intervals(1)
def expm1(x) -> Interval:
    """``exp([x]) - 1`` without cancellation near 0."""
    return _increasing(_expm1_point, x)


@compiled_on_intervals(1)
def log(x) -> Interval:
    """``log`` of the part of ``[x]`` in ``(0, +inf]``; ``log([0, 1]) = [-inf, 0]``, ``log([-2,-1]) = ∅``."""
    x = as_interval(x)
    xd = _restrict(x, 0.0, INF)
    xd = _empty_where(xd, xd.hi <= 0)
    return _increasing(_log_point, xd)


def _empty_where(x: Interval, mask) -> Interval:
    """``x`` with the elements where ``mask`` holds replaced by the empty set."""
    return Interval._raw(select(mask, INF, x.lo), select(mask, -INF, x.hi))


@compiled_on_intervals(1)
def log1p(x) -> Interval:
    """``log(1 + [x])`` for the part of ``[x]`` in ``(-1, +inf]``, accurate near 0."""
    x = as_interval(x)
    xd = _restrict(x, -1.0, INF)
    xd = _empty_where(xd, xd.hi <= -1)
    return _increasing(_log1p_point, xd)


@compiled_on_intervals(1)
def sqrt(x) -> Interval:
    """``sqrt`` of the part of ``[x]`` in ``[0, +inf]``: ``sqrt([-2, 4]) = [0, 2]``."""
    x = as_interval(x)
    xd = _empty_where(_restrict(x, 0.0, INF), x.hi < 0)
    s_lo = jnp.sqrt(jnp.maximum(xd.lo, 0.0))
    s_hi = jnp.sqrt(jnp.maximum(xd.hi, 0.0))
    # IEEE sqrt is correctly rounded: one ulp out is a proof, unless s * s == a exactly
    # (decided on the bits, see is_exact_square_root) proves s exact
    lo = select(is_exact_square_root(s_lo, xd.lo), s_lo, jnp.maximum(down(s_lo), 0.0))
    hi = select(is_exact_square_root(s_hi, xd.hi), s_hi, up(s_hi))
    return _with_empty(Interval._raw(lo, hi), xd)


@compiled_on_intervals(1)
def rsqrt(x) -> Interval:
    """``1 / sqrt([x])``."""
    return div(1.0, sqrt(x))


@compiled_on_intervals(1)
def sin(x) -> Interval:
    """``sin([x])``, hull of the image: ``sin([0, 2π/3]) = [0, 1]`` with the 1 exact."""
    return _sin_shifted(as_interval(x), 0)


@compiled_on_intervals(1)
def cos(x) -> Interval:
    """``cos([x]) = sin([x] + π/2)``, shifted exactly in the quadrant index."""
    return _sin_shifted(as_interval(x), 1)


@compiled_on_intervals(1)
def sincos(x, tight: bool = True) -> tuple[Interval, Interval]:
    """``(sin([x]), cos([x]))``, each exactly as :func:`sin` and :func:`cos` return it, from
    one argument reduction (half the work of calling both).

    ``tight=False``: the reduction ``x - k π/2`` widens each of its steps instead of
    proving them exact (about an ulp of ``k π/2`` wider, a smaller program; what the
    compiled kernels use, through ``lift(f, tight=False)``)."""
    x = as_interval(x)
    reduced = _index_range(x, tight)
    values = _shifted_end_values(reduced, (0, 1))
    return _sin_shifted(x, 0, reduced, values), _sin_shifted(x, 1, reduced, values)


@compiled_on_intervals(1)
def tan(x) -> Interval:
    """``tan([x])``: the whole line if ``[x]`` may contain a pole ``(2j+1) π/2``."""
    x = as_interval(x)
    reduced = _index_range(x)
    _, j_lo, j_hi, _ = reduced
    values = _shifted_end_values(reduced, (0, 1))  # sin and cos at both end points
    lo = _div(values[0][0], values[1][0])[0]
    hi = _div(values[0][1], values[1][1])[1]
    pole = _contains_residue(j_lo, j_hi, 1.0) | _contains_residue(j_lo, j_hi, 3.0)
    too_big = ~((jnp.abs(x.lo) <= _TRIG_LIMIT) & (jnp.abs(x.hi) <= _TRIG_LIMIT))
    bad = pole | too_big
    lo = select(bad, -INF, lo)
    hi = select(bad, INF, hi)
    return _with_empty(Interval._raw(lo, hi), x)


@compiled_on_intervals(1)
def atan(x) -> Interval:
    """``atan([x])``, increasing; ``atan([-inf, inf]) = [-π/2, π/2]`` (outward)."""
    return _increasing(_atan_point, x)


@compiled_on_intervals(2)
def atan2(y, x) -> Interval:
    """``atan2([y], [x])``: the angles in ``[-π, π]`` of the points ``(x, y)`` of the box
    (IEEE 1788: ``π`` on the negative x-axis, the origin left out; XLA's value there, 0 or
    ``±π`` by the zeros' signs, lies in ``[-π, π]``, what any box holding the origin gets).

    By the box's position, each operand once in a monotone expression (the hull up to
    rounding): right of the y-axis (``x > 0``) ``atan(y / x)``; above the x-axis
    (``y >= 0``) ``π/2 - atan(x / y)``, below (``y < 0``) ``-π/2 - atan(x / y)``, with the
    extended division for a ``y`` reaching 0; ``y = [0, 0]`` exactly: ``π`` left of the
    origin, ``[0, π]`` across it; a box across the negative x-axis, ``[-π, π]``."""
    y, x = _broadcast(as_interval(y), as_interval(x))
    half = Interval._raw(jnp.full(x.shape, HALF_PI[0]), jnp.full(x.shape, HALF_PI[1]))
    whole = Interval._raw(jnp.full(x.shape, -PI[1]), jnp.full(x.shape, PI[1]))
    right = atan(div(y, x))
    q = atan(div(x, y))
    upper = sub(half, q)
    lower = sub(-half, q)
    on_axis = Interval._raw(  # y = 0: π left of the origin, [0, π] across it (0 at x >= 0)
        jnp.zeros(x.shape), select(x.hi < 0, PI[1], select(x.lo < 0, PI[1], 0.0))
    )
    on_axis = Interval._raw(select(x.hi < 0, PI[0], on_axis.lo), on_axis.hi)
    zero_y = (y.lo == 0) & (y.hi == 0)

    def pick(mask, a, b):
        return Interval._raw(select(mask, a.lo, b.lo), select(mask, a.hi, b.hi))

    out = pick(y.hi < 0, lower, whole)
    out = pick(y.lo >= 0, upper, out)
    out = pick(zero_y, on_axis, out)
    out = pick(x.lo > 0, right, out)
    return _with_empty(intersect(out, whole), y, x)


@compiled_on_intervals(1)
def tanh(x) -> Interval:
    """``tanh([x])``, increasing, within ``[-1, 1]``."""
    return _increasing(_tanh_point, x)


@compiled_on_intervals(1)
def sinh(x) -> Interval:
    return _increasing(_sinh_point, x)


@compiled_on_intervals(1)
def cosh(x) -> Interval:
    """``cosh([x]) = [cosh(mig), cosh(mag)]``."""
    x = as_interval(x)
    m, M = mig_mag_bounds(x.lo, x.hi)
    (lo, _), (_, hi) = _stacked(_cosh_point, Interval._raw(m, M))
    return _with_empty(Interval._raw(lo, hi), x)


@compiled_on_intervals(1)
def asin(x) -> Interval:
    """``asin`` of the part of ``[x]`` in ``[-1, 1]``."""
    return _increasing(_asin_point, _restrict(as_interval(x), -1.0, 1.0))


@compiled_on_intervals(1)
def acos(x) -> Interval:
    """``acos`` of the part of ``[x]`` in ``[-1, 1]`` (decreasing)."""
    x = _restrict(as_interval(x), -1.0, 1.0)
    (_, ahi), (blo, _) = _stacked(_acos_point, x)
    return _with_empty(Interval._raw(blo, ahi), x)


@compiled_on_intervals(1)
def erf(x) -> Interval:
    """``erf([x])``, increasing, within ``[-1, 1]``; ``erf([0, 0]) = [0, 0]``."""
    return _increasing(_erf_point, x)


@compiled_on_intervals(1)
def erfc(x) -> Interval:
    """``erfc([x]) = 1 - erf([x])``, decreasing, within ``[0, 2]``: its own continued fraction
    for ``x >= 2`` (relative accuracy in the tail), ``1 - erf`` below (absolute accuracy there)."""
    x = as_interval(x)
    (_, ahi), (blo, _) = _stacked(_erfc_point, x)
    return _with_empty(Interval._raw(blo, ahi), x)


@compiled_on_intervals(1)
def cbrt(x) -> Interval:
    """``cbrt([x])``, the real cube root (odd, increasing on the whole line)."""
    return _increasing(_cbrt_point, x)


@compiled_on_intervals(1)
def asinh(x) -> Interval:
    """``asinh([x])``, increasing on the whole line."""
    return _increasing(_asinh_point, x)


@compiled_on_intervals(1)
def acosh(x) -> Interval:
    """``acosh`` of the part of ``[x]`` in ``[1, +inf]`` (increasing): ``acosh([0, 2]) =
    [0, acosh 2]``, ``acosh([-1, 0.5]) = ∅``."""
    x = as_interval(x)
    xd = _empty_where(_restrict(x, 1.0, INF), x.hi < 1)
    return _increasing(_acosh_point, xd)


@compiled_on_intervals(1)
def atanh(x) -> Interval:
    """``atanh`` of the part of ``[x]`` in the open ``(-1, 1)`` (increasing):
    ``atanh([0, 1]) = [0, +inf]``, ``atanh([1, 2]) = ∅``."""
    x = as_interval(x)
    xd = _restrict(x, -1.0, 1.0)
    xd = _empty_where(xd, (xd.hi <= -1) | (xd.lo >= 1))
    return _increasing(_atanh_point, xd)


def pow(x, y) -> Interval:
    """``x^y = exp(y log x)`` on ``x >= 0`` (IEEE 1788 ``pow``), for interval ``y``.

    Each variable occurs once, so the interval evaluation is the hull of the
    image up to rounding. A point integer ``y`` (a Python or numpy number, or a concrete
    0-d array, whose value is an integer) is handed to :func:`pown` (which also accepts
    negative ``x``).
    """
    v = as_python_number(y)
    if isinstance(v, int) and not isinstance(v, bool):
        return pown(x, v)
    if isinstance(v, float) and v.is_integer() and builtins.abs(v) < 2**31:
        return pown(x, int(v))
    return _pow_general(x, y)


@compiled_on_intervals(2)
def _pow_general(x, y) -> Interval:
    x = as_interval(x)
    y = as_interval(y)
    x, y = _broadcast(x, y)
    xd = _empty_where(_restrict(x, 0.0, INF), x.hi < 0)
    # log with log(0) = -inf, as the limit needed by pow
    (alo, _), (_, bhi) = _stacked(_log_point, xd)
    lx = Interval._raw(alo, select(xd.hi == 0, -INF, bhi))
    lx = _with_empty(lx, xd)
    z = mul(y, lx)
    out = exp(z)
    zero_only = (xd.hi == 0) & (y.lo <= 0)
    out = Interval._raw(out.lo, select(zero_only & (y.lo < 0), INF, out.hi))
    return _with_empty(out, xd, y)
