r"""Inclusion functions by interpreting jaxprs in interval arithmetic.

``lift(f)`` turns a function written with ``jax.numpy`` on arrays into its
*natural inclusion function* (report §II.3): ``f`` is traced once per input
signature with :func:`jax.make_jaxpr`, and its jaxpr is evaluated with one
interval rule per primitive, all registered in the primitive table :mod:`ivjax.rules` (modelled on
``jax.experimental.jet``'s rule table). Structural primitives (reshape,
slice, gather, ...) act on ``lo`` and ``hi`` alike; arithmetic ones use
:mod:`ivjax.interval` / :mod:`ivjax.elementary`; a comparison whose answer
is uncertain makes ``select_n`` and ``cond`` return the hull of the branches
that can be taken.

Values. Inside the interpreter a variable holds either a *point* (a plain
array: exact, from the caller, a literal or a structural operation on
points) or an interval. Float arithmetic on points is never done in plain
floating point, which would round: it is promoted to degenerate intervals,
so a lifted function is an inclusion function even for its constant
sub-expressions. Booleans of uncertain value are :class:`BoolInterval`\ s
(``certain``, ``possible``), integers derived from them :class:`IntInterval`\ s.

``centered(f)`` is the mean-value form ``f(m) + [J]([x] - m)`` with
``[J] = lift(jax.jacfwd(f))([x])`` (report §II.3.2), usually much tighter than
``lift(f)`` on small boxes.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import elementary as el
from . import interval as ivm
from . import rules
from .interval import Interval, as_interval, interval_sum
from .program import Program, check_static_indices, discontinuities, flatten, partner_pairs
from .rounding import INF, TINY, down, select, up
from .rules import Arithmetic

__all__ = ["lift", "centered", "register", "BoolInterval", "IntInterval", "LiftError"]


from .errors import LiftError  # noqa: E402  (re-exported here, where it is raised)


class _BoundsPair:
    """Two arrays as one pytree (the base of the uncertain boolean / integer values)."""

    _fields = ("lo", "hi")

    def __init__(self, a, b):
        setattr(self, self._fields[0], a)
        setattr(self, self._fields[1], b)

    def tree_flatten(self):
        return tuple(getattr(self, k) for k in self._fields), None

    @classmethod
    def tree_unflatten(cls, aux, ch):
        return cls(*ch)

    @property
    def shape(self):
        return jnp.shape(getattr(self, self._fields[0]))


@jax.tree_util.register_pytree_node_class
class BoolInterval(_BoundsPair):
    """A boolean of possibly uncertain value: ``certain`` ⇒ true, ``possible`` ⇐ true."""

    _fields = ("certain", "possible")


@jax.tree_util.register_pytree_node_class
class IntInterval(_BoundsPair):
    """An integer range ``[lo, hi]`` (e.g. a branch index from an uncertain test)."""


_UNCERTAIN = (Interval, BoolInterval, IntInterval)


def _is_point(v) -> bool:
    return not isinstance(v, _UNCERTAIN)


def _is_float_dtype(dt) -> bool:
    return jnp.issubdtype(dt, jnp.floating)


# --- rule registry: the shared primitive table (ivjax._src.rules) --------------------

register = rules.definterval
"""Decorator registering the interval rule of primitives (:func:`ivjax.rules.definterval`)."""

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


def _bind(eqn, invals):
    out = eqn.primitive.bind(*invals, **eqn.params)
    return list(out) if eqn.primitive.multiple_results else [out]


def _to_iv(v) -> Interval:
    if isinstance(v, Interval):
        return v
    if isinstance(v, (BoolInterval, IntInterval)):
        return Interval._raw(
            jnp.asarray(v.lo if isinstance(v, IntInterval) else v.certain, jnp.float64),
            jnp.asarray(v.hi if isinstance(v, IntInterval) else v.possible, jnp.float64),
        )
    return as_interval(v)


def _bounds_apply(fn, v):
    """Apply an exact, monotone (order-preserving) map to both bounds."""
    if isinstance(v, Interval):
        return Interval._raw(fn(v.lo), fn(v.hi))
    if isinstance(v, IntInterval):
        return IntInterval(fn(v.lo), fn(v.hi))
    if isinstance(v, BoolInterval):
        return BoolInterval(fn(v.certain), fn(v.possible))
    return fn(v)


# --- evaluation ---------------------------------------------------------------------


def eval_jaxpr(jaxpr, consts, *args, mode: Arithmetic = Arithmetic.TIGHT):
    """Evaluate ``jaxpr`` on points and intervals in the arithmetic ``mode``; returns the
    list of outputs. (Flattens it first: :func:`eval_program` of :func:`program.flatten`.)"""
    return eval_program(flatten(jaxpr, consts, [f"a{k}" for k in range(len(jaxpr.invars))]), *args, mode=mode)


def eval_program(prog: Program, *args, mode: Arithmetic = Arithmetic.TIGHT):
    """Evaluate the flat program ``prog`` (:mod:`ivjax._src.program`: calls inlined, equal
    subexpressions merged) on points and intervals in the arithmetic ``mode``.

    ``sin`` and ``cos`` of one interval share their argument reduction
    (:func:`ivjax.elementary.sincos`, ``rules.defpartners``): models write ``sin(th - a)``
    and ``cos(th - a)``, and each rigorous sine is a few thousand operations in every
    compiled kernel."""
    env: dict[str, Any] = dict(prog.consts)
    env.update(zip(prog.in_keys, args))
    partners = partner_pairs(prog.ops)
    computed: dict[str, Any] = {}  # a partner's output, computed with the earlier equation of its pair
    for eqn, ins, outs in prog.ops:
        invals = [env[k] for k in ins]
        pair = partners.get(outs[0])
        if pair is not None and outs[0] in computed:
            results = [computed.pop(outs[0])]
        elif pair is not None and pair[1] and isinstance(invals[0], Interval):
            other, joint, index = rules.entry(eqn.primitive).partner
            both = joint(invals[0], mode)
            computed[pair[0]] = both[1 - index]
            results = [both[index]]
        else:
            results = eval_eqn(eqn, invals, mode)
        env.update(zip(outs, results))
    return [env[k] for k in prog.out_keys]


def eval_eqn(eqn, invals, mode: Arithmetic = Arithmetic.TIGHT):
    """One equation on points/intervals: exact point primitives bind, the rest use their
    interval rule for the arithmetic ``mode`` from the primitive table."""
    info = rules.entry(eqn.primitive)
    all_points = all(_is_point(v) for v in invals)
    if (
        all_points
        and not info.higher_order
        and (
            info.exact_on_points or not any(_is_float_dtype(v.aval.dtype) for v in list(eqn.invars) + list(eqn.outvars))
        )
    ):
        return _bind(eqn, invals)
    rule = info.interval_rule(mode)
    if rule is None:
        name = eqn.primitive.name
        raise LiftError(
            f"ivjax.lift: no interval rule for primitive '{name}' "
            f"(equation: {eqn}). Rewrite that part of the model with supported operations, "
            f"or register a rule for that Primitive object with @ivjax.rules.definterval(<the primitive '{name}'>) "
            "(the table is keyed by Primitive objects, not names: see ivjax.rules)."
        )
    outs = rule(eqn, invals, mode)
    return list(outs) if isinstance(outs, (list, tuple)) else [outs]


# --- lift / centered ---------------------------------------------------------------


def _is_array_leaf(x) -> bool:
    return isinstance(x, (jax.Array, np.ndarray, np.generic, jax.core.Tracer))


_TRACE_CACHE_SIZE = 64  # traced jaxprs kept per lifted function (least recently used dropped)


def lift(f: Callable, *, tight: bool = True, bulk: bool = False) -> Callable:
    """The natural interval extension of ``f``.

    Args:
        f: a function of arrays (pytrees of arrays) written with ``jax.numpy``
            / ``lax``.
        tight: ``True`` (default): arithmetic proves exact results exact, so bounds are
            as tight as IEEE 1788 asks (``[1, 2] + [3, 4] = [4, 6]``). ``False``: every
            ``+ - *`` (and ``dot``) result is widened by one ulp instead
            (``[4 - ulp, 6 + ulp]``), equally rigorous, with fewer operations: for
            compiled kernels that evaluate ``f`` many times, where compile time and
            throughput matter more than an ulp (the integrator's a priori enclosure and
            the estimators' corrections use it). :attr:`Arithmetic.FAST`.
        bulk: ``True``: ``+ - * /`` by the finite-operand kernels of
            :mod:`ivjax.interval` (the extreme round-to-nearest results, widened by an
            ulp: two or four floating operations a bound), each bound that comes out NaN
            made infinite on its side: an overflow whose widening is ``inf - inf``, a
            product ``0 * inf`` or quotient ``inf / inf`` of an infinite operand (whose
            other bounds are IEEE 1788's), an empty operand (the whole line, not the
            empty set). A divisor containing 0 gives the whole line. As rigorous as
            ``tight=False``, never tighter on finite boxes: the smallest programs, for
            kernels that evaluate ``f`` on finite boxes and reject a non-finite result
            anyway (the integrators' a priori enclosure test). Implies
            ``tight=False`` for the other primitives. :attr:`Arithmetic.BULK`.
            (Measured sizes and speeds of the three modes: ``docs/HISTORY.md``.)

    Returns:
        ``F`` with the same signature, where any array argument may be an
        :class:`Interval` (or a pytree containing them). Arrays stay exact
        points, Python scalars and other non-array arguments are taken as
        static (baked into the trace, like ``functools.partial``). Float
        outputs are :class:`Interval`\\ s that contain ``f(x)`` for every
        point ``x`` in the input boxes. ``F`` is ``jit``- and ``vmap``-able.

    Raises:
        LiftError: naming the first primitive without an interval rule.
    """
    mode = Arithmetic.of(tight, bulk)
    cache: dict = {}

    @functools.wraps(f)
    def lifted(*args, **kwargs):
        leaves, treedef = jax.tree_util.tree_flatten((args, kwargs), is_leaf=lambda x: isinstance(x, Interval))
        dyn_idx, dyn_vals, standins, static = [], [], [], []
        for i, leaf in enumerate(leaves):
            if isinstance(leaf, Interval):
                dyn_idx.append(i)
                dyn_vals.append(leaf)
                standins.append(jax.ShapeDtypeStruct(leaf.shape, jnp.float64))
            elif _is_array_leaf(leaf):
                dyn_idx.append(i)
                dyn_vals.append(leaf)
                standins.append(jax.ShapeDtypeStruct(jnp.shape(leaf), jnp.result_type(leaf)))
            else:
                static.append((i, leaf))
        try:
            key = (treedef, tuple(static), tuple((s.shape, s.dtype) for s in standins))
            hash(key)
        except TypeError:
            key = None

        def flat_f(*dyn):
            full = list(leaves)
            for i, v in zip(dyn_idx, dyn):
                full[i] = v
            a, kw = jax.tree_util.tree_unflatten(treedef, full)
            return f(*a, **kw)

        if key is not None and key in cache:
            traced = cache.pop(key)
            cache[key] = traced  # most recently used last
        else:
            closed, out_shape = jax.make_jaxpr(flat_f, return_shape=True)(*standins)
            check_static_indices(closed.jaxpr, closed.consts)
            prog = flatten(closed, None, [f"a{k}" for k in range(len(standins))])
            traced = (prog, [v.aval for v in closed.jaxpr.outvars], jax.tree_util.tree_structure(out_shape))
            if key is not None:
                cache[key] = traced
                if len(cache) > _TRACE_CACHE_SIZE:  # bounded: one entry per static-argument value
                    cache.pop(next(iter(cache)))
        prog, out_avals, out_tree = traced
        outs = eval_program(prog, *dyn_vals, mode=mode)
        outs = [_finish_output(o, aval) for o, aval in zip(outs, out_avals)]
        return jax.tree_util.tree_unflatten(out_tree, outs)

    return lifted


def _finish_output(o, aval):
    if _is_float_dtype(aval.dtype):
        return _to_iv(o)
    return o


def centered(f: Callable) -> Callable:
    """Mean-value (centred) inclusion function of ``f`` in its first argument.

    ``F_c([x]) = [f](m) + [J]([x]) ([x] - m)``, ``m = mid([x])``, where
    ``[f](m)`` is the lifted ``f`` at the degenerate box (so rounding in
    ``f(m)`` is enclosed too) and ``[J] = lift(jax.jacfwd(f))``. The first
    argument is an interval array of shape ``(n,)`` (or ``()``); ``f`` may
    return any array shape. Further arguments are passed through as in
    :func:`lift`. The result is intersected with nothing: combine with
    ``lift(f)`` through :func:`ivjax.intersect` for the best of both.

    The mean-value theorem needs ``f`` continuous along every segment of the box
    (piecewise smooth is enough: ``abs``, ``maximum``, a ``where`` between branches
    that agree is not detected as such, see below). Where ``f`` may jump in its
    first argument — ``floor``, ``sign``, ``round``, a ``where``/``cond`` whose
    predicate depends on it, a conversion to integers — ``jacfwd`` returns a
    derivative blind to the jump, so the form is not valid: ``centered`` then
    returns the natural inclusion ``lift(f)`` instead (still an enclosure, never a
    false one). :func:`discontinuities` lists what was found.
    """
    lf = lift(f)
    lj = lift(jax.jacfwd(f))
    jumps_cache: dict = {}

    def has_jumps(x, args, kwargs):
        # keyed like lift's trace cache: array arguments by shape and dtype, the rest by value
        leaves, tree = jax.tree_util.tree_flatten((args, kwargs), is_leaf=lambda v: isinstance(v, Interval))
        sig = tuple(
            (jnp.shape(v), str(jnp.result_type(v))) if isinstance(v, Interval) or _is_array_leaf(v) else v
            for v in leaves
        )
        try:
            key = hash((x.shape, tree, sig)) and (x.shape, tree, sig)
        except TypeError:
            key = None
        if key is None or key not in jumps_cache:
            std = jax.ShapeDtypeStruct(x.shape, jnp.float64)
            closed = jax.make_jaxpr(lambda z: f(z, *args, **kwargs))(std)
            found = discontinuities(closed.jaxpr, [True])
            if key is None:
                return found
            jumps_cache[key] = found
        return jumps_cache[key]

    @functools.wraps(f)
    def centred(x, *args, **kwargs):
        x = as_interval(x)
        if has_jumps(x, args, kwargs):
            return lf(x, *args, **kwargs)
        m = ivm.mid(x)
        fm = lf(Interval._raw(m, m), *args, **kwargs)
        try:
            J = lj(x, *args, **kwargs)
        except NotImplementedError as exc:
            if isinstance(exc, LiftError):
                raise
            # JAX's own "Differentiation rule for 'p' not implemented": a user primitive
            # with an interval rule but no JVP
            raise LiftError(
                f"centered: the mean-value form needs the derivative of f, and JAX could not differentiate it "
                f"({exc}); give the primitive a JVP rule (jax.interpreters.ad.primitive_jvps), or register it with "
                "ivjax.rules.defjump so that centered() falls back to the natural form, or use ivjax.lift"
            ) from exc
        d = ivm.sub(x, m)
        nd = len(x.shape)
        # sum over the input axes of J (the trailing nd axes)
        prod = ivm.mul(J, Interval._raw(d.lo, d.hi))
        axes = tuple(range(len(J.shape) - nd, len(J.shape)))
        lin = interval_sum(prod, axes) if axes else prod
        return ivm.add(fm, lin)

    return centred


def _binary(fn):
    def rule(eqn, invals):
        a, b = invals
        return [fn(_to_iv(a), _to_iv(b))]

    return rule


def _unary(fn):
    def rule(eqn, invals):
        return [fn(_to_iv(invals[0]))]

    return rule


_LN2 = Interval._raw(np.float64(el.LN2[0]), np.float64(el.LN2[1]))  # ln 2, enclosed (numpy: no device work at import)
_BINARY = {
    lax.add_p: ivm.add,
    **dict.fromkeys(rules.ADD_ANY, ivm.add),
    lax.sub_p: ivm.sub,
    lax.mul_p: ivm.mul,
    lax.div_p: ivm.div,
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
    if _is_point(x) or _is_point(y):
        v, c = (y, x) if _is_point(x) else (x, y)
        return [ivm.scale_bulk(_to_iv(v), c)]
    return [ivm.mul_bulk(_to_iv(x), _to_iv(y))]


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
        if _is_point(c) and isinstance(v, Interval) and _is_float_dtype(jnp.result_type(c)):
            c = jnp.asarray(c, jnp.float64)
            real = jnp.isfinite(c)
            finite = order(v, as_interval(jnp.where(real, c, 0.0)))
            at_identity = c == identity
            lo = select(real, finite.lo, select(at_identity, fn(v.lo, c), -INF))
            hi = select(real, finite.hi, select(at_identity, fn(v.hi, c), INF))
            return ivm._with_empty(Interval._raw(lo, hi), v)
    return order(_to_iv(a), _to_iv(b))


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
    x = _to_iv(invals[0])
    return [BoolInterval(jnp.isfinite(x.lo) & jnp.isfinite(x.hi), jnp.ones(x.shape, bool))]


@rules.definterval(lax.integer_pow_p)
def _integer_pow_rule(eqn, invals):
    return [el.pown(_to_iv(invals[0]), eqn.params["y"])]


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
    if _is_point(y) and not isinstance(y, jax.core.Tracer):
        ya = np.asarray(y)
        if ya.ndim == 0 and float(ya).is_integer() and abs(float(ya)) < 2**31:
            return [el.pown(_to_iv(x), int(ya))]
    X, Y = _to_iv(x), _to_iv(y)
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
    return [_bounds_apply(lambda v: eqn.primitive.bind(v, **eqn.params), invals[0])]


@rules.definterval(lax.clamp_p)
def _clamp_rule(eqn, invals):
    lo, x, hi = invals
    return [_order("min", _order("max", _to_iv(x), lo), hi)]


@rules.definterval(lax.reduce_sum_p)
def _reduce_sum_rule(eqn, invals):
    return [interval_sum(_to_iv(invals[0]), eqn.params["axes"])]


@rules.definterval(lax.reduce_max_p, lax.reduce_min_p, lax.cummax_p, lax.cummin_p)
def _reduce_order_rule(eqn, invals):
    x = _to_iv(invals[0])
    return [_bounds_apply(lambda v: eqn.primitive.bind(v, **eqn.params), x)]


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
    return [dot_general_intervals(eqn, _to_iv(invals[0]), _to_iv(invals[1]))]


@rules.definterval(lax.dot_general_p, fast=True)
def _dot_general_fast_rule(eqn, invals):
    return [dot_general_intervals(eqn, _to_iv(invals[0]), _to_iv(invals[1]), mul=ivm.mul_fast)]


# --- structural rules: the same map on both bounds ------------------------------------


def _structural(eqn, invals):
    """Apply the primitive to lo and hi; point operands are shared by both."""
    if not any(isinstance(v, _UNCERTAIN) for v in invals):
        return _bind(eqn, invals)
    float_ops = [isinstance(v, Interval) or (_is_point(v) and _is_float_dtype(jnp.result_type(v))) for v in invals]
    kinds = {type(v) for v in invals if isinstance(v, _UNCERTAIN)}
    if len(kinds) > 1:
        raise LiftError(f"ivjax.lift: '{eqn.primitive.name}' mixes interval kinds {kinds}")
    kind = kinds.pop()
    lo_args, hi_args = [], []
    for v, is_f in zip(invals, float_ops):
        if kind is Interval and is_f:
            iv = _to_iv(v)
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
    lo = _bind(eqn, lo_args)
    hi = _bind(eqn, hi_args)
    return [kind._raw(l, h) if kind is Interval else kind(l, h) for l, h in zip(lo, hi)]


def _structural_index_checked(eqn, invals, data_positions):
    for i, v in enumerate(invals):
        if i not in data_positions and isinstance(v, _UNCERTAIN):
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
            invals = [_to_iv(v) if k in data_positions else v for k, v in enumerate(invals)]
        return _structural_index_checked(eqn, invals, data_positions)

    return rule


rules.definterval(lax.dynamic_slice_p, lax.gather_p)(_indexed_rule({0}))
rules.definterval(lax.dynamic_update_slice_p)(_indexed_rule({0, 1}))
rules.definterval(lax.scatter_p)(_indexed_rule({0, 2}))


@rules.definterval(lax.scatter_add_p)
def _scatter_add_rule(eqn, invals):
    """Scatter-add rounds like a sum: bound it by the count of terms per slot."""
    op, idx, upd = invals
    if isinstance(idx, _UNCERTAIN):
        raise LiftError("ivjax.lift: scatter-add with uncertain indices is not supported")
    op, upd = _to_iv(op), _to_iv(upd)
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
        if _is_float_dtype(new):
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
        if _is_float_dtype(new):
            return [Interval._raw(x.certain.astype(jnp.float64), x.possible.astype(jnp.float64))]
        return [IntInterval(x.certain.astype(new), x.possible.astype(new))]
    if isinstance(x, IntInterval):
        if _is_float_dtype(new):
            return [Interval._raw(x.lo.astype(jnp.float64), x.hi.astype(jnp.float64))]
        return [IntInterval(x.lo.astype(new), x.hi.astype(new))]
    # a point: int -> float64 is exact below 2^53; float64 -> float64 is a no-op
    if _is_float_dtype(new) and jnp.dtype(new) != jnp.float64:
        raise LiftError(f"ivjax.lift: conversion to {new} rounds; compute in float64")
    return _bind(eqn, [x])


# --- comparisons and logic ---------------------------------------------------------


def _cmp(kind):
    def rule(eqn, invals):
        a, b = invals
        if isinstance(a, (BoolInterval, IntInterval)) or isinstance(b, (BoolInterval, IntInterval)):
            a, b = _to_iv(a), _to_iv(b)
        a, b = ivm._broadcast(_to_iv(a), _to_iv(b))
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
    out = _to_iv(vals[0])
    for v in vals[1:]:
        out = ivm.hull(out, _to_iv(v))
    return out


def _case_iv(c) -> Interval:
    """A case of ``select_n`` / ``cond`` as an interval. A point case may hold non-real
    values, ``-inf`` or NaN, that the function never selects where it is defined
    (``jnp.where(b != 0, x, -inf)``, ``jnp.where(s < 0, nan, y)`` in ``jax.nn.logsumexp``):
    those elements are the whole line, as the bulk rules make a NaN bound (an enclosure
    of anything a float can hold), so the case is never refused, and only matters where it
    may be taken."""
    if _is_point(c) and _is_float_dtype(jnp.result_type(c)):
        a = jnp.asarray(c, jnp.float64)
        ok = jnp.isfinite(a)
        return Interval._raw(select(ok, a, -INF), select(ok, a, INF))  # traced or not: one rule
    return _to_iv(c)


def _select_by_range(lo_idx, hi_idx, cases):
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
    if _is_point(pred):
        if all(_is_point(c) for c in cases):
            return _bind(eqn, invals)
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
    if all(isinstance(c, BoolInterval) or (_is_point(c) and jnp.result_type(c) == jnp.bool_) for c in cases):
        bs = [_as_bool_iv(c) for c in cases]
        cert = jnp.ones(jnp.shape(lo_idx), bool)
        poss = jnp.zeros(jnp.shape(lo_idx), bool)
        for j, b in enumerate(bs):
            take = (lo_idx <= j) & (j <= hi_idx)
            cert = cert & (~take | b.certain)
            poss = poss | (take & b.possible)
        return [BoolInterval(cert, poss)]
    return [_select_by_range(lo_idx, hi_idx, cases)]


# --- higher-order primitives -----------------------------------------------------------


@rules.definterval(*rules.CALLS)
def _call_rule(eqn, invals, mode):
    # reached only by an equation evaluated alone (eval_eqn): programs have their calls inlined
    return eval_jaxpr(*rules.sub_jaxpr(eqn), *invals, mode=mode)


@rules.definterval(lax.cond_p)
def _cond_rule(eqn, invals, mode):
    idx, *ops = invals
    branches = eqn.params["branches"]
    outs = [eval_jaxpr(b.jaxpr, b.consts, *ops, mode=mode) for b in branches]
    nb = len(branches)
    if _is_point(idx):
        lo_idx = hi_idx = jnp.clip(idx, 0, nb - 1)
    elif isinstance(idx, BoolInterval):
        lo_idx, hi_idx = idx.certain.astype(jnp.int32), idx.possible.astype(jnp.int32)
    else:
        lo_idx, hi_idx = jnp.clip(idx.lo, 0, nb - 1), jnp.clip(idx.hi, 0, nb - 1)
    results = []
    for k in range(len(outs[0])):
        vals = [o[k] for o in outs]
        if all(_is_point(v) for v in vals) and _is_point(idx):
            results.append(lax.select_n(lo_idx, *vals) if nb > 1 else vals[0])
        else:
            results.append(_select_by_range(lo_idx, hi_idx, vals))
    return results


@rules.definterval(lax.while_p, lax.scan_p)
def _loop_rule(eqn, invals):
    if all(_is_point(v) for v in invals) and not any(
        _is_float_dtype(v.aval.dtype) for v in list(eqn.invars) + list(eqn.outvars)
    ):
        return _bind(eqn, invals)
    raise LiftError(
        f"ivjax.lift: '{eqn.primitive.name}' loops over interval values are not supported; "
        "unroll the loop in Python (its trip count is static) or lift the loop body instead"
    )


del _prim, _k
