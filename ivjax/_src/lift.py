r"""Inclusion functions by interpreting jaxprs in interval arithmetic.

``lift(f)`` turns a function written with ``jax.numpy`` on arrays into its
*natural inclusion function* (report §II.3): ``f`` is traced once per input
signature with :func:`jax.make_jaxpr`, and its jaxpr is evaluated with one
interval rule per primitive, all registered in the primitive table :mod:`ivjax.rules` (modelled on
``jax.experimental.jet``'s rule table). This module is the interpreter (over the flat
program of :mod:`ivjax._src.program`) and the rules of the higher-order primitives; the
first-order rules are in :mod:`ivjax._src.interval_rules`, the values besides intervals in
:mod:`ivjax._src.uncertain`. Structural primitives (reshape,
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

from . import interval as ivm
from . import rules
from .errors import LiftError
from .interval import Interval, as_interval, interval_sum
from .interval_rules import bind_points, select_by_range
from .program import Program, check_static_indices, discontinuities, flatten
from .rules import Arithmetic
from .uncertain import BoolInterval, IntInterval, is_float_dtype, is_point, to_interval

__all__ = ["lift", "centered", "register", "BoolInterval", "IntInterval", "LiftError"]


register = rules.definterval
"""Decorator registering the interval rule of primitives (:func:`ivjax.rules.definterval`)."""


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
    partners = prog.partners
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
    all_points = all(is_point(v) for v in invals)
    if (
        all_points
        and not info.higher_order
        and (
            info.exact_on_points or not any(is_float_dtype(v.aval.dtype) for v in list(eqn.invars) + list(eqn.outvars))
        )
    ):
        return bind_points(eqn, invals)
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
    if is_float_dtype(aval.dtype):
        return to_interval(o)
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
    if is_point(idx):
        lo_idx = hi_idx = jnp.clip(idx, 0, nb - 1)
    elif isinstance(idx, BoolInterval):
        lo_idx, hi_idx = idx.certain.astype(jnp.int32), idx.possible.astype(jnp.int32)
    else:
        lo_idx, hi_idx = jnp.clip(idx.lo, 0, nb - 1), jnp.clip(idx.hi, 0, nb - 1)
    results = []
    for k in range(len(outs[0])):
        vals = [o[k] for o in outs]
        if all(is_point(v) for v in vals) and is_point(idx):
            results.append(lax.select_n(lo_idx, *vals) if nb > 1 else vals[0])
        else:
            results.append(select_by_range(lo_idx, hi_idx, vals))
    return results


@rules.definterval(lax.while_p, lax.scan_p)
def _loop_rule(eqn, invals):
    if all(is_point(v) for v in invals) and not any(
        is_float_dtype(v.aval.dtype) for v in list(eqn.invars) + list(eqn.outvars)
    ):
        return bind_points(eqn, invals)
    raise LiftError(
        f"ivjax.lift: '{eqn.primitive.name}' loops over interval values are not supported; "
        "unroll the loop in Python (its trip count is static) or lift the loop body instead"
    )
