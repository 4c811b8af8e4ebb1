r"""Interval Taylor-mode AD over a model's jaxpr: ODE Taylor coefficients (DESIGN §4).

For ``x' = f(x, p)`` the normalised Taylor coefficients ``x[i] = x^{(i)}(t)/i!``
satisfy ``x[i+1] = (f∘x)[i] / (i+1)``. This module computes enclosures of
``x[0..k]`` over a box of initial states (and of parameters) by running
``f``'s jaxpr in *series* arithmetic: every variable holds the interval
coefficients ``v[0..k]`` of its Taylor series, and one pass over the
equations computes coefficient ``i`` of every variable from coefficients
``<= i`` with one rule per primitive — the recurrences of
``jax.experimental.jet`` written in interval arithmetic:

=====================  =====================================================================
primitive              coefficient ``i`` (``u, w`` inputs, ``v`` output)
=====================  =====================================================================
add, sub, neg, linear  coefficient-wise
mul, dot_general       Cauchy product ``Σ_{j<=i} u_j w_{i-j}``
div                    ``v_i = (u_i - Σ_{j<i} v_j w_{i-j}) / w_0``
exp                    ``v_i = (1/i) Σ_{j=1..i} j u_j v_{i-j}``
sin, cos (together)    ``s_i = (1/i) Σ j u_j c_{i-j}``, ``c_i = -(1/i) Σ j u_j s_{i-j}``
log                    ``v_i = (u_i - (1/i) Σ_{j=1..i-1} j v_j u_{i-j}) / u_0``
sqrt                   ``v_i = (u_i - Σ_{j=1..i-1} v_j v_{i-j}) / (2 v_0)``
atan                   ``v_i = (i u_i - Σ_{j=1..i-1} j v_j g_{i-j}) / (i g_0)``, ``g = 1 + u²``
tanh                   ``v_i = (1/i) Σ j u_j g_{i-j}``, ``g = 1 - v²``
integer_pow            chained Cauchy products (``1/·`` for negative powers)
=====================  =====================================================================

The orders run in a ``lax.fori_loop`` (coefficient ``i`` is a traced
index, sums are masked over a fixed length ``k+1``), so the compiled program
has the size of ``f``'s jaxpr whatever ``k`` is. With ``unroll=True`` they run
in a Python loop instead, order ``i`` reading only the ``i + 2`` rows it needs: each
Cauchy sum then runs over exactly its terms (at most ``i + 1`` instead of ``k + 1``:
less than half the work at ``k = 8``) as static slices, in a program about ``k``
times larger (a slower compile; see :class:`ivjax.IntegratorConfig`'s ``unroll``).
Sub-expressions that do not
depend on the state (parameters, constants) are folded once, with
:mod:`ivjax.lift`'s interval rules, before the loop.

The Jacobians ``∂x[i]/∂x(0)`` needed by the mean-value and Lohner steps are
forward-mode tangents carried through the same recurrences (``jacobians=True``:
every series holds a :class:`Dual`, value plus ``n`` tangent directions, and each
rule applies the product, quotient and chain rules in interval arithmetic). This
is ``n`` directions per primitive instead of the ``n²`` series of the dense
variational system ``V' = J_f V`` (:func:`variational_system`, kept as a
cross-check). The series arithmetic uses the bulk kernels of ``ivjax.interval``
(rigorous for finite operands; callers reject non-finite results).

``jax.experimental.jet`` is the point reference: the tests check that the
series at degenerate boxes contain jet's point series.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import elementary as el
from . import interval as ivm
from . import rules
from .cache import compiled_when_eager
from .interval import Interval, as_interval, interval_sum_bulk
from .interval_rules import dot_general_intervals
from .lift import eval_eqn
from .loops import batched_fori_loop, read_row, read_window, update_row
from .program import dependents, flatten, partner_pairs
from .rounding import select
from .rules import Arithmetic
from .uncertain import BoolInterval, IntInterval

__all__ = [
    "taylor_coefficients",
    "variational_system",
    "extend_parameters",
    "ConstantStates",
    "extend_time",
    "TaylorError",
    "ode_taylor_kernel",
]


from .errors import TaylorError  # noqa: E402  (re-exported here, where it is raised)

# Coefficient i of these depends only on the inputs' coefficients i (structure, sums,
# selections with point predicates): lift's rule is applied coefficient by coefficient.
rules.deflinear(
    lax.broadcast_in_dim_p,
    lax.reshape_p,
    lax.squeeze_p,
    lax.slice_p,
    lax.concatenate_p,
    lax.transpose_p,
    lax.reduce_sum_p,
    lax.convert_element_type_p,
    lax.dynamic_slice_p,
    lax.gather_p,
    lax.rev_p,
    lax.pad_p,
    lax.select_n_p,
    *rules.MOVED_STRUCTURAL,
)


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
            return _tan(self._v)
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
    return _join_slots(_tan(v), d)


def _laid_out_as(u: Dual, vals: Interval, d: Interval) -> Dual:
    """The :class:`Dual` of values ``vals`` (trailing axis, ``u.nv`` of them) and tangents
    ``d`` in ``u``'s layout: stacked, or apart (``vals``' one slot)."""
    if u.is_stacked:
        return Dual.from_values(vals, d)
    return Dual(_first_slot(vals), d)


def _first_slot(vals: Interval) -> Interval:
    """Slot 0 of values ``lead + (V,)``: the tangents' box, ``lead``."""
    return Interval._raw(vals.lo[..., 0], vals.hi[..., 0])


def _stacked(*xs) -> bool:
    """Whether every one of ``xs`` is a stacked :class:`Dual`."""
    return all(isinstance(x, Dual) and x.is_stacked for x in xs)


def _val(a):
    return a.v if isinstance(a, Dual) else a


def _tan(a: Interval) -> Interval:
    return Interval._raw(a.lo[..., None], a.hi[..., None])


# The series arithmetic uses the bulk kernels of ``ivjax.interval`` (no IEEE 1788
# special cases, no exactness proofs): operands are finite boxes, and the integrator
# rejects any step whose result has a non-finite bound (see ``ivjax.interval.mul_bulk``).
# A raw array operand is an exact point (a model constant, a weight ``j``, ``1/i``).


def _iv(a) -> Interval:
    return a if isinstance(a, Interval) else as_interval(a)


def _add(a, b):
    if _stacked(a, b):
        return Dual.stacked(ivm.add_bulk(a.s, b.s), a.nv)
    if _stacked(a) or _stacked(b):  # a constant adds to the values, not to the tangents
        x, c = (a, b) if _stacked(a) else (b, a)
        return Dual.from_values(ivm.add_bulk(x.vals, _tan(_iv(c))), x.d)
    v = ivm.add_bulk(_iv(_val(a)), _iv(_val(b)))
    ds = [x.d for x in (a, b) if isinstance(x, Dual)]
    if not ds:
        return v
    d = ds[0] if len(ds) == 1 else ivm.add_bulk(*ds)
    shape = v.shape + d.shape[-1:]  # a constant term has zero tangents
    return Dual(v, Interval._raw(jnp.broadcast_to(d.lo, shape), jnp.broadcast_to(d.hi, shape)))


def _neg(a):
    if isinstance(a, Dual):
        return Dual.stacked(-a.s, a.nv) if a.is_stacked else Dual(-a.v, -a.d)
    return -a


def _sub(a, b):
    return _add(a, _neg(b))


def _is_point(a) -> bool:
    return not isinstance(a, (Interval, Dual))


def _mul(a, b):
    """Product rule: ``(uw)' = u' w + u w'`` (a point factor costs two products)."""
    if _is_point(a):
        a, b = b, a
    if _is_point(b):
        c = jnp.asarray(b, jnp.float64)
        if _stacked(a):
            return Dual.stacked(ivm.scale_bulk(a.s, c[..., None]), a.nv)
        if isinstance(a, Dual):
            return Dual(ivm.scale_bulk(a.v, c), ivm.scale_bulk(a.d, c[..., None]))
        return ivm.scale_bulk(_iv(a), c)
    if isinstance(a, Dual) and isinstance(b, Dual):  # each value slot by its own; u' w + u w' at slot 0
        tangents = ivm.add_bulk(ivm.mul_bulk(a.d, _tan(b.v)), ivm.mul_bulk(_tan(a.v), b.d))
        return _laid_out_as(a, ivm.mul_bulk(a.vals, b.vals), tangents)
    if isinstance(a, Dual) or isinstance(b, Dual):
        x, c = (a, b) if isinstance(a, Dual) else (b, a)
        if x.is_stacked:
            return Dual.stacked(ivm.mul_bulk(x.s, _tan(c)), x.nv)
        return Dual(ivm.mul_bulk(x.v, c), ivm.mul_bulk(x.d, _tan(c)))
    return ivm.mul_bulk(a, b)


def _div_index(a, c):
    """``a / c`` for a positive exact point ``c`` (``i``, ``i + 1``; a scalar)."""
    return _map(lambda x: ivm.div_by_positive_bulk(x, c), a)


def _div(a, b):
    """Quotient rule: ``(u/w)' = (u' - (u/w) w') / w``."""
    if not isinstance(b, Dual):  # values and tangents by the same divisor
        c = _iv(b)
        if _stacked(a):
            return Dual.stacked(ivm.div_bulk(a.s, _tan(c)), a.nv)
        if isinstance(a, Dual):
            return Dual(ivm.div_bulk(a.v, c), ivm.div_bulk(a.d, _tan(c)))
        return ivm.div_bulk(_iv(a), c)
    # every value slot by its own divisor; the tangents' rule at slot 0
    qs = ivm.div_bulk(a.vals if isinstance(a, Dual) else _tan(_iv(a)), b.vals)
    wq = ivm.mul_bulk(_tan(_first_slot(qs)), b.d)
    num = ivm.sub_bulk(a.d, wq) if isinstance(a, Dual) else -wq
    return _laid_out_as(b, qs, ivm.div_bulk(num, _tan(b.v)))


def _where(pred, a, b):
    if _stacked(a) != _stacked(b):
        u = a if _stacked(a) else b
        a, b = (x if isinstance(x, Dual) else u.layout.constant(_iv(x), u.d.shape[-1]) for x in (a, b))
    if _stacked(a, b):
        return Dual.stacked(ivm.where(jnp.asarray(pred)[..., None], a.s, b.s), a.nv)
    if isinstance(a, Dual) or isinstance(b, Dual):
        n = (a if isinstance(a, Dual) else b).d.shape[-1]
        da = a.d if isinstance(a, Dual) else _zero_tangent(a, n)
        db = b.d if isinstance(b, Dual) else _zero_tangent(b, n)
        return Dual(ivm.where(pred, _val(a), _val(b)), ivm.where(jnp.asarray(pred)[..., None], da, db))
    return ivm.where(pred, a, b)


def _zero_tangent(a: Interval, n: int) -> Interval:
    z = jnp.zeros(a.shape + (n,))
    return Interval._raw(z, z)


def _zero_like(x):
    """Zeros shaped like an :class:`Interval` or a :class:`Dual` (value and tangents)."""
    if _stacked(x):
        return Dual.stacked(_zero_like(x.s), x.nv)
    if isinstance(x, Dual):
        return Dual(_zero_like(x.v), _zero_like(x.d))
    z = jnp.zeros(x.shape)
    return Interval._raw(z, z)


def _map(fn, *xs):
    """``fn`` on series/coefficients: on a :class:`Dual`'s value and tangents, in one call on
    their stacked arrays when every one of ``xs`` is stacked (``fn`` acts on the leading,
    coefficient axes or elementwise)."""
    if _stacked(*xs):  # value and tangents in one call on the stacked arrays
        return Dual.stacked(fn(*[x.s for x in xs]), xs[0].nv)
    if isinstance(xs[0], Dual):
        return Dual(fn(*[x.v for x in xs]), fn(*[x.d for x in xs]))
    return fn(*xs)


def _coef_iv(S: Interval, i) -> Interval:
    return Interval._raw(read_row(S.lo, i), read_row(S.hi, i))


def _coef(S, i):
    """Coefficient ``i`` of a series (leading axis)."""
    return _map(lambda x: _coef_iv(x, i), S)


def _set_iv(S: Interval, i, v: Interval) -> Interval:
    v = ivm._broadcast(v, Interval._raw(S.lo[0], S.hi[0]))[0]
    return Interval._raw(update_row(S.lo, v.lo, i), update_row(S.hi, v.hi, i))


def _set(S, i, v):
    """The series ``S`` with coefficient ``i`` replaced by ``v`` (a constant ``v`` on a
    tangent-carrying series gets zero tangents)."""
    if isinstance(S, Dual):
        if not isinstance(v, Dual):
            v = S.layout.constant(as_interval(v), S.d.shape[-1])
        if S.is_stacked:
            return Dual.stacked(_set_iv(S.s, i, v.s), S.nv)
        return Dual(_set_iv(S.v, i, v.v), _set_iv(S.d, i, v.d))
    return _set_iv(S, i, _val(v))


def _align(S: Interval, nd: int) -> Interval:
    """Insert singleton axes after the coefficient axis so that trailing shapes broadcast."""
    extra = nd - S.ndim
    if extra == 0:
        return S
    shape = (S.shape[0],) + (1,) * extra + S.shape[1:]
    return Interval._raw(S.lo.reshape(shape), S.hi.reshape(shape))


def _align_series(S, nd: int):
    if _stacked(S):
        return Dual.stacked(_align(S.s, nd + 1), S.nv)
    if isinstance(S, Dual):
        return Dual(_align(S.v, nd), _align(S.d, nd + 1))
    return _align(S, nd)


def _static_order(i) -> int | None:
    """The order as an ``int`` when it is static (the unrolled orders), else ``None``."""
    return int(i) if isinstance(i, (int, np.integer)) else None


def _rows(S, start: int, stop: int):
    """Rows ``start:stop`` (coefficient axis) of a series or its :class:`Dual`."""
    return _map(lambda x: Interval._raw(x.lo[start:stop], x.hi[start:stop]), S)


def _unrolled_operands(i, *series):
    """At a static order ``i``, each series cut to rows ``0..i+1``: what order ``i`` reads
    (row ``i+1`` is still zero), so that an unrolled order's sums have its own length."""
    k = _static_order(i)
    return series if k is None else tuple(_rows(S, 0, k + 2) for S in series)


def _sum0(x, one_reduction: bool = False):
    return _map(lambda a: interval_sum_bulk(a, (0,), one_reduction), x)


def _masked(keep, x: Interval) -> Interval:
    """``x`` with exact zeros where the coefficient-axis mask ``keep`` is false."""
    m = keep.reshape(keep.shape + (1,) * (x.ndim - keep.ndim))
    return Interval._raw(select(m, x.lo, 0.0), select(m, x.hi, 0.0))


def _reversed_window(B, i, size: int | None = None):
    """``B_{i-j}`` for ``j = 0..size-1`` (default ``K + 1``, all rows; zeros for ``j > i``):
    one slice of ``B`` reversed and padded with ``K`` zeros, a row window that stays a
    slice under ``vmap`` (no gather)."""
    K1 = _val(B).shape[0]

    def window(x):
        rev = jnp.flip(x, axis=0)
        return read_window(jnp.concatenate([rev, jnp.zeros_like(rev[1:])], axis=0), K1 - 1 - i, size or K1)

    return _map(lambda b: Interval._raw(window(b.lo), window(b.hi)), B)


def _loop_terms(K1: int) -> int:
    """The most terms a Cauchy sum has in the order loop over series of ``K1`` rows: its
    orders are ``i <= K1 - 2`` (the last row is only written, by the last order), so the
    sums run over ``K1 - 1`` terms, one fewer than the rows (a product per term saved)."""
    return max(K1 - 1, 1)


def _conv(A, B, i, jmin: int, jmax_back: int, weight: str | None = None):
    """``Σ_{j=jmin}^{i-jmax_back} w_j A_j B_{i-j}`` (w_j = j if weight == 'j'), at a fixed length.

    ``B_{i-j}`` is :func:`_reversed_window` (``B_0..B_{jmax_back-1}`` zeroed first), so
    the terms with ``j > i - jmax_back`` read exact zeros: no index arithmetic, no gather,
    no mask that depends on ``i``."""
    A, B = _unrolled_operands(i, A, B)
    K1 = _val(A).shape[0]
    nd = max(_val(A).ndim, _val(B).ndim)
    A, B = _align_series(A, nd), _align_series(B, nd)  # numpy broadcasting of the coefficient shapes
    k = _static_order(i)
    if k is not None and jmin <= k - jmax_back:
        return _conv_static(A, B, k, jmin, k - jmax_back, weight, nd)
    if jmax_back:
        B = _map(lambda x: _masked(jnp.arange(K1) >= jmax_back, x), B)
    L = K1 if k is not None else _loop_terms(K1)  # a static order here has no term: any length
    A, Br = _rows(A, 0, L), _reversed_window(B, i, L)
    j = jnp.arange(L)
    # the j-dependent factors (lower limit, weight) go on the factor without tangents
    # where there is one: fewer elements, and a zero factor zeroes value and tangents alike
    if isinstance(Br, Dual) and not isinstance(A, Dual):
        A, Br = Br, A
    if jmin:
        Br = _map(lambda x: _masked(j >= jmin, x), Br)
    if weight == "j":
        Br = _mul(Br, j.astype(jnp.float64).reshape((-1,) + (1,) * (nd - 1)))
    # a static order is an unrolled one, whose sums are faster as one reduction
    return _sum0(_mul(A, Br), one_reduction=k is not None)


def _conv_static(A, B, i: int, first: int, last: int, weight, nd: int):
    """``_conv`` at a static order ``i`` (the unrolled orders): the terms
    ``j = first..last`` only, ``A_j`` a slice and ``B_{i-j}`` a reversed slice."""
    Aw = _rows(A, first, last + 1)
    Bw = _map(lambda x: Interval._raw(jnp.flip(x.lo, 0), jnp.flip(x.hi, 0)), _rows(B, i - last, i - first + 1))
    if isinstance(Bw, Dual) and not isinstance(Aw, Dual):  # the weight on the factor without tangents
        Aw, Bw = Bw, Aw
    if weight == "j":
        Bw = _mul(Bw, np.arange(first, last + 1, dtype=np.float64).reshape((-1,) + (1,) * (nd - 1)))
    return _sum0(_mul(Aw, Bw), one_reduction=True)


class _Program:
    """A flattened jaxpr with constant folding, ready for series evaluation."""

    def __init__(self, fn: Callable, n_state: int, const_args, n_const: int = 0):
        spec = lambda n: jax.ShapeDtypeStruct((n,), jnp.float64)  # noqa: E731
        states = [spec(n_state)] + ([spec(n_const)] if n_const else [])
        closed = jax.make_jaxpr(fn)(
            *states,
            *[jax.ShapeDtypeStruct(jnp.shape(a.lo if isinstance(a, Interval) else a), jnp.float64) for a in const_args],
        )
        in_keys = ["x"] + (["q"] if n_const else []) + [f"p{k}" for k in range(len(const_args))]
        prog = flatten(closed, None, in_keys)
        self.ops, self.consts, self.out_keys = list(prog.ops), dict(prog.consts), list(prog.out_keys)
        self.const_args = const_args
        self.state_sizes = {"x": n_state, "q": n_const}
        # which keys depend on the state, in program order: a dict, not a set, so that the
        # traced program (and the persistent compilation cache's key) is the same in every
        # process (a set of strings iterates in an order that changes with PYTHONHASHSEED).
        # ``tc``: keys that depend on the constant states ``q`` only, whose series are
        # ``(c, 0, 0, ...)``: their coefficient 0 is computed once, before the order loop
        self.dep = dependents(self.ops, ["x"])
        self.tc = dependents(self.ops, ["q"], self.dep) if n_const else {}
        self.partners = {**partner_pairs(self.ops, self.dep), **partner_pairs(self.ops, self.tc)}
        for eqn, ins, _outs in self.ops:
            if any(k in self.dep or k in self.tc for k in ins) and not _has_series_rule(eqn.primitive):
                raise TaylorError(
                    f"ivjax.taylor: no series rule for primitive '{eqn.primitive.name}' on the state (equation: "
                    f"{eqn}); Taylor coefficients need smooth operations{_NON_SMOOTH_HINTS.get(eqn.primitive, '')}"
                )

    def fold_constants(self):
        """Values of all state-independent keys (points or intervals), computed once.

        With ``lift``'s bulk rules (results widened by an ulp instead of proved exact, a
        NaN bound made infinite): these fold the model's constants with its inputs inside
        every step's kernels, where the exactness proofs were about 7 % of the flight
        filter's equations."""
        vals = dict(self.consts)
        for k, a in enumerate(self.const_args):
            vals[f"p{k}"] = a
        for eqn, ins, outs in self.ops:
            if all(k not in self.dep and k not in self.tc for k in ins):
                res = eval_eqn(eqn, [vals[k] for k in ins], Arithmetic.BULK)
                for o, r in zip(outs, res):
                    vals[o] = r
        return vals


def _const_at(c, i):
    """Series coefficient ``i`` of a constant: ``c`` at ``i = 0``, else 0 (the series
    algebra broadcasts it against the other operand); a time-constant :class:`Dual`'s
    tangents likewise."""
    if _stacked(c):
        return Dual.stacked(_const_at(c.s, i), c.nv)
    if isinstance(c, Dual):
        return Dual(_const_at(c.v, i), _const_at(c.d, i))
    c = as_interval(c)
    z = jnp.zeros(c.shape)
    return Interval._raw(select(i == 0, c.lo, z), select(i == 0, c.hi, z))


# what users most often write that reaches a primitive without a series, and the smooth form
_NON_SMOOTH_HINTS = {
    lax.reduce_max_p: " (jax.nn.logsumexp and softmax subtract a max for float safety: write "
    "jnp.log(jnp.sum(jnp.exp(x))) and jnp.exp(x) / jnp.sum(jnp.exp(x)) instead)",
    **dict.fromkeys(
        (lax.max_p, lax.min_p, lax.abs_p, lax.clamp_p, lax.sign_p, lax.select_n_p),
        " (max/min/relu/clip/abs/sign/where switch between branches: the Taylor series of a step needs one "
        "smooth branch on the whole a priori enclosure)",
    ),
}


def _has_series_rule(primitive) -> bool:
    info = rules.entry(primitive)
    return info.series is not None or info.linear


def _shape_of(eqn):
    return eqn.outvars[0].aval.shape


def _coef_or_const(ctx, k, i):
    """Coefficient ``i`` of key ``k``: its series'; a float constant's (``c`` at order 0,
    else 0); an integer or boolean constant (index, predicate) as it is."""
    if not ctx.is_const(k):
        return ctx.coef(k, i)
    return _const_at(ctx.val(k), i) if _is_float_key(ctx.consts, k) else ctx.val(k)


def _reads_nothing(ins, outs, is_const):
    return ()


def _reads_operands_unless_constant(ins, outs, is_const):
    """A product's Cauchy sum reads both series; a product with a constant, one term."""
    return () if any(is_const(k) for k in ins) else ins


def _reads_quotient(ins, outs, is_const):
    """``q_i = (a_i - Σ_{j<i} q_j b_{i-j}) / b_0``: the quotient's and divisor's series."""
    return () if is_const(ins[1]) else (outs[0], ins[1])


@rules.defseries(lax.add_p, *rules.ADD_ANY, lax.sub_p, reads=_reads_nothing)
def _add_series(ctx, eqn, ins, outs, i):
    a, b = (_coef_or_const(ctx, k, i) for k in ins)
    return [_sub(a, b) if eqn.primitive is lax.sub_p else _add(a, b)]


@rules.defseries(lax.neg_p, reads=_reads_nothing)
def _neg_series(ctx, eqn, ins, outs, i):
    return [_neg(ctx.coef(ins[0], i))]


@rules.defseries(lax.mul_p, reads=_reads_operands_unless_constant)
def _mul_series(ctx, eqn, ins, outs, i):
    a, b = ins
    if ctx.is_const(a) or ctx.is_const(b):
        c, s = (a, b) if ctx.is_const(a) else (b, a)
        return [_mul(ctx.coef(s, i), ctx.val(c))]
    return [_conv(ctx.series[a], ctx.series[b], i, 0, 0)]


def _const_operand(c):
    """A constant as an operand of the series algebra: a time-constant :class:`Dual` as it is."""
    return c if isinstance(c, Dual) else as_interval(c)


def _dot_one(eqn, x: Interval, y: Interval) -> Interval:
    return dot_general_intervals(eqn, _iv(x), _iv(y), mul=ivm.mul_bulk)


def _dot(eqn, a, b, batched: bool):
    """``dot_general`` of coefficients with the product rule on tangents (leading axis
    of ``a``, ``b`` mapped when ``batched``; tangents are the trailing axis)."""
    base = jax.vmap(lambda x, y: _dot_one(eqn, x, y)) if batched else (lambda x, y: _dot_one(eqn, x, y))
    stacked = _stacked(a) or _stacked(b)
    if stacked:  # every value slot, the constant operand shared
        axes = [-1 if isinstance(x, Dual) else None for x in (a, b)]
        v = jax.vmap(base, in_axes=axes, out_axes=-1)(*[x.vals if isinstance(x, Dual) else x for x in (a, b)])
    else:
        v = base(_val(a), _val(b))
    parts = []
    if isinstance(a, Dual):
        parts.append(jax.vmap(lambda da: base(da, _val(b)), in_axes=-1, out_axes=-1)(a.d))
    if isinstance(b, Dual):
        parts.append(jax.vmap(lambda db: base(_val(a), db), in_axes=-1, out_axes=-1)(b.d))
    if not parts:
        return v
    d = parts[0] if len(parts) == 1 else ivm.add_bulk(parts[0], parts[1])
    return Dual.from_values(v, d) if stacked else Dual(v, d)


@rules.defseries(lax.dot_general_p, reads=_reads_operands_unless_constant)
def _dot_series(ctx, eqn, ins, outs, i):
    a, b = ins
    if ctx.is_const(a) or ctx.is_const(b):
        av = _const_operand(ctx.val(a)) if ctx.is_const(a) else ctx.coef(a, i)
        bv = _const_operand(ctx.val(b)) if ctx.is_const(b) else ctx.coef(b, i)
        return [_dot(eqn, av, bv, False)]
    A, B = _unrolled_operands(i, ctx.series[a], ctx.series[b])
    K1 = _val(A).shape[0]
    L = K1 if _static_order(i) is not None else _loop_terms(K1)
    terms = _dot(eqn, _rows(A, 0, L), _reversed_window(B, i, L), True)
    # the bulk products of the window's zero rows are not exact zeros: mask them
    keep = jnp.arange(L) <= i
    return [_sum0(_map(lambda x: _masked(keep, x), terms))]


@rules.defseries(lax.div_p, reads=_reads_quotient)
def _div_series(ctx, eqn, ins, outs, i):
    a, b = ins
    (q,) = outs
    num = _coef_or_const(ctx, a, i)
    if ctx.is_const(b):
        return [_div(num, _const_operand(ctx.val(b)))]
    Q, B = ctx.series[q], ctx.series[b]
    acc = _conv(Q, B, i, 0, 1)  # Σ_{j<i} q_j b_{i-j}
    return [_div(_sub(num, acc), _coef(B, 0))]


def _order_zero(i, u0, value, tangent_factor):
    """Order-0 coefficient ``v_0 = fn(u_0)`` (zeros at other orders): the elementary
    function runs once per series (``lax.cond`` on the unbatched loop index stays a
    real branch under vmap). ``tangent_factor(v_0, u_0)`` encloses ``fn'(u_0)``; the
    chain rule gives ``d v_0 = fn'(u_0) d u_0``."""

    def at_zero():
        if not isinstance(u0, Dual):
            return value(u0)
        v0 = value(u0.vals)  # every value slot in one call
        return _laid_out_as(u0, v0, ivm.mul_fast(_tan(tangent_factor(_first_slot(v0), u0.v)), u0.d))

    def elsewhere():
        return _zero_like(u0)

    return _at_order_zero(i, at_zero, elsewhere)


def _at_order_zero(i, at_zero, elsewhere):
    """``at_zero()`` at order 0, else ``elsewhere()``: a branch under the traced loop
    index, the one branch itself for an unrolled (static) order."""
    k = _static_order(i)
    if k is not None:
        return at_zero() if k == 0 else elsewhere()
    return lax.cond(i == 0, at_zero, elsewhere)


def _unary_parts(ctx, ins, outs, i, fn, tangent_factor):
    """``(U, V, u0, fn(u0) at order 0)`` for a unary series rule ``v = fn(u)``."""
    (u,), (v,) = ins, outs
    U, V = ctx.series[u], ctx.series[v]
    u0 = _coef(U, 0)
    return U, V, u0, _order_zero(i, u0, fn, tangent_factor)


def _index_over_i(i):
    """``i`` as an exact float divisor (1 at ``i = 0``, where the recurrence is not used)."""
    return jnp.maximum(i, 1).astype(jnp.float64)


@rules.defseries(lax.exp_p)
def _exp_series(ctx, eqn, ins, outs, i):
    U, V, _, zero = _unary_parts(ctx, ins, outs, i, el.exp, lambda v0, u0: v0)
    rec = _div_index(_conv(U, V, i, 1, 0, "j"), _index_over_i(i))
    return [_where(i == 0, zero, rec)]


@rules.defseries(lax.sin_p, lax.cos_p, hidden=lambda eqn: {"sincos": _shape_of(eqn)})
def _sincos_series(ctx, eqn, ins, outs, i):
    (u,), (v,) = ins, outs
    pair = ctx.prog.partners.get(outs[0])
    if pair is not None and not pair[1]:  # its partner, earlier, computed this coefficient
        return [ctx.coef(v, i)]
    other = pair[0] if pair is not None else ctx.hidden_key(outs[0], "sincos")
    is_sin = eqn.primitive is lax.sin_p
    s_key, c_key = (v, other) if is_sin else (other, v)
    U = ctx.series[u]
    u0 = _coef(U, 0)

    def at_zero():
        if not isinstance(u0, Dual):
            return el.sincos(u0, tight=False)  # bulk, like the rest of the series
        s0, c0 = el.sincos(u0.vals, tight=False)  # every value slot in one call
        ds = ivm.mul_fast(_tan(_first_slot(c0)), u0.d)
        dc = -ivm.mul_fast(_tan(_first_slot(s0)), u0.d)
        return _laid_out_as(u0, s0, ds), _laid_out_as(u0, c0, dc)

    def elsewhere():
        z = _zero_like(u0)
        return z, z

    z0 = _at_order_zero(i, at_zero, elsewhere)
    ii = _index_over_i(i)
    # c_i reads s_{<i} from the series s_i has been written to, so that every read of a
    # carried series comes before its row update in the data flow (else XLA copies it)
    ctx.write(s_key, i, _where(i == 0, z0[0], _div_index(_conv(U, ctx.series[c_key], i, 1, 0, "j"), ii)))
    ctx.write(c_key, i, _where(i == 0, z0[1], _neg(_div_index(_conv(U, ctx.series[s_key], i, 1, 0, "j"), ii))))
    return [ctx.coef(v, i)]


# ``fn'(u_0)`` of the unary rules below, from ``v_0 = fn(u_0)`` and ``u_0``, in the bulk
# kernels (a derivative unbounded over the box, 1/[u] with 0 in [u], is the whole line)


def _log_factor(v0, u0):
    return ivm.div_bulk(as_interval(1.0), u0)


def _sqrt_factor(v0, u0):
    return ivm.div_bulk(as_interval(1.0), ivm.scale_bulk(v0, 2.0))


def _atan_factor(v0, u0):
    return ivm.div_bulk(as_interval(1.0), ivm.add_bulk(as_interval(1.0), el.sqr(u0)))


@rules.defseries(lax.log_p)
def _log_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.log, _log_factor)
    ii = _index_over_i(i)
    acc = _div_index(_conv(V, U, i, 1, 1, "j"), ii)
    rec = _div(_sub(ctx.coef(ins[0], i), acc), u0)
    return [_where(i == 0, zero, rec)]


@rules.defseries(lax.sqrt_p)
def _sqrt_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.sqrt, _sqrt_factor)
    acc = _conv(V, V, i, 1, 1)
    rec = _div(_sub(ctx.coef(ins[0], i), acc), _mul(_coef(V, 0), 2.0))
    return [_where(i == 0, zero, rec)]


@rules.defseries(lax.atan_p, hidden=lambda eqn: {"atan_g": _shape_of(eqn)})
def _atan_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.atan, _atan_factor)
    g = ctx.hidden_key(outs[0], "atan_g")  # g = 1 + u^2, coefficient i computed first
    ctx.write(g, i, _add(_const_at(1.0, i), _conv(U, U, i, 0, 0)))
    G = ctx.series[g]
    ii = _index_over_i(i)
    num = _sub(_mul(ctx.coef(ins[0], i), ii), _conv(V, G, i, 1, 1, "j"))
    rec = _div(num, _mul(_coef(G, 0), ii))
    return [_where(i == 0, zero, rec)]


@rules.defseries(lax.tanh_p, hidden=lambda eqn: {"tanh_g": _shape_of(eqn)})
def _tanh_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.tanh, lambda v0, u0: ivm.sub_fast(1.0, el.sqr(v0)))
    g = ctx.hidden_key(outs[0], "tanh_g")  # g = 1 - v^2, coefficients < i available
    G = ctx.series[g]
    ii = _index_over_i(i)
    (v,) = outs
    ctx.write(v, i, _where(i == 0, zero, _div_index(_conv(U, G, i, 1, 0, "j"), ii)))
    V2 = ctx.series[v]
    ctx.write(g, i, _sub(_const_at(1.0, i), _conv(V2, V2, i, 0, 0)))
    return [ctx.coef(v, i)]


def _power_hidden(eqn):
    """``u^m`` is built by a chain of hidden series ``u^2, ..., u^m``."""
    m = 2 if eqn.primitive in rules.SQUARE else abs(int(eqn.params["y"]))
    return {f"pow{e}": eqn.invars[0].aval.shape for e in range(2, m + 1)}


@rules.defseries(lax.integer_pow_p, *rules.SQUARE, hidden=_power_hidden)
def _pow_series(ctx, eqn, ins, outs, i):
    (u,) = ins
    n = 2 if eqn.primitive in rules.SQUARE else int(eqn.params["y"])
    U = ctx.series[u]
    if n == 0:
        return [_const_at(1.0, i)]
    m = abs(n)
    # u^m by a chain of hidden series u^2, u^3, ..., u^m (small m in models)
    prev = U
    for e in range(2, m + 1):
        key = ctx.hidden_key(outs[0], f"pow{e}")
        ctx.write(key, i, _conv(prev, U, i, 0, 0))
        prev = ctx.series[key]
    if n > 0:
        return [ctx.coef(key, i)]
    (q,) = outs
    num = _const_at(1.0, i)
    acc = _conv(ctx.series[q], prev, i, 0, 1)
    return [_div(_sub(num, acc), _coef(prev, 0))]


class _SeriesStore(dict):
    """The series of one order: a read of a key that keeps no series is a rule-table bug."""

    def __missing__(self, k):
        raise TaylorError(
            f"ivjax.taylor: a series rule read the whole series of {k!r}, which keeps only its current "
            "coefficient: the rule's reads= (rules.defseries) must name every operand whose series it reads"
        )


class _Ctx:
    def __init__(self, prog, series, consts, hidden_keys, keys):
        self.prog = prog
        self.series = _SeriesStore(series)
        self.consts = consts
        self.hidden_keys = hidden_keys
        self.keys = keys  # the keys that depend on the state
        self.fresh = {}  # coefficient i of the keys computed so far in this order

    def is_const(self, k):
        return k not in self.keys

    def coef(self, k, i):
        """Coefficient ``i`` of the state-dependent key ``k``: as computed in this order
        (keys without a series keep only that), else read from its series."""
        if k in self.fresh:
            return self.fresh[k]
        return _coef(self.series[k], i)

    def write(self, k, i, value, shape=None):
        """Record coefficient ``i`` of ``k`` (and write it to ``k``'s series, if it has one)."""
        r = value if isinstance(value, Dual) else _to_interval(value)
        if shape is None:
            shape = _val(self.series[k]).shape[1:] if k in self.series else r.shape
        r = _to_row(r, shape)
        self.fresh[k] = r
        if k in self.series:
            self.series[k] = _set(self.series[k], i, r)

    def val(self, k):
        return self.consts[k]

    def hidden_key(self, out, tag):
        """The key of the hidden series ``tag`` of the equation whose output key is ``out``
        (output keys are unique per equation of the program; equation objects are not: a
        helper called twice is inlined twice)."""
        return self.hidden_keys[(out, tag)]


def _hidden_specs(prog, keys):
    """``{(output key, tag): shape}``: the hidden series the series rules of the equations on
    ``keys`` declare."""
    specs = {}
    for eqn, _ins, outs in prog.ops:
        hidden = rules.entry(eqn.primitive).hidden
        if hidden is not None and _runs_on(outs, keys) and outs[0] not in prog.partners:
            specs.update({(outs[0], tag): shape for tag, shape in hidden(eqn).items()})
    return specs


def _runs_on(outs, keys) -> bool:
    """Whether an equation computes keys of ``keys`` (those on the state, or on the constant
    states only)."""
    return outs[0] in keys


def _is_float_operand(c) -> bool:
    """An interval or float point operand (tangent zero), as opposed to an index or predicate."""
    return isinstance(c, Interval) or (
        not isinstance(c, (BoolInterval, IntInterval)) and jnp.issubdtype(jnp.result_type(c), jnp.floating)
    )


def _linear_eqn(eqn, coefs):
    """A linear/structural primitive on coefficients: ``lift``'s rule on the values and,
    vmapped over the trailing axis, on the tangents (float constants have zero tangent;
    integer and boolean operands — indices, predicates — are shared)."""
    duals = [c for c in coefs if isinstance(c, Dual)]
    if duals and _stacked(*duals):
        # values and tangents as one vmapped rule over the stacked arrays' last axis: a
        # float constant as a Dual (its value in every slot, zero tangents), indices and
        # predicates shared
        layout, n = duals[0].layout, duals[0].d.shape[-1]
        coefs = [layout.constant(_iv(c), n) if not isinstance(c, Dual) and _is_float_operand(c) else c for c in coefs]
        outs = jax.vmap(
            lambda *a: [_to_interval(r) for r in eval_eqn(eqn, list(a))],
            in_axes=[-1 if isinstance(c, Dual) else None for c in coefs],
            out_axes=-1,
            axis_size=duals[0].s.shape[-1],
        )(*[c.s if isinstance(c, Dual) else c for c in coefs])
        return [Dual.stacked(o, duals[0].nv) for o in outs]
    vals = [_val(c) for c in coefs]
    res = [_to_interval(r) for r in eval_eqn(eqn, vals)]
    if not duals:
        return res
    n = duals[0].d.shape[-1]
    axes, targs = [], []
    for c in coefs:
        if isinstance(c, Dual):
            axes.append(-1)
            targs.append(c.d)
        elif _is_float_operand(c):
            axes.append(None)
            targs.append(_zero_like(as_interval(c)))
        else:
            axes.append(None)
            targs.append(c)
    tans = jax.vmap(
        lambda *a: [_to_interval(r) for r in eval_eqn(eqn, list(a))], in_axes=axes, out_axes=-1, axis_size=n
    )(*targs)
    return [Dual(v, d) for v, d in zip(res, tans)]


@dataclass(frozen=True)
class ConstantStates:
    """A right-hand side whose states after the first ``n_states`` are constant in time.

    ``ConstantStates(f, n)(z, *params) = (f(z[:n], z[n:], *params), 0)``: uncertain
    parameters carried as states with ``p' = 0`` (Remark III.2). Called, it is that
    right-hand side on ``z``; :func:`taylor_coefficients` also uses the structure: the
    series of anything computed from the parameters alone is ``(c, 0, 0, ...)``, so it is
    evaluated once (with its tangents) instead of at every order, and a product with it
    is one term per order instead of a Cauchy sum.
    """

    f: Callable
    n_states: int

    def __call__(self, z, *params):
        n = self.n_states
        return jnp.concatenate([self.f(z[:n], z[n:], *params), jnp.zeros_like(z[n:])])


@compiled_when_eager
def taylor_coefficients(f: Callable, x: Interval, order: int, *params, jacobians: bool = False, unroll: bool = False):
    """Enclosures of the normalised Taylor coefficients ``x[0..order]`` of ``x' = f(x, *params)``.

    Args:
        f: right-hand side ``f(x, *params) -> dx/dt`` written with ``jax.numpy``
            (autonomous; see :func:`extend_time` otherwise), or a
            :class:`ConstantStates` (uncertain parameters as constant states).
        x: box of states at the expansion time, :class:`Interval` ``(n,)``
            (a degenerate box gives the coefficients at a point).
        order: ``k``; coefficients ``0..k`` are returned.
        *params: parameters, arrays (exact) or :class:`Interval` s.
        jacobians: also return ``∂x[i]/∂x(0)`` over the box, propagated as
            ``n`` forward-mode tangents through the same series recurrences.
        unroll: run the orders in a Python loop, each on the rows it needs
            (module doc): about half the arithmetic at order 8 and a program about
            ``order`` times larger. The same enclosures up to the rounding of sums
            with fewer zero terms.

    Returns:
        :class:`Interval` of shape ``(order + 1, n)``: row ``i`` encloses
        ``x^{(i)}/i!`` for every initial state in ``x`` and parameter in
        ``params``; with ``jacobians=True`` also an :class:`Interval`
        ``(order + 1, n, n)`` whose ``[i, a, b]`` encloses ``∂x_a[i]/∂x_b(0)``.
        ``jit``/``vmap``-able; called eagerly, one compiled program per signature
        (``f``, ``order`` and the flags are static).
    """
    # the looped orders stack value and tangents; the unrolled ones keep them apart, which
    # measured faster on large batches (4,096 boxes, XLA's default emitters: 78k-84k
    # box-steps/s stacked against 92k-100k)
    layout = DualLayout(0 if unroll else 1) if jacobians else None
    return _taylor_coefficients(f, as_interval(x), order, params, layout, unroll)


def coefficients_with_jacobians_and_values(f: Callable, x: Interval, others: Interval, order: int, *params):
    """:func:`taylor_coefficients` with ``jacobians=True`` over the box ``x``, and the
    coefficients alone over each box of ``others``, in one run of the looped orders.

    The values over ``others`` ride in the value slots of the run's :class:`Dual` s beside
    the value over ``x``: every rule on values runs once for all of them (one copy in the
    program, where separate runs were a copy each), the tangents' rules read ``x``'s.
    A validated step needs the coefficients at a point, over the a priori enclosure and,
    with their Jacobians, over the box: ``others`` are the point and the enclosure.

    Args:
        f, x, order, *params: as for :func:`taylor_coefficients` (``x`` is ``(n,)``).
        others: ``Interval (E, n)``.

    Returns:
        ``(coeffs, jacobians, others_coeffs)``: :class:`Interval` s ``(order + 1, n)``,
        ``(order + 1, n, n)`` and ``(E, order + 1, n)``, each the enclosure
        :func:`taylor_coefficients` gives for its box (up to the rounding XLA's fusion of
        the joined program may change).
    """
    x, others = as_interval(x), as_interval(others)
    return _taylor_coefficients(f, x, order, params, DualLayout(1 + others.shape[0]), False, others=others)


def _taylor_coefficients(f, x: Interval, order: int, params, layout: DualLayout | None, unroll: bool, others=None):
    """The series run. ``layout``: the :class:`DualLayout` of the tangent-carrying series
    (``None``: no tangents, the series are :class:`Interval` s); with ``others``
    (``Interval (E, n)``) it is stacked with ``V = 1 + E`` values, ``x``'s in slot 0."""
    jacobians = layout is not None
    n = x.shape[-1]
    m = n - f.n_states if isinstance(f, ConstantStates) else 0
    prog = _Program(f.f if m else f, n - m, params, n_const=m)
    out_key = prog.out_keys[0]
    if out_key not in prog.dep and out_key not in prog.tc:
        raise TaylorError("ivjax.taylor: f does not depend on the state")
    consts = prog.fold_constants()
    eye = jnp.eye(n)

    def seed(rows):
        """The state's (or the constant states') coefficient 0: the boxes' rows, with
        tangents the identity's rows."""
        box = Interval._raw(x.lo[rows], x.hi[rows])
        if not jacobians:
            return box
        tangents = Interval._raw(eye[rows], eye[rows])
        if others is None:
            return layout.dual(box, tangents)
        vals = [
            jnp.concatenate([a[rows][:, None], b[:, rows].T], axis=-1)
            for a, b in ((x.lo, others.lo), (x.hi, others.hi))
        ]
        return Dual.from_values(Interval._raw(*vals), tangents)

    xs = seed(slice(0, n - m))
    if m:  # the constant states' keys: coefficient 0 once, at a static order 0
        q = seed(slice(n - m, n))
        tc_specs = _hidden_specs(prog, prog.tc)
        tc_hidden = {spec: f"g{idx}" for idx, spec in enumerate(tc_specs)}
        tc_series = _zero_series(prog, prog.tc, tc_specs, tc_hidden, 1, n, layout)
        tc_series["q"] = _set(tc_series["q"], 0, q)
        tc_series = _series_order(prog, consts, tc_hidden, tc_series, 0, prog.tc).series
        consts.update({k: _coef(tc_series[k], 0) for k in prog.tc})
    specs = _hidden_specs(prog, prog.dep)
    hidden_keys = {spec: f"h{idx}" for idx, spec in enumerate(specs)}
    series = _zero_series(prog, _series_keys(prog, prog.dep), specs, hidden_keys, order + 1, n, layout)
    series["x"] = _set(series["x"], 0, xs)

    # x[i] rides in the carry beside the series: the state's reads then come from it, not
    # from the series that the order's last row update writes (XLA fuses those reads into
    # other updates, which it cannot order before that write, and copies the series)
    def body(i, carry):
        series, x_i = carry
        ctx = _series_order(prog, consts, hidden_keys, series, i, prog.dep, fresh={"x": x_i})
        # x[i+1] = f[i] / (i + 1)
        f_i = _div_index(_coef_or_const(ctx, out_key, i), (i + 1).astype(jnp.float64))
        if jacobians and not isinstance(f_i, Dual):  # the carry's structure, whatever f depends on
            f_i = layout.constant(_iv(f_i), n)
        x_next = _to_row(f_i, x_i.shape)
        cur = dict(ctx.series)
        cur["x"] = _set(cur["x"], i + 1, x_next)
        return cur, x_next

    if unroll:  # static orders: the sums read only the rows they need (_unrolled_operands)
        x_i = xs
        for i in range(order):
            series, x_i = body(np.int32(i), (series, x_i))
    else:
        series, _ = batched_fori_loop(0, order, body, (series, xs), like=x.lo)
    xs = series["x"]
    if m:  # the constant states' series: (q, 0, ...), tangents (e_q, 0, ...)
        qs = _zero_series(prog, {"q": None}, {}, {}, order + 1, n, layout)["q"]
        join = lambda a, b: Interval._raw(jnp.concatenate([a.lo, b.lo], 1), jnp.concatenate([a.hi, b.hi], 1))  # noqa: E731
        xs = _map(join, xs, _set(qs, 0, q))
    if others is not None:
        rest = Interval._raw(xs.vals.lo[..., 1:], xs.vals.hi[..., 1:])
        return xs.v, xs.d, Interval._raw(jnp.moveaxis(rest.lo, -1, 0), jnp.moveaxis(rest.hi, -1, 0))
    return (xs.v, xs.d) if jacobians else xs


def _zero_series(prog, keys, specs, hidden_keys, K1: int, n: int, layout: DualLayout | None) -> dict:
    """Zero series (``K1`` coefficients, the leading axis) for ``keys`` (``"x"``, ``"q"``
    and keys of ``prog``) and the hidden series ``hidden_keys``: :class:`Interval` s
    without ``layout``, else :class:`Dual` s with ``n`` tangents in ``layout``."""
    shapes = {}
    for eqn, _ins, outs in prog.ops:
        for o, ov in zip(outs, eqn.outvars):
            shapes[o] = ov.aval.shape
    shapes.update({key: specs[spec] for spec, key in hidden_keys.items()})
    shapes.update({k: (prog.state_sizes[k],) for k in ("x", "q") if k in keys})

    def zeros(shape):
        if layout is not None:
            return layout.zeros((K1,) + tuple(shape), n)
        z = jnp.zeros((K1,) + tuple(shape))
        return Interval._raw(z, z)

    return {k: zeros(shapes[k]) for k in list(keys) + list(hidden_keys.values())}


def _series_order(prog, consts, hidden_keys, cur: dict, i, keys, fresh=None) -> _Ctx:
    """Coefficient ``i`` of every key of ``keys`` (and hidden series), in program order,
    from the coefficients ``< i`` (and the state's ``i``) already in ``cur`` (or ``fresh``).
    Returns the context: its ``series`` (a copy of ``cur`` with the rows written) and
    ``fresh``."""
    ctx = _Ctx(prog, cur, consts, hidden_keys, keys)
    ctx.fresh.update(fresh or {})
    for eqn, ins, outs in prog.ops:
        if not _runs_on(outs, keys):
            continue
        series_rule = rules.entry(eqn.primitive).series
        if series_rule is not None:
            res = series_rule(ctx, eqn, ins, outs, i)
        else:  # linear / structural: lift's rule on the coefficients
            res = _linear_eqn(eqn, [_coef_or_const(ctx, k, i) for k in ins])
        for o, r, ov in zip(outs, res, eqn.outvars):
            if o not in ctx.fresh:  # not written by the rule itself
                ctx.write(o, i, r, ov.aval.shape)
    return ctx


def _to_row(r, shape):
    """A coefficient broadcast to its key's shape (tangents, if any, likewise)."""
    if tuple(r.shape) == tuple(shape):
        return r
    if _stacked(r):
        return Dual.stacked(_to_row(r.s, tuple(shape) + r.s.shape[-1:]), r.nv)
    if isinstance(r, Dual):
        n = r.d.shape[-1]
        return Dual(_to_row(r.v, shape), _to_row(r.d, tuple(shape) + (n,)))
    return Interval._raw(jnp.broadcast_to(r.lo, shape), jnp.broadcast_to(r.hi, shape))


def _series_keys(prog, keys) -> dict:
    """The keys of ``keys`` whose whole series some rule reads (its ``reads`` in the rule
    table; linear rules read only coefficient ``i``), in program order, and the state
    ``x``. The others keep only their current coefficient: a series per key was a
    full-array row update per key and order in the loop carry."""
    out = {"x": None} if "x" in keys else {}
    is_const = lambda k: k not in keys  # noqa: E731
    for eqn, ins, outs in prog.ops:
        info = rules.entry(eqn.primitive)
        if not _runs_on(outs, keys) or info.series is None:
            continue
        read = list(ins) + list(outs) if info.series_reads is None else info.series_reads(ins, outs, is_const)
        out.update(dict.fromkeys(k for k in read if k in keys))
    return out


def _is_float_key(consts, k):
    v = consts[k]
    if isinstance(v, (Interval, Dual)):
        return True
    if isinstance(v, (BoolInterval, IntInterval)):
        return False
    return jnp.issubdtype(jnp.result_type(v), jnp.floating)


def _to_interval(r):
    if isinstance(r, Interval):
        return r
    if isinstance(r, (BoolInterval, IntInterval)):
        raise TaylorError("ivjax.taylor: uncertain boolean/integer values on the state are not supported")
    return as_interval(r)


# --- system transformations ---------------------------------------------------------


def variational_system(f: Callable, n: int) -> Callable:
    """The augmented right-hand side ``(x, vec V) -> (f(x), vec(J_f(x) V))``.

    Its Taylor coefficients from ``V(0) = I`` are ``(x[i], ∂x[i]/∂x(0))``.
    """
    jac = jax.jacfwd(f, argnums=0)

    def aug(z, *params):
        x = z[:n]
        V = z[n:].reshape(n, n)
        return jnp.concatenate([f(x, *params), (jac(x, *params) @ V).reshape(-1)])

    return aug


@compiled_when_eager
def ode_taylor_kernel(f: Callable, x: Interval, order: int, *params):
    """Coefficients ``x[0..order]`` and Jacobians ``∂x[i]/∂x(0)`` over the box ``x``.

    Returns ``(coeffs (order+1, n), jacobians (order+1, n, n))`` (forward-mode
    tangents through the series interpreter; :func:`variational_system` is the
    dense formulation of the same quantity, kept as a cross-check).
    """
    return taylor_coefficients(f, as_interval(x), order, *params, jacobians=True)


def extend_parameters(f: Callable, n_state: int) -> Callable:
    """Uncertain parameters as extra states with ``p' = 0`` (Remark III.2).

    ``f(x, p)`` becomes ``g(z) = (f(z[:n], z[n:]), 0)`` with ``z = (x, p)``, a
    :class:`ConstantStates`, whose structure the Taylor interpreter uses.
    """
    return ConstantStates(f, n_state)


def extend_time(f: Callable) -> Callable:
    """A non-autonomous ``f(t, x, *args)`` as an autonomous one in ``z = (x, t)``, ``t' = 1`` (Remark III.1)."""

    def g(z, *rest):
        x, t = z[:-1], z[-1]
        return jnp.concatenate([f(t, x, *rest), jnp.ones((1,))])

    return g
