"""The interval rules of JAX's first-order primitives, registered in the primitive table
(:mod:`ivjax.rules`): arithmetic, elementary functions, order, powers, sums and products,
structure and indexing, comparisons and selections (DESIGN §3).

Each rule maps the operands' enclosures (points, :class:`~ivjax.Interval`\\ s, the
uncertain values of :mod:`ivjax._src.uncertain`) to enclosures of the results, rounding
included: ``rule(eqn, invals)`` where the rule is the same in every arithmetic mode, or a
separate rule registered per mode (``definterval(p, fast=True)``, ``bulk=True``). The
higher-order primitives (calls, ``cond``, loops), whose rules run the interpreter on a
sub-jaxpr, are registered with it in :mod:`ivjax.lift`.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import elementary as el
from . import interval as ivm
from . import rules
from .errors import LiftError
from .interval import Interval, as_interval, interval_sum
from .rounding import INF, TINY, down, select, up
from .rules import Arithmetic
from .uncertain import UNCERTAIN, BoolInterval, IntInterval, bounds_apply, is_float_dtype, is_point, to_interval

__all__ = ["bind_points", "dot_general_intervals", "select_by_range"]


# --- kinds of primitive: the shared primitive table (ivjax._src.rules) --------------

# Structural primitives: the same map on lo and hi (exact on points, and for intervals
# it is the primitive applied to both bounds, see _structural below).
_STRUCTURAL = (
    lax.broadcast_in_dim_p,
    lax.reshape_p,
    lax.squeeze_p,
    lax.concatenate_p,
    lax.slice_p,
    lax.transpose_p,
    lax.rev_p,
    lax.pad_p,
    *rules.MOVED_STRUCTURAL,
)
_STOP_GRADIENT = rules.jax_primitives("stop_gradient_p")
rules.defexact(
    *_STRUCTURAL,
    lax.dynamic_slice_p,
    lax.dynamic_update_slice_p,
    lax.gather_p,
    lax.scatter_p,
    lax.select_n_p,
    lax.lt_p,
    lax.le_p,
    lax.gt_p,
    lax.ge_p,
    lax.eq_p,
    lax.ne_p,
    lax.and_p,
    lax.or_p,
    lax.not_p,
    lax.xor_p,
    lax.iota_p,
    lax.max_p,
    lax.min_p,
    lax.neg_p,
    lax.abs_p,
    lax.sign_p,
    lax.floor_p,
    lax.ceil_p,
    lax.round_p,
    lax.reduce_max_p,
    lax.reduce_min_p,
    lax.argmax_p,
    lax.argmin_p,
    lax.is_finite_p,
    lax.clamp_p,
    lax.sort_p,
    *_STOP_GRADIENT,
    lax.reduce_and_p,
    lax.reduce_or_p,
)
# Primitives at which a function of the state can jump: a mean-value form through them
# would use a derivative (zero, from jacfwd) that says nothing about the jump. stop_gradient
# is smooth, but jacfwd takes its derivative as zero: the same false mean-value form.
rules.defjump(
    *_STOP_GRADIENT,
    lax.floor_p,
    lax.ceil_p,
    lax.round_p,
    lax.sign_p,
    lax.rem_p,
    lax.nextafter_p,
    lax.is_finite_p,
    lax.argmax_p,
    lax.argmin_p,
    lax.while_p,
    lax.scan_p,
    lax.sort_p,
)


def bind_points(eqn, invals):
    out = eqn.primitive.bind(*invals, **eqn.params)
    return list(out) if eqn.primitive.multiple_results else [out]


def _binary(fn):
    def rule(eqn, invals):
        a, b = invals
        return [fn(to_interval(a), to_interval(b))]

    return rule


def _unary(fn):
    def rule(eqn, invals):
        return [fn(to_interval(invals[0]))]

    return rule


_LN2 = Interval._raw(np.float64(el.LN2[0]), np.float64(el.LN2[1]))  # ln 2, enclosed (numpy: no device work at import)
_BINARY = {
    lax.add_p: ivm.add,
    **dict.fromkeys(rules.ADD_ANY, ivm.add),
    lax.sub_p: ivm.sub,
    lax.mul_p: ivm.mul,
    lax.div_p: ivm.div,
    lax.atan2_p: el.atan2,  # lax.atan2(y, x): the angle of (x, y)
}
# Proof-free variants for lift(f, tight=False). Not for div: with div_fast (quotients
# widened without the exactness test) XLA CPU fuses the flight model's divisions into a
# program that runs 400x slower (5.6 s against 14 ms for 4096 boxes, measured); the tight
# division keeps its speed there.
_BINARY_FAST = {
    lax.add_p: ivm.add_fast,
    **dict.fromkeys(rules.ADD_ANY, ivm.add_fast),
    lax.sub_p: ivm.sub_fast,
    lax.mul_p: ivm.mul_fast,
}
_UNARY = {
    lax.neg_p: lambda x: -x,
    lax.abs_p: el.abs,
    lax.sqrt_p: el.sqrt,
    lax.rsqrt_p: el.rsqrt,
    lax.exp_p: el.exp,
    lax.expm1_p: el.expm1,
    lax.log_p: el.log,
    lax.log1p_p: el.log1p,
    lax.sin_p: el.sin,
    lax.cos_p: el.cos,
    lax.tan_p: el.tan,
    lax.atan_p: el.atan,
    lax.tanh_p: el.tanh,
    lax.sinh_p: el.sinh,
    lax.cosh_p: el.cosh,
    lax.asin_p: el.asin,
    lax.acos_p: el.acos,
    lax.asinh_p: el.asinh,
    lax.acosh_p: el.acosh,
    lax.atanh_p: el.atanh,
    lax.erf_p: el.erf,
    lax.erfc_p: el.erfc,
    lax.cbrt_p: el.cbrt,
    **dict.fromkeys(rules.SQUARE, el.sqr),
    lax.logistic_p: lambda x: ivm.div(1.0, ivm.add(1.0, el.exp(-x))),
    lax.exp2_p: lambda x: el.exp(ivm.mul(x, _LN2)),
}


# Finite-operand kernels for lift(f, bulk=True), each made an enclosure whatever its
# operands by ivm.nan_to_entire (a NaN bound, from 0 * inf, inf / inf, an empty operand
# or the widening of an overflow, becomes infinite): no NaN reaches a comparison or a
# select of the model. A point operand of a product is exact: two products, not four.
def _bulk_product_rule(eqn, invals):
    x, y = invals
    if is_point(x) or is_point(y):
        v, c = (y, x) if is_point(x) else (x, y)
        return [ivm.scale_bulk(to_interval(v), c)]
    return [ivm.mul_bulk(to_interval(x), to_interval(y))]


def _nan_guarded(rule):
    return lambda eqn, invals: [ivm.nan_to_entire(r) for r in rule(eqn, invals)]


_BINARY_BULK = {
    lax.add_p: _binary(ivm.add_bulk),
    **dict.fromkeys(rules.ADD_ANY, _binary(ivm.add_bulk)),
    lax.sub_p: _binary(ivm.sub_bulk),
    lax.mul_p: _bulk_product_rule,
    lax.div_p: _binary(ivm.div_bulk),
}
_UNARY_FAST = {lax.sin_p: lambda x: el.sincos(x, tight=False)[0], lax.cos_p: lambda x: el.sincos(x, tight=False)[1]}
for _table, _wrap, _fast in (
    (_BINARY, _binary, False),
    (_BINARY_FAST, _binary, True),
    (_UNARY, _unary, False),
    (_UNARY_FAST, _unary, True),
):
    for _prim, _fn in _table.items():
        rules.definterval(_prim, fast=_fast)(_wrap(_fn))
for _prim, _rule in _BINARY_BULK.items():
    rules.definterval(_prim, bulk=True)(_nan_guarded(_rule))
rules.defpartners(lax.sin_p, lax.cos_p, lambda x, mode: el.sincos(x, tight=mode is Arithmetic.TIGHT))


def _order(name: str, a, b) -> Interval:
    """``max`` / ``min`` of two operands, exact on bounds.

    A float point operand ``c`` may hold values that are no real number. At the identity of
    the operation (``-inf`` for ``max``, ``+inf`` for ``min``: ``jax.nn.logsumexp`` writes
    ``max(-inf, m)``, ``jnp.clip(x, 0, jnp.inf)`` a ``min`` with ``+inf``) the result is the
    other operand, which is a real: the operation is done on its bounds. At the other
    infinity, or NaN, the result is no real number, and that element is the whole line (as
    the bulk rules make a NaN bound, and as ``select_n`` treats such a case). One traced
    decision per element, so the rule gives the same enclosure eagerly and under ``jit``,
    whether ``c`` is a constant or a traced argument."""
    fn, identity = (jnp.maximum, -INF) if name == "max" else (jnp.minimum, INF)
    order = el.maximum if name == "max" else el.minimum
    for c, v in ((a, b), (b, a)):
        if is_point(c) and isinstance(v, Interval) and is_float_dtype(jnp.result_type(c)):
            c = jnp.asarray(c, jnp.float64)
            real = jnp.isfinite(c)
            finite = order(v, as_interval(jnp.where(real, c, 0.0)))
            at_identity = c == identity
            lo = select(real, finite.lo, select(at_identity, fn(v.lo, c), -INF))
            hi = select(real, finite.hi, select(at_identity, fn(v.hi, c), INF))
            return ivm._with_empty(Interval._raw(lo, hi), v)
    return order(to_interval(a), to_interval(b))


@rules.definterval(lax.max_p, lax.min_p)
def _order_rule(eqn, invals):
    return [_order("max" if eqn.primitive is lax.max_p else "min", *invals)]


@rules.definterval(*_STOP_GRADIENT)
def _stop_gradient_rule(eqn, invals):
    """The identity on values (it only stops derivatives)."""
    return [invals[0]]


@rules.definterval(lax.is_finite_p)
def _is_finite_rule(eqn, invals):
    """Certainly true where both bounds are finite (the value is a real of bounded size,
    whose computation did not overflow), possibly true everywhere: an infinite bound means
    an unbounded range or a possible overflow, so the answer is uncertain there (a ``where``
    on it takes the hull of both branches)."""
    x = to_interval(invals[0])
    return [BoolInterval(jnp.isfinite(x.lo) & jnp.isfinite(x.hi), jnp.ones(x.shape, bool))]


@rules.definterval(lax.integer_pow_p)
def _integer_pow_rule(eqn, invals):
    return [el.pown(to_interval(invals[0]), eqn.params["y"])]


@rules.definterval(lax.pow_p)
def _pow_rule(eqn, invals):
    """``lax.pow(x, y)``: real for ``x >= 0`` (IEEE 1788 ``pow``, :func:`ivjax.pow`) and, as
    in C and XLA, for ``x < 0`` at the integer ``y``, where ``x^y = ±|x|^y`` (``+`` for even
    ``y``). A concrete scalar integer ``y`` is :func:`ivjax.pown`. Otherwise (a traced, an
    array or an uncertain exponent) the negative part of ``x`` adds ``|x|^y`` with the sign
    of ``(-1)^y`` where ``y`` is one known integer, and ``[-M, M]`` (``M`` the largest
    ``|x|^y``) where ``[y]`` contains several integers; a ``[y]`` without an integer adds
    nothing (``x^y`` is NaN there: no real number to enclose)."""
    x, y = invals
    if is_point(y) and not isinstance(y, jax.core.Tracer):
        ya = np.asarray(y)
        if ya.ndim == 0 and float(ya).is_integer() and abs(float(ya)) < 2**31:
            return [el.pown(to_interval(x), int(ya))]
    X, Y = to_interval(x), to_interval(y)
    X, Y = ivm._broadcast(X, Y)
    nonnegative = el.pow(X, Y)
    # magnitudes of the negative part of X, and the powers they give
    magnitude = Interval._raw(jnp.maximum(-X.hi, 0.0), -X.lo)
    power = el.pow(magnitude, Y)
    first, last = jnp.ceil(Y.lo), jnp.floor(Y.hi)
    one_integer = first == last
    odd = one_integer & (jnp.floor(first / 2) * 2 != first)
    signed = Interval._raw(
        select(one_integer, select(odd, -power.hi, power.lo), -power.hi), select(odd, -power.lo, power.hi)
    )
    has_negative = (X.lo < 0) & (first <= last) & ~ivm.is_empty(Y)
    negative = ivm._with_empty(signed, power)
    out = ivm.hull(nonnegative, negative)
    return [Interval._raw(select(has_negative, out.lo, nonnegative.lo), select(has_negative, out.hi, nonnegative.hi))]


@rules.definterval(lax.sign_p, lax.floor_p, lax.ceil_p, lax.round_p)
def _monotone_exact_rule(eqn, invals):
    return [bounds_apply(lambda v: eqn.primitive.bind(v, **eqn.params), invals[0])]


@rules.definterval(lax.clamp_p)
def _clamp_rule(eqn, invals):
    lo, x, hi = invals
    return [_order("min", _order("max", to_interval(x), lo), hi)]


@rules.definterval(lax.reduce_sum_p)
def _reduce_sum_rule(eqn, invals):
    return [interval_sum(to_interval(invals[0]), eqn.params["axes"])]


@rules.definterval(lax.reduce_max_p, lax.reduce_min_p, lax.cummax_p, lax.cummin_p)
def _reduce_order_rule(eqn, invals):
    x = to_interval(invals[0])
    return [bounds_apply(lambda v: eqn.primitive.bind(v, **eqn.params), x)]


def dot_general_intervals(eqn, a: Interval, b: Interval, mul: Callable = None) -> Interval:
    """``dot_general`` of two interval arrays with the equation's dimension numbers:
    elementwise interval products (``mul``, default :func:`ivjax.interval.mul`) and one
    rigorous sum over the contracting axes."""
    mul = ivm.mul if mul is None else mul
    (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
    lf = [d for d in range(a.ndim) if d not in lc and d not in lb]
    rf = [d for d in range(b.ndim) if d not in rc and d not in rb]
    perm_a = list(lb) + lf + list(lc)
    perm_b = list(rb) + rf + list(rc)
    at = Interval._raw(jnp.transpose(a.lo, perm_a), jnp.transpose(a.hi, perm_a))
    bt = Interval._raw(jnp.transpose(b.lo, perm_b), jnp.transpose(b.hi, perm_b))
    nb, nlf, nrf, nc = len(lb), len(lf), len(rf), len(lc)
    bshape = at.shape[:nb]
    lfs = at.shape[nb : nb + nlf]
    rfs = bt.shape[nb : nb + nrf]
    cs = at.shape[nb + nlf :]
    a_e = at.reshape(bshape + lfs + (1,) * nrf + cs)
    b_e = bt.reshape(bshape + (1,) * nlf + rfs + cs)
    prod = mul(a_e, b_e)
    axes = tuple(range(nb + nlf + nrf, nb + nlf + nrf + nc))
    return interval_sum(prod, axes) if nc else prod


@rules.definterval(lax.dot_general_p)
def _dot_general_rule(eqn, invals):
    return [dot_general_intervals(eqn, to_interval(invals[0]), to_interval(invals[1]))]


@rules.definterval(lax.dot_general_p, fast=True)
def _dot_general_fast_rule(eqn, invals):
    return [dot_general_intervals(eqn, to_interval(invals[0]), to_interval(invals[1]), mul=ivm.mul_fast)]


# --- structural rules: the same map on both bounds ------------------------------------


def _structural(eqn, invals):
    """Apply the primitive to lo and hi; point operands are shared by both."""
    if not any(isinstance(v, UNCERTAIN) for v in invals):
        return bind_points(eqn, invals)
    float_ops = [isinstance(v, Interval) or (is_point(v) and is_float_dtype(jnp.result_type(v))) for v in invals]
    kinds = {type(v) for v in invals if isinstance(v, UNCERTAIN)}
    if len(kinds) > 1:
        raise LiftError(f"ivjax.lift: '{eqn.primitive.name}' mixes interval kinds {kinds}")
    kind = kinds.pop()
    lo_args, hi_args = [], []
    for v, is_f in zip(invals, float_ops):
        if kind is Interval and is_f:
            iv = to_interval(v)
            lo_args.append(iv.lo)
            hi_args.append(iv.hi)
        elif isinstance(v, IntInterval):
            lo_args.append(v.lo)
            hi_args.append(v.hi)
        elif isinstance(v, BoolInterval):
            lo_args.append(v.certain)
            hi_args.append(v.possible)
        else:
            lo_args.append(v)
            hi_args.append(v)
    lo = bind_points(eqn, lo_args)
    hi = bind_points(eqn, hi_args)
    return [kind._raw(l, h) if kind is Interval else kind(l, h) for l, h in zip(lo, hi)]


def _structural_index_checked(eqn, invals, data_positions):
    for i, v in enumerate(invals):
        if i not in data_positions and isinstance(v, UNCERTAIN):
            raise LiftError(
                f"ivjax.lift: '{eqn.primitive.name}' with an uncertain index operand is not supported "
                "(indices must not depend on interval inputs)"
            )
    return _structural(eqn, invals)


rules.definterval(*_STRUCTURAL, lax.reduce_precision_p)(_structural)


def _indexed_rule(data_positions):
    """Rule for primitives with data operands at ``data_positions`` and point indices:
    data operands are promoted together to intervals, then mapped on both bounds."""

    def rule(eqn, invals):
        if any(isinstance(invals[k], Interval) for k in data_positions):
            invals = [to_interval(v) if k in data_positions else v for k, v in enumerate(invals)]
        return _structural_index_checked(eqn, invals, data_positions)

    return rule


rules.definterval(lax.dynamic_slice_p, lax.gather_p)(_indexed_rule({0}))
rules.definterval(lax.dynamic_update_slice_p)(_indexed_rule({0, 1}))
rules.definterval(lax.scatter_p)(_indexed_rule({0, 2}))


@rules.definterval(lax.scatter_add_p)
def _scatter_add_rule(eqn, invals):
    """Scatter-add rounds like a sum: bound it by the count of terms per slot."""
    op, idx, upd = invals
    if isinstance(idx, UNCERTAIN):
        raise LiftError("ivjax.lift: scatter-add with uncertain indices is not supported")
    op, upd = to_interval(op), to_interval(upd)
    bind = lambda o, u: eqn.primitive.bind(o, idx, u, **eqn.params)  # noqa: E731
    slo, shi = bind(op.lo, upd.lo), bind(op.hi, upd.hi)
    alo = bind(jnp.abs(op.lo), jnp.abs(upd.lo))
    ahi = bind(jnp.abs(op.hi), jnp.abs(upd.hi))
    cnt = bind(jnp.ones_like(op.lo), jnp.ones_like(upd.lo))  # terms per slot (exact small ints)
    # per-slot error <= γ_{cnt-1} Σ|terms| <= 2 (cnt - 1) u Σ|.| for cnt u << 1
    fac = (cnt - 1.0) * 2.0**-52 * 1.01
    lo = down(slo - up(alo * fac + (cnt - 1.0) * TINY))
    hi = up(shi + up(ahi * fac + (cnt - 1.0) * TINY))
    exact = cnt <= 1.0
    return [Interval._raw(select(exact, slo, lo), select(exact, shi, hi))]


@rules.definterval(lax.convert_element_type_p)
def _convert_rule(eqn, invals):
    (x,) = invals
    new = eqn.params["new_dtype"]
    if isinstance(x, Interval):
        if is_float_dtype(new):
            if jnp.dtype(new) != jnp.float64:
                raise LiftError(f"ivjax.lift: conversion of intervals to {new} is not supported (use float64)")
            return [x]
        if jnp.issubdtype(new, jnp.integer):
            return [IntInterval(x.lo.astype(new), x.hi.astype(new))]  # truncation is monotone
        if new == jnp.bool_:
            nonzero_certain = (x.lo > 0) | (x.hi < 0)
            nonzero_possible = ~((x.lo == 0) & (x.hi == 0))
            return [BoolInterval(nonzero_certain, nonzero_possible)]
    if isinstance(x, BoolInterval):
        if is_float_dtype(new):
            return [Interval._raw(x.certain.astype(jnp.float64), x.possible.astype(jnp.float64))]
        return [IntInterval(x.certain.astype(new), x.possible.astype(new))]
    if isinstance(x, IntInterval):
        if is_float_dtype(new):
            return [Interval._raw(x.lo.astype(jnp.float64), x.hi.astype(jnp.float64))]
        return [IntInterval(x.lo.astype(new), x.hi.astype(new))]
    # a point: int -> float64 is exact below 2^53; float64 -> float64 is a no-op
    if is_float_dtype(new) and jnp.dtype(new) != jnp.float64:
        raise LiftError(f"ivjax.lift: conversion to {new} rounds; compute in float64")
    return bind_points(eqn, [x])


# --- comparisons and logic ---------------------------------------------------------


def _cmp(kind):
    def rule(eqn, invals):
        a, b = invals
        if isinstance(a, (BoolInterval, IntInterval)) or isinstance(b, (BoolInterval, IntInterval)):
            a, b = to_interval(a), to_interval(b)
        a, b = ivm._broadcast(to_interval(a), to_interval(b))
        if kind == "lt":
            return [BoolInterval(a.hi < b.lo, a.lo < b.hi)]
        if kind == "le":
            return [BoolInterval(a.hi <= b.lo, a.lo <= b.hi)]
        if kind == "gt":
            return [BoolInterval(a.lo > b.hi, a.hi > b.lo)]
        if kind == "ge":
            return [BoolInterval(a.lo >= b.hi, a.hi >= b.lo)]
        same = (a.lo == a.hi) & (b.lo == b.hi) & (a.lo == b.lo)
        overlap = ~ivm.disjoint(a, b)
        if kind == "eq":
            return [BoolInterval(same, overlap)]
        return [BoolInterval(~overlap, ~same)]  # ne

    return rule


for _k, _prim in (
    ("lt", lax.lt_p),
    ("le", lax.le_p),
    ("gt", lax.gt_p),
    ("ge", lax.ge_p),
    ("eq", lax.eq_p),
    ("ne", lax.ne_p),
):
    rules.definterval(_prim)(_cmp(_k))


def _as_bool_iv(v) -> BoolInterval:
    if isinstance(v, BoolInterval):
        return v
    v = jnp.asarray(v)
    return BoolInterval(v, v)


@rules.definterval(lax.not_p)
def _not_rule(eqn, invals):
    b = invals[0]
    if isinstance(b, BoolInterval):
        return [BoolInterval(~b.possible, ~b.certain)]
    raise LiftError("ivjax.lift: 'not' on uncertain integers is not supported")


@rules.definterval(lax.and_p)
def _and_rule(eqn, invals):
    a, b = (_as_bool_iv(v) for v in invals)
    return [BoolInterval(a.certain & b.certain, a.possible & b.possible)]


@rules.definterval(lax.or_p)
def _or_rule(eqn, invals):
    a, b = (_as_bool_iv(v) for v in invals)
    return [BoolInterval(a.certain | b.certain, a.possible | b.possible)]


def _hull_values(vals):
    out = to_interval(vals[0])
    for v in vals[1:]:
        out = ivm.hull(out, to_interval(v))
    return out


def _case_iv(c) -> Interval:
    """A case of ``select_n`` / ``cond`` as an interval. A point case may hold non-real
    values, ``-inf`` or NaN, that the function never selects where it is defined
    (``jnp.where(b != 0, x, -inf)``, ``jnp.where(s < 0, nan, y)`` in ``jax.nn.logsumexp``):
    those elements are the whole line, as the bulk rules make a NaN bound (an enclosure
    of anything a float can hold), so the case is never refused, and only matters where it
    may be taken."""
    if is_point(c) and is_float_dtype(jnp.result_type(c)):
        a = jnp.asarray(c, jnp.float64)
        ok = jnp.isfinite(a)
        return Interval._raw(select(ok, a, -INF), select(ok, a, INF))  # traced or not: one rule
    return to_interval(c)


def select_by_range(lo_idx, hi_idx, cases):
    """Hull of ``cases[j]`` over the (elementwise) index range ``[lo_idx, hi_idx]``."""
    cases = [_case_iv(c) for c in cases]
    cases = ivm._broadcast(*cases)
    shape = cases[0].shape
    lo_idx = jnp.broadcast_to(lo_idx, shape)
    hi_idx = jnp.broadcast_to(hi_idx, shape)
    lo = jnp.full(shape, INF)
    hi = jnp.full(shape, -INF)
    for j, c in enumerate(cases):
        take = (lo_idx <= j) & (j <= hi_idx)
        lo = select(take, jnp.minimum(lo, c.lo), lo)
        hi = select(take, jnp.maximum(hi, c.hi), hi)
    return Interval._raw(lo, hi)


@rules.definterval(lax.select_n_p)
def _select_n_rule(eqn, invals):
    pred, *cases = invals
    if is_point(pred):
        if all(is_point(c) for c in cases):
            return bind_points(eqn, invals)
        if any(isinstance(c, (BoolInterval, IntInterval)) for c in cases):
            raise LiftError("ivjax.lift: select_n over uncertain booleans/integers is not supported")
        cs = ivm._broadcast(*[_case_iv(c) for c in cases])
        lo = lax.select_n(pred, *[c.lo for c in cs])
        hi = lax.select_n(pred, *[c.hi for c in cs])
        return [Interval._raw(lo, hi)]
    if isinstance(pred, BoolInterval):
        lo_idx = pred.certain.astype(jnp.int32)
        hi_idx = pred.possible.astype(jnp.int32)
    else:
        lo_idx, hi_idx = pred.lo, pred.hi
    if all(isinstance(c, BoolInterval) or (is_point(c) and jnp.result_type(c) == jnp.bool_) for c in cases):
        bs = [_as_bool_iv(c) for c in cases]
        cert = jnp.ones(jnp.shape(lo_idx), bool)
        poss = jnp.zeros(jnp.shape(lo_idx), bool)
        for j, b in enumerate(bs):
            take = (lo_idx <= j) & (j <= hi_idx)
            cert = cert & (~take | b.certain)
            poss = poss | (take & b.possible)
        return [BoolInterval(cert, poss)]
    return [select_by_range(lo_idx, hi_idx, cases)]


del _prim, _k
