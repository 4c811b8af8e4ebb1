"""Outward rounding under XLA's round-to-nearest, flush-to-zero arithmetic.

XLA has no directed rounding modes, and on CPU it runs with FTZ/DAZ set:
subnormal inputs are read as zero and subnormal results are written as zero,
in comparisons too. Everything rigorous in ivjax rests on the three facts
below, written down once here.

1. ``+ - * / sqrt`` are correctly rounded (IEEE 754), so the computed ``r``
   and the exact ``v`` satisfy ``pred(r) <= v <= succ(r)`` whenever ``v`` is
   normal.
2. ``down(r) = r - (|r| * c + 2**-1022)`` with ``c = 2**-53 * (1 + 2**-52)``
   is ``<= pred(r)``, and usually equal to it (a one-ulp widening, without
   ``nextafter``, which compiles very slowly in XLA). Proof for normal
   ``r = ±2**e (1 + f)``, ``ulp = 2**(e-52)``: the computed ``δ = fl(|r| c)``
   satisfies ``δ > ulp/2``: the exact product is
   ``2**(e-53) (1 + f)(1 + 2**-52)``, which exceeds ``2**(e-53)(1 + f)``
   by ``2**(e-105)(1 + f)``, more than the half ulp of ``δ`` that rounding
   may remove (``2**(e-106)``, or ``2**(e-105)`` when ``1 + f`` is close to 2);
   and ``δ < 2 ulp``. So ``r - δ`` lies strictly beyond the midpoint between
   ``r`` and ``pred(r)`` (also at a binade boundary, where the gap below
   ``2**e`` is ``ulp/2``: then it lies below ``pred(r)`` itself), and
   rounding to nearest, being monotone, returns ``pred(r)`` or less: never
   ``r``, never a tie back to ``r``. Adding ``2**-1022`` (smallest normal)
   only increases ``δ``; it covers results whose exact value was subnormal
   and flushed to zero (then ``|v| < 2**-1022``). A difference that is
   itself subnormal is flushed towards zero, still on the correct side for
   ``r > 0``; for ``r <= 0`` the difference has magnitude ``>= 2**-1022``.
   ``up`` is symmetric. An FMA contraction of ``r - |r| c`` by XLA computes
   the exact ``r - |r| c``, for which the same argument holds.
   ``down(+inf)`` would be ``inf - inf = nan``: an overflowed lower bound is
   replaced by the largest finite double, which is below any exact value that
   rounded to ``+inf``. This form compiles fast, unlike ``nextafter``.
3. Subnormal *inputs* are read as zero by XLA, so they must never reach a
   kernel: :func:`sanitize_lo` / :func:`sanitize_hi` round them outward to
   ``0`` or ``+-2**-1022`` with integer bit tests (integer ops are not
   flushed). Values computed inside XLA are never subnormal (FTZ), so only
   user input needs this.

Exactness. Many bounds are exact (``[1,3] - [-1,2] = [-1,4]``); widening them
would lose the exact answers of the report's examples. :func:`sum_is_exact`
and :func:`product_is_exact` decide exactness from the bit patterns of the
operands and the result (no error-free transformations, which XLA may
rewrite), and the callers skip the widening only when the test proves it.
"""

from __future__ import annotations

from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

EPS = 2.0**-53 * (1.0 + 2.0**-52)  # fl(|r| * EPS) is strictly between ulp(r)/2 and 2 ulp(r)
TINY = 2.0**-1022  # smallest positive normal double
MAX = float(np.finfo(np.float64).max)
INF = float("inf")

_MANT_MASK = (1 << 52) - 1
_HIDDEN = 1 << 52


def is_f64(r) -> bool:
    """Whether ``r`` is a float64 JAX array (or tracer)."""
    return isinstance(r, jax.Array) and r.dtype == jnp.float64


def as_f64(r):
    """``r`` as a float64 JAX array. The rounding helpers and the bulk kernels bind
    ``lax`` primitives on it directly: ``jnp``'s functions give the same equations but
    each goes through a ``jit`` of its own while tracing, and these helpers run on every
    bound of every kernel (that Python work was a fifth of an integrator's trace time)."""
    return r if is_f64(r) else jnp.asarray(r, jnp.float64)


def select(cond, a, b):
    """``jnp.where(cond, a, b)`` (broadcasting, dtype promotion) bound as ``lax`` equations.

    ``jnp.where`` is a ``jit`` of its own: while tracing it adds a nested call (its own
    jaxpr, batched and lowered apart) at every use, ~600 in the flight filter kernel.
    With two Python scalars it is ``jnp.where`` (their weak type is kept)."""
    if not isinstance(a, jax.Array) and not isinstance(b, jax.Array):
        return jnp.where(cond, a, b)
    dtype = jnp.result_type(a, b)
    shape = np.broadcast_shapes(np.shape(cond), np.shape(a), np.shape(b))

    def fit(x, dt):
        if not isinstance(x, jax.Array):
            x = np.asarray(x, dt)
        elif x.dtype != dt:
            x = lax.convert_element_type(x, dt)
        if x.shape != shape:
            x = lax.broadcast_in_dim(x, shape, tuple(range(len(shape) - x.ndim, len(shape))))
        return x

    return lax.select(fit(cond, np.bool_), fit(a, dtype), fit(b, dtype))


def _widening(r):
    """``|r| * EPS + TINY``, the widening of facts 1-2 above."""
    return lax.add(lax.mul(lax.abs(r), EPS), TINY)


def down(r):
    """A double ``<= pred(r)``: rigorous lower bound of a round-to-nearest result."""
    r = as_f64(r)
    return lax.select(lax.eq(r, INF), lax.full_like(r, MAX), lax.sub(r, _widening(r)))


def up(r):
    """A double ``>= succ(r)``: rigorous upper bound of a round-to-nearest result."""
    r = as_f64(r)
    return lax.select(lax.eq(r, -INF), lax.full_like(r, -MAX), lax.add(r, _widening(r)))


def down_finite(r):
    """``down`` for values known finite (polynomial internals): no infinity test."""
    r = as_f64(r)
    return lax.sub(r, _widening(r))


def up_finite(r):
    r = as_f64(r)
    return lax.add(r, _widening(r))


def down_unless(r, exact):
    return select(exact, r, down(r))


def up_unless(r, exact):
    return select(exact, r, up(r))


# --- bit-level helpers (integer ops: immune to FTZ/DAZ) -------------------


def _bits(x):
    return lax.bitcast_convert_type(x, jnp.int64)


def _biased_exponent(bits):
    return (bits >> 52) & 0x7FF


def _trailing_zeros(bits):
    """Trailing zeros of the 53-bit significand (hidden bit included) of a normal double."""
    m = (bits & _MANT_MASK) | _HIDDEN
    lowest = m & (-m)
    return 63 - lax.clz(lowest)


def _lsb_exponent(x):
    """Exponent of the lowest set bit of a normal double (``+big`` for zero)."""
    b = _bits(x)
    e = _biased_exponent(b)
    lsb = e - 1075 + _trailing_zeros(b)
    return select(x == 0, 1 << 20, lsb)


def _significant_bits(x):
    b = _bits(x)
    return 53 - _trailing_zeros(b)


def sum_is_exact(a, b, r):
    """Whether the computed ``r = fl(a + b)`` equals the exact sum.

    ``a`` and ``b`` are normal or zero (never subnormal, see module notes).
    The exact sum is a multiple of ``2**min(lsb(a), lsb(b))`` and lies below
    ``2**(e_r + 1)`` where ``e_r`` is the exponent of ``r`` (rounding to nearest
    never lowers the binade), so it has at most 53 bits, hence is
    representable and equals ``r``, when ``min lsb >= e_r - 52``. A zero
    result is exact only for ``a == -b``: otherwise it may be a flushed
    subnormal.
    """
    er = _biased_exponent(_bits(r))
    lsb = jnp.minimum(_lsb_exponent(a), _lsb_exponent(b))
    normal = jnp.isfinite(r) & (er >= 1)
    return select(r == 0, a == -b, normal & (lsb >= er - 1075))


def product_is_exact(a, b, r):
    """Whether the computed ``r = fl(a * b)`` equals the exact product.

    Exact when a factor is zero, or when the significands have at most 53
    significant bits together and the result is a finite double of magnitude
    above ``2**-1021`` (so the exact product was not in the subnormal range).
    """
    zero = (a == 0) | (b == 0)
    fits = _significant_bits(a) + _significant_bits(b) <= 53
    return zero | (fits & jnp.isfinite(r) & (jnp.abs(r) >= 2.0 * TINY))


def product_equals(x, y, z):
    """Whether ``x * y == z`` exactly (the real product), for doubles normal or zero.

    Decided in integers on the bit patterns, never by a floating product: XLA's algebraic
    simplifier may rewrite one (``sqrt(a) * sqrt(a)`` to ``a``, which made every root look
    exact in compiled code: ``sqrt([0.9999, 1 + 2**-52])`` had the upper bound 1, below the
    true root). Write each nonzero value as an odd integer times a power of two,
    ``x = m 2**k``; the odd factor and the exponent of a double are unique, so
    ``x y = z`` iff the signs agree, ``m_x m_y = m_z`` and ``k_x + k_y = k_z``. The odd
    factor of ``z`` has at most 53 bits, so equality needs ``m_x m_y < 2**54``, which
    the test asks first (and which keeps the integer product within int64). A zero
    factor gives ``z == 0``. Infinities and NaN are never equal to a product here.
    """
    bx, by, bz = _bits(x), _bits(y), _bits(z)

    def odd_part(b):
        tz = _trailing_zeros(b)
        return ((b & _MANT_MASK) | _HIDDEN) >> tz, _biased_exponent(b) + tz, 53 - tz

    (mx, kx, nx), (my, ky, ny), (mz, kz, _) = odd_part(bx), odd_part(by), odd_part(bz)
    fits = nx + ny <= 54
    # biased exponents: x = m_x 2**(k_x - 1075)
    same = fits & (select(fits, mx, 0) * select(fits, my, 0) == mz) & (kx + ky - 1075 == kz) & ((bx ^ by ^ bz) >= 0)
    finite = (_biased_exponent(bx) < 0x7FF) & (_biased_exponent(by) < 0x7FF) & (_biased_exponent(bz) < 0x7FF)
    zero = (x == 0) | (y == 0)
    return finite & select(zero, z == 0, (z != 0) & same)


def is_exact_square_root(s, a):
    """Whether ``s = fl(sqrt(a))`` is exact: ``s * s == a`` (:func:`product_equals`)."""
    return product_equals(s, s, a)


def sanitize_lo(x):
    """Round subnormal lower bounds outward (to ``0`` or ``-2**-1022``)."""
    if isinstance(x, np.ndarray) or np.isscalar(x):
        x = np.asarray(x, dtype=np.float64)
        sub = (x != 0) & (np.abs(x) < TINY)
        return np.where(sub, np.where(x > 0, 0.0, -TINY), x)
    b = _bits(x)
    sub = (_biased_exponent(b) == 0) & ((b & _MANT_MASK) != 0)
    return select(sub, select(b < 0, -TINY, 0.0), x)


def sanitize_hi(x):
    """Round subnormal upper bounds outward (to ``0`` or ``+2**-1022``)."""
    if isinstance(x, np.ndarray) or np.isscalar(x):
        x = np.asarray(x, dtype=np.float64)
        sub = (x != 0) & (np.abs(x) < TINY)
        return np.where(sub, np.where(x > 0, TINY, 0.0), x)
    b = _bits(x)
    sub = (_biased_exponent(b) == 0) & ((b & _MANT_MASK) != 0)
    return select(sub, select(b < 0, 0.0, TINY), x)


# --- exact rational constants, rounded outward once at import ------------


def fraction_down(q: Fraction) -> float:
    """Largest double ``<= q`` (Python's int/int division is correctly rounded)."""
    f = q.numerator / q.denominator
    if Fraction(f) > q:
        f = float(np.nextafter(f, -np.inf))
    return f


def fraction_up(q: Fraction) -> float:
    """Smallest double ``>= q``."""
    f = q.numerator / q.denominator
    if Fraction(f) < q:
        f = float(np.nextafter(f, np.inf))
    return f


def enclose_fraction(q: Fraction) -> tuple[float, float]:
    """Outward double enclosure of ``q``, subnormals rounded out (XLA reads them as 0)."""
    return float(sanitize_lo(fraction_down(q))), float(sanitize_hi(fraction_up(q)))
