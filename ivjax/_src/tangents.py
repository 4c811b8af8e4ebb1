r"""The algebra of :mod:`ivjax.taylor`'s series: interval Taylor coefficients, optionally
with first-order tangents in the initial state (:class:`Dual`), and the sums, products and
windows the series rules are made of (DESIGN §4).

A series of a variable is an interval array whose leading axis is the coefficient index
``0..K`` (``K`` the order); with tangents, each entry is a :class:`Dual` (value and ``n``
tangent directions). The operations below take points (exact arrays), :class:`Interval`\ s
and :class:`Dual`\ s alike, in the bulk kernels of :mod:`ivjax.interval` (rigorous for
finite operands; the integrator rejects a step with a non-finite bound), and apply the
product, quotient and chain rules to the tangents in interval arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import interval as ivm
from .errors import TaylorError
from .interval import Interval, as_interval, interval_sum_bulk
from .loops import read_row, read_window, update_row
from .rounding import select

__all__ = [
    "Dual",
    "DualLayout",
    "add",
    "all_stacked",
    "as_iv",
    "coef",
    "coef_rows",
    "conv",
    "div",
    "div_index",
    "first_slot",
    "laid_out_as",
    "loop_terms",
    "map_parts",
    "masked",
    "mul",
    "neg",
    "reversed_window",
    "set_coef",
    "slot_axis",
    "static_order",
    "sub",
    "sum0",
    "unrolled_operands",
    "value_of",
    "where",
    "zero_like",
]


# --- series algebra: intervals, optionally with first-order tangents -----------------------


@jax.tree_util.register_pytree_node_class
class Dual:
    r"""An interval value with its tangents in the initial state: ``v + d · δx(0)``.

    ``v`` is an :class:`Interval` of any shape, ``d`` an :class:`Interval` of
    shape ``v.shape + (n,)``: ``d[..., k]`` encloses ``∂v/∂x_k(0)`` over the
    box. The operations below are the product, quotient and chain rules
    evaluated in interval arithmetic, so ``d`` encloses the true derivative at
    every point of the box (natural inclusion of the derivative expression).
    This replaces the dense variational system ``V' = J_f V`` of DESIGN §4:
    ``n`` directions through each primitive instead of ``n²`` series through
    ``J_f`` — the same enclosure of ``∂x[i]/∂x(0)``, at a fraction of the work.

    Two layouts, both giving ``v``, ``vals`` (the ``V`` values, trailing axis), ``d``
    and ``s``:

    - *apart* (``Dual(v, d)``): ``v`` and ``d`` kept as two arrays, ``V = 1``;
    - *stacked* (``Dual.stacked(s, nv)``): one interval array ``s`` of shape
      ``v.shape + (V + n,)`` with ``V = nv >= 1``: the value in slot 0, the values of
      the same expression over ``V - 1`` other boxes in slots ``1..V-1`` (``V = 1``
      unless the run evaluates other boxes beside the tangents' one, see
      :func:`coefficients_with_jacobians_and_values`), then the tangents. A sum, a row
      read or write, a window, a mask, a product with a point or with an interval
      without tangents, a selection, a linear primitive is then one operation on ``s``
      for values and tangents together (one copy in the program instead of two). The
      tangents' rules read slot 0 only (``v``).

    The operations take the one-array path when every operand is stacked, and give a
    result in their operands' layout (a constant joining a Dual takes that Dual's
    :attr:`layout`). A Dual built from scratch (the initial state, zero series) takes
    the run's :class:`DualLayout`, an explicit value chosen by :func:`taylor_coefficients`
    (stacked in the looped orders, apart in the unrolled ones) or
    :func:`coefficients_with_jacobians_and_values` (stacked, ``V = 1 + E``).
    """

    __slots__ = ("_v", "_d", "_s", "_nv")

    def __init__(self, v: Interval, d: Interval):
        """The apart layout: value ``v`` (any shape) and tangents ``d`` (``v.shape + (n,)``)."""
        self._v, self._d, self._s, self._nv = v, d, None, 1

    @classmethod
    def stacked(cls, s: Interval, nv: int) -> Dual:
        """The stacked layout: ``s`` of shape ``v.shape + (nv + n,)``, ``nv >= 1`` values
        first (slot 0 the tangents' box), then the ``n`` tangents."""
        obj = object.__new__(cls)
        obj._v = obj._d = None
        obj._s = s
        obj._nv = nv
        return obj

    @classmethod
    def from_values(cls, vals: Interval, d: Interval) -> Dual:
        """The stacked :class:`Dual` of the ``V`` values ``vals`` (trailing axis) and tangents ``d``."""
        return cls.stacked(_join_slots(vals, d), vals.shape[-1])

    @property
    def is_stacked(self) -> bool:
        return self._s is not None

    @property
    def layout(self) -> DualLayout:
        """This Dual's layout: the one a constant joining it takes."""
        return DualLayout(self._nv if self._s is not None else 0)

    @property
    def nv(self) -> int:
        """``V``, the number of values (slot 0 is the tangents' box)."""
        return self._nv

    @property
    def v(self) -> Interval:
        return self._v if self._s is None else Interval._raw(self._s.lo[..., 0], self._s.hi[..., 0])

    @property
    def vals(self) -> Interval:
        """The ``V`` values, ``v.shape + (V,)`` (``v`` first)."""
        if self._s is None:
            return slot_axis(self._v)
        return Interval._raw(self._s.lo[..., : self._nv], self._s.hi[..., : self._nv])

    @property
    def d(self) -> Interval:
        return self._d if self._s is None else Interval._raw(self._s.lo[..., self._nv :], self._s.hi[..., self._nv :])

    @property
    def s(self) -> Interval:
        return self._s if self._s is not None else _stack(self._v, self._d)

    def tree_flatten(self):
        return ((self._s,), (True, self._nv)) if self._s is not None else ((self._v, self._d), (False, 1))

    @classmethod
    def tree_unflatten(cls, aux, ch):
        stacked, nv = aux
        if stacked:
            return cls.stacked(*ch, nv)
        obj = object.__new__(cls)
        obj._v, obj._d, obj._s, obj._nv = ch[0], ch[1], None, 1
        return obj

    @property
    def shape(self):
        return self._v.shape if self._s is None else self._s.shape[:-1]


@dataclass(frozen=True)
class DualLayout:
    """How the :class:`Dual` s that a run builds from scratch are laid out.

    ``values = 0``: apart, ``v`` (shape ``lead``) and ``d`` (``lead + (n,)``) two arrays;
    ``values = V >= 1``: stacked, one array ``s`` of shape ``lead + (V + n,)``, the ``V``
    values (slot 0 the tangents' box) then the ``n`` tangents. A static value of the
    traced program (chosen by :func:`taylor_coefficients` and
    :func:`coefficients_with_jacobians_and_values`, passed down to what builds the
    initial state and the zero series); the arithmetic on Duals keeps its operands' layout.
    """

    values: int = 0

    def __post_init__(self):
        if self.values < 0:
            raise ValueError(f"DualLayout: values must be >= 0, got {self.values}")

    def dual(self, v: Interval, d: Interval) -> Dual:
        """Value ``v`` (``lead``) with tangents ``d`` (``lead + (n,)``) in this layout: apart,
        or stacked as ``lead + (1 + n,)``. A run of several values (``V > 1``) has no single
        value for its ``V`` slots: :meth:`constant` or :meth:`Dual.from_values` there."""
        if self.values > 1:
            raise TaylorError("ivjax.taylor (internal): DualLayout.dual(v, d) in a run of several values")
        return Dual.stacked(_stack(v, d), 1) if self.values else Dual(v, d)

    def constant(self, c: Interval, n: int) -> Dual:
        """A value ``c`` (``lead``) that does not depend on the state, with ``n`` zero
        tangents (``lead + (n,)``), in this layout: ``c`` in every one of the ``V`` value
        slots of a stacked layout (``lead + (V + n,)``)."""
        if self.values <= 1:
            return self.dual(c, _zero_tangent(c, n))
        return Dual.from_values(
            Interval._raw(*(jnp.broadcast_to(a[..., None], c.shape + (self.values,)) for a in (c.lo, c.hi))),
            _zero_tangent(c, n),
        )

    def zeros(self, shape: tuple, n: int) -> Dual:
        """Exact zeros of shape ``shape`` with ``n`` zero tangents in this layout (apart:
        ``shape`` and ``shape + (n,)``; stacked: ``shape + (V + n,)``)."""
        if self.values:
            zt = jnp.zeros(tuple(shape) + (self.values + n,))
            return Dual.stacked(Interval._raw(zt, zt), self.values)
        z = jnp.zeros(tuple(shape))
        zt = jnp.zeros(tuple(shape) + (n,))
        return Dual(Interval._raw(z, z), Interval._raw(zt, zt))


def _join_slots(vals: Interval, d: Interval) -> Interval:
    """Values ``lead + (V,)`` and tangents ``lead + (n,)`` (broadcast to one ``lead``) as
    one array ``lead + (V + n,)``."""
    lead = jnp.broadcast_shapes(vals.shape[:-1], d.shape[:-1])

    def join(a, b):
        return jnp.concatenate(
            [jnp.broadcast_to(a, lead + a.shape[-1:]), jnp.broadcast_to(b, lead + b.shape[-1:])], axis=-1
        )

    return Interval._raw(join(vals.lo, d.lo), join(vals.hi, d.hi))


def _stack(v: Interval, d: Interval) -> Interval:
    """``v`` and ``d`` as one array ``lead + (1 + n,)``, the value in slot 0."""
    return _join_slots(slot_axis(v), d)


def laid_out_as(u: Dual, vals: Interval, d: Interval) -> Dual:
    """The :class:`Dual` of values ``vals`` (trailing axis, ``u.nv`` of them) and tangents
    ``d`` in ``u``'s layout: stacked, or apart (``vals``' one slot)."""
    if u.is_stacked:
        return Dual.from_values(vals, d)
    return Dual(first_slot(vals), d)


def first_slot(vals: Interval) -> Interval:
    """Slot 0 of values ``lead + (V,)``: the tangents' box, ``lead``."""
    return Interval._raw(vals.lo[..., 0], vals.hi[..., 0])


def all_stacked(*xs) -> bool:
    """Whether every one of ``xs`` is a stacked :class:`Dual`."""
    return all(isinstance(x, Dual) and x.is_stacked for x in xs)


def value_of(a):
    return a.v if isinstance(a, Dual) else a


def slot_axis(a: Interval) -> Interval:
    return Interval._raw(a.lo[..., None], a.hi[..., None])


# The series arithmetic uses the bulk kernels of ``ivjax.interval`` (no IEEE 1788
# special cases, no exactness proofs): operands are finite boxes, and the integrator
# rejects any step whose result has a non-finite bound (see ``ivjax.interval.mul_bulk``).
# A raw array operand is an exact point (a model constant, a weight ``j``, ``1/i``).


def as_iv(a) -> Interval:
    return a if isinstance(a, Interval) else as_interval(a)


def add(a, b):
    if all_stacked(a, b):
        return Dual.stacked(ivm.add_bulk(a.s, b.s), a.nv)
    if all_stacked(a) or all_stacked(b):  # a constant adds to the values, not to the tangents
        x, c = (a, b) if all_stacked(a) else (b, a)
        return Dual.from_values(ivm.add_bulk(x.vals, slot_axis(as_iv(c))), x.d)
    v = ivm.add_bulk(as_iv(value_of(a)), as_iv(value_of(b)))
    ds = [x.d for x in (a, b) if isinstance(x, Dual)]
    if not ds:
        return v
    d = ds[0] if len(ds) == 1 else ivm.add_bulk(*ds)
    shape = v.shape + d.shape[-1:]  # a constant term has zero tangents
    return Dual(v, Interval._raw(jnp.broadcast_to(d.lo, shape), jnp.broadcast_to(d.hi, shape)))


def neg(a):
    if isinstance(a, Dual):
        return Dual.stacked(-a.s, a.nv) if a.is_stacked else Dual(-a.v, -a.d)
    return -a


def sub(a, b):
    return add(a, neg(b))


def _is_point(a) -> bool:
    return not isinstance(a, (Interval, Dual))


def mul(a, b):
    """Product rule: ``(uw)' = u' w + u w'`` (a point factor costs two products)."""
    if _is_point(a):
        a, b = b, a
    if _is_point(b):
        c = jnp.asarray(b, jnp.float64)
        if all_stacked(a):
            return Dual.stacked(ivm.scale_bulk(a.s, c[..., None]), a.nv)
        if isinstance(a, Dual):
            return Dual(ivm.scale_bulk(a.v, c), ivm.scale_bulk(a.d, c[..., None]))
        return ivm.scale_bulk(as_iv(a), c)
    if isinstance(a, Dual) and isinstance(b, Dual):  # each value slot by its own; u' w + u w' at slot 0
        tangents = ivm.add_bulk(ivm.mul_bulk(a.d, slot_axis(b.v)), ivm.mul_bulk(slot_axis(a.v), b.d))
        return laid_out_as(a, ivm.mul_bulk(a.vals, b.vals), tangents)
    if isinstance(a, Dual) or isinstance(b, Dual):
        x, c = (a, b) if isinstance(a, Dual) else (b, a)
        if x.is_stacked:
            return Dual.stacked(ivm.mul_bulk(x.s, slot_axis(c)), x.nv)
        return Dual(ivm.mul_bulk(x.v, c), ivm.mul_bulk(x.d, slot_axis(c)))
    return ivm.mul_bulk(a, b)


def div_index(a, c):
    """``a / c`` for a positive exact point ``c`` (``i``, ``i + 1``; a scalar)."""
    return map_parts(lambda x: ivm.div_by_positive_bulk(x, c), a)


def div(a, b):
    """Quotient rule: ``(u/w)' = (u' - (u/w) w') / w``."""
    if not isinstance(b, Dual):  # values and tangents by the same divisor
        c = as_iv(b)
        if all_stacked(a):
            return Dual.stacked(ivm.div_bulk(a.s, slot_axis(c)), a.nv)
        if isinstance(a, Dual):
            return Dual(ivm.div_bulk(a.v, c), ivm.div_bulk(a.d, slot_axis(c)))
        return ivm.div_bulk(as_iv(a), c)
    # every value slot by its own divisor; the tangents' rule at slot 0
    qs = ivm.div_bulk(a.vals if isinstance(a, Dual) else slot_axis(as_iv(a)), b.vals)
    wq = ivm.mul_bulk(slot_axis(first_slot(qs)), b.d)
    num = ivm.sub_bulk(a.d, wq) if isinstance(a, Dual) else -wq
    return laid_out_as(b, qs, ivm.div_bulk(num, slot_axis(b.v)))


def where(pred, a, b):
    if all_stacked(a) != all_stacked(b):
        u = a if all_stacked(a) else b
        a, b = (x if isinstance(x, Dual) else u.layout.constant(as_iv(x), u.d.shape[-1]) for x in (a, b))
    if all_stacked(a, b):
        return Dual.stacked(ivm.where(jnp.asarray(pred)[..., None], a.s, b.s), a.nv)
    if isinstance(a, Dual) or isinstance(b, Dual):
        n = (a if isinstance(a, Dual) else b).d.shape[-1]
        da = a.d if isinstance(a, Dual) else _zero_tangent(a, n)
        db = b.d if isinstance(b, Dual) else _zero_tangent(b, n)
        return Dual(ivm.where(pred, value_of(a), value_of(b)), ivm.where(jnp.asarray(pred)[..., None], da, db))
    return ivm.where(pred, a, b)


def _zero_tangent(a: Interval, n: int) -> Interval:
    z = jnp.zeros(a.shape + (n,))
    return Interval._raw(z, z)


def zero_like(x):
    """Zeros shaped like an :class:`Interval` or a :class:`Dual` (value and tangents)."""
    if all_stacked(x):
        return Dual.stacked(zero_like(x.s), x.nv)
    if isinstance(x, Dual):
        return Dual(zero_like(x.v), zero_like(x.d))
    z = jnp.zeros(x.shape)
    return Interval._raw(z, z)


def map_parts(fn, *xs):
    """``fn`` on series/coefficients: on a :class:`Dual`'s value and tangents, in one call on
    their stacked arrays when every one of ``xs`` is stacked (``fn`` acts on the leading,
    coefficient axes or elementwise)."""
    if all_stacked(*xs):  # value and tangents in one call on the stacked arrays
        return Dual.stacked(fn(*[x.s for x in xs]), xs[0].nv)
    if isinstance(xs[0], Dual):
        return Dual(fn(*[x.v for x in xs]), fn(*[x.d for x in xs]))
    return fn(*xs)


def _coef_iv(S: Interval, i) -> Interval:
    return Interval._raw(read_row(S.lo, i), read_row(S.hi, i))


def coef(S, i):
    """Coefficient ``i`` of a series (leading axis)."""
    return map_parts(lambda x: _coef_iv(x, i), S)


def _set_iv(S: Interval, i, v: Interval) -> Interval:
    v = ivm._broadcast(v, Interval._raw(S.lo[0], S.hi[0]))[0]
    return Interval._raw(update_row(S.lo, v.lo, i), update_row(S.hi, v.hi, i))


def set_coef(S, i, v):
    """The series ``S`` with coefficient ``i`` replaced by ``v`` (a constant ``v`` on a
    tangent-carrying series gets zero tangents)."""
    if isinstance(S, Dual):
        if not isinstance(v, Dual):
            v = S.layout.constant(as_interval(v), S.d.shape[-1])
        if S.is_stacked:
            return Dual.stacked(_set_iv(S.s, i, v.s), S.nv)
        return Dual(_set_iv(S.v, i, v.v), _set_iv(S.d, i, v.d))
    return _set_iv(S, i, value_of(v))


def _align(S: Interval, nd: int) -> Interval:
    """Insert singleton axes after the coefficient axis so that trailing shapes broadcast."""
    extra = nd - S.ndim
    if extra == 0:
        return S
    shape = (S.shape[0],) + (1,) * extra + S.shape[1:]
    return Interval._raw(S.lo.reshape(shape), S.hi.reshape(shape))


def _align_series(S, nd: int):
    if all_stacked(S):
        return Dual.stacked(_align(S.s, nd + 1), S.nv)
    if isinstance(S, Dual):
        return Dual(_align(S.v, nd), _align(S.d, nd + 1))
    return _align(S, nd)


def static_order(i) -> int | None:
    """The order as an ``int`` when it is static (the unrolled orders), else ``None``."""
    return int(i) if isinstance(i, (int, np.integer)) else None


def coef_rows(S, start: int, stop: int):
    """Rows ``start:stop`` (coefficient axis) of a series or its :class:`Dual`."""
    return map_parts(lambda x: Interval._raw(x.lo[start:stop], x.hi[start:stop]), S)


def unrolled_operands(i, *series):
    """At a static order ``i``, each series cut to rows ``0..i+1``: what order ``i`` reads
    (row ``i+1`` is still zero), so that an unrolled order's sums have its own length."""
    k = static_order(i)
    return series if k is None else tuple(coef_rows(S, 0, k + 2) for S in series)


def sum0(x, one_reduction: bool = False):
    return map_parts(lambda a: interval_sum_bulk(a, (0,), one_reduction), x)


def masked(keep, x: Interval) -> Interval:
    """``x`` with exact zeros where the coefficient-axis mask ``keep`` is false."""
    m = keep.reshape(keep.shape + (1,) * (x.ndim - keep.ndim))
    return Interval._raw(select(m, x.lo, 0.0), select(m, x.hi, 0.0))


def reversed_window(B, i, size: int | None = None):
    """``B_{i-j}`` for ``j = 0..size-1`` (default ``K + 1``, all rows; zeros for ``j > i``):
    one slice of ``B`` reversed and padded with ``K`` zeros, a row window that stays a
    slice under ``vmap`` (no gather)."""
    K1 = value_of(B).shape[0]

    def window(x):
        rev = jnp.flip(x, axis=0)
        return read_window(jnp.concatenate([rev, jnp.zeros_like(rev[1:])], axis=0), K1 - 1 - i, size or K1)

    return map_parts(lambda b: Interval._raw(window(b.lo), window(b.hi)), B)


def loop_terms(K1: int) -> int:
    """The most terms a Cauchy sum has in the order loop over series of ``K1`` rows: its
    orders are ``i <= K1 - 2`` (the last row is only written, by the last order), so the
    sums run over ``K1 - 1`` terms, one fewer than the rows (a product per term saved)."""
    return max(K1 - 1, 1)


def conv(A, B, i, jmin: int, jmax_back: int, weight: str | None = None):
    """``Σ_{j=jmin}^{i-jmax_back} w_j A_j B_{i-j}`` (w_j = j if weight == 'j'), at a fixed length.

    ``B_{i-j}`` is :func:`reversed_window` (``B_0..B_{jmax_back-1}`` zeroed first), so
    the terms with ``j > i - jmax_back`` read exact zeros: no index arithmetic, no gather,
    no mask that depends on ``i``."""
    A, B = unrolled_operands(i, A, B)
    K1 = value_of(A).shape[0]
    nd = max(value_of(A).ndim, value_of(B).ndim)
    A, B = _align_series(A, nd), _align_series(B, nd)  # numpy broadcasting of the coefficient shapes
    k = static_order(i)
    if k is not None and jmin <= k - jmax_back:
        return _conv_static(A, B, k, jmin, k - jmax_back, weight, nd)
    if jmax_back:
        B = map_parts(lambda x: masked(jnp.arange(K1) >= jmax_back, x), B)
    L = K1 if k is not None else loop_terms(K1)  # a static order here has no term: any length
    A, Br = coef_rows(A, 0, L), reversed_window(B, i, L)
    j = jnp.arange(L)
    # the j-dependent factors (lower limit, weight) go on the factor without tangents
    # where there is one: fewer elements, and a zero factor zeroes value and tangents alike
    if isinstance(Br, Dual) and not isinstance(A, Dual):
        A, Br = Br, A
    if jmin:
        Br = map_parts(lambda x: masked(j >= jmin, x), Br)
    if weight == "j":
        Br = mul(Br, j.astype(jnp.float64).reshape((-1,) + (1,) * (nd - 1)))
    # a static order is an unrolled one, whose sums are faster as one reduction
    return sum0(mul(A, Br), one_reduction=k is not None)


def _conv_static(A, B, i: int, first: int, last: int, weight, nd: int):
    """``conv`` at a static order ``i`` (the unrolled orders): the terms
    ``j = first..last`` only, ``A_j`` a slice and ``B_{i-j}`` a reversed slice."""
    Aw = coef_rows(A, first, last + 1)
    Bw = map_parts(lambda x: Interval._raw(jnp.flip(x.lo, 0), jnp.flip(x.hi, 0)), coef_rows(B, i - last, i - first + 1))
    if isinstance(Bw, Dual) and not isinstance(Aw, Dual):  # the weight on the factor without tangents
        Aw, Bw = Bw, Aw
    if weight == "j":
        Bw = mul(Bw, np.arange(first, last + 1, dtype=np.float64).reshape((-1,) + (1,) * (nd - 1)))
    return sum0(mul(Aw, Bw), one_reduction=True)
