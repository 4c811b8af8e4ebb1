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
tan                    ``v_i = (1/i) Σ j u_j g_{i-j}``, ``g = 1 + v²``
logistic               ``v_i = (1/i) Σ j u_j g_{i-j}``, ``g = v - v²``
sinh, cosh             ``s_i = (1/i) Σ j u_j c_{i-j}``, ``c_i = (1/i) Σ j u_j s_{i-j}``
expm1                  ``v_i = (1/i) Σ_{j=1..i} j u_j v_{i-j} + u_i``
log1p                  log's, with ``1 + u_0`` for ``u_0``
pow (point ``a``)      ``v_i = (a Σ_{j=1..i} j u_j v_{i-j} - Σ_{k=1..i-1} k v_k u_{i-k}) / (i u_0)``
pow (varying ``y``)    ``exp(m)``, ``m = y l``, ``l = log x``: the three recurrences, ``l``, ``m`` hidden
rsqrt                  pow's, ``a = -1/2``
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

from . import rules
from .cache import compiled_when_eager
from .errors import TaylorError  # re-exported here, where it is raised
from .interval import Interval, as_interval
from .lift import eval_eqn
from .loops import batched_fori_loop
from .program import dependents, flatten, partner_pairs
from .rules import Arithmetic
from .series_rules import NON_SMOOTH_HINTS, as_series_interval, coef_or_const, has_series_rule, linear_eqn
from .tangents import Dual, DualLayout, all_stacked, as_iv, coef, div_index, map_parts, set_coef, value_of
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
            if any(k in self.dep or k in self.tc for k in ins) and not has_series_rule(eqn.primitive):
                raise TaylorError(
                    f"ivjax.taylor: no series rule for primitive '{eqn.primitive.name}' on the state (equation: "
                    f"{eqn}); Taylor coefficients need smooth operations{NON_SMOOTH_HINTS.get(eqn.primitive, '')}"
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
        return coef(self.series[k], i)

    def write(self, k, i, value, shape=None):
        """Record coefficient ``i`` of ``k`` (and write it to ``k``'s series, if it has one).
        A boolean or integer key on the state (a comparison's decision) keeps its value for
        this order only: it has no series."""
        if isinstance(value, (BoolInterval, IntInterval)) or (
            not isinstance(value, (Dual, Interval)) and not jnp.issubdtype(jnp.result_type(value), jnp.floating)
        ):
            self.fresh[k] = value
            return
        r = value if isinstance(value, Dual) else as_series_interval(value)
        if shape is None:
            shape = value_of(self.series[k]).shape[1:] if k in self.series else r.shape
        r = _to_row(r, shape)
        self.fresh[k] = r
        if k in self.series:
            self.series[k] = set_coef(self.series[k], i, r)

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
        tc_series["q"] = set_coef(tc_series["q"], 0, q)
        tc_ctx = _series_order(prog, consts, tc_hidden, tc_series, 0, prog.tc)
        # each key's coefficient 0 as the run computed it: a decision (a comparison of the
        # parameters) has no series to read it from
        consts.update({k: tc_ctx.fresh[k] if k in tc_ctx.fresh else coef(tc_ctx.series[k], 0) for k in prog.tc})
    specs = _hidden_specs(prog, prog.dep)
    hidden_keys = {spec: f"h{idx}" for idx, spec in enumerate(specs)}
    series = _zero_series(prog, _series_keys(prog, prog.dep), specs, hidden_keys, order + 1, n, layout)
    series["x"] = set_coef(series["x"], 0, xs)

    # x[i] rides in the carry beside the series: the state's reads then come from it, not
    # from the series that the order's last row update writes (XLA fuses those reads into
    # other updates, which it cannot order before that write, and copies the series)
    def body(i, carry):
        series, x_i = carry
        ctx = _series_order(prog, consts, hidden_keys, series, i, prog.dep, fresh={"x": x_i})
        # x[i+1] = f[i] / (i + 1)
        f_i = div_index(coef_or_const(ctx, out_key, i), (i + 1).astype(jnp.float64))
        if jacobians and not isinstance(f_i, Dual):  # the carry's structure, whatever f depends on
            f_i = layout.constant(as_iv(f_i), n)
        x_next = _to_row(f_i, x_i.shape)
        cur = dict(ctx.series)
        cur["x"] = set_coef(cur["x"], i + 1, x_next)
        return cur, x_next

    if unroll:  # static orders: the sums read only the rows they need (unrolled_operands)
        x_i = xs
        for i in range(order):
            series, x_i = body(np.int32(i), (series, x_i))
    else:
        series, _ = batched_fori_loop(0, order, body, (series, xs), like=x.lo)
    xs = series["x"]
    if m:  # the constant states' series: (q, 0, ...), tangents (e_q, 0, ...)
        qs = _zero_series(prog, {"q": None}, {}, {}, order + 1, n, layout)["q"]
        join = lambda a, b: Interval._raw(jnp.concatenate([a.lo, b.lo], 1), jnp.concatenate([a.hi, b.hi], 1))  # noqa: E731
        xs = map_parts(join, xs, set_coef(qs, 0, q))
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
            res = linear_eqn(eqn, [coef_or_const(ctx, k, i) for k in ins])
        for o, r, ov in zip(outs, res, eqn.outvars):
            if o not in ctx.fresh:  # not written by the rule itself
                ctx.write(o, i, r, ov.aval.shape)
    return ctx


def _to_row(r, shape):
    """A coefficient broadcast to its key's shape (tangents, if any, likewise)."""
    if tuple(r.shape) == tuple(shape):
        return r
    if all_stacked(r):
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
    # only float keys have series: a comparison's decision is kept for its order alone
    floats = {o for eqn, _ins, outs in prog.ops for o, v in zip(outs, eqn.outvars) if _is_float(v.aval.dtype)}
    floats.update(("x", "q"))
    for eqn, ins, outs in prog.ops:
        info = rules.entry(eqn.primitive)
        if not _runs_on(outs, keys) or info.series is None:
            continue
        read = list(ins) + list(outs) if info.series_reads is None else info.series_reads(ins, outs, is_const)
        out.update(dict.fromkeys(k for k in read if k in keys and k in floats))
    return out


def _is_float(dtype) -> bool:
    return jnp.issubdtype(dtype, jnp.floating)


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
