"""Intervals as JAX pytrees of two float64 arrays, with outward-rounded arithmetic.

An :class:`Interval` ``[x] = [lo, hi]`` holds two float64 arrays of one shape
and stands for the set ``{x : lo <= x <= hi}`` elementwise (a *box* when the
last axis is read as the dimension). The empty set is ``[+inf, -inf]``; the
whole line is ``[-inf, +inf]``. Every operation returns an enclosure of the
exact image of its operands (the inclusion property of the report, §II.2),
rounded outward as explained in :mod:`ivjax._rounding`, with IEEE 1788
semantics for division and for functions evaluated partly outside their
domain (the image of the part inside the domain).

Point operands. A Python float or an array mixed into interval arithmetic is
taken as the *exact* degenerate interval at that double: ``x * 0.1`` means
``x * 0.1000000000000000055511151231257827``, not ``x * 1/10``. To enclose a
decimal exactly, pass a string: ``interval("0.1")`` is the tightest interval
of doubles around 1/10.

Construction checks. ``Interval(lo, hi)`` with concrete arrays raises
``ValueError`` naming the bad elements when a bound is NaN, when
``lo > hi`` (other than the empty encoding), or when the shapes differ.
Under ``jit``/``vmap`` values are abstract and cannot be checked; there a bad
element (NaN or reversed bounds) is replaced by the whole line
``[-inf, +inf]``, so no wrong enclosure can come out of it. Subnormal bounds
are always rounded outward to ``0`` or ``+-2**-1022`` (XLA on CPU reads
subnormals as zero).
"""

from __future__ import annotations

import builtins
from fractions import Fraction
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .cache import as_python_number, compiled_when_eager
from .rounding import (
    INF,
    TINY,
    as_f64,
    down,
    down_finite,
    down_unless,
    enclose_fraction,
    fraction_up,
    product_equals,
    product_is_exact,
    sanitize_hi,
    sanitize_lo,
    select,
    sum_is_exact,
    up,
    up_finite,
    up_unless,
)

__all__ = [
    "Interval",
    "interval",
    "as_interval",
    "empty",
    "entire",
    "width",
    "mid",
    "rad",
    "mag",
    "mig",
    "hull",
    "intersect",
    "is_empty",
    "subset",
    "interior_subset",
    "disjoint",
    "contains",
    "bisect",
    "box_width",
    "volume",
    "stack",
    "concatenate",
    "where",
    "sqr",
    "pown",
    "abs",
    "minimum",
    "maximum",
    "interval_sum",
    # not exported: the bulk kernels' helpers interval_sum_bulk, nan_to_entire and
    # magnitude_sum_upper (the package and its tests import them from ivjax._src.interval)
]


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _describe_bad(mask: np.ndarray, lo: np.ndarray, hi: np.ndarray, limit: int = 5) -> str:
    idx = np.argwhere(mask)
    shown = ", ".join(f"{tuple(int(i) for i in ix)}: [{lo[tuple(ix)]!r}, {hi[tuple(ix)]!r}]" for ix in idx[:limit])
    more = f" (and {len(idx) - limit} more)" if len(idx) > limit else ""
    return f"{len(idx)} element(s) {shown}{more}"


@jax.tree_util.register_pytree_node_class
class Interval:
    """An array of closed real intervals ``[lo, hi]`` (float64), a JAX pytree.

    Args:
        lo, hi: array-likes of one shape (float64 after conversion). ``hi``
            omitted means the degenerate interval ``[lo, lo]``.

    Shapes follow numpy: ``x.shape``, ``x[i]``, broadcasting in arithmetic,
    :func:`stack` / :func:`concatenate` for boxes. Works under ``jit``,
    ``vmap``, ``lax.scan`` (both bounds are leaves).
    """

    __slots__ = ("lo", "hi")
    __array_priority__ = 1000  # numpy defers to our reflected operators

    def __init__(self, lo, hi=None):
        for name, v in (("lo", lo), ("hi", hi)):
            if isinstance(v, (str, bytes)) or (isinstance(v, np.ndarray) and v.dtype.kind in "USO"):
                raise TypeError(
                    f"Interval({name}=...) takes numbers (doubles, used exactly), not strings: "
                    f"{v!r} would be rounded to the nearest double, which may not contain the "
                    f"decimal value. Use ivjax.interval({v!r}) for the tightest enclosure."
                )
        if lo is None:
            raise TypeError("Interval(lo, hi) needs numbers or arrays, got lo=None")
        if hi is None:
            hi = lo
        if _is_concrete(lo) and _is_concrete(hi):
            lo_n = np.asarray(lo, dtype=np.float64)
            hi_n = np.asarray(hi, dtype=np.float64)
            if lo_n.shape != hi_n.shape:
                raise ValueError(
                    f"Interval bounds have mismatched shapes lo{lo_n.shape} and hi{hi_n.shape}; "
                    "broadcast them explicitly first"
                )
            nan = np.isnan(lo_n) | np.isnan(hi_n)
            if nan.any():
                raise ValueError(f"Interval bound is NaN at {_describe_bad(nan, lo_n, hi_n)}")
            emptyenc = (lo_n == INF) & (hi_n == -INF)
            unbounded = ((lo_n == INF) | (hi_n == -INF)) & ~emptyenc & ~(lo_n > hi_n)
            if unbounded.any():
                raise ValueError(
                    "Interval bounds are reals or lo = -inf / hi = +inf: an interval cannot start at +inf or end "
                    f"at -inf (the empty set is written [+inf, -inf]); bad at {_describe_bad(unbounded, lo_n, hi_n)}"
                )
            bad = (lo_n > hi_n) & ~emptyenc
            if bad.any():
                raise ValueError(
                    "Interval needs lo <= hi (the empty set is written [+inf, -inf]); "
                    f"bad at {_describe_bad(bad, lo_n, hi_n)}"
                )
            self.lo = jnp.asarray(sanitize_lo(lo_n))
            self.hi = jnp.asarray(sanitize_hi(hi_n))
        else:
            lo_j = jnp.asarray(lo, dtype=jnp.float64)
            hi_j = jnp.asarray(hi, dtype=jnp.float64)
            if lo_j.shape != hi_j.shape:
                raise ValueError(f"Interval bounds have mismatched shapes lo{lo_j.shape} and hi{hi_j.shape}")
            lo_j, hi_j = sanitize_lo(lo_j), sanitize_hi(hi_j)
            emptyenc = (lo_j == INF) & (hi_j == -INF)
            bad = (jnp.isnan(lo_j) | jnp.isnan(hi_j) | (lo_j > hi_j)) & ~emptyenc
            self.lo = select(bad, -INF, lo_j)
            self.hi = select(bad, INF, hi_j)

    @classmethod
    def _raw(cls, lo, hi) -> Interval:
        """Internal constructor: no checks (bounds produced by ivjax itself)."""
        obj = object.__new__(cls)
        obj.lo = lo
        obj.hi = hi
        return obj

    # --- pytree ---------------------------------------------------------
    def tree_flatten(self):
        return (self.lo, self.hi), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        return cls._raw(*children)

    # --- array protocol -------------------------------------------------
    @property
    def shape(self):
        return jnp.shape(self.lo)

    @property
    def ndim(self):
        return len(self.shape)

    @property
    def size(self):
        return int(np.prod(self.shape))

    @property
    def dtype(self):
        return jnp.float64

    def __len__(self):
        return self.shape[0]

    def __getitem__(self, idx):
        return Interval._raw(self.lo[idx], self.hi[idx])

    def reshape(self, *shape):
        return Interval._raw(
            jnp.reshape(self.lo, shape if len(shape) != 1 else shape[0]),
            jnp.reshape(self.hi, shape if len(shape) != 1 else shape[0]),
        )

    @property
    def T(self):
        return Interval._raw(self.lo.T, self.hi.T)

    def __repr__(self):
        if not (_is_concrete(self.lo) and _is_concrete(self.hi)):
            return f"Interval(shape={self.shape})"
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        if lo.ndim == 0:  # repr(float) round-trips, so outward rounding is visible
            return f"Interval({float(lo)!r}, {float(hi)!r})" if lo <= hi else "Interval(empty)"
        with np.printoptions(floatmode="unique", precision=17):
            return f"Interval(lo={lo!r},\n         hi={hi!r})"

    # --- arithmetic -----------------------------------------------------
    def __neg__(self):
        return Interval._raw(-self.hi, -self.lo)

    def __pos__(self):
        return self

    def __add__(self, other):
        return add(self, other)

    def __radd__(self, other):
        return add(other, self)

    def __sub__(self, other):
        return sub(self, other)

    def __rsub__(self, other):
        return sub(other, self)

    def __mul__(self, other):
        return mul(self, other)

    def __rmul__(self, other):
        return mul(other, self)

    def __truediv__(self, other):
        return div(self, other)

    def __rtruediv__(self, other):
        return div(other, self)

    def __pow__(self, n):
        if isinstance(n, (int, np.integer)) or (isinstance(n, float) and n.is_integer() and -(2**31) < n < 2**31):
            return pown(self, int(n))
        raise TypeError(
            f"Interval ** {n!r}: the operator takes integer powers (IEEE 1788 pown); "
            "use ivjax.pow(x, y) for a real exponent"
        )

    def __abs__(self):
        return abs(self)

    def __and__(self, other):  # set intersection
        return intersect(self, other)

    def __or__(self, other):  # interval hull of the union
        return hull(self, other)

    def __contains__(self, x):
        return bool(jnp.all(contains(self, x)))

    # comparisons are set relations, not order: use subset() etc.
    def __eq__(self, other):
        other = as_interval(other)
        return (self.lo == other.lo) & (self.hi == other.hi)

    __hash__ = None


# --- construction -----------------------------------------------------------


def _enclose_scalar(v) -> tuple[float, float]:
    """Exact or outward double enclosure of a Python number or decimal string."""
    if isinstance(v, str):
        try:
            frac = Fraction(v.strip())
        except ValueError:
            raise ValueError(f"interval: {v!r} is not a decimal number (e.g. '0.1', '-2.5e-3', '1/3')") from None
        try:
            return enclose_fraction(frac)
        except OverflowError:  # beyond the largest double: the enclosure is a ray
            big = float(np.finfo(np.float64).max)
            return (big, INF) if frac > 0 else (-INF, -big)
    if isinstance(v, Fraction):
        return enclose_fraction(v)
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return enclose_fraction(Fraction(int(v)))
    f = float(v)
    return float(sanitize_lo(f)), float(sanitize_hi(f))


def _enclose_array(v) -> tuple[Any, Any]:
    arr = np.asarray(v)
    if arr.dtype.kind in "iu":
        big = np.abs(arr.astype(object)) > 2**53 if arr.size else np.zeros(arr.shape, bool)
        if np.any(big):
            los, his = zip(*(_enclose_scalar(int(x)) for x in arr.ravel())) if arr.size else ((), ())
            return np.reshape(los, arr.shape), np.reshape(his, arr.shape)
    if arr.dtype.kind in "OU":
        pairs = [_enclose_scalar(x) for x in arr.ravel()]
        los = np.array([p[0] for p in pairs]).reshape(arr.shape)
        his = np.array([p[1] for p in pairs]).reshape(arr.shape)
        return los, his
    arr = arr.astype(np.float64)
    return arr, arr


def interval(lo, hi=None) -> Interval:
    """Build an interval, enclosing decimal strings and big integers exactly.

    ``interval(x)`` is the degenerate interval at a double ``x``, or the
    tightest double enclosure of a decimal string / ``Fraction`` / integer
    (``interval("0.1")`` contains 1/10, ``interval(0.1)`` is the double 0.1).
    ``interval(lo, hi)`` takes the lower bound of ``lo``'s enclosure and the
    upper bound of ``hi``'s.
    """
    if isinstance(lo, Interval) and hi is None:
        return lo
    if not _is_concrete(lo) or (hi is not None and not _is_concrete(hi)):
        return Interval(lo, hi)
    hi = lo if hi is None else hi
    if np.ndim(lo) == 0 and np.ndim(hi) == 0 and not isinstance(lo, jax.Array):
        l, _ = _enclose_scalar(lo)
        _, h = _enclose_scalar(hi)
        return Interval(l, h)
    l, _ = _enclose_array(lo)
    _, h = _enclose_array(hi)
    return Interval(l, h)


def as_interval(x) -> Interval:
    """``x`` if it is an :class:`Interval`, else the exact degenerate interval at ``x``."""
    if isinstance(x, Interval):
        return x
    if isinstance(x, (str, Fraction)):
        return interval(x)
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool) and builtins.abs(int(x)) > 2**53:
        return interval(x)
    return Interval(x, x)


def empty(shape=()) -> Interval:
    """The empty set ``[+inf, -inf]`` of the given shape."""
    return Interval._raw(jnp.full(shape, INF), jnp.full(shape, -INF))


def entire(shape=()) -> Interval:
    """The whole real line ``[-inf, +inf]`` of the given shape."""
    return Interval._raw(jnp.full(shape, -INF), jnp.full(shape, INF))


def _broadcast(*xs: Interval) -> list[Interval]:
    shape = jnp.broadcast_shapes(*(x.shape for x in xs))
    return [
        x if x.shape == shape else Interval._raw(jnp.broadcast_to(x.lo, shape), jnp.broadcast_to(x.hi, shape))
        for x in xs
    ]


def _with_empty(result: Interval, *args: Interval) -> Interval:
    """Empty where any argument is empty (empties never leak as NaN or garbage)."""
    e = is_empty(args[0])
    for a in args[1:]:
        e = e | is_empty(a)
    return Interval._raw(select(e, INF, result.lo), select(e, -INF, result.hi))


# --- raw kernels on bounds (no empty handling) ------------------------------


def add_bounds(al, ah, bl, bh):
    lo = al + bl
    hi = ah + bh
    return down_unless(lo, sum_is_exact(al, bl, lo)), up_unless(hi, sum_is_exact(ah, bh, hi))


def _zero_safe_product(a, b):
    # IEEE 1788: 0 * inf contributes 0 (the bound is a limit of real products).
    return select((a == 0) | (b == 0), 0.0, a * b)


def mul_bounds(al, ah, bl, bh):
    """Bounds of ``[al,ah] * [bl,bh]``: the extreme products, each proved exact or widened.

    The lower bound is the smallest computed product; it needs no widening
    only if every product that rounds to it is exact (a product rounding
    strictly above it has an exact value above it, by monotone rounding).
    When no exact product can be negative (signs), the lower bound is also
    clamped at 0, which keeps ``[0, a] * [0, b]`` exactly non-negative.
    """
    p = [_zero_safe_product(x, y) for x, y in ((al, bl), (al, bh), (ah, bl), (ah, bh))]
    ex = [product_is_exact(x, y, q) for (x, y), q in zip(((al, bl), (al, bh), (ah, bl), (ah, bh)), p)]
    lo = jnp.minimum(jnp.minimum(p[0], p[1]), jnp.minimum(p[2], p[3]))
    hi = jnp.maximum(jnp.maximum(p[0], p[1]), jnp.maximum(p[2], p[3]))
    lo_exact = ex[0] | (p[0] != lo)
    hi_exact = ex[0] | (p[0] != hi)
    for q, e in zip(p[1:], ex[1:]):
        lo_exact = lo_exact & (e | (q != lo))
        hi_exact = hi_exact & (e | (q != hi))
    return _clamp_product_sign(down_unless(lo, lo_exact), up_unless(hi, hi_exact), al, ah, bl, bh)


def _clamp_product_sign(lo, hi, al, ah, bl, bh):
    """Where no exact product can be negative (positive), the bound is clamped at 0."""
    can_be_neg = ((al < 0) & (bh > 0)) | ((ah > 0) & (bl < 0))
    can_be_pos = ((al < 0) & (bl < 0)) | ((ah > 0) & (bh > 0))
    return select(can_be_neg, lo, jnp.maximum(lo, 0.0)), select(can_be_pos, hi, jnp.minimum(hi, 0.0))


def mul_bounds_fast(al, ah, bl, bh):
    """``[a] * [b]`` without the exactness proofs of :func:`mul_bounds` (bulk kernels:
    Taylor recurrences, matrix products): always one ulp of widening, far smaller
    programs. Still IEEE 1788 (``0 * inf = 0``) and sign-preserving."""
    p = [_zero_safe_product(x, y) for x, y in ((al, bl), (al, bh), (ah, bl), (ah, bh))]
    lo = down(jnp.minimum(jnp.minimum(p[0], p[1]), jnp.minimum(p[2], p[3])))
    hi = up(jnp.maximum(jnp.maximum(p[0], p[1]), jnp.maximum(p[2], p[3])))
    return _clamp_product_sign(lo, hi, al, ah, bl, bh)


def _quotient_exact(a, b, q):
    """``q = fl(a / b)`` is exact iff ``q * b == a`` exactly, decided on the bit patterns
    (:func:`ivjax._src.rounding.product_equals`: XLA may rewrite ``(a / b) * b`` to ``a``).
    A zero quotient counts as inexact (it may be a flushed subnormal)."""
    return product_equals(q, b, a) & (q != 0)


def _div_down(a, b, prove_exact=True):
    q = a / b
    return down_unless(q, _quotient_exact(a, b, q)) if prove_exact else down(q)


def _div_up(a, b, prove_exact=True):
    q = a / b
    return up_unless(q, _quotient_exact(a, b, q)) if prove_exact else up(q)


def div_bounds(al, ah, bl, bh, prove_exact=True):
    """IEEE 1788 division: the hull of ``{x / y : x in [a], y in [b], y != 0}``.

    Quotients are widened unless ``q * b == a`` proves them exact (with
    ``prove_exact=False``, always widened: the bulk kernels' choice).
    ``[b] = [0, 0]`` gives empty (returned as lo=+inf, hi=-inf).
    """
    pos = bl > 0
    neg = bh < 0
    a_nonneg = al >= 0
    a_nonpos = ah <= 0
    b_zero = (bl == 0) & (bh == 0)
    zb = ~pos & ~neg
    b_lo0 = (bl == 0) & (bh > 0)
    b_hi0 = (bl < 0) & (bh == 0)
    a_neg = ah < 0
    a_pos = al > 0
    # Two quotients in all: the numerator/denominator of each bound by case.
    # 0 not in [b]: the classic sign table. 0 in [b] (one-sided): a ray, e.g.
    # x < 0, [b] = [0, b] -> [-inf, x.hi / b.hi]; x > 0, [b] = [0, b] -> [x.lo / b.hi, inf].
    lo_num = select(zb, select(a_neg, ah, al), select(pos, al, ah))
    lo_den = select(zb, select(a_neg, bl, bh), select(pos, select(a_nonneg, bh, bl), select(a_nonpos, bl, bh)))
    hi_num = select(zb, select(a_neg, ah, al), select(pos, ah, al))
    hi_den = select(zb, select(a_neg, bh, bl), select(pos, select(a_nonpos, bh, bl), select(a_nonneg, bl, bh)))
    lo = _div_down(lo_num, lo_den, prove_exact)
    hi = _div_up(hi_num, hi_den, prove_exact)
    # sign of the quotient is certain in these cases: keep it (x/inf -> 0 exactly)
    nonneg_q = (pos & a_nonneg) | (neg & a_nonpos)
    nonpos_q = (pos & a_nonpos) | (neg & a_nonneg)
    lo = select(nonneg_q, jnp.maximum(lo, 0.0), lo)
    hi = select(nonpos_q, jnp.minimum(hi, 0.0), hi)
    has_lo = (a_neg & b_hi0) | (a_pos & b_lo0)
    has_hi = (a_neg & b_lo0) | (a_pos & b_hi0)
    lo = select(zb & ~has_lo, -INF, lo)
    hi = select(zb & ~has_hi, INF, hi)
    lo = select(b_zero, INF, lo)
    hi = select(b_zero, -INF, hi)
    return lo, hi


# --- public arithmetic --------------------------------------------------------


def compiled_on_intervals(count: int):
    """Decorator: the public interval operation it wraps runs compiled when called eagerly
    (:func:`ivjax._src.cache.compiled_when_eager`), its first ``count`` positional
    arguments taken as intervals first. That conversion runs eagerly, so a bad point
    operand (NaN, a decimal string) is checked or enclosed as by :func:`as_interval`, and
    a Python number becomes an input of the program (one program for every value), not
    a constant compiled into it. The arguments after them are parameters read in Python
    (``pown``'s ``n``, ``sincos``'s ``tight``): static, numpy scalars and concrete 0-d
    arrays made Python numbers first."""

    def prepare(args):
        return (*(as_interval(a) for a in args[:count]), *map(as_python_number, args[count:]))

    return compiled_when_eager(prepare=prepare)


@compiled_on_intervals(2)
def add(x, y) -> Interval:
    """``[x] + [y]``, outward rounded (exact when the bit patterns prove it)."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(*add_bounds(x.lo, x.hi, y.lo, y.hi)), x, y)


@compiled_on_intervals(2)
def sub(x, y) -> Interval:
    """``[x] - [y] = [x.lo - y.hi, x.hi - y.lo]``."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(*add_bounds(x.lo, x.hi, -y.hi, -y.lo)), x, y)


@compiled_on_intervals(2)
def mul(x, y) -> Interval:
    """``[x] * [y]``: hull of the four endpoint products (IEEE 1788: ``0 * inf = 0``)."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(*mul_bounds(x.lo, x.hi, y.lo, y.hi)), x, y)


def mul_fast(x, y) -> Interval:
    """``[x] * [y]`` like :func:`mul`, without proving exact products exact (smaller kernels)."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(*mul_bounds_fast(x.lo, x.hi, y.lo, y.hi)), x, y)


def add_fast(x, y) -> Interval:
    """``[x] + [y]`` always widened by one ulp (no exactness proof): for bulk kernels
    (Taylor recurrences, Lohner algebra), where the proofs cost more than the sum."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(down(x.lo + y.lo), up(x.hi + y.hi)), x, y)


def sub_fast(x, y) -> Interval:
    """``[x] - [y]`` always widened by one ulp (see :func:`add_fast`)."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(down(x.lo - y.hi), up(x.hi - y.lo)), x, y)


def div_fast(x, y) -> Interval:
    """``[x] / [y]`` per IEEE 1788, quotients always widened (see :func:`add_fast`)."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(*div_bounds(x.lo, x.hi, y.lo, y.hi, prove_exact=False)), x, y)


# --- bulk kernels: for finite operands inside the Taylor / Lohner kernels --------------
#
# The Taylor recurrences and the Lohner algebra run hundreds of interval products per
# box-step, where the IEEE 1788 refinements of ``mul`` (``0 * inf = 0``, exactness
# proofs, sign clamps) and the empty-set bookkeeping are most of the operation count
# and do not matter: the operands are finite boxes. The kernels below are rigorous for
# finite operands (each bound is the extreme round-to-nearest result widened by
# ``down_finite``/``up_finite``, see ``_rounding``). With a non-finite operand they
# return an infinite or NaN bound (XLA's min/max propagate NaN), so a caller must check
# the finiteness of what it builds from them and reject the result otherwise: the
# integrator treats a step with any non-finite bound as not proved. Operands are
# Intervals (or a point array ``c`` where named); shapes broadcast as in numpy.


def _operands(*xs):
    """``xs`` as float64 JAX arrays of one shape (numpy broadcasting), for the ``lax``
    bodies of the bulk kernels (see :func:`ivjax._src.rounding.as_f64`). Operands of one
    rank, the kernels' usual case, are broadcast by ``broadcast_in_dim`` (size-1 axes)."""
    xs = [as_f64(x) for x in xs]
    shape = tuple(max(d) for d in zip(*(x.shape for x in xs))) if len({x.ndim for x in xs}) == 1 else None
    if shape is None or any(a not in (1, b) for x in xs for a, b in zip(x.shape, shape)):
        return jnp.broadcast_arrays(*xs)  # other ranks (a scalar constant), or an error
    return [x if x.shape == shape else lax.broadcast_in_dim(x, shape, tuple(range(len(shape)))) for x in xs]


def mul_bulk(x: Interval, y: Interval) -> Interval:
    """``[x] * [y]`` for finite operands (see the note above)."""
    xl, xh, yl, yh = _operands(x.lo, x.hi, y.lo, y.hi)
    p1, p2, p3, p4 = lax.mul(xl, yl), lax.mul(xl, yh), lax.mul(xh, yl), lax.mul(xh, yh)
    lo = lax.min(lax.min(p1, p2), lax.min(p3, p4))
    hi = lax.max(lax.max(p1, p2), lax.max(p3, p4))
    return Interval._raw(down_finite(lo), up_finite(hi))


def scale_bulk(x: Interval, c) -> Interval:
    """``c * [x]`` for a point array ``c`` (exact operand) and a finite ``[x]``: two products."""
    c, xl, xh = _operands(c, x.lo, x.hi)
    a, b = lax.mul(c, xl), lax.mul(c, xh)
    return Interval._raw(down_finite(lax.min(a, b)), up_finite(lax.max(a, b)))


def add_bulk(x: Interval, y: Interval) -> Interval:
    """``[x] + [y]`` for finite operands."""
    xl, xh, yl, yh = _operands(x.lo, x.hi, y.lo, y.hi)
    return Interval._raw(down_finite(lax.add(xl, yl)), up_finite(lax.add(xh, yh)))


def sub_bulk(x: Interval, y: Interval) -> Interval:
    """``[x] - [y]`` for finite operands."""
    xl, xh, yl, yh = _operands(x.lo, x.hi, y.lo, y.hi)
    return Interval._raw(down_finite(lax.sub(xl, yh)), up_finite(lax.sub(xh, yl)))


def div_bulk(x: Interval, y: Interval) -> Interval:
    """``[x] / [y]`` for the bulk kernels: the extreme quotients, widened, and the whole
    line where ``[y]`` contains 0 (the quotient is unbounded there). A non-finite or NaN
    bound is the caller's to reject, as for the other bulk kernels; an infinite end of
    ``[y]`` (not containing 0) gives the right limit ``x / inf = 0``."""
    xl, xh, yl, yh = _operands(x.lo, x.hi, y.lo, y.hi)
    q1, q2, q3, q4 = lax.div(xl, yl), lax.div(xl, yh), lax.div(xh, yl), lax.div(xh, yh)
    lo = lax.min(lax.min(q1, q2), lax.min(q3, q4))
    hi = lax.max(lax.max(q1, q2), lax.max(q3, q4))
    zero_in = lax.bitwise_and(lax.le(yl, 0.0), lax.ge(yh, 0.0))
    return Interval._raw(
        lax.select(zero_in, lax.full_like(lo, -INF), down_finite(lo)),
        lax.select(zero_in, lax.full_like(hi, INF), up_finite(hi)),
    )


def nan_to_entire(r: Interval) -> Interval:
    """``r`` with a NaN lower (upper) bound replaced by ``-inf`` (``+inf``).

    Makes a bulk kernel's result an enclosure whatever its operands: on finite operands
    the kernels are rigorous, and a bound that overflowed to ``±inf`` is still a bound,
    except that widening it gives NaN (``inf - inf``); an infinite operand gives the
    IEEE 1788 result except where a product is ``0 * inf`` or a quotient ``inf / inf``,
    which are NaN and reach the bound (XLA's min/max propagate NaN). An empty operand
    ``[inf, -inf]`` gives the whole line. What ``lift(f, bulk=True)`` uses."""
    return Interval._raw(
        lax.select(lax.ne(r.lo, r.lo), lax.full_like(r.lo, -INF), r.lo),
        lax.select(lax.ne(r.hi, r.hi), lax.full_like(r.hi, INF), r.hi),
    )


def div_by_positive_bulk(x: Interval, c) -> Interval:
    """``[x] / c`` for a point array ``c > 0`` (e.g. the ``1/i`` of the Taylor recurrences)."""
    return Interval._raw(down_finite(x.lo / c), up_finite(x.hi / c))


@compiled_on_intervals(2)
def div(x, y) -> Interval:
    """``[x] / [y]`` per IEEE 1788.

    ``[1,2]/[0,1] = [1, +inf]``, ``[1,2]/[0,0] = empty``,
    ``[-1,1]/[-1,1] = entire``, ``[1,2]/[-1,1] = entire`` (hull of two rays).
    """
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(*div_bounds(x.lo, x.hi, y.lo, y.hi)), x, y)


def neg(x) -> Interval:
    x = as_interval(x)
    return -x


# --- set functions --------------------------------------------------------------


def is_empty(x) -> jax.Array:
    """True where ``[x]`` is the empty set."""
    x = as_interval(x)
    return x.lo > x.hi


@compiled_on_intervals(1)
def width(x) -> jax.Array:
    """``hi - lo`` rounded up (``nan`` for the empty set, as IEEE 1788)."""
    x = as_interval(x)
    w = x.hi - x.lo
    return select(is_empty(x), jnp.nan, up_unless(w, sum_is_exact(x.hi, -x.lo, w)))


@compiled_on_intervals(1)
def mid(x) -> jax.Array:
    """A double inside ``[x]`` near its centre: ``0`` for the whole line, ``+-MAX`` for rays.

    Not an enclosure: a point chosen inside the interval (``lo <= mid <= hi``).
    """
    x = as_interval(x)
    m = 0.5 * x.lo + 0.5 * x.hi
    m = select(x.lo == -INF, select(x.hi == INF, 0.0, -np.finfo(np.float64).max), m)
    m = select((x.hi == INF) & (x.lo > -INF), np.finfo(np.float64).max, m)
    m = jnp.clip(m, x.lo, x.hi)
    return select(is_empty(x), jnp.nan, m)


@compiled_on_intervals(1)
def rad(x) -> jax.Array:
    """Radius: an upper bound of ``max(mid - lo, hi - mid)``."""
    x = as_interval(x)
    m = mid(x)
    a, b = m - x.lo, x.hi - m
    r = jnp.maximum(up_unless(a, sum_is_exact(m, -x.lo, a)), up_unless(b, sum_is_exact(x.hi, -m, b)))
    return select(is_empty(x), jnp.nan, r)


def mig_mag_bounds(lo, hi):
    """``(mig, mag)`` of the interval ``[lo, hi]`` (arrays; no empty-set handling): the
    smallest and largest ``|x|`` over it."""
    m = select((lo <= 0) & (hi >= 0), 0.0, jnp.minimum(jnp.abs(lo), jnp.abs(hi)))
    return m, jnp.maximum(jnp.abs(lo), jnp.abs(hi))


@compiled_on_intervals(1)
def mag(x) -> jax.Array:
    """Magnitude ``max |x|`` over ``[x]``."""
    x = as_interval(x)
    return select(is_empty(x), jnp.nan, mig_mag_bounds(x.lo, x.hi)[1])


@compiled_on_intervals(1)
def mig(x) -> jax.Array:
    """Mignitude ``min |x|`` over ``[x]`` (0 when ``[x]`` contains 0)."""
    x = as_interval(x)
    m = mig_mag_bounds(x.lo, x.hi)[0]
    return select(is_empty(x), jnp.nan, m)


def hull(x, *ys) -> Interval:
    """Smallest interval containing all arguments (empties are neutral)."""
    x = as_interval(x)
    for y in ys:
        x, y = _broadcast(x, as_interval(y))
        x = Interval._raw(jnp.minimum(x.lo, y.lo), jnp.maximum(x.hi, y.hi))
    return x


def _normalize_empty(lo, hi) -> Interval:
    e = lo > hi
    return Interval._raw(select(e, INF, lo), select(e, -INF, hi))


def intersect(x, *ys) -> Interval:
    """Intersection (exact); empty where the arguments are disjoint."""
    x = as_interval(x)
    for y in ys:
        x, y = _broadcast(x, as_interval(y))
        x = _normalize_empty(jnp.maximum(x.lo, y.lo), jnp.minimum(x.hi, y.hi))
    return x


def subset(x, y) -> jax.Array:
    """``[x] ⊆ [y]`` elementwise (the empty set is a subset of everything)."""
    x, y = as_interval(x), as_interval(y)
    return is_empty(x) | ((y.lo <= x.lo) & (x.hi <= y.hi))


def interior_subset(x, y) -> jax.Array:
    """``[x] ⊆ interior([y])`` (infinite ends of ``[y]`` count as open)."""
    x, y = as_interval(x), as_interval(y)
    left = (y.lo < x.lo) | (y.lo == -INF)
    right = (x.hi < y.hi) | (y.hi == INF)
    return is_empty(x) | (left & right)


def disjoint(x, y) -> jax.Array:
    """``[x] ∩ [y] = ∅`` elementwise."""
    x, y = as_interval(x), as_interval(y)
    return is_empty(x) | is_empty(y) | (x.hi < y.lo) | (y.hi < x.lo)


def contains(x, p) -> jax.Array:
    """``p ∈ [x]`` elementwise for points ``p`` (arrays of doubles)."""
    x = as_interval(x)
    return (x.lo <= p) & (p <= x.hi)


def where(cond, x, y) -> Interval:
    """Elementwise choice between two intervals by a point boolean mask."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return Interval._raw(select(cond, x.lo, y.lo), select(cond, x.hi, y.hi))


def stack(xs, axis: int = 0) -> Interval:
    """Stack intervals along a new axis (e.g. components into a box: ``axis=-1``)."""
    xs = [as_interval(x) for x in xs]
    return Interval._raw(jnp.stack([x.lo for x in xs], axis), jnp.stack([x.hi for x in xs], axis))


def concatenate(xs, axis: int = 0) -> Interval:
    xs = [as_interval(x) for x in xs]
    return Interval._raw(jnp.concatenate([x.lo for x in xs], axis), jnp.concatenate([x.hi for x in xs], axis))


# --- boxes (last axis = dimension) --------------------------------------------


def box_width(box) -> jax.Array:
    """Width of a box: its widest side, ``max_i width([x_i])`` over the last axis."""
    return jnp.max(width(box), axis=-1)


def volume(box) -> jax.Array:
    """Product of side widths over the last axis (float, not an enclosure)."""
    box = as_interval(box)
    return jnp.prod(box.hi - box.lo, axis=-1)


def bisect(box, axis=None) -> tuple[Interval, Interval]:
    """Split boxes in two along their widest side (report §II.1.2).

    Args:
        box: ``Interval`` of shape ``(..., n)``.
        axis: optional array ``(...,)`` of the components to split; default
            the widest one of each box.

    Returns ``(left, right)`` with ``left ∪ right = box`` and a shared face at
    the split point (a double inside the side, its midpoint as computed).
    """
    box = as_interval(box)
    w = box.hi - box.lo
    if axis is None:
        axis = jnp.argmax(w, axis=-1)
    onehot = jnp.arange(box.shape[-1]) == jnp.expand_dims(axis, -1)
    m = mid(box)
    left = Interval._raw(box.lo, select(onehot, m, box.hi))
    right = Interval._raw(select(onehot, m, box.lo), box.hi)
    return left, right


# --- algebraic functions: powers, absolute value, min / max, sums ------------------------


def sqr(x) -> Interval:
    """``[x]^2`` as a single-variable function: ``sqr([-2, 2]) = [0, 4]``."""
    return pown(x, 2)


def _pow_pos(a, n: int, rounding):
    """``a^n`` for ``a >= 0``, each product rounded in one direction (monotone)."""
    result = None
    base = a
    while n:
        if n & 1:
            if result is None:
                result = base
            else:
                p = result * base
                result = select(product_is_exact(result, base, p), p, rounding(p))
                result = jnp.maximum(result, 0.0)
        n >>= 1
        if n:
            p = base * base
            base = jnp.maximum(select(product_is_exact(base, base, p), p, rounding(p)), 0.0)
    return result


@compiled_on_intervals(1)
def pown(x, n: int) -> Interval:
    """``[x]^n`` for an integer ``n`` (IEEE 1788 ``pown``).

    Even ``n``: ``[mig^n, mag^n]``; odd ``n``: increasing. Negative ``n``:
    ``1 / [x]^|n|`` with IEEE 1788 division (``pown([-1, 1], -2) = [1, +inf]``).
    ``pown(x, 0) = [1, 1]`` (``∅`` stays ``∅``).
    """
    x = as_interval(x)
    n = int(n)
    if n == 0:
        return _with_empty(Interval._raw(jnp.ones(x.shape), jnp.ones(x.shape)), x)
    if n < 0:
        return div(1.0, pown(x, -n))
    if n == 1:
        return x
    if n % 2 == 0:
        m, M = mig_mag_bounds(x.lo, x.hi)
        lo = _pow_pos(m, n, down)
        hi = _pow_pos(M, n, up)
    else:
        lo_abs = _pow_pos(jnp.abs(x.lo), n, lambda v: select(x.lo < 0, up(v), down(v)))
        hi_abs = _pow_pos(jnp.abs(x.hi), n, lambda v: select(x.hi < 0, down(v), up(v)))
        lo = select(x.lo < 0, -lo_abs, lo_abs)
        hi = select(x.hi < 0, -hi_abs, hi_abs)
    return _with_empty(Interval._raw(lo, hi), x)


@compiled_on_intervals(1)
def abs(x) -> Interval:
    """``|[x]| = [mig, mag]`` (exact)."""
    x = as_interval(x)
    m, M = mig_mag_bounds(x.lo, x.hi)
    return _with_empty(Interval._raw(m, M), x)


@compiled_on_intervals(2)
def minimum(x, y) -> Interval:
    """Elementwise ``min`` (exact)."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(jnp.minimum(x.lo, y.lo), jnp.minimum(x.hi, y.hi)), x, y)


@compiled_on_intervals(2)
def maximum(x, y) -> Interval:
    """Elementwise ``max`` (exact)."""
    x, y = _broadcast(as_interval(x), as_interval(y))
    return _with_empty(Interval._raw(jnp.maximum(x.lo, y.lo), jnp.maximum(x.hi, y.hi)), x, y)


def _sum_error_factor(n: int) -> float:
    """``c >= γ_{n-1}/(1 - γ_{n-1})``, ``γ_k = k u/(1 - k u)``, ``u = 2^-53``."""
    if n <= 1:
        return 0.0
    u = Fraction(1, 2**53)
    g = (n - 1) * u / (1 - (n - 1) * u)
    return fraction_up(g / (1 - g) * (1 + Fraction(1, 2**40)))


def _sum_axes(x: Interval, axes) -> tuple[tuple[int, ...], int]:
    """The summed axes (non-negative) and the number of terms per sum."""
    axes = tuple(a % len(x.shape) for a in axes) if axes else ()
    return axes, int(np.prod([x.shape[a] for a in axes])) if axes else 1


def interval_sum(x: Interval, axes) -> Interval:
    """Rigorous ``sum`` of an interval array over ``axes``.

    XLA may add in any order (trees, vector lanes); for any order the
    rounding error of a float sum of ``n`` terms is at most
    ``γ_{n-1} Σ|x_i|`` (Higham, Thm 4.3) plus ``(n-1) 2^-1022`` for flushed
    subnormal partial sums. The computed ``Σ|x_i|`` underestimates the true
    one by at most the factor ``1 - γ_{n-1}``; both are folded into one
    constant. Empty elements make the sum empty.
    """
    axes, n = _sum_axes(x, axes)
    if n == 0:
        z = jnp.zeros(tuple(s for i, s in enumerate(x.shape) if i not in axes))
        return Interval._raw(z, z)
    if n == 1:
        return Interval._raw(jnp.sum(x.lo, axis=axes), jnp.sum(x.hi, axis=axes))
    c = _sum_error_factor(n)
    slo = jnp.sum(x.lo, axis=axes)
    shi = jnp.sum(x.hi, axis=axes)
    alo = jnp.sum(jnp.abs(x.lo), axis=axes)
    ahi = jnp.sum(jnp.abs(x.hi), axis=axes)
    under = (n - 1) * TINY
    dlo = up(alo * c + under)
    dhi = up(ahi * c + under)
    # the final subtraction/addition rounds too: one more outward step
    lo = down(slo - dlo)
    hi = up(shi + dhi)
    empty = jnp.any(x.lo > x.hi, axis=axes)
    return Interval._raw(select(empty, INF, lo), select(empty, -INF, hi))


def interval_sum_bulk(x: Interval, axes, one_reduction: bool = False) -> Interval:
    """:func:`interval_sum` for finite, non-empty operands (the bulk kernels' contract):
    one magnitude sum ``Σ max(|lo_i|, |hi_i|)`` bounds the rounding error of both ends
    (it is at least ``Σ|lo_i|`` and ``Σ|hi_i|``), and there are no empties to look for:
    three sums instead of five.

    ``one_reduction``: the three sums as one variadic reduction. As three, XLA fuses the
    operand's producers (the interval products of a Cauchy sum) into each and computes
    them three times. Which is faster depends on the program around them: one reduction
    speeds up the unrolled integrator on large batches and slows down the estimators'
    small filter kernels (docs/HISTORY.md, "Measurements moved from docstrings"). So the
    unrolled integrator asks for one (``IntegratorConfig.unroll``), everything else keeps
    three.
    The error bound holds for any order of addition, whatever order XLA picks."""
    axes, n = _sum_axes(x, axes)
    if n <= 1:
        return interval_sum(x, axes)
    lo, hi = _operands(x.lo, x.hi)
    mag = lax.max(lax.abs(lo), lax.abs(hi))
    if one_reduction:
        zero = np.zeros((), lo.dtype)
        slo, shi, msum = lax.reduce((lo, hi, mag), (zero,) * 3, _add_triples, axes)
    else:
        slo, shi, msum = lax.reduce_sum(lo, axes), lax.reduce_sum(hi, axes), lax.reduce_sum(mag, axes)
    d = _sum_error_bound(msum, n)
    return Interval._raw(down(slo - d), up(shi + d))


def _add_triples(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _sum_error_bound(mag, n: int):
    """A bound of the rounding error of a floating sum of ``n`` terms whose computed
    magnitude sum is ``mag`` (:func:`_sum_error_factor`; ``TINY`` per addition). The bound
    is never ``-inf`` (``mag >= 0``), so :func:`up_finite` is :func:`up` here, without the
    infinity test (two operations fewer per sum; a fifth of a kernel's operations are
    these roundings)."""
    return up_finite(mag * _sum_error_factor(n) + (n - 1) * TINY)


def magnitude_sum_upper(m, axes):
    """An upper bound of ``Σ m`` over ``axes`` for non-negative finite terms ``m`` (a
    norm, a radius): one reduction, ``fl(Σ m) (1 + γ_{n-1}/(1 - γ_{n-1}))`` rounded up,
    which is the upper end of :func:`interval_sum_bulk` on ``[m, m]``."""
    (m,) = _operands(m)
    axes = tuple(a % m.ndim for a in axes)
    n = int(np.prod([m.shape[a] for a in axes]))
    s = lax.reduce_sum(m, axes)
    return s if n <= 1 else up_finite(s + _sum_error_bound(s, n))  # s >= 0: never -inf


# --- arithmetic rules -------------------------------------------------------------
