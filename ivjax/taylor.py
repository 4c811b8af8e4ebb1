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
has the size of ``f``'s jaxpr whatever ``k`` is. Sub-expressions that do not
depend on the state (parameters, constants) are folded once, with
:mod:`ivjax.lift`'s interval rules, before the loop.

The Jacobians ``∂x[i]/∂x(0)`` needed by the mean-value and Lohner steps are
the Taylor coefficients of the variational equation ``V' = J_f(x) V``,
``V(0) = I``, obtained by running the same interpreter on the augmented
system (:func:`variational_system`).

``jax.experimental.jet`` is the point reference: the tests check that the
series at degenerate boxes contain jet's point series.
"""

from __future__ import annotations

import itertools
from typing import Callable, Optional

import jax
import jax.numpy as jnp
from jax import lax

from . import elementary as el
from .interval import Interval, as_interval
from .lift import RULES, BoolInterval, IntInterval, eval_eqn, interval_sum
import sys as _sys

ivm = _sys.modules["ivjax.interval"]

__all__ = ["taylor_coefficients", "variational_system", "extend_parameters", "extend_time", "TaylorError",
           "ode_taylor_kernel"]


class TaylorError(NotImplementedError):
    """A primitive that has no series rule (non-smooth, or not implemented)."""


# primitives whose coefficient i depends only on the inputs' coefficient i
LINEAR = {"add", "add_any", "sub", "neg", "broadcast_in_dim", "reshape", "squeeze", "expand_dims", "slice",
          "concatenate", "stack", "transpose", "reduce_sum", "convert_element_type", "copy", "copy_p",
          "dynamic_slice", "gather", "rev", "pad", "select_n", "split"}
INLINE = {"pjit", "jit", "closed_call", "core_call", "custom_jvp_call", "custom_vjp_call",
          "custom_vjp_call_jaxpr", "remat", "checkpoint"}


def _flatten(jaxpr, consts, in_keys, ops, counter, const_env):
    """Inline nested calls: a flat list of (eqn, in_keys, out_keys); literals become constants."""
    env = {}
    for v, c in zip(jaxpr.constvars, consts):
        key = f"c{next(counter)}"
        const_env[key] = c
        env[v] = key
    for v, k in zip(jaxpr.invars, in_keys):
        env[v] = k

    def key_of(v):
        if type(v).__name__ == "Literal":
            key = f"c{next(counter)}"
            const_env[key] = v.val
            return key
        return env[v]

    for eqn in jaxpr.eqns:
        ins = [key_of(v) for v in eqn.invars]
        name = eqn.primitive.name
        if name in INLINE:
            j = eqn.params.get("jaxpr", eqn.params.get("call_jaxpr", eqn.params.get("fun_jaxpr")))
            inner_consts = getattr(j, "consts", ())
            inner = getattr(j, "jaxpr", j)
            outs = _flatten(inner, inner_consts, ins, ops, counter, const_env)
        else:
            outs = [f"v{next(counter)}" for _ in eqn.outvars]
            ops.append((eqn, ins, outs))
        for v, k in zip(eqn.outvars, outs):
            env[v] = k
    return [key_of(v) for v in jaxpr.outvars]


def _zero_like(x: Interval) -> Interval:
    z = jnp.zeros(x.shape)
    return Interval._raw(z, z)


def _coef(S: Interval, i) -> Interval:
    return Interval._raw(lax.dynamic_index_in_dim(S.lo, i, 0, keepdims=False),
                         lax.dynamic_index_in_dim(S.hi, i, 0, keepdims=False))


def _set(S: Interval, i, v: Interval) -> Interval:
    v = ivm._broadcast(v, Interval._raw(S.lo[0], S.hi[0]))[0]
    return Interval._raw(lax.dynamic_update_index_in_dim(S.lo, v.lo, i, 0),
                         lax.dynamic_update_index_in_dim(S.hi, v.hi, i, 0))


def _align(S: Interval, nd: int) -> Interval:
    """Insert singleton axes after the coefficient axis so that trailing shapes broadcast."""
    extra = nd - S.ndim
    if extra == 0:
        return S
    shape = (S.shape[0],) + (1,) * extra + S.shape[1:]
    return Interval._raw(S.lo.reshape(shape), S.hi.reshape(shape))


def _conv(A: Interval, B: Interval, i, jmin: int, jmax_back: int, weight: Optional[str] = None) -> Interval:
    """``Σ_{j=jmin}^{i-jmax_back} w_j A_j B_{i-j}`` (w_j = j if weight == 'j'), masked to a fixed length."""
    K1 = A.shape[0]
    nd = max(A.ndim, B.ndim)
    A, B = _align(A, nd), _align(B, nd)  # numpy broadcasting of the coefficient shapes
    j = jnp.arange(K1)
    idx = jnp.clip(i - j, 0, K1 - 1)
    Br = Interval._raw(jnp.take(B.lo, idx, axis=0), jnp.take(B.hi, idx, axis=0))
    Aw = A
    if weight == "j":
        jw = j.astype(jnp.float64).reshape((-1,) + (1,) * (A.ndim - 1))
        Aw = ivm.mul_fast(A, Interval._raw(jnp.broadcast_to(jw, A.shape), jnp.broadcast_to(jw, A.shape)))
    Aw, Br = ivm._broadcast(Aw, Br)
    prod = ivm.mul_fast(Aw, Br)
    mask = ((j >= jmin) & (j <= i - jmax_back)).reshape((-1,) + (1,) * (prod.ndim - 1))
    prod = Interval._raw(jnp.where(mask, prod.lo, 0.0), jnp.where(mask, prod.hi, 0.0))
    return interval_sum(prod, (0,))


class _Program:
    """A flattened jaxpr with constant folding, ready for series evaluation."""

    def __init__(self, fn: Callable, n_state: int, const_args):
        closed = jax.make_jaxpr(fn)(jax.ShapeDtypeStruct((n_state,), jnp.float64),
                                    *[jax.ShapeDtypeStruct(jnp.shape(a.lo if isinstance(a, Interval) else a),
                                                           jnp.float64) for a in const_args])
        counter = itertools.count()
        self.ops = []
        self.consts = {}
        in_keys = ["x"] + [f"p{k}" for k in range(len(const_args))]
        self.out_keys = _flatten(closed.jaxpr, closed.consts, in_keys, self.ops, counter, self.consts)
        self.const_args = const_args
        # which keys depend on the state
        dep = {"x"}
        for eqn, ins, outs in self.ops:
            if any(k in dep for k in ins):
                dep.update(outs)
        self.dep = dep
        for eqn, ins, outs in self.ops:
            name = eqn.primitive.name
            if any(k in dep for k in ins) and name not in SERIES_RULES and name not in LINEAR:
                raise TaylorError(
                    f"ivjax.taylor: no series rule for primitive '{name}' on the state (equation: {eqn}); "
                    "Taylor coefficients need smooth operations"
                )

    def fold_constants(self):
        """Values of all state-independent keys (points or intervals), computed once."""
        vals = dict(self.consts)
        for k, a in enumerate(self.const_args):
            vals[f"p{k}"] = a
        for eqn, ins, outs in self.ops:
            if all(k not in self.dep for k in ins):
                res = eval_eqn(eqn, [vals[k] for k in ins])
                for o, r in zip(outs, res):
                    vals[o] = r
        return vals


def _const_at(c, i, shape_like: Optional[Interval] = None) -> Interval:
    """Series coefficient ``i`` of a constant: ``c`` at ``i = 0``, else 0."""
    c = as_interval(c)
    if shape_like is not None:
        c = ivm._broadcast(c, shape_like)[0]
    z = jnp.zeros(c.shape)
    return Interval._raw(jnp.where(i == 0, c.lo, z), jnp.where(i == 0, c.hi, z))


SERIES_RULES: dict[str, Callable] = {}


def series_rule(*names):
    def deco(fn):
        for n in names:
            SERIES_RULES[n] = fn
        return fn

    return deco


def _shape_of(eqn):
    return eqn.outvars[0].aval.shape


@series_rule("mul")
def _mul_series(ctx, eqn, ins, outs, i):
    a, b = ins
    if ctx.is_const(a) or ctx.is_const(b):
        c, s = (a, b) if ctx.is_const(a) else (b, a)
        return [ivm.mul(as_interval(ctx.val(c)), _coef(ctx.series[s], i))]
    return [_conv(ctx.series[a], ctx.series[b], i, 0, 0)]


@series_rule("dot_general")
def _dot_series(ctx, eqn, ins, outs, i):
    a, b = ins
    rule = RULES["dot_general"]
    if ctx.is_const(a) or ctx.is_const(b):
        av = ctx.val(a) if ctx.is_const(a) else _coef(ctx.series[a], i)
        bv = ctx.val(b) if ctx.is_const(b) else _coef(ctx.series[b], i)
        return rule(eqn, [av, bv])
    A, B = ctx.series[a], ctx.series[b]
    K1 = A.shape[0]
    j = jnp.arange(K1)
    idx = jnp.clip(i - j, 0, K1 - 1)
    Br = Interval._raw(jnp.take(B.lo, idx, axis=0), jnp.take(B.hi, idx, axis=0))
    terms = jax.vmap(lambda x, y: rule(eqn, [x, y])[0])(A, Br)
    mask = (j <= i).reshape((-1,) + (1,) * (terms.ndim - 1))
    terms = Interval._raw(jnp.where(mask, terms.lo, 0.0), jnp.where(mask, terms.hi, 0.0))
    return [interval_sum(terms, (0,))]


@series_rule("div")
def _div_series(ctx, eqn, ins, outs, i):
    a, b = ins
    (q,) = outs
    if ctx.is_const(b):
        return [ivm.div(_coef(ctx.series[a], i) if not ctx.is_const(a) else _const_at(ctx.val(a), i, _coef(ctx.series[q], 0)),
                        as_interval(ctx.val(b)))]
    B = ctx.series[b]
    num = _coef(ctx.series[a], i) if not ctx.is_const(a) else _const_at(ctx.val(a), i, _coef(B, 0))
    acc = _conv(ctx.series[q], B, i, 0, 1)  # Σ_{j<i} q_j b_{i-j}
    return [ivm.div(ivm.sub(num, acc), _coef(B, 0))]


def _order_zero(i, fn, u0: Interval) -> Interval:
    """``fn(u0)`` at order 0, zeros otherwise: the elementary function runs once per
    series (``lax.cond`` on the unbatched loop index stays a real branch under vmap)."""
    return lax.cond(i == 0, lambda: fn(u0), lambda: _zero_like(u0))


def _unary_parts(ctx, ins, outs, i, fn):
    """``(U, V, u0, fn(u0) at order 0)`` for a unary series rule ``v = fn(u)``."""
    (u,), (v,) = ins, outs
    U, V = ctx.series[u], ctx.series[v]
    u0 = _coef(U, 0)
    return U, V, u0, _order_zero(i, fn, u0)


def _index_over_i(i):
    """``i`` as a float divisor (1 at ``i = 0``, where the recurrence is not used)."""
    return jnp.maximum(i, 1).astype(jnp.float64)


@series_rule("exp")
def _exp_series(ctx, eqn, ins, outs, i):
    U, V, _, zero = _unary_parts(ctx, ins, outs, i, el.exp)
    rec = ivm.div(_conv(U, V, i, 1, 0, "j"), _index_over_i(i))
    return [ivm.where(i == 0, zero, rec)]


@series_rule("sin", "cos")
def _sincos_series(ctx, eqn, ins, outs, i):
    (u,), (v,) = ins, outs
    other = ctx.hidden_key(eqn, "sincos")
    is_sin = eqn.primitive.name == "sin"
    U = ctx.series[u]
    S, C = (ctx.series[v], ctx.series[other]) if is_sin else (ctx.series[other], ctx.series[v])
    u0 = _coef(U, 0)
    z0 = lax.cond(i == 0, lambda: (el.sin(u0), el.cos(u0)), lambda: (_zero_like(u0), _zero_like(u0)))
    ii = _index_over_i(i)
    s_i = ivm.where(i == 0, z0[0], ivm.div(_conv(U, C, i, 1, 0, "j"), ii))
    c_i = ivm.where(i == 0, z0[1], -ivm.div(_conv(U, S, i, 1, 0, "j"), ii))
    ctx.hidden_updates[other] = c_i if is_sin else s_i
    return [s_i if is_sin else c_i]


@series_rule("log")
def _log_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.log)
    ii = _index_over_i(i)
    acc = ivm.div(_conv(V, U, i, 1, 1, "j"), ii)
    rec = ivm.div(ivm.sub(_coef(U, i), acc), u0)
    return [ivm.where(i == 0, zero, rec)]


@series_rule("sqrt")
def _sqrt_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.sqrt)
    acc = _conv(V, V, i, 1, 1)
    rec = ivm.div(ivm.sub(_coef(U, i), acc), ivm.mul(2.0, _coef(V, 0)))
    return [ivm.where(i == 0, zero, rec)]


@series_rule("atan")
def _atan_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.atan)
    g = ctx.hidden_key(eqn, "atan_g")  # g = 1 + u^2, coefficient i computed first
    g_i = ivm.add(_const_at(1.0, i, u0), _conv(U, U, i, 0, 0))
    G = _set(ctx.series[g], i, g_i)
    ctx.hidden_updates[g] = g_i
    ii = _index_over_i(i)
    num = ivm.sub(ivm.mul(ii, _coef(U, i)), _conv(V, G, i, 1, 1, "j"))
    rec = ivm.div(num, ivm.mul(ii, _coef(G, 0)))
    return [ivm.where(i == 0, zero, rec)]


@series_rule("tanh")
def _tanh_series(ctx, eqn, ins, outs, i):
    U, V, u0, zero = _unary_parts(ctx, ins, outs, i, el.tanh)
    g = ctx.hidden_key(eqn, "tanh_g")  # g = 1 - v^2, coefficients < i available
    G = ctx.series[g]
    ii = _index_over_i(i)
    v_i = ivm.where(i == 0, zero, ivm.div(_conv(U, G, i, 1, 0, "j"), ii))
    V2 = _set(V, i, v_i)
    ctx.hidden_updates[g] = ivm.sub(_const_at(1.0, i, u0), _conv(V2, V2, i, 0, 0))
    return [v_i]


@series_rule("integer_pow", "square")
def _pow_series(ctx, eqn, ins, outs, i):
    (u,) = ins
    n = 2 if eqn.primitive.name == "square" else int(eqn.params["y"])
    U = ctx.series[u]
    if n == 0:
        return [_const_at(1.0, i, _coef(U, 0))]
    m = abs(n)
    # u^m by a chain of hidden series u^2, u^3, ..., u^m (small m in models)
    prev = U
    for e in range(2, m + 1):
        key = ctx.hidden_key(eqn, f"pow{e}")
        c = _conv(prev, U, i, 0, 0)
        ctx.hidden_updates[key] = c
        prev = _set(ctx.series[key], i, c)
    if n > 0:
        return [_coef(prev, i)]
    (q,) = outs
    num = _const_at(1.0, i, _coef(U, 0))
    acc = _conv(ctx.series[q], prev, i, 0, 1)
    return [ivm.div(ivm.sub(num, acc), _coef(prev, 0))]


class _Ctx:
    def __init__(self, prog, series, consts, hidden_keys):
        self.prog = prog
        self.series = series
        self.consts = consts
        self.hidden_keys = hidden_keys
        self.hidden_updates = {}

    def is_const(self, k):
        return k not in self.prog.dep

    def val(self, k):
        return self.consts[k]

    def hidden_key(self, eqn, tag):
        return self.hidden_keys[(id(eqn), tag)]


def _hidden_specs(prog):
    specs = {}
    for eqn, ins, outs in prog.ops:
        name = eqn.primitive.name
        if not any(k in prog.dep for k in ins):
            continue
        shape = _shape_of(eqn)
        if name in ("sin", "cos"):
            specs[(id(eqn), "sincos")] = shape
        elif name == "atan":
            specs[(id(eqn), "atan_g")] = shape
        elif name == "tanh":
            specs[(id(eqn), "tanh_g")] = shape
        elif name in ("integer_pow", "square"):
            m = 2 if name == "square" else abs(int(eqn.params["y"]))
            for e in range(2, m + 1):
                specs[(id(eqn), f"pow{e}")] = eqn.invars[0].aval.shape
    return specs


def taylor_coefficients(f: Callable, x: Interval, order: int, *params) -> Interval:
    """Enclosures of the normalised Taylor coefficients ``x[0..order]`` of ``x' = f(x, *params)``.

    Args:
        f: right-hand side ``f(x, *params) -> dx/dt`` written with ``jax.numpy``
            (autonomous; see :func:`extend_time` otherwise).
        x: box of states at the expansion time, :class:`Interval` ``(n,)``
            (a degenerate box gives the coefficients at a point).
        order: ``k``; coefficients ``0..k`` are returned.
        *params: parameters, arrays (exact) or :class:`Interval` s.

    Returns:
        :class:`Interval` of shape ``(order + 1, n)``: row ``i`` encloses
        ``x^{(i)}/i!`` for every initial state in ``x`` and parameter in
        ``params``. ``jit``/``vmap``-able.
    """
    x = as_interval(x)
    n = x.shape[-1]
    prog = _Program(f, n, params)
    consts = prog.fold_constants()
    specs = _hidden_specs(prog)
    K1 = order + 1
    hidden_keys = {spec: f"h{idx}" for idx, spec in enumerate(specs)}

    shapes = {"x": (n,)}
    for eqn, ins, outs in prog.ops:
        for o, ov in zip(outs, eqn.outvars):
            shapes[o] = ov.aval.shape

    def zeros(shape):
        z = jnp.zeros((K1,) + tuple(shape))
        return Interval._raw(z, z)

    series = {k: zeros(shapes[k]) for k in prog.dep}
    for spec, key in hidden_keys.items():
        series[key] = zeros(specs[spec])
    series["x"] = _set(series["x"], 0, x)
    out_key = prog.out_keys[0]
    if out_key not in prog.dep:
        raise TaylorError("ivjax.taylor: f does not depend on the state")

    def body(i, series):
        ctx = _Ctx(prog, series, consts, hidden_keys)
        cur = dict(series)
        ctx.series = cur
        for eqn, ins, outs in prog.ops:
            if not any(k in prog.dep for k in ins):
                continue
            name = eqn.primitive.name
            if name in SERIES_RULES:
                res = SERIES_RULES[name](ctx, eqn, ins, outs, i)
            else:
                # linear/structural: a float constant contributes to coefficient 0 only;
                # integer/boolean constants (indices, predicates) pass through
                coefs = [_coef(cur[k], i) if k in prog.dep
                         else (_const_at(consts[k], i) if _is_float_key(consts, k) else consts[k])
                         for k in ins]
                res = eval_eqn(eqn, coefs)  # lift's rule on single coefficients
            for o, r in zip(outs, res):
                cur[o] = _set(cur[o], i, _to_interval(r))
            for hk, hv in ctx.hidden_updates.items():
                cur[hk] = _set(cur[hk], i, hv)
            ctx.hidden_updates = {}
        # x[i+1] = f[i] / (i + 1)
        fi = _coef(cur[out_key], i)
        nxt = ivm.div(fi, (i + 1).astype(jnp.float64))
        cur["x"] = _set(cur["x"], i + 1, nxt)
        return cur

    series = lax.fori_loop(0, order, body, series)
    return series["x"]


def _is_float_key(consts, k):
    v = consts[k]
    if isinstance(v, (Interval,)):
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


def ode_taylor_kernel(f: Callable, x: Interval, order: int, *params):
    """Coefficients ``x[0..order]`` and Jacobians ``∂x[i]/∂x(0)`` over the box ``x``.

    Returns ``(coeffs (order+1, n), jacobians (order+1, n, n))``.
    """
    x = as_interval(x)
    n = x.shape[-1]
    eye = jnp.eye(n).reshape(-1)
    z = Interval._raw(jnp.concatenate([x.lo, eye]), jnp.concatenate([x.hi, eye]))
    s = taylor_coefficients(variational_system(f, n), z, order, *params)
    coeffs = s[:, :n]
    jacs = Interval._raw(s.lo[:, n:].reshape(order + 1, n, n), s.hi[:, n:].reshape(order + 1, n, n))
    return coeffs, jacs


def extend_parameters(f: Callable, n_state: int) -> Callable:
    """Uncertain parameters as extra states with ``p' = 0`` (Remark III.2).

    ``f(x, p)`` becomes ``g(z) = (f(z[:n], z[n:]), 0)`` with ``z = (x, p)``.
    """

    def g(z, *rest):
        x, p = z[:n_state], z[n_state:]
        return jnp.concatenate([f(x, p, *rest), jnp.zeros_like(p)])

    return g


def extend_time(f: Callable) -> Callable:
    """A non-autonomous ``f(t, x, *args)`` as an autonomous one in ``z = (x, t)``, ``t' = 1`` (Remark III.1)."""

    def g(z, *rest):
        x, t = z[:-1], z[-1]
        return jnp.concatenate([f(t, x, *rest), jnp.ones((1,))])

    return g
