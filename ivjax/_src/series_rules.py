r"""The series rules of :mod:`ivjax.taylor`: coefficient ``i`` of each primitive's output
from coefficients ``<= i`` of its inputs, ``jax.experimental.jet``'s recurrences in interval
arithmetic, registered in the primitive table (:func:`ivjax.rules.defseries`,
:func:`ivjax.rules.deflinear`); the table of recurrences is in :mod:`ivjax.taylor`'s
docstring (DESIGN §4).

A rule is ``rule(ctx, eqn, ins, outs, i)``: ``ins`` and ``outs`` are the equation's keys in
the flat program, ``ctx`` the order's context (the series so far, the constants, the hidden
series a rule declared with ``hidden=``), ``i`` the order (traced in the looped orders,
static in the unrolled ones).
"""

from __future__ import annotations

from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import elementary as el
from . import interval as ivm
from . import rules
from .errors import TaylorError
from .interval import Interval, as_interval
from .interval_rules import dot_general_intervals
from .lift import eval_eqn
from .rounding import enclose_fraction, select
from .tangents import (
    Dual,
    add,
    all_stacked,
    as_iv,
    coef,
    coef_rows,
    conv,
    div,
    div_index,
    first_slot,
    laid_out_as,
    loop_terms,
    map_parts,
    masked,
    mul,
    neg,
    reversed_window,
    slot_axis,
    static_order,
    sub,
    sum0,
    unrolled_operands,
    value_of,
    where,
    zero_like,
)
from .uncertain import BoolInterval, IntInterval

__all__ = [
    "as_series_interval",
    "is_float_key",
    "coef_or_const",
    "const_at",
    "is_float_operand",
    "has_series_rule",
    "linear_eqn",
    "NON_SMOOTH_HINTS",
]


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
    *rules.MOVED_STRUCTURAL,
)


def const_at(c, i):
    """Series coefficient ``i`` of a constant: ``c`` at ``i = 0``, else 0 (the series
    algebra broadcasts it against the other operand); a time-constant :class:`Dual`'s
    tangents likewise."""
    if all_stacked(c):
        return Dual.stacked(const_at(c.s, i), c.nv)
    if isinstance(c, Dual):
        return Dual(const_at(c.v, i), const_at(c.d, i))
    c = as_interval(c)
    z = jnp.zeros(c.shape)
    return Interval._raw(select(i == 0, c.lo, z), select(i == 0, c.hi, z))


# what users most often write that reaches a primitive without a series, and the smooth form
NON_SMOOTH_HINTS = {
    **dict.fromkeys(
        (lax.floor_p, lax.ceil_p, lax.round_p),
        " (floor/ceil/round jump at every integer: a piecewise-constant term of the state has no series "
        "rule; where/max/min/abs/clip/sign have, on the steps whose enclosure decides them)",
    ),
}


def has_series_rule(primitive) -> bool:
    info = rules.entry(primitive)
    return info.series is not None or info.linear


def _shape_of(eqn):
    return eqn.outvars[0].aval.shape


def coef_or_const(ctx, k, i):
    """Coefficient ``i`` of key ``k``: its series'; a float constant's (``c`` at order 0,
    else 0); an integer or boolean constant (index, predicate) as it is."""
    if not ctx.is_const(k):
        return ctx.coef(k, i)
    return const_at(ctx.val(k), i) if is_float_key(ctx.consts, k) else ctx.val(k)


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
    a, b = (coef_or_const(ctx, k, i) for k in ins)
    return [sub(a, b) if eqn.primitive is lax.sub_p else add(a, b)]


@rules.defseries(lax.neg_p, reads=_reads_nothing)
def _neg_series(ctx, eqn, ins, outs, i):
    return [neg(ctx.coef(ins[0], i))]


@rules.defseries(lax.mul_p, reads=_reads_operands_unless_constant)
def _mul_series(ctx, eqn, ins, outs, i):
    a, b = ins
    if ctx.is_const(a) or ctx.is_const(b):
        c, s = (a, b) if ctx.is_const(a) else (b, a)
        return [mul(ctx.coef(s, i), ctx.val(c))]
    return [conv(ctx.series[a], ctx.series[b], i, 0, 0)]


def _const_operand(c):
    """A constant as an operand of the series algebra: a time-constant :class:`Dual` as it is."""
    return c if isinstance(c, Dual) else as_interval(c)


def _dot_one(eqn, x: Interval, y: Interval) -> Interval:
    return dot_general_intervals(eqn, as_iv(x), as_iv(y), mul=ivm.mul_bulk)


def _dot(eqn, a, b, batched: bool):
    """``dot_general`` of coefficients with the product rule on tangents (leading axis
    of ``a``, ``b`` mapped when ``batched``; tangents are the trailing axis)."""
    base = jax.vmap(lambda x, y: _dot_one(eqn, x, y)) if batched else (lambda x, y: _dot_one(eqn, x, y))
    stacked = all_stacked(a) or all_stacked(b)
    if stacked:  # every value slot, the constant operand shared
        axes = [-1 if isinstance(x, Dual) else None for x in (a, b)]
        v = jax.vmap(base, in_axes=axes, out_axes=-1)(*[x.vals if isinstance(x, Dual) else x for x in (a, b)])
    else:
        v = base(value_of(a), value_of(b))
    parts = []
    if isinstance(a, Dual):
        parts.append(jax.vmap(lambda da: base(da, value_of(b)), in_axes=-1, out_axes=-1)(a.d))
    if isinstance(b, Dual):
        parts.append(jax.vmap(lambda db: base(value_of(a), db), in_axes=-1, out_axes=-1)(b.d))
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
    A, B = unrolled_operands(i, ctx.series[a], ctx.series[b])
    K1 = value_of(A).shape[0]
    L = K1 if static_order(i) is not None else loop_terms(K1)
    terms = _dot(eqn, coef_rows(A, 0, L), reversed_window(B, i, L), True)
    # the bulk products of the window's zero rows are not exact zeros: mask them
    keep = jnp.arange(L) <= i
    return [sum0(map_parts(lambda x: masked(keep, x), terms))]


@rules.defseries(lax.div_p, reads=_reads_quotient)
def _div_series(ctx, eqn, ins, outs, i):
    a, b = ins
    (q,) = outs
    num = coef_or_const(ctx, a, i)
    if ctx.is_const(b):
        return [div(num, _const_operand(ctx.val(b)))]
    Q, B = ctx.series[q], ctx.series[b]
    acc = conv(Q, B, i, 0, 1)  # Σ_{j<i} q_j b_{i-j}
    return [div(sub(num, acc), coef(B, 0))]


def _order_zero(i, u0, value, tangent_factor):
    """Order-0 coefficient ``v_0 = fn(u_0)`` (zeros at other orders): the elementary
    function runs once per series (``lax.cond`` on the unbatched loop index stays a
    real branch under vmap). ``tangent_factor(v_0, u_0)`` encloses ``fn'(u_0)``; the
    chain rule gives ``d v_0 = fn'(u_0) d u_0``."""

    def at_zero():
        if not isinstance(u0, Dual):
            return value(u0)
        v0 = value(u0.vals)  # every value slot in one call
        return laid_out_as(u0, v0, ivm.mul_fast(slot_axis(tangent_factor(first_slot(v0), u0.v)), u0.d))

    def elsewhere():
        return zero_like(u0)

    return _at_order_zero(i, at_zero, elsewhere)


def _at_order_zero(i, at_zero, elsewhere):
    """``at_zero()`` at order 0, else ``elsewhere()``: a branch under the traced loop
    index, the one branch itself for an unrolled (static) order."""
    k = static_order(i)
    if k is not None:
        return at_zero() if k == 0 else elsewhere()
    return lax.cond(i == 0, at_zero, elsewhere)


def _unary_parts(ctx, ins, outs, i, fn, tangent_factor):
    """``(U, V, u0, fn(u0) at order 0)`` for a unary series rule ``v = fn(u)``."""
    (u,), (v,) = ins, outs
    U, V = ctx.series[u], ctx.series[v]
    u0 = coef(U, 0)
    return U, V, u0, _order_zero(i, u0, fn, tangent_factor)


def _index_over_i(i):
    """``i`` as an exact float divisor (1 at ``i = 0``, where the recurrence is not used)."""
    return jnp.maximum(i, 1).astype(jnp.float64)


def _chain_coefficient(A, B, i):
    """Coefficient ``i >= 1`` of ``v`` with ``v' = a' b`` (exp, sin/cos, erf, ...):
    ``v_i = (1/i) Σ_{j=1..i} j a_j b_{i-j}``."""
    return div_index(conv(A, B, i, 1, 0, "j"), _index_over_i(i))


def _log_coefficient(ctx, u, L, i):
    """Coefficient ``i >= 1`` of ``l = log u``, from ``u l' = u'``:
    ``l_i = (u_i - (1/i) Σ_{j=1..i-1} j l_j u_{i-j}) / u_0``."""
    U = ctx.series[u]
    return div(sub(ctx.coef(u, i), div_index(conv(L, U, i, 1, 1, "j"), _index_over_i(i))), coef(U, 0))


@rules.defseries(lax.exp_p)
def _exp_series(ctx, eqn, ins, outs, i):
    U, V, _, zero = _unary_parts(ctx, ins, outs, i, el.exp, lambda v0, u0: v0)
    rec = _chain_coefficient(U, V, i)
    return [where(i == 0, zero, rec)]


@rules.defseries(lax.sin_p, lax.cos_p, hidden=lambda eqn: {"sincos": _shape_of(eqn)})
def _sincos_series(ctx, eqn, ins, outs, i):
    (u,), (v,) = ins, outs
    pair = ctx.prog.partners.get(outs[0])
    if pair is not None and not pair[1]:  # its partner, earlier, computed this coefficient
        return [ctx.coef(v, i)]
    other = pair[0] if pair is not None else ctx.hidden_key(outs[0], "sincos")
    is_sin = eqn.primitive is lax.sin_p
    s_key, c_key = (v, other) if is_sin else (other, v)
    return _paired_series(ctx, u, v, s_key, c_key, i, lambda x: el.sincos(x, tight=False), -1.0)


def _paired_series(ctx, u, v, s_key, c_key, i, values, sign):
    """The pair ``s' = c u'``, ``c' = sign · s u'`` (sin and cos: ``sign = -1``; sinh and
    cosh: ``+1``), both coefficients ``i`` written; ``values(u0) -> (s0, c0)`` (bulk, like the
    rest of the series). Returns coefficient ``i`` of ``v``, one of them."""
    U = ctx.series[u]
    u0 = coef(U, 0)

    def at_zero():
        if not isinstance(u0, Dual):
            return values(u0)
        s0, c0 = values(u0.vals)  # every value slot in one call
        ds = ivm.mul_fast(slot_axis(first_slot(c0)), u0.d)
        dc = ivm.mul_fast(slot_axis(first_slot(s0)), u0.d)
        return laid_out_as(u0, s0, ds), laid_out_as(u0, c0, dc if sign > 0 else -dc)

    def elsewhere():
        z = zero_like(u0)
        return z, z

    z0 = _at_order_zero(i, at_zero, elsewhere)
    # c_i reads s_{<i} from the series s_i has been written to, so that every read of a
    # carried series comes before its row update in the data flow (else XLA copies it)
    ctx.write(s_key, i, where(i == 0, z0[0], _chain_coefficient(U, ctx.series[c_key], i)))
    c_rec = _chain_coefficient(U, ctx.series[s_key], i)
    ctx.write(c_key, i, where(i == 0, z0[1], c_rec if sign > 0 else neg(c_rec)))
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
    _, V, _, zero = _unary_parts(ctx, ins, outs, i, el.log, _log_factor)
    return [where(i == 0, zero, _log_coefficient(ctx, ins[0], V, i))]


@rules.defseries(lax.sqrt_p)
def _sqrt_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.sqrt, _sqrt_factor)
    acc = conv(V, V, i, 1, 1)
    rec = div(sub(ctx.coef(ins[0], i), acc), mul(coef(V, 0), 2.0))
    return [where(i == 0, zero, rec)]


def _atanh_factor(v0, u0):
    return ivm.div_bulk(as_interval(1.0), ivm.sub_bulk(as_interval(1.0), el.sqr(u0)))


@rules.defseries(lax.atan_p, lax.atanh_p, hidden=lambda eqn: {"atan_g": _shape_of(eqn)})
def _atan_series(ctx, eqn, ins, outs, i):
    # atan: g v' = u' with g = 1 + u^2; atanh: g = 1 - u^2 (a g_0 holding 0, |u| reaching 1,
    # makes every coefficient the whole line: the step is refused)
    is_atan = eqn.primitive is lax.atan_p
    fn, factor = (el.atan, _atan_factor) if is_atan else (el.atanh, _atanh_factor)
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, fn, factor)
    g = ctx.hidden_key(outs[0], "atan_g")  # g = 1 ± u^2, coefficient i computed first
    square = conv(U, U, i, 0, 0)
    ctx.write(g, i, add(const_at(1.0, i), square) if is_atan else sub(const_at(1.0, i), square))
    G = ctx.series[g]
    ii = _index_over_i(i)
    num = sub(mul(ctx.coef(ins[0], i), ii), conv(V, G, i, 1, 1, "j"))
    rec = div(num, mul(coef(G, 0), ii))
    return [where(i == 0, zero, rec)]


@rules.defseries(lax.tanh_p, hidden=lambda eqn: {"tanh_g": _shape_of(eqn)})
def _tanh_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.tanh, lambda v0, u0: ivm.sub_fast(1.0, el.sqr(v0)))
    g = ctx.hidden_key(outs[0], "tanh_g")  # g = 1 - v^2, coefficients < i available
    G = ctx.series[g]
    (v,) = outs
    ctx.write(v, i, where(i == 0, zero, _chain_coefficient(U, G, i)))
    V2 = ctx.series[v]
    ctx.write(g, i, sub(const_at(1.0, i), conv(V2, V2, i, 0, 0)))
    return [ctx.coef(v, i)]


@rules.defseries(lax.expm1_p)
def _expm1_series(ctx, eqn, ins, outs, i):
    # v = e^u - 1: v' = (v + 1) u', so i v_i = Σ_{j=1..i} j u_j v_{i-j} + i u_i
    U, V, _, zero = _unary_parts(ctx, ins, outs, i, el.expm1, lambda v0, u0: ivm.add_bulk(as_interval(1.0), v0))
    rec = add(_chain_coefficient(U, V, i), ctx.coef(ins[0], i))
    return [where(i == 0, zero, rec)]


def _log1p_factor(v0, u0):
    return ivm.div_bulk(as_interval(1.0), ivm.add_bulk(as_interval(1.0), u0))


@rules.defseries(lax.log1p_p)
def _log1p_series(ctx, eqn, ins, outs, i):
    # v = log(w), w = 1 + u: log's recurrence, whose sums read w_j = u_j (j >= 1) only
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.log1p, _log1p_factor)
    acc = div_index(conv(V, U, i, 1, 1, "j"), _index_over_i(i))
    rec = div(sub(ctx.coef(ins[0], i), acc), add(1.0, u0))
    return [where(i == 0, zero, rec)]


def _logistic(u):
    """``1 / (1 + e^{-u})``, ``u`` occurring once: the hull up to rounding."""
    return ivm.div_bulk(as_interval(1.0), ivm.add_bulk(as_interval(1.0), el.exp(-u)))


@rules.defseries(lax.logistic_p, hidden=lambda eqn: {"logistic_g": _shape_of(eqn)})
def _logistic_series(ctx, eqn, ins, outs, i):
    # v = σ(u): v' = g u' with g = v - v^2 (tanh's pattern, g's coefficients < i first)
    U, V, u0, zero = _unary_parts(
        ctx, ins, outs, i, _logistic, lambda v0, u0: ivm.mul_bulk(v0, ivm.sub_bulk(as_interval(1.0), v0))
    )
    g = ctx.hidden_key(outs[0], "logistic_g")
    (v,) = outs
    ctx.write(v, i, where(i == 0, zero, _chain_coefficient(U, ctx.series[g], i)))
    V2 = ctx.series[v]
    ctx.write(g, i, sub(ctx.coef(v, i), conv(V2, V2, i, 0, 0)))
    return [ctx.coef(v, i)]


@rules.defseries(lax.tan_p, hidden=lambda eqn: {"tan_g": _shape_of(eqn)})
def _tan_series(ctx, eqn, ins, outs, i):
    # v = tan(u): v' = g u' with g = 1 + v^2
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.tan, lambda v0, u0: ivm.add_bulk(as_interval(1.0), el.sqr(v0)))
    g = ctx.hidden_key(outs[0], "tan_g")
    (v,) = outs
    ctx.write(v, i, where(i == 0, zero, _chain_coefficient(U, ctx.series[g], i)))
    V2 = ctx.series[v]
    ctx.write(g, i, add(const_at(1.0, i), conv(V2, V2, i, 0, 0)))
    return [ctx.coef(v, i)]


@rules.defseries(lax.sinh_p, lax.cosh_p, hidden=lambda eqn: {"sinhcosh": _shape_of(eqn)})
def _sinhcosh_series(ctx, eqn, ins, outs, i):
    # sinh' = cosh u', cosh' = sinh u': the partner is a hidden series
    (u,), (v,) = ins, outs
    other = ctx.hidden_key(outs[0], "sinhcosh")
    is_sinh = eqn.primitive is lax.sinh_p
    s_key, c_key = (v, other) if is_sinh else (other, v)
    return _paired_series(ctx, u, v, s_key, c_key, i, lambda x: (el.sinh(x), el.cosh(x)), 1.0)


_TWO_OVER_SQRT_PI = Interval._raw(np.float64(el.TWO_OVER_SQRT_PI[0]), np.float64(el.TWO_OVER_SQRT_PI[1]))
_THIRD = Interval._raw(*(np.float64(b) for b in enclose_fraction(Fraction(1, 3))))


def _gauss(u):
    """``e^{-u²}`` (``u`` once: the hull up to rounding)."""
    return el.exp(-el.sqr(u))


def _erf_hidden(eqn):
    shape = _shape_of(eqn)
    return {"erf_g": shape, "erf_w": shape}


@rules.defseries(lax.erf_p, lax.erfc_p, hidden=_erf_hidden)
def _erf_series(ctx, eqn, ins, outs, i):
    # v = erf(u): v' = c w u' with w = e^{-u^2}, c = 2/√π (erfc: -c), so
    # i v_i = c Σ_{j=1..i} j u_j w_{i-j}; w = e^g, g = -u^2, by exp's recurrence
    # i w_i = Σ_{j=1..i} j g_j w_{i-j}; g and w are hidden series
    c = _TWO_OVER_SQRT_PI if eqn.primitive is lax.erf_p else -_TWO_OVER_SQRT_PI
    fn = el.erf if eqn.primitive is lax.erf_p else el.erfc
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, fn, lambda v0, x0: ivm.mul_bulk(c, _gauss(x0)))
    gk, wk = ctx.hidden_key(outs[0], "erf_g"), ctx.hidden_key(outs[0], "erf_w")
    rec = mul(_chain_coefficient(U, ctx.series[wk], i), c)  # reads w_{<i}
    ctx.write(gk, i, neg(conv(U, U, i, 0, 0)))
    w0 = _order_zero(i, u0, _gauss, lambda w, x0: ivm.mul_bulk(ivm.scale_bulk(x0, -2.0), w))
    ctx.write(wk, i, where(i == 0, w0, _chain_coefficient(ctx.series[gk], ctx.series[wk], i)))
    return [where(i == 0, zero, rec)]


def _root_hidden(eqn):
    shape = _shape_of(eqn)
    return {"root_g": shape, "root_q": shape}


@rules.defseries(lax.asinh_p, lax.acosh_p, hidden=_root_hidden)
def _asinh_series(ctx, eqn, ins, outs, i):
    # v = asinh(u): q v' = u' with q = √g, g = u^2 + 1 (acosh: g = u^2 - 1); q by sqrt's
    # recurrence q_i = (g_i - Σ_{j=1..i-1} q_j q_{i-j}) / (2 q_0), then atan's division
    # i q_0 v_i = i u_i - Σ_{j=1..i-1} j v_j q_{i-j}. A q_0 holding 0 (acosh at u = 1, where
    # the derivative is infinite) makes every coefficient the whole line: the step is refused.
    one = 1.0 if eqn.primitive is lax.asinh_p else -1.0
    fn = el.asinh if eqn.primitive is lax.asinh_p else el.acosh

    def root(x):
        return el.sqrt(ivm.add_bulk(el.sqr(x), as_interval(one)))

    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, fn, lambda v0, x0: ivm.div_bulk(as_interval(1.0), root(x0)))
    gk, qk = ctx.hidden_key(outs[0], "root_g"), ctx.hidden_key(outs[0], "root_q")
    ctx.write(gk, i, add(const_at(one, i), conv(U, U, i, 0, 0)))
    Q = ctx.series[qk]
    q0 = _order_zero(i, u0, root, lambda q, x0: ivm.div_bulk(x0, q))
    ctx.write(qk, i, where(i == 0, q0, div(sub(ctx.coef(gk, i), conv(Q, Q, i, 1, 1)), mul(coef(Q, 0), 2.0))))
    Q = ctx.series[qk]
    ii = _index_over_i(i)
    num = sub(mul(ctx.coef(ins[0], i), ii), conv(V, Q, i, 1, 1, "j"))
    return [where(i == 0, zero, div(num, mul(coef(Q, 0), ii)))]


@rules.defseries(lax.cbrt_p)
def _cbrt_series(ctx, eqn, ins, outs, i):
    # u^(1/3) with 1/3 enclosed (a double 1/3 is not one third); a u_0 holding 0, where the
    # derivative is infinite, makes the coefficients the whole line: the step is refused
    return _real_power_series(ctx, ins[0], outs[0], i, _THIRD, el.cbrt)


def _real_power_series(ctx, u, v, i, a, value):
    """``v = u^a`` for a point exponent ``a``: ``u v' = a v u'``, so
    ``i u_0 v_i = a Σ_{j=1..i} j u_j v_{i-j} - Σ_{k=1..i-1} k v_k u_{i-k}`` (the two sums
    of ``jet``'s power rule kept apart: ``((a + 1) j - i)`` as one weight cancels more);
    ``value(u0)`` encloses ``u_0^a``. A ``u_0`` holding 0 makes the coefficients the whole
    line (the step is then refused: ``u^a`` is singular there)."""
    U, V = ctx.series[u], ctx.series[v]
    u0 = coef(U, 0)
    aa = as_interval(a)
    zero = _order_zero(i, u0, value, lambda v0, x0: ivm.div_bulk(ivm.mul_bulk(aa, v0), x0))
    num = sub(mul(conv(U, V, i, 1, 0, "j"), aa), conv(V, U, i, 1, 1, "j"))
    ii = _index_over_i(i)
    rec = div(div_index(num, ii), u0)
    return [where(i == 0, zero, rec)]


def _pow_hidden(eqn):
    """``x ** y`` with a varying or uncertain ``y`` runs as ``exp(y log x)``: the hidden
    series of ``log x`` and ``y log x``."""
    shape = _shape_of(eqn)
    return {"pow_log": shape, "pow_ylog": shape}


def _pow_by_logarithm(ctx, eqn, ins, outs, i):
    """``v = exp(m)``, ``m = y l``, ``l = log x`` (``x > 0``; a base reaching 0 or below has
    no real power for a non-integer exponent: its log, and every coefficient, is not
    finite there, and the step is refused). Each by its recurrence, ``l`` and ``m`` hidden."""
    u, b = ins
    (v,) = outs
    U = ctx.series[u]
    u0 = coef(U, 0)
    lk, mk = ctx.hidden_key(v, "pow_log"), ctx.hidden_key(v, "pow_ylog")
    L = ctx.series[lk]
    l0 = _order_zero(i, u0, el.log, _log_factor)
    ctx.write(lk, i, where(i == 0, l0, _log_coefficient(ctx, u, L, i)))
    L = ctx.series[lk]
    if ctx.is_const(b):  # an uncertain constant exponent: one term
        m = mul(ctx.coef(lk, i), _const_operand(ctx.val(b)))
    else:
        m = conv(ctx.series[b], L, i, 0, 0)
    ctx.write(mk, i, m)
    M = ctx.series[mk]
    m0 = coef(M, 0)
    v0 = _order_zero(i, m0, el.exp, lambda e0, _m0: e0)
    ctx.write(v, i, where(i == 0, v0, _chain_coefficient(M, ctx.series[v], i)))
    return [ctx.coef(v, i)]


@rules.defseries(lax.pow_p, hidden=_pow_hidden)
def _pow_real_series(ctx, eqn, ins, outs, i):
    u, b = ins
    if ctx.is_const(u) and ctx.is_const(b):
        return [const_at(eval_eqn(eqn, [ctx.val(u), ctx.val(b)])[0], i)]
    a = ctx.val(b) if ctx.is_const(b) else None
    if ctx.is_const(u) or not ctx.is_const(b) or isinstance(a, (Interval, Dual)):
        if ctx.is_const(u):
            raise TaylorError(
                "ivjax.taylor: c ** y for a constant base c and an exponent on the state has no series rule: "
                "write jnp.exp(y * jnp.log(c)) instead"
            )
        # an exponent that varies along the solution, or an uncertain one
        return _pow_by_logarithm(ctx, eqn, ins, outs, i)
    # lift's pow rule at order 0: it encloses XLA's real results at integer exponents of a
    # negative base, traced exponents included
    return _real_power_series(ctx, u, outs[0], i, a, lambda x: as_series_interval(eval_eqn(eqn, [x, a])[0]))


@rules.defseries(lax.rsqrt_p)
def _rsqrt_series(ctx, eqn, ins, outs, i):
    return _real_power_series(ctx, ins[0], outs[0], i, -0.5, el.rsqrt)


def _entire_where(cut, x):
    """``x`` (an interval or a :class:`Dual`, values and tangents) with every part the whole
    line where ``cut`` (the shape of ``x``'s values, broadcast over trailing axes)."""

    def part(z: Interval) -> Interval:
        m = cut.reshape(cut.shape + (1,) * (z.ndim - cut.ndim))
        return Interval._raw(select(m, -jnp.inf, z.lo), select(m, jnp.inf, z.hi))

    return map_parts(part, x)


@rules.defseries(lax.atan2_p, hidden=lambda eqn: {"atan2_g": _shape_of(eqn)})
def _atan2_series(ctx, eqn, ins, outs, i):
    # v = atan2(u, w), the angle of (w, u): g v' = w u' - u w' with g = u^2 + w^2, so
    # i g_0 v_i = Σ_{m=1..i} m (u_m w_{i-m} - w_m u_{i-m}) - Σ_{m=1..i-1} m v_m g_{i-m}.
    # The branch cut (w <= 0, u = 0) and the origin are not smooth: a box there gets the
    # whole line at every order from 1 (its value at order 0 is still the hull), so a step
    # whose a priori enclosure meets them is refused, never expanded across them.
    a, b = ins
    (v,) = outs
    if ctx.is_const(a) or ctx.is_const(b):
        raise TaylorError(
            "ivjax.taylor: atan2 with a constant operand has no series rule: write jnp.arctan(y / c) for a "
            "constant c > 0 (or the angle's other smooth forms) instead"
        )
    U, W = ctx.series[a], ctx.series[b]
    u0, w0 = coef(U, 0), coef(W, 0)
    uv, wv = as_iv(value_of(u0)), as_iv(value_of(w0))  # the tangents' box (slot 0)
    # the cut is decided over every box of the run, the step's a priori enclosure with them
    # (as the piecewise rules decide): slot 0 alone let a step cross it
    uh, wh = (as_iv(_order0_hull(ctx, k)) for k in ins)
    cut = (wh.lo <= 0) & (uh.lo <= 0) & (uh.hi >= 0)

    def at_zero():
        if not isinstance(u0, Dual):
            return el.atan2(uv, wv)
        vals = el.atan2(u0.vals, w0.vals)  # every value slot in one call
        g0 = ivm.add_bulk(el.sqr(uv), el.sqr(wv))
        num = ivm.sub_bulk(ivm.mul_bulk(slot_axis(wv), u0.d), ivm.mul_bulk(slot_axis(uv), w0.d))
        return laid_out_as(u0, vals, ivm.div_bulk(num, slot_axis(g0)))

    zero = _at_order_zero(i, at_zero, lambda: zero_like(u0))
    g = ctx.hidden_key(outs[0], "atan2_g")
    ctx.write(g, i, add(conv(U, U, i, 0, 0), conv(W, W, i, 0, 0)))
    G = ctx.series[g]
    num = sub(sub(conv(U, W, i, 1, 0, "j"), conv(W, U, i, 1, 0, "j")), conv(ctx.series[v], G, i, 1, 1, "j"))
    ii = _index_over_i(i)
    rec = div(num, mul(coef(G, 0), ii))
    out = where(i == 0, zero, rec)
    guarded = _entire_where(cut, out)
    if isinstance(out, Dual):  # at order 0 the value stays the hull, the tangents are unknown
        return [where(i == 0, laid_out_as(out, out.vals, guarded.d), guarded)]
    return [where(i == 0, out, guarded)]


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
        return [const_at(1.0, i)]
    m = abs(n)
    # u^m by a chain of hidden series u^2, u^3, ..., u^m (small m in models)
    prev = U
    for e in range(2, m + 1):
        key = ctx.hidden_key(outs[0], f"pow{e}")
        ctx.write(key, i, conv(prev, U, i, 0, 0))
        prev = ctx.series[key]
    if n > 0:
        return [ctx.coef(key, i)]
    (q,) = outs
    num = const_at(1.0, i)
    acc = conv(ctx.series[q], prev, i, 0, 1)
    return [div(sub(num, acc), coef(prev, 0))]


# --- piecewise-smooth primitives: one branch where the step's enclosure decides it ---------
#
# A comparison on the state (``x > c``), and the selections built on it (``where``, ``max``,
# ``min``, ``abs``, ``clip``, ``sign``), are smooth wherever their decision is constant. A
# validated step computes the coefficients over the box, a point and the a priori
# enclosure of the whole step (the value slots of one run; the enclosure holds the other
# two): each decision is taken on the hull of the order-0 values over all of them, that is
# over every state the step can reach. Where it is decided, the function *is* one branch on
# the whole tube, and that branch's series is the function's. Where it is not, every
# coefficient is the whole line: the step is refused and the integrator shortens it, and
# reports ENCLOSURE_FAILED if no step decides it; never a series across a switch.


def _order0_hull(ctx, k):
    """The value of key ``k`` that a decision is taken on: a constant as it is, a decision
    as this order computed it, a float key's order-0 coefficient over every value slot
    (their hull)."""
    if ctx.is_const(k):
        c0 = ctx.val(k)  # a constant, or a function of the constant states (with tangents)
    elif k in ctx.fresh and not isinstance(ctx.fresh[k], (Interval, Dual)):
        return ctx.fresh[k]  # a decision (bool or integer) of this order
    else:
        c0 = coef(ctx.series[k], 0)
    if isinstance(c0, Dual):
        vals = c0.vals
        return Interval._raw(jnp.min(vals.lo, axis=-1), jnp.max(vals.hi, axis=-1))
    return c0


def _reads_state_operands(ins, outs, is_const):
    """A decision reads its float operands' order-0 coefficients (boolean ones have none)."""
    return tuple(k for k in ins if not is_const(k))


_DECISIONS = (
    lax.gt_p,
    lax.ge_p,
    lax.lt_p,
    lax.le_p,
    lax.eq_p,
    lax.ne_p,
    lax.and_p,
    lax.or_p,
    lax.not_p,
    lax.is_finite_p,  # certain where the step's hull is bounded (jax.nn.logsumexp's guard)
)


@rules.defseries(*_DECISIONS, reads=_reads_state_operands)
def _decision_series(ctx, eqn, ins, outs, i):
    if eqn.primitive in (lax.eq_p, lax.ne_p) and len(ins) == 2 and ins[0] == ins[1]:
        # x == x: true for every real x (a NaN test, as jnp.logaddexp's; no enclosure the
        # integrator accepts holds a NaN)
        return [jnp.full(_shape_of(eqn), eqn.primitive is lax.eq_p)]
    return eval_eqn(eqn, [_order0_hull(ctx, k) for k in ins])


def _certain(decision, shape):
    """``(certainly true, possibly true)`` masks of a decision (a point or a BoolInterval)."""
    if isinstance(decision, BoolInterval):
        return jnp.broadcast_to(decision.certain, shape), jnp.broadcast_to(decision.possible, shape)
    d = jnp.broadcast_to(jnp.asarray(decision, bool), shape)
    return d, d


def _decided(true, false, a, b):
    """``a`` where ``true``, ``b`` where ``false``, the whole line elsewhere (masks of the
    values' shape; ``a``, ``b`` coefficients, intervals or :class:`Dual` s)."""
    return _entire_where(~(true | false), where(true, a, b))


@rules.defseries(lax.select_n_p, reads=_reads_nothing)
def _select_n_series(ctx, eqn, ins, outs, i):
    pred, *cases = ins
    coefs = [coef_or_const(ctx, k, i) for k in cases]
    decision = ctx.val(pred) if ctx.is_const(pred) else None
    if ctx.is_const(pred) and not (isinstance(decision, BoolInterval) and any(isinstance(c, Dual) for c in coefs)):
        # a predicate off the state, a point or one fixed for each value of the constants:
        # every solution keeps one branch, so the hull of the branches' coefficients holds
        return linear_eqn(eqn, [coef_or_const(ctx, pred, i), *coefs])
    # an uncertain predicate of the constant states with tangents in them: across its
    # switch the derivative in them does not exist (a jump), so no tangent holds there
    if len(cases) != 2:
        raise TaylorError(
            "ivjax.taylor: a select of more than two branches whose index depends on the state has no series "
            "rule: write it as nested jnp.where"
        )
    decision = _order0_hull(ctx, pred)
    if isinstance(decision, IntInterval):  # an integer 0/1 index: 1 picks the second case
        decision = BoolInterval(decision.lo >= 1, decision.hi >= 1)
    certain, possible = _certain(decision, _shape_of(eqn))
    a, b = coefs
    return [_decided(certain, ~possible, b, a)]


def _at_least(u: Interval, w: Interval):
    """``u >= w`` for every pair of points (the masks of ``max``'s and ``min``'s branches)."""
    return u.lo >= w.hi


def _order_operand(ctx, k, i, identity: float):
    """``(hull, coefficient i, not real)`` of an operand of ``max``/``min``/``clamp``. A float
    point constant may hold ``±inf`` or NaN (``jax.nn.logsumexp`` writes ``max(-inf, m)``,
    ``jnp.clip(x, 0, inf)`` a ``min`` with ``inf``): its hull keeps the value (no interval
    object refuses it), its coefficient is 0 there (a stand-in, never selected where the
    decision is taken: at the operation's ``identity`` the other operand is above or below
    it on every state), and the third entry marks the elements where it is neither a real
    number nor the identity: the result is no real number there, the whole line."""
    v = ctx.val(k) if ctx.is_const(k) else None
    if v is None or isinstance(v, (Interval, Dual, BoolInterval, IntInterval)) or not is_float_key(ctx.consts, k):
        return as_iv(_order0_hull(ctx, k)), coef_or_const(ctx, k, i), False
    c = jnp.asarray(v, jnp.float64)
    real = jnp.isfinite(c)
    return Interval._raw(c, c), const_at(jnp.where(real, c, 0.0), i), ~real & (c != identity)


@rules.defseries(lax.max_p, lax.min_p, reads=_reads_state_operands)
def _max_min_series(ctx, eqn, ins, outs, i):
    is_max = eqn.primitive is lax.max_p
    (u, ca, bad_a), (w, cb, bad_b) = (_order_operand(ctx, k, i, -jnp.inf if is_max else jnp.inf) for k in ins)
    shape = _shape_of(eqn)
    a_above, b_above = (jnp.broadcast_to(m, shape) for m in (_at_least(u, w), _at_least(w, u)))
    out = _decided(a_above, b_above, ca, cb) if is_max else _decided(b_above, a_above, ca, cb)
    return [_entire_where(jnp.broadcast_to(bad_a | bad_b, shape), out)]


@rules.defseries(lax.reduce_max_p, lax.reduce_min_p, reads=_reads_state_operands)
def _reduce_max_min_series(ctx, eqn, ins, outs, i):
    """``max`` (``min``) over ``axes``: where one element's order-0 hull (over every value
    slot: the step's whole tube) lies above (below) every other element's, the maximum *is*
    that element on the whole step, and its series is the maximum's; elsewhere every
    coefficient is the whole line (the step is refused). The element tried is the largest
    lower bound, the largest upper bound among ties: if any element is above all others,
    that one is (a tie of equal points is the same function on the step, either series)."""
    (k,) = ins
    in_shape = tuple(eqn.invars[0].aval.shape)
    if not jnp.issubdtype(eqn.invars[0].aval.dtype, jnp.floating):
        raise TaylorError(f"ivjax.taylor: {eqn.primitive.name} of integers on the state has no series rule")
    axes = tuple(int(a) for a in eqn.params["axes"])
    kept = [d for d in range(len(in_shape)) if d not in axes]
    out_shape = tuple(in_shape[d] for d in kept)
    perm = kept + list(axes)
    u = as_iv(_order0_hull(ctx, k))
    if eqn.primitive is lax.reduce_min_p:
        u = Interval._raw(-u.hi, -u.lo)

    def grouped(a):  # the reduced axes as one trailing axis of n elements
        a = jnp.transpose(a, perm + list(range(len(in_shape), a.ndim)))
        return a.reshape(out_shape + (-1,) + a.shape[len(in_shape) :])

    lo, hi = grouped(jnp.broadcast_to(u.lo, in_shape)), grouped(jnp.broadcast_to(u.hi, in_shape))
    n = lo.shape[-1]
    best_lo = jnp.max(lo, axis=-1, keepdims=True)
    ties = lo == best_lo
    best_hi = jnp.max(jnp.where(ties, hi, -jnp.inf), axis=-1, keepdims=True)
    first = jnp.argmax(ties & (hi == best_hi), axis=-1)
    chosen = jnp.arange(n) == first[..., None]
    others = jnp.max(jnp.where(chosen, -jnp.inf, hi), axis=-1)
    real = jnp.all(~jnp.isnan(lo) & ~jnp.isnan(hi), axis=-1)  # a NaN bound decides nothing
    decided = real & (best_lo[..., 0] >= others)

    def pick(a):
        g = grouped(a)
        extra = g.shape[len(out_shape) + 1 :]
        idx = jnp.broadcast_to(first.reshape(out_shape + (1,) + (1,) * len(extra)), out_shape + (1,) + extra)
        return jnp.take_along_axis(g, idx, axis=len(out_shape)).reshape(out_shape + extra)

    c = map_parts(lambda z: Interval._raw(pick(z.lo), pick(z.hi)), ctx.coef(k, i))
    return [_entire_where(~decided, c)]


@rules.defseries(*rules.jax_primitives("stop_gradient_p"), reads=_reads_nothing)
def _stop_gradient_series(ctx, eqn, ins, outs, i):
    """The identity: ``stop_gradient`` changes no value, and the series (in time) and the
    tangents (in the initial state) carried here are those of the values (it only hides its
    operand from JAX's own differentiation, which the interpreter does not use)."""
    return [coef_or_const(ctx, ins[0], i)]


@rules.defseries(lax.abs_p, reads=_reads_state_operands)
def _abs_series(ctx, eqn, ins, outs, i):
    u = as_iv(_order0_hull(ctx, ins[0]))
    c = ctx.coef(ins[0], i)
    return [_decided(u.lo >= 0, u.hi <= 0, c, neg(c))]


@rules.defseries(lax.sign_p, reads=_reads_state_operands)
def _sign_series(ctx, eqn, ins, outs, i):
    u = as_iv(_order0_hull(ctx, ins[0]))
    one = const_at(jnp.ones(_shape_of(eqn)), i)
    return [_decided(u.lo > 0, u.hi < 0, one, neg(one))]


@rules.defseries(lax.clamp_p, reads=_reads_state_operands)
def _clamp_series(ctx, eqn, ins, outs, i):
    lo_k, x_k, hi_k = ins  # lax.clamp(min, x, max); an infinite bound on its own side: no bound
    (lo, clo, bad_lo), (x, cx, bad_x), (hi, chi, bad_hi) = (
        _order_operand(ctx, k, i, ident) for k, ident in zip(ins, (-jnp.inf, jnp.nan, jnp.inf))
    )
    shape = _shape_of(eqn)
    below, above = jnp.broadcast_to(x.hi <= lo.lo, shape), jnp.broadcast_to(x.lo >= hi.hi, shape)
    inside = jnp.broadcast_to((x.lo >= lo.hi) & (x.hi <= hi.lo), shape)
    # one of the three everywhere it is decided, the whole line elsewhere
    out = _decided(below, ~below, clo, _decided(above, ~above, chi, cx))
    bad = jnp.broadcast_to(bad_lo | bad_x | bad_hi, shape)
    return [_entire_where(~(below | above | inside) | bad, out)]


def is_float_operand(c) -> bool:
    """An interval or float point operand (tangent zero), as opposed to an index or predicate."""
    return isinstance(c, Interval) or (
        not isinstance(c, (BoolInterval, IntInterval)) and jnp.issubdtype(jnp.result_type(c), jnp.floating)
    )


def linear_eqn(eqn, coefs):
    """A linear/structural primitive on coefficients: ``lift``'s rule on the values and,
    vmapped over the trailing axis, on the tangents (float constants have zero tangent;
    integer and boolean operands — indices, predicates — are shared)."""
    duals = [c for c in coefs if isinstance(c, Dual)]
    if duals and all_stacked(*duals):
        # values and tangents as one vmapped rule over the stacked arrays' last axis: a
        # float constant as a Dual (its value in every slot, zero tangents), indices and
        # predicates shared
        layout, n = duals[0].layout, duals[0].d.shape[-1]
        coefs = [layout.constant(as_iv(c), n) if not isinstance(c, Dual) and is_float_operand(c) else c for c in coefs]
        outs = jax.vmap(
            lambda *a: [as_series_interval(r) for r in eval_eqn(eqn, list(a))],
            in_axes=[-1 if isinstance(c, Dual) else None for c in coefs],
            out_axes=-1,
            axis_size=duals[0].s.shape[-1],
        )(*[c.s if isinstance(c, Dual) else c for c in coefs])
        return [Dual.stacked(o, duals[0].nv) for o in outs]
    vals = [value_of(c) for c in coefs]
    res = [as_series_interval(r) for r in eval_eqn(eqn, vals)]
    if not duals:
        return res
    n = duals[0].d.shape[-1]
    axes, targs = [], []
    for c in coefs:
        if isinstance(c, Dual):
            axes.append(-1)
            targs.append(c.d)
        elif is_float_operand(c):
            axes.append(None)
            targs.append(zero_like(as_interval(c)))
        else:
            axes.append(None)
            targs.append(c)
    tans = jax.vmap(
        lambda *a: [as_series_interval(r) for r in eval_eqn(eqn, list(a))], in_axes=axes, out_axes=-1, axis_size=n
    )(*targs)
    return [Dual(v, d) for v, d in zip(res, tans)]


def is_float_key(consts, k):
    v = consts[k]
    if isinstance(v, (Interval, Dual)):
        return True
    if isinstance(v, (BoolInterval, IntInterval)):
        return False
    return jnp.issubdtype(jnp.result_type(v), jnp.floating)


def as_series_interval(r):
    if isinstance(r, Interval):
        return r
    if isinstance(r, (BoolInterval, IntInterval)):
        raise TaylorError("ivjax.taylor: uncertain boolean/integer values on the state are not supported")
    return as_interval(r)
