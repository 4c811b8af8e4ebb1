r"""Forward-backward contractors over a function's jaxpr (HC4-revise).

``contractor(f, Y)`` returns ``C`` with ``C([x]) ⊆ [x]`` keeping every ``x ∈ [x]`` with
``f(x) ∈ Y``: the constraint propagation of Benhamou, Goualard, Granvilliers and Puget,
*Revising hull and box consistency* (ICLP 1999), HC4-revise, over the jaxpr of ``f``
instead of a parsed expression tree (Jaulin, Kieffer, Didrit, Walter, *Applied Interval
Analysis*, Springer 2001, ch. 4: contractors, forward-backward propagation).

One sweep on a box ``[x]``:

1. *forward*: the jaxpr (its calls inlined) is evaluated with the interval rules of
   :mod:`ivjax.lift` in TIGHT or FAST arithmetic, keeping the enclosure ``[v]`` of every
   variable ``v``, not only of the outputs;
2. the outputs are intersected with ``Y``;
3. *backward*: the equations are visited in reverse order, and each primitive's
   backward (projection) rule, registered in the primitive table with
   :func:`ivjax.rules.defbackward`, contracts the enclosures of its inputs given their
   current enclosures and the contracted outputs: for ``z = x + y``,
   ``[x] ← [x] ∩ ([z] - [y])`` and ``[y] ← [y] ∩ ([z] - [x])``. A variable used by several
   equations is intersected with the contraction of each (its later uses come first in
   reverse order). The input variable's final enclosure is the contracted box.

Sweeps repeat until no side of the box shrinks by more than ``tol`` of its width, or
``sweeps`` times. If any enclosure becomes empty, no ``x`` of the box satisfies the
constraint, and the whole box is returned empty (every side ``[+inf, -inf]``, as
:func:`ivjax.empty`).

Why it is rigorous. For every ``x`` of the box with ``f(x) ∈ Y``, each variable's value
at ``x`` lies in its forward enclosure (lift's inclusion property) and the outputs' in
``Y``; each backward rule returns a set holding every input value consistent with its
outputs, computed with the outward-rounded operations of :mod:`ivjax.interval` and
:mod:`ivjax.elementary` (never a plain float bound), so by induction the values at ``x``
stay in every contracted enclosure, and ``x`` in the result. Points where ``f`` is
undefined over the reals (a division by zero, ``log`` of a negative number: IEEE 1788's
domains, which lift's rules follow) are not solutions. A primitive without a backward
rule contracts nothing; booleans and integers are never contracted (a ``where``'s
predicate is read from the forward pass).

``contractor(f, Y, outside=True)`` keeps every ``x`` with ``f(x) ∉ Y``: the complement of a
box ``Y ⊂ R^m`` is the union over the components ``j`` of ``f_j(x) < Y_j.lo`` and
``f_j(x) > Y_j.hi``; each half-line is contracted for (closed, a superset) and the result is
the hull of the ``2m`` contractions. :func:`separator` returns both (a separator in the
sense of Jaulin and Desrochers, *Introduction to the algebra of separators*, 2014).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import elementary as el
from . import interval as ivm
from . import lift, rules
from .cache import compiled_when_eager
from .interval import Interval, as_interval, interval_sum
from .lift import BoolInterval, IntInterval
from .loops import batched_while_loop
from .program import Program, check_static_indices, flatten
from .rounding import INF, down, select, up
from .rules import Arithmetic

__all__ = ["contractor", "separator"]

_HALF_PI = Interval._raw(np.float64(el.HALF_PI[0]), np.float64(el.HALF_PI[1]))


# --- the program: the jaxpr flattened, the equations the output needs ----------------------


@dataclasses.dataclass(frozen=True)
class _Constraint:
    """``f``'s jaxpr as a flat program (:func:`ivjax._src.program.flatten`: calls inlined,
    equal subexpressions merged, each variable a key), only the equations the output
    depends on kept. Its ``out_keys`` are all its keys (the input's and every equation's
    outputs): the forward pass keeps every value, which the backward pass contracts."""

    program: Program
    output_key: str
    output_shape: tuple


def _constraint(closed) -> _Constraint:
    flat = flatten(closed, None, ["x"])
    needed = set(flat.out_keys)
    kept = []
    for op in reversed(flat.ops):
        _, ins, outs = op
        if needed.intersection(outs):
            kept.append(op)
            needed.update(ins)
    ops = tuple(reversed(kept))
    every_key = tuple(flat.in_keys) + tuple(k for _, _, outs in ops for k in outs)
    program = dataclasses.replace(flat, ops=ops, out_keys=every_key)
    return _Constraint(program, flat.out_keys[0], tuple(closed.jaxpr.outvars[0].aval.shape))


# --- values --------------------------------------------------------------------------


def _is_float(dtype) -> bool:
    return jnp.issubdtype(dtype, jnp.floating)


def _enclosure(v) -> Interval:
    """An interval holding the lift value ``v`` (a point is its degenerate interval, its
    bounds as they are: no check, so a traced point and ``±inf`` pass)."""
    if isinstance(v, Interval):
        return v
    a = jnp.asarray(v, jnp.float64)
    return Interval._raw(a, a)


def _meet(current: Interval, new: Interval) -> Interval:
    """``current ∩ new``, ``new`` reduced to ``current``'s shape first (a rule may return the
    broadcast shape of its operands). A NaN bound of ``new`` (an indeterminate form of the
    reals, ``inf - inf``) contracts nothing: the comparisons that choose each bound are
    false on NaN."""
    new = _unbroadcast(new, current.shape)
    lo = select(new.lo > current.lo, new.lo, current.lo)
    hi = select(new.hi < current.hi, new.hi, current.hi)
    gone = lo > hi
    return Interval._raw(select(gone, INF, lo), select(gone, -INF, hi))


def _unbroadcast(x: Interval, shape) -> Interval:
    """The intersection of the copies of each element that numpy broadcasting of an array
    of ``shape`` made in ``x`` (``x`` unchanged if it has ``shape``)."""
    shape = tuple(shape)
    if x.shape == shape:
        return x
    lead = x.ndim - len(shape)
    axes = tuple(range(lead)) + tuple(lead + i for i, s in enumerate(shape) if s == 1 and x.shape[lead + i] != 1)
    lo = jnp.max(x.lo, axis=axes, keepdims=True) if axes else x.lo
    hi = jnp.min(x.hi, axis=axes, keepdims=True) if axes else x.hi
    return Interval._raw(lo.reshape(shape), hi.reshape(shape))


def _any_empty(x: Interval):
    return jnp.any(x.lo > x.hi)


def _empty_like(x: Interval) -> Interval:
    return Interval._raw(jnp.full(x.shape, INF), jnp.full(x.shape, -INF))


def _where(cond, a: Interval, b: Interval) -> Interval:
    a, b = ivm._broadcast(a, b)
    return Interval._raw(select(cond, a.lo, b.lo), select(cond, a.hi, b.hi))


def _entire_like(x: Interval) -> Interval:
    return Interval._raw(jnp.full(x.shape, -INF), jnp.full(x.shape, INF))


def _ray(lo=-INF, hi=INF) -> Interval:
    return Interval._raw(np.float64(lo), np.float64(hi))


# --- one sweep ------------------------------------------------------------------------


def _forward(constraint: _Constraint, box: Interval, mode: Arithmetic) -> dict:
    """Every key's interval value (lift's evaluation, its ``sin``/``cos`` pairs included),
    and the constants'."""
    program = constraint.program
    values = dict(zip(program.out_keys, lift.eval_program(program, box, mode=mode)))
    return {**program.consts, **values}


def _outside(target: Interval, point):
    """Whether the point ``point`` (a constant ``f``) lies outside the box ``target``."""
    a = jnp.asarray(point, jnp.float64)
    return jnp.any((a < target.lo) | (a > target.hi))


def _backward(constraint: _Constraint, values: dict, target: Interval, mode: Arithmetic):
    """The contracted box and whether the constraint was proved infeasible on it."""
    program = constraint.program
    enclosures = dict(values)
    infeasible = jnp.zeros((), bool)
    out = constraint.output_key
    if isinstance(enclosures[out], Interval):
        enclosures[out] = _meet(enclosures[out], target)
    else:  # f returns a point (a constant)
        infeasible |= _outside(target, enclosures[out])
    for eqn, ins, outs in reversed(program.ops):
        outvals = [enclosures[k] for k in outs]  # final here: every use of them came later
        for v in outvals:
            if isinstance(v, Interval):
                infeasible |= _any_empty(v)
        rule = rules.entry(eqn.primitive).backward
        if rule is None or not any(isinstance(v, Interval) for v in outvals):
            continue
        invals = [enclosures[k] for k in ins]
        if not any(isinstance(v, Interval) for v in invals):
            continue  # computed from points only: nothing to contract
        contracted = rule(eqn, invals, outvals, mode)
        for key, var, old, new in zip(ins, eqn.invars, invals, contracted):
            # only interval operands are contracted: a point (a constant) is known exactly
            if new is not None and isinstance(old, Interval) and _is_float(var.aval.dtype):
                enclosures[key] = _meet(old, new)
    box = enclosures[program.in_keys[0]]
    return box, infeasible | _any_empty(box)


def _sweep(constraint: _Constraint, box: Interval, target: Interval, mode: Arithmetic) -> Interval:
    values = _forward(constraint, box, mode)
    contracted, infeasible = _backward(constraint, values, target, mode)
    contracted = _meet(box, contracted)
    return _where(infeasible, _empty_like(box), contracted)


def _fixpoint(constraint: _Constraint, box: Interval, target: Interval, mode, sweeps: int, tol: float) -> Interval:
    """Sweeps until no side shrinks by more than ``tol`` of its width (a stopping test,
    not a bound: plain floats), or ``sweeps`` of them, or the box is empty."""
    box = _where(_any_empty(box), _empty_like(box), box)

    def cond(carry):
        _, count, shrinking = carry
        return (count < sweeps) & shrinking

    def body(carry):
        old, count, _ = carry
        new = _sweep(constraint, old, target, mode)
        shrank = jnp.any((new.hi - new.lo) < (1.0 - tol) * (old.hi - old.lo))
        return new, count + 1, shrank & ~_any_empty(new)

    like = jnp.concatenate([box.lo.reshape(-1)[:1], target.lo.reshape(-1)[:1]])
    init = (box, jnp.zeros((), jnp.int32), ~_any_empty(box))
    result, _, _ = batched_while_loop(cond, body, init, like=like)
    return result


def _single_sweeps(constraint: _Constraint, box: Interval, targets: Interval, mode) -> Interval:
    """One sweep for each target (rows of ``targets``) with the box's forward pass computed
    once, the backward passes unrolled: half the run time of the vmapped fixed point for a
    separator's three targets on XLA's CPU, and no loop to compile (twice the compile time
    of one vmapped copy, hence the cap). With more sweeps the loop dominates and one
    vmapped copy of it compiles faster."""
    empty = _any_empty(box)
    values = _forward(constraint, _where(empty, _entire_like(box), box), mode)

    def backward(target):
        contracted, infeasible = _backward(constraint, values, target, mode)
        return _where(infeasible | empty, _empty_like(box), _meet(box, contracted))

    if targets.shape[0] > _UNROLLED_TARGETS:  # many half-lines: one copy, compiled once
        return jax.vmap(backward)(targets)
    each = [backward(Interval._raw(targets.lo[i], targets.hi[i])) for i in range(targets.shape[0])]
    return Interval._raw(jnp.stack([b.lo for b in each]), jnp.stack([b.hi for b in each]))


# a single sweep's backward passes unrolled up to this many targets (a separator of one
# constraint has three): each copy costs compile time
_UNROLLED_TARGETS = 3


def _half_lines(target: Interval) -> Interval:
    """The ``2m`` constraints whose union is the complement of the box ``target`` (shape
    ``s``, ``m`` elements): row ``2j`` is ``f_j ≤ target_j.lo``, row ``2j + 1``
    ``f_j ≥ target_j.hi``, the other components free; a half-line beyond an infinite bound
    is empty (no real is below ``-inf``). Shape ``(2m,) + s``."""
    m = int(np.prod(target.shape))
    lo, hi = target.lo.reshape(-1), target.hi.reshape(-1)
    own = jnp.eye(m, dtype=bool)  # row j constrains component j only
    below = Interval._raw(jnp.full((m, m), -INF), jnp.where(own, lo, INF))
    above = Interval._raw(jnp.where(own, hi, -INF), jnp.full((m, m), INF))
    below = _where(own & (lo == -INF), _empty_like(below), below)
    above = _where(own & (hi == INF), _empty_like(above), above)
    rows_lo = jnp.stack([below.lo, above.lo], axis=1).reshape((2 * m,) + target.shape)
    rows_hi = jnp.stack([below.hi, above.hi], axis=1).reshape((2 * m,) + target.shape)
    return Interval._raw(rows_lo, rows_hi)


def _check_settings(sweeps, tol, tight, outside) -> None:
    if isinstance(sweeps, bool) or not isinstance(sweeps, (int, np.integer)) or sweeps < 1:
        raise ValueError(f"contractor: sweeps must be a positive integer (a static count), not {sweeps!r}")
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)) or not 0.0 <= float(tol) < 1.0:
        raise ValueError(f"contractor: tol must be a number in [0, 1) (a relative width), not {tol!r}")
    for name, flag in (("tight", tight), ("outside", outside)):
        if not isinstance(flag, (bool, np.bool_)):
            raise TypeError(f"contractor: {name} must be True or False, not {flag!r}")


def contraction(f: Callable, Y, sweeps: int, tol: float, tight: bool, parts: tuple) -> Callable:
    """``box -> tuple``: for each of ``parts`` (``"in"``, ``"out"``), the contraction of the
    box for ``f(x) ∈ Y`` or ``f(x) ∉ Y``. All the targets (``Y`` and its ``2m`` half-lines)
    are contracted for by one ``vmap`` of the sweeps, one copy of the program."""
    target = as_interval(Y)
    mode = Arithmetic.of(tight=bool(tight))
    programs: dict = {}

    def constraint_for(point_shape) -> _Constraint:
        if point_shape not in programs:
            closed = jax.make_jaxpr(f)(jax.ShapeDtypeStruct(point_shape, jnp.float64))
            check_static_indices(closed.jaxpr, closed.consts)
            outvars = closed.jaxpr.outvars
            if len(outvars) != 1 or not _is_float(outvars[0].aval.dtype):
                raise TypeError(
                    "contractor: f must return one float array (stack several constraints into one "
                    f"vector, e.g. jnp.stack([g(x), h(x)])); it returns {[v.aval for v in outvars]}"
                )
            programs[point_shape] = _constraint(closed)
        return programs[point_shape]

    def contract_one(box: Interval) -> tuple:
        constraint = constraint_for(box.shape)
        shape = constraint.output_shape
        try:
            y = Interval._raw(jnp.broadcast_to(target.lo, shape), jnp.broadcast_to(target.hi, shape))
        except ValueError:
            raise ValueError(
                f"contractor: Y of shape {target.shape} does not broadcast to f's output shape {shape}"
            ) from None
        rows = [Interval._raw(y.lo[None], y.hi[None])] if "in" in parts else []
        rows += [_half_lines(y)] if "out" in parts else []
        targets = Interval._raw(jnp.concatenate([r.lo for r in rows]), jnp.concatenate([r.hi for r in rows]))
        if int(sweeps) == 1:
            boxes = _single_sweeps(constraint, box, targets, mode)
        else:
            boxes = jax.vmap(lambda t: _fixpoint(constraint, box, t, mode, int(sweeps), float(tol)))(targets)
        results = []
        if "in" in parts:
            results.append(Interval._raw(boxes.lo[0], boxes.hi[0]))
        if "out" in parts:  # the hull of the half-lines' contractions (empty ones are neutral)
            first = 1 if "in" in parts else 0
            results.append(Interval._raw(jnp.min(boxes.lo[first:], axis=0), jnp.max(boxes.hi[first:], axis=0)))
        return tuple(results)

    @compiled_when_eager(prepare=lambda args: (as_interval(args[0]),))
    def contract(box):
        box = as_interval(box)
        if box.ndim <= 1:
            return contract_one(box)
        batch, n = box.shape[:-1], box.shape[-1]
        flat = Interval._raw(box.lo.reshape((-1, n)), box.hi.reshape((-1, n)))
        return tuple(
            Interval._raw(r.lo.reshape(batch + (n,)), r.hi.reshape(batch + (n,))) for r in jax.vmap(contract_one)(flat)
        )

    return contract


def contractor(
    f: Callable, Y, *, sweeps: int = 8, tol: float = 0.01, outside: bool = False, tight: bool = True
) -> Callable:
    """The forward-backward contractor of the constraint ``f(x) ∈ Y`` (HC4-revise).

    Args:
        f: a function of one array ``x`` of shape ``(n,)`` (or ``()``) written with
            ``jax.numpy`` / ``lax``, returning one float array (any shape): every primitive
            needs an interval rule of :mod:`ivjax.lift`; those with a backward rule
            (``rules.defbackward``) contract, the others only pass enclosures forward.
        Y: the box of allowed values of ``f(x)``: an :class:`~ivjax.Interval` (or a number
            or array, a degenerate one) of ``f``'s output shape or broadcastable to it.
            Bounds may be infinite (``f(x) ≤ 0`` is ``Y = Interval(-inf, 0)``).
        sweeps: the most forward-backward sweeps per box (a static count).
        tol: sweeps stop when no side of the box shrank by more than this fraction of its
            width in the last one (plain floats: a stopping test, never a bound).
        outside: ``False``: keep every ``x`` with ``f(x) ∈ Y``. ``True``: keep every ``x``
            with ``f(x) ∉ Y`` (the complementary contractor: one contraction for each
            half-line ``f_j ≤ Y_j.lo``, ``f_j ≥ Y_j.hi``, their hull), for which
            ``box \\ C(box)`` is proved inside.
        tight: the arithmetic of the forward pass and of the rules: ``True`` lift's TIGHT
            (exact results proved exact), ``False`` its FAST one (every ``+ - *`` widened
            by an ulp: as rigorous, smaller programs).

    Returns:
        ``C(box) -> box``: ``box`` an :class:`~ivjax.Interval` of shape ``(n,)``, or a batch
        ``(..., n)`` of boxes (each contracted on its own, as by ``vmap``); the result has
        the same shape, is contained in ``box`` and contains every ``x`` of ``box`` with
        ``f(x) ∈ Y`` (``∉`` with ``outside``), outward rounding included. A box proved to
        hold no such ``x`` comes back empty in every component (:func:`ivjax.is_empty`
        true throughout). ``C`` is ``jit``- and ``vmap``-able; called outside any
        transformation it runs as one compiled program per shape.

    Raises:
        LiftError: (when ``C`` is first called on a shape) naming a primitive of ``f``
            without an interval rule.

    Example: the annulus ``1 ≤ x² + y² ≤ 2``::

        C = iv.contractor(lambda x: x[0] ** 2 + x[1] ** 2, iv.Interval(1.0, 2.0))
        C(iv.Interval(np.array([-2.0, -2.0]), np.array([2.0, 2.0])))  # within [-√2, √2]²
    """
    _check_settings(sweeps, tol, tight, outside)
    contract = contraction(f, Y, sweeps, tol, tight, ("out",) if outside else ("in",))

    def contract_box(box):
        """The box contracted (see :func:`ivjax.contractor`)."""
        return contract(box)[0]

    return contract_box


def separator(f: Callable, Y, *, sweeps: int = 8, tol: float = 0.01, tight: bool = True) -> Callable:
    """The separator of ``f(x) ∈ Y``: ``S(box) -> (box_in, box_out)``, the contractions of
    :func:`contractor` for ``f(x) ∈ Y`` and for ``f(x) ∉ Y`` (``outside=True``), in one
    program.

    ``box_in`` keeps every ``x`` of ``box`` with ``f(x) ∈ Y`` and ``box_out`` every ``x``
    with ``f(x) ∉ Y``, so every ``x`` of ``box \\ box_in`` is proved outside the solution set
    and every ``x`` of ``box \\ box_out`` inside it (Jaulin and Desrochers 2014), where ``f``
    is defined: as for :func:`ivjax.lift`, a point where ``f`` is not real (``log`` of a
    negative number, a division by zero) is in neither set, so it may be in neither box.
    Arguments as :func:`contractor`; shapes and batches too."""
    _check_settings(sweeps, tol, tight, False)
    return contraction(f, Y, sweeps, tol, tight, ("in", "out"))


# --- backward rules: arithmetic ---------------------------------------------------------


def _arith(mode: Arithmetic):
    """``add, sub, mul`` of the mode (TIGHT proves exact results exact; the others widen)."""
    if mode is Arithmetic.TIGHT:
        return ivm.add, ivm.sub, ivm.mul
    return ivm.add_fast, ivm.sub_fast, ivm.mul_fast


def _flat_join(arrays):
    """Arrays of one shape as one 1-d array (each flattened, concatenated): a kernel
    evaluated once on it evaluates every part elementwise, with one copy of its code in
    the program instead of one per part (as ``elementary`` joins the two ends)."""
    return jnp.concatenate([jnp.reshape(a, (-1,)) for a in arrays])


def _split(joined, shape, count: int):
    size = int(np.prod(shape))
    return [jnp.reshape(joined[k * size : (k + 1) * size], shape) for k in range(count)]


def _on_joined(fn, *arrays):
    """``fn`` (arrays -> tuple of arrays, elementwise) evaluated once on ``arrays`` (one
    shape) joined, its results split back per array: ``[(r_1(a), r_2(a), ...), ...]``."""
    shape = jnp.shape(arrays[0])
    results = [_split(r, shape, len(arrays)) for r in fn(_flat_join(arrays))]
    return [tuple(r[k] for r in results) for k in range(len(arrays))]


def _factors_of(product: Interval, *pairs) -> list:
    """For each ``(other, current)`` of ``pairs``: an enclosure of
    ``{a ∈ current : a·b ∈ product for some b ∈ other}``.

    For ``b ≠ 0``, ``a = p / b``: the quotients by the negative and by the positive part of
    ``other`` (IEEE 1788 division, a ray where the part reaches 0, empty for ``[0, 0]``),
    each met with ``current``, and their hull: the extended division, which keeps the gap
    of ``[1, 2] / [-1, 1]`` around 0 out of ``current``. Where ``0 ∈ other`` and
    ``0 ∈ product``, ``b = 0`` allows any ``a``: no contraction. All the quotients by
    intervals are one division kernel on the parts joined; a point ``other`` (a constant
    factor) is divided by directly (:func:`_divided_by_point`)."""
    shape = jnp.broadcast_shapes(product.shape, *(v.shape for pair in pairs for v in pair))
    product = ivm._broadcast(product, _entire_shaped(shape))[0]
    by_interval = [k for k, (other, _) in enumerate(pairs) if isinstance(other, Interval)]
    numerators, divisors = [], []
    for k in by_interval:
        other = ivm._broadcast(pairs[k][0], product)[0]
        numerators += [product, product]
        divisors += [ivm.intersect(other, _ray(hi=0.0)), ivm.intersect(other, _ray(lo=0.0))]
    quotients = []
    if divisors:
        joined = ivm.div(
            Interval._raw(_flat_join([n.lo for n in numerators]), _flat_join([n.hi for n in numerators])),
            Interval._raw(_flat_join([d.lo for d in divisors]), _flat_join([d.hi for d in divisors])),
        )
        lows, highs = _split(joined.lo, shape, len(divisors)), _split(joined.hi, shape, len(divisors))
        quotients = [Interval._raw(lo, hi) for lo, hi in zip(lows, highs)]
    results = []
    for k, (other, current) in enumerate(pairs):
        current = ivm._broadcast(current, product)[0]
        if k not in by_interval:
            results.append(_divided_by_point(product, other, current))
            continue
        q = 2 * by_interval.index(k)
        by_negative = ivm.intersect(current, quotients[q])
        by_positive = ivm.intersect(current, quotients[q + 1])
        free = ivm.contains(product, 0.0) & ivm.contains(other, 0.0)
        results.append(_where(free, current, ivm.hull(by_negative, by_positive)))
    return results


def _divided_by_point(product: Interval, c, current: Interval) -> Interval:
    """``{a ∈ current : a·c ∈ product}`` for a point ``c``: ``product / c`` for a finite
    ``c ≠ 0`` (two correctly rounded quotients, each widened: an ulp wider than a proved
    quotient, a fraction of the division kernel); for ``c = 0``, ``current`` if
    ``0 ∈ product`` and empty otherwise; for a non-finite ``c`` (no real product),
    ``current``."""
    c = jnp.asarray(c, jnp.float64)
    usable = jnp.isfinite(c) & (c != 0)
    safe = select(usable, c, 1.0)
    q1, q2 = product.lo / safe, product.hi / safe
    quotient = ivm._with_empty(Interval._raw(down(jnp.minimum(q1, q2)), up(jnp.maximum(q1, q2))), product)
    at_zero = _where(ivm.contains(product, 0.0), current, _empty_like(current))
    return _where(usable, quotient, _where(c == 0, at_zero, current))


def _entire_shaped(shape) -> Interval:
    return Interval._raw(jnp.full(shape, -INF), jnp.full(shape, INF))


@rules.defbackward(lax.add_p, *rules.ADD_ANY)
def _add_backward(eqn, invals, outvals, mode):
    """``z = x + y``: ``x ∈ z - y``, ``y ∈ z - x``."""
    _, sub, _ = _arith(mode)
    x, y = map(_enclosure, invals)
    (z,) = outvals
    return [sub(z, y), sub(z, x)]


@rules.defbackward(lax.sub_p)
def _sub_backward(eqn, invals, outvals, mode):
    """``z = x - y``: ``x ∈ z + y``, ``y ∈ x - z``."""
    add, sub, _ = _arith(mode)
    x, y = map(_enclosure, invals)
    (z,) = outvals
    return [add(z, y), sub(x, z)]


@rules.defbackward(lax.mul_p)
def _mul_backward(eqn, invals, outvals, mode):
    """``z = x·y``: ``x ∈ z / y``, ``y ∈ z / x`` by extended division (:func:`_factors_of`);
    ``x·x`` is the square (:func:`_power_backward`), both signs of ``±sqrt(z)``."""
    x, y = invals
    (z,) = outvals
    if x is y and isinstance(x, Interval):  # one variable (the driver hands one object per key)
        return [_power_backward(x, z, 2), None]
    wanted = [k for k, v in enumerate(invals) if isinstance(v, Interval)]  # a point stays as it is
    factors = _factors_of(z, *((invals[1 - k], invals[k]) for k in wanted))
    results = [None, None]
    for k, factor in zip(wanted, factors):
        results[k] = factor
    return results


@rules.defbackward(lax.div_p)
def _div_backward(eqn, invals, outvals, mode):
    """``z = x / y`` (``y ≠ 0``): ``x = z·y`` exactly, so ``x ∈ z·y``; and ``y·z = x``, so
    ``y ∈ x / z`` by extended division (any ``y`` where ``0 ∈ z`` and ``0 ∈ x``)."""
    _, _, mul = _arith(mode)
    x, y = invals
    (z,) = outvals
    x_new = mul(z, _enclosure(y)) if isinstance(x, Interval) else None
    y_new = _factors_of(_enclosure(x), (z, y))[0] if isinstance(y, Interval) else None
    return [x_new, y_new]


@rules.defbackward(lax.neg_p)
def _neg_backward(eqn, invals, outvals, mode):
    """``z = -x``: ``x ∈ -z``."""
    return [-outvals[0]]


# --- backward rules: powers and roots -------------------------------------------------------


def _root_bounds(a, n: int):
    """Lower and upper bounds of ``a^(1/n)`` for doubles ``a ≥ 0`` (``+inf`` allowed), ``n ≥ 2``.

    A candidate root (XLA's ``pow`` and one Newton step, in plain floats, accurate to an
    ulp or two but not trusted) is moved two widenings out and *verified*: ``c`` is a lower
    bound of the root if ``c^n ≤ a`` with ``c^n`` rounded up by :func:`ivjax.pown` (the
    root is increasing), an upper bound if ``c^n ≥ a`` rounded down. A candidate that fails
    is replaced by ``0`` (lower) or ``+inf`` (upper): never a false bound."""
    finite = jnp.isfinite(a) & (a > 0)
    safe = select(finite, a, 1.0)
    r = jnp.power(safe, 1.0 / n)
    newton = r - (r**n - safe) / (n * r ** (n - 1))
    r = select(jnp.isfinite(newton) & (newton > 0), newton, r)
    lo_c = jnp.maximum(down(down(r)), 0.0)
    hi_c = up(up(r))
    lo_ok = ivm.pown(Interval._raw(lo_c, lo_c), n).hi <= safe
    hi_ok = ivm.pown(Interval._raw(hi_c, hi_c), n).lo >= safe
    lo = select(finite, select(lo_ok, lo_c, 0.0), select(a == 0, 0.0, INF))
    hi = select(finite, select(hi_ok, hi_c, INF), select(a == 0, 0.0, INF))
    return lo, hi


def _root(w: Interval, n: int) -> Interval:
    """``[w]^(1/n)`` for ``[w] ⊆ [0, inf]`` (increasing): ``sqrt`` for ``n = 2`` (exact
    squares exact), verified bounds (:func:`_root_bounds`) at both ends otherwise."""
    if n == 2:
        return el.sqrt(w)
    (lo, _), (_, hi) = _on_joined(lambda a: _root_bounds(a, n), w.lo, w.hi)
    return ivm._with_empty(Interval._raw(lo, hi), w)


def _power_backward(x: Interval, z: Interval, n: int):
    """``z = x^n`` for an integer ``n``: the values of ``x`` with ``x^n ∈ z``.

    ``n < 0``: ``x ≠ 0`` and ``x^|n| = 1/z``. Even ``n``: ``|x| ∈ z^(1/n)`` (``z ∩ [0, inf]``),
    both branches ``±`` met with ``x`` and hulled. Odd ``n``: the real root, increasing,
    ``sign(z) |z|^(1/n)`` at both ends of ``z``."""
    if n == 0:
        return None
    if n < 0:
        z, n = ivm.div(1.0, z), -n
    if n == 1:
        return z
    if n % 2 == 0:
        r = _root(ivm.intersect(z, _ray(lo=0.0)), n)
        return ivm.hull(ivm.intersect(x, r), ivm.intersect(x, -r))
    (lo_of_lo, hi_of_lo), (lo_of_hi, hi_of_hi) = _on_joined(lambda a: _root_bounds(a, n), jnp.abs(z.lo), jnp.abs(z.hi))
    lo = select(z.lo >= 0, lo_of_lo, -hi_of_lo)
    hi = select(z.hi >= 0, hi_of_hi, -lo_of_hi)
    return ivm._with_empty(Interval._raw(lo, hi), z)


@rules.defbackward(lax.integer_pow_p)
def _integer_pow_backward(eqn, invals, outvals, mode):
    """``z = x^n`` (``n`` static): see :func:`_power_backward`."""
    return [_power_backward(_enclosure(invals[0]), outvals[0], int(eqn.params["y"]))]


@rules.defbackward(*rules.SQUARE)
def _square_backward(eqn, invals, outvals, mode):
    """``z = x²``: ``x ∈ ±sqrt(z ∩ [0, inf])``, both branches met with ``x`` and hulled."""
    return [_power_backward(_enclosure(invals[0]), outvals[0], 2)]


@rules.defbackward(lax.sqrt_p)
def _sqrt_backward(eqn, invals, outvals, mode):
    """``z = sqrt(x)`` (``x ≥ 0``, ``z ≥ 0``): ``x = z²``, so ``x ∈ (z ∩ [0, inf])²``."""
    return [ivm.sqr(ivm.intersect(outvals[0], _ray(lo=0.0)))]


@rules.defbackward(lax.rsqrt_p)
def _rsqrt_backward(eqn, invals, outvals, mode):
    """``z = 1/sqrt(x)`` (``x > 0``): ``x = 1/z²`` for ``z > 0``."""
    return [ivm.div(1.0, ivm.sqr(ivm.intersect(outvals[0], _ray(lo=0.0))))]


@rules.defbackward(lax.pow_p)
def _pow_backward(eqn, invals, outvals, mode):
    """``z = x^y``.

    ``y`` a point known when tracing: an integer scalar is :func:`_power_backward`; an
    array of non-integers has ``x ≥ 0`` (``x^y`` is not real for ``x < 0``) and
    ``x = z^(1/y)`` (``exp(log(z) / y)``, with ``0^y = 0`` for ``y > 0`` kept). ``x`` a
    positive point ``≠ 1``: ``y = log(z) / log(x)``. Otherwise nothing is contracted."""
    x, y = invals
    (z,) = outvals
    if not isinstance(y, (Interval, BoolInterval, IntInterval, jax.core.Tracer)):
        exponent = np.asarray(y, np.float64)
        if exponent.ndim == 0 and float(exponent).is_integer() and abs(float(exponent)) < 2**31:
            return [_power_backward(_enclosure(x), z, int(exponent)), None]
        if np.all(np.isfinite(exponent) & (exponent != np.round(exponent))):
            w = ivm.intersect(z, _ray(lo=0.0))
            root = el.exp(ivm.div(el.log(w), exponent))
            at_zero = (w.lo == 0) & (exponent > 0)
            root = Interval._raw(select(at_zero, 0.0, root.lo), select(at_zero & (w.hi == 0), 0.0, root.hi))
            return [ivm._with_empty(root, w), None]
        return [None, None]
    if isinstance(y, Interval) and not isinstance(x, (Interval, BoolInterval, IntInterval)):
        base = jnp.asarray(x, jnp.float64)
        usable = (base > 0) & (base != 1)
        log_base = el.log(_enclosure(select(usable, base, 2.0)))
        exponent = ivm.div(el.log(z), log_base)
        return [None, _where(usable, exponent, _entire_like(exponent))]
    return [None, None]


# --- backward rules: monotone elementary functions -----------------------------------------


# How far out the candidates of a verified inverse are moved: about 4 ulps, then absolute
# and relative offsets growing to 2^-24, tried at once; the tightest that verifies is kept.
# A flat function needs the wide ones: tanh(10)'s rigorous enclosure is a few ulps of 1
# wide, which is 1e-7 in x.
_LADDER = ((2.0**-50, 0.0), (2.0**-48, 2.0**-48), (2.0**-36, 2.0**-36), (2.0**-24, 2.0**-24))


def _verified_inverse(g: Callable, approx: Callable, w: Interval, lowest=-INF, highest=INF, domain=None) -> Interval:
    """``[g⁻¹(w.lo), g⁻¹(w.hi)]`` enclosed, for ``g`` increasing on ``domain`` (the line if
    ``None``) and ``w`` within its range.

    ``approx`` (XLA's inverse, in plain floats, never trusted) gives a candidate for each
    end, moved out by each offset of ``_LADDER``; a candidate counts only if the rigorous
    interval function ``g`` *verifies* it (``c ≤ g⁻¹(w.lo)`` if ``g(c) ≤ w.lo``: ``g`` is
    increasing), the tightest verified one is the bound, and with none it is ``lowest`` /
    ``highest`` (bounds of ``g⁻¹`` over its whole range). A lower candidate is first
    moved below the domain's upper end (where the test would not prove it) and an upper
    one above its lower end; beyond the other end a candidate is a bound whatever ``g``
    says there. ``g`` is evaluated once, on all candidates joined: an inverse verified at
    the price of the function (``exp`` for ``log``: a fifth of the program of a rigorous
    ``log``)."""
    a_lo, a_hi = approx(w.lo), approx(w.hi)
    lows = [down(a_lo - (jnp.abs(a_lo) * rel + ab)) for rel, ab in _LADDER]
    highs = [up(a_hi + (jnp.abs(a_hi) * rel + ab)) for rel, ab in _LADDER]
    if domain is not None:
        lows = [jnp.minimum(c, domain[1]) for c in lows]
        highs = [jnp.maximum(c, domain[0]) for c in highs]

    def image(c):
        r = g(Interval._raw(c, c))
        return r.lo, r.hi

    images = _on_joined(image, *lows, *highs)
    lo = jnp.full(w.shape, lowest)
    hi = jnp.full(w.shape, highest)
    for k in reversed(range(len(_LADDER))):  # the tightest verified candidate last
        lo = select(images[k][1] <= w.lo, lows[k], lo)  # a NaN candidate fails its test
        hi = select(images[len(_LADDER) + k][0] >= w.hi, highs[k], hi)
    return ivm._with_empty(Interval._raw(lo, hi), w)


def _within(z: Interval, low: float, high: float, open_low: bool = False, open_high: bool = False) -> Interval:
    """``z ∩ [low, high]``, empty where it can only touch an open end (``exp(x) = 0``)."""
    w = ivm.intersect(z, _ray(low, high))
    gone = (w.hi <= low) if open_low else jnp.zeros(w.shape, bool)
    if open_high:
        gone = gone | (w.lo >= high)
    return _where(gone, _empty_like(w), w)


@rules.defbackward(lax.exp_p)
def _exp_backward(eqn, invals, outvals, mode):
    """``z = exp(x) > 0``: ``x = log(z)``, verified by ``exp`` (:func:`_verified_inverse`)."""
    w = _within(outvals[0], 0.0, INF, open_low=True)
    return [_verified_inverse(el.exp, jnp.log, w)]


@rules.defbackward(lax.expm1_p)
def _expm1_backward(eqn, invals, outvals, mode):
    """``z = exp(x) - 1 > -1``: ``x = log1p(z)``, verified by ``expm1``."""
    w = _within(outvals[0], -1.0, INF, open_low=True)
    return [_verified_inverse(el.expm1, jnp.log1p, w)]


@rules.defbackward(lax.log_p)
def _log_backward(eqn, invals, outvals, mode):
    """``z = log(x)``: ``x ∈ exp(z)``."""
    return [el.exp(outvals[0])]


@rules.defbackward(lax.log1p_p)
def _log1p_backward(eqn, invals, outvals, mode):
    """``z = log(1 + x)``: ``x ∈ expm1(z)``."""
    return [el.expm1(outvals[0])]


@rules.defbackward(lax.tanh_p)
def _tanh_backward(eqn, invals, outvals, mode):
    """``z = tanh(x) ∈ (-1, 1)``: ``x = atanh(z)``, verified by ``tanh`` (unbounded at ``±1``)."""
    w = _within(outvals[0], -1.0, 1.0, open_low=True, open_high=True)
    return [_verified_inverse(el.tanh, jnp.arctanh, w)]


def _logistic(c: Interval) -> Interval:
    """``1 / (1 + exp(-c))``, rigorous (one occurrence of ``c``), increasing."""
    return ivm.div(1.0, ivm.add(1.0, el.exp(-c)))


@rules.defbackward(lax.logistic_p)
def _logistic_backward(eqn, invals, outvals, mode):
    """``z = 1 / (1 + exp(-x)) ∈ (0, 1)``: ``x = log(z / (1 - z))``, verified by the logistic."""
    w = _within(outvals[0], 0.0, 1.0, open_low=True, open_high=True)
    return [_verified_inverse(_logistic, lambda v: jnp.log(v) - jnp.log1p(-v), w)]


@rules.defbackward(lax.atan_p)
def _atan_backward(eqn, invals, outvals, mode):
    """``z = atan(x) ∈ (-π/2, π/2)``: ``x = tan(z)``, verified by ``atan`` (increasing on the
    whole line, so a candidate past a pole simply fails and leaves that side unbounded)."""
    w = _within(outvals[0], -float(el.HALF_PI[1]), float(el.HALF_PI[1]))
    return [_verified_inverse(el.atan, jnp.tan, w)]


# --- backward rules: periodic functions ----------------------------------------------------


def _multiple_of_pi(k) -> Interval:
    """``kπ`` for integer-valued doubles ``k``: the two products with the ends of π's
    enclosure, widened (an ulp wider than a proved product; these are branch ends)."""
    a, b = k * float(el.PI[0]), k * float(el.PI[1])
    return Interval._raw(down(jnp.minimum(a, b)), up(jnp.maximum(a, b)))


def _asin(w: Interval) -> Interval:
    """``asin`` of ``w ⊆ [-1, 1]``, verified by ``sin`` on ``[-π/2, π/2]``."""
    half_pi_in = float(el.HALF_PI[0])  # below π/2: inside sin's increasing branch
    return _verified_inverse(
        el.sin, jnp.arcsin, w, -float(el.HALF_PI[1]), float(el.HALF_PI[1]), domain=(-half_pi_in, half_pi_in)
    )


def _periodic_backward(x: Interval, principal: Interval, edge: Interval | None, base, sign) -> Interval:
    """The values of ``x`` on the monotone branches of a function whose inverse on branch
    ``k`` is ``base(k)·π + sign(k)·principal``.

    Branch ``k`` is ``[kπ + e, (k+1)π + e]`` with ``e`` the interval ``edge`` (``-π/2`` for
    ``sin`` and ``tan``, ``0`` for ``cos`` when ``None``). The four branches from ``k0 - 1``
    (``k0`` a float guess of the branch of ``x.lo``) are used when they provably cover
    ``x`` (branch ends as interval enclosures): each one's solutions are met with ``x`` and
    with the branch's enclosure, and hulled. Otherwise (``x`` wider than about ``2π``, or
    unbounded) ``x`` is returned unchanged."""
    shift = 0.0 if edge is None else float(edge.lo)
    guess = jnp.floor((x.lo - shift) / float(el.PI[0]))
    k0 = select(jnp.isfinite(guess) & (jnp.abs(guess) < 2.0**50), guess, 0.0)

    def left_end(k):
        m = _multiple_of_pi(k)
        return m if edge is None else ivm.add_fast(m, edge)

    covered = (x.lo >= left_end(k0 - 1.0).hi) & (x.hi <= left_end(k0 + 3.0).lo)
    pieces = []
    for j in range(4):
        k = k0 - 1.0 + j
        branch = Interval._raw(left_end(k).lo, left_end(k + 1.0).hi)
        solution = ivm.add_fast(_multiple_of_pi(base(k)), _where(sign(k) > 0, principal, -principal))
        pieces.append(ivm.intersect(x, branch, solution))
    return _where(covered, ivm.hull(*pieces), x)


def _is_even(k):
    return jnp.mod(k, 2.0) == 0


def _alternating(k):
    return select(_is_even(k), 1.0, -1.0)


@rules.defbackward(lax.sin_p)
def _sin_backward(eqn, invals, outvals, mode):
    """``z = sin(x)``: on branch ``[kπ - π/2, kπ + π/2]``, ``x = kπ + (-1)^k asin(z)``
    (see :func:`_periodic_backward`)."""
    principal = _asin(_within(outvals[0], -1.0, 1.0))
    return [_periodic_backward(_enclosure(invals[0]), principal, -_HALF_PI, base=lambda k: k, sign=_alternating)]


@rules.defbackward(lax.cos_p)
def _cos_backward(eqn, invals, outvals, mode):
    """``z = cos(x)``: on branch ``[kπ, (k+1)π]``, ``x = kπ + acos(z)`` (``k`` even) or
    ``(k+1)π - acos(z)`` (``k`` odd), with ``acos = π/2 - asin``."""
    principal = ivm.sub_fast(_HALF_PI, _asin(_within(outvals[0], -1.0, 1.0)))
    return [
        _periodic_backward(
            _enclosure(invals[0]), principal, None, base=lambda k: select(_is_even(k), k, k + 1.0), sign=_alternating
        )
    ]


@rules.defbackward(lax.tan_p)
def _tan_backward(eqn, invals, outvals, mode):
    """``z = tan(x)``: on branch ``(kπ - π/2, kπ + π/2)``, ``x = kπ + atan(z)``."""
    principal = el.atan(outvals[0])
    return [
        _periodic_backward(
            _enclosure(invals[0]), principal, -_HALF_PI, base=lambda k: k, sign=lambda k: jnp.ones_like(k)
        )
    ]


# --- backward rules: order, absolute value, selection ---------------------------------------


@rules.defbackward(lax.abs_p)
def _abs_backward(eqn, invals, outvals, mode):
    """``z = |x|``: ``x ∈ ±(z ∩ [0, inf])``, both signs met with ``x`` and hulled."""
    x = _enclosure(invals[0])
    w = ivm.intersect(outvals[0], _ray(lo=0.0))
    return [ivm.hull(ivm.intersect(x, w), ivm.intersect(x, -w))]


@rules.defbackward(lax.max_p)
def _max_backward(eqn, invals, outvals, mode):
    """``z = max(x, y)``: ``x ≤ z`` and ``y ≤ z``; where ``y < z`` for sure (``y.hi < z.lo``)
    the maximum is ``x``, so ``x ∈ z`` (and symmetrically). Exact comparisons of bounds."""
    x, y = map(_enclosure, invals)
    (z,) = outvals
    below = Interval._raw(jnp.full(z.shape, -INF), z.hi)
    x_new = _where(y.hi < z.lo, z, below)
    y_new = _where(x.hi < z.lo, z, below)
    return [x_new, y_new]


@rules.defbackward(lax.min_p)
def _min_backward(eqn, invals, outvals, mode):
    """``z = min(x, y)``: ``x ≥ z`` and ``y ≥ z``; where ``y > z`` for sure, ``x ∈ z``."""
    x, y = map(_enclosure, invals)
    (z,) = outvals
    above = Interval._raw(z.lo, jnp.full(z.shape, INF))
    x_new = _where(y.lo > z.hi, z, above)
    y_new = _where(x.lo > z.hi, z, above)
    return [x_new, y_new]


@rules.defbackward(lax.clamp_p)
def _clamp_backward(eqn, invals, outvals, mode):
    """``z = clamp(a, x, b) = min(max(x, a), b)``: where ``z > a`` for sure
    (``z.lo > a.hi``), ``x ≥ z``; where ``z < b`` for sure, ``x ≤ z`` (any ``a``, ``b``)."""
    a, x, b = map(_enclosure, invals)
    (z,) = outvals
    a, x, b, z = ivm._broadcast(a, x, b, z)
    lo = select(z.lo > a.hi, z.lo, -INF)
    hi = select(z.hi < b.lo, z.hi, INF)
    return [None, Interval._raw(lo, hi), None]


def _branch_range(pred, shape):
    """The smallest and largest branch index ``select_n`` may take, elementwise."""
    if isinstance(pred, BoolInterval):
        lo, hi = pred.certain.astype(jnp.int32), pred.possible.astype(jnp.int32)
    elif isinstance(pred, IntInterval):
        lo, hi = pred.lo, pred.hi
    else:
        lo = hi = jnp.asarray(pred).astype(jnp.int32)
    return jnp.broadcast_to(lo, shape), jnp.broadcast_to(hi, shape)


@rules.defbackward(lax.select_n_p)
def _select_n_backward(eqn, invals, outvals, mode):
    """``z = select_n(p, c_0, c_1, ...)``: branch ``j`` is *possible* where ``p`` may be ``j``
    (from the forward pass) and ``c_j ∩ z ≠ ∅``. Where one branch alone is possible, it is
    the one taken: ``c_j ∈ z``. Where none is, no ``x`` is a solution: every case is made
    empty. The other cases, and the predicate, are left alone."""
    pred, *cases = invals
    (z,) = outvals
    cases = [_enclosure(c) for c in cases]
    lo_idx, hi_idx = _branch_range(pred, z.shape)
    possible = [(lo_idx <= j) & (j <= hi_idx) & ~ivm.is_empty(ivm.intersect(c, z)) for j, c in enumerate(cases)]
    count = sum(p.astype(jnp.int32) for p in possible)
    contracted = []
    for c, p in zip(cases, possible):
        alone = p & (count == 1)
        c_new = _where(alone, ivm.intersect(c, z), _entire_like(z))
        contracted.append(_where(count == 0, _empty_like(z), c_new))
    return [None, *contracted]


# --- backward rules: linear forms ----------------------------------------------------------


def _sums_of_others(terms: Interval, axes: tuple) -> Interval:
    """Elementwise enclosures of the sum of the *other* terms along ``axes``.

    The sum of the lower bounds but one is ``Σ_j lo_j - lo_k`` exactly (in the reals), and
    the computed ``S.lo`` of :func:`ivjax.interval_sum` is below ``Σ_j lo_j``: so
    ``down(S.lo - lo_k)`` is a lower bound, and likewise above. (The interval ``S - [t_k]``
    would also enclose it, with ``t_k``'s width counted twice: no contraction ever.)
    ``S.lo = lo_k = -inf`` gives NaN there: no bound, ``-inf``."""
    total = interval_sum(terms, axes)
    kept = tuple(d for d in range(terms.ndim) if d not in axes)
    s_lo = lax.broadcast_in_dim(total.lo, terms.shape, kept)
    s_hi = lax.broadcast_in_dim(total.hi, terms.shape, kept)
    lo = down(s_lo - terms.lo)
    hi = up(s_hi - terms.hi)
    return Interval._raw(select(jnp.isnan(lo), -INF, lo), select(jnp.isnan(hi), INF, hi))


def _terms_backward(terms: Interval, total: Interval, axes: tuple, mode) -> Interval:
    """``total = Σ_axes terms``: each term ``t_k ∈ total - Σ_{j≠k} t_j`` (met with ``t_k``)."""
    _, sub, _ = _arith(mode)
    kept = tuple(d for d in range(terms.ndim) if d not in axes)
    z = Interval._raw(
        lax.broadcast_in_dim(total.lo, terms.shape, kept), lax.broadcast_in_dim(total.hi, terms.shape, kept)
    )
    if not axes:
        return ivm.intersect(terms, z)
    return ivm.intersect(terms, sub(z, _sums_of_others(terms, axes)))


@rules.defbackward(lax.reduce_sum_p)
def _reduce_sum_backward(eqn, invals, outvals, mode):
    """``z = Σ_axes x``: ``x_k ∈ z - Σ_{j≠k} x_j`` (HC4 on a linear form)."""
    x = _enclosure(invals[0])
    axes = tuple(a % x.ndim for a in eqn.params["axes"])
    return [_terms_backward(x, outvals[0], axes, mode)]


@rules.defbackward(lax.dot_general_p)
def _dot_general_backward(eqn, invals, outvals, mode):
    """``z = dot_general(a, b)``: with the terms ``t = a_i b_i`` of each output element
    (the layout of :func:`ivjax.lift.dot_general_intervals`: batch, free axes of ``a``,
    free axes of ``b``, contracted axes), ``t_k ∈ z - Σ_{j≠k} t_j``, then ``a_k ∈ t_k / b_k``
    and ``b_k ∈ t_k / a_k`` by extended division (a point operand, a constant matrix,
    divides as a point); an operand element used in several output elements (a
    matrix-matrix product) is met with each."""
    _, _, mul = _arith(mode)
    (z,) = outvals
    (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
    a_shape, b_shape = (v.aval.shape for v in eqn.invars)
    lf = [d for d in range(len(a_shape)) if d not in lc and d not in lb]
    rf = [d for d in range(len(b_shape)) if d not in rc and d not in rb]
    perm_a, perm_b = list(lb) + lf + list(lc), list(rb) + rf + list(rc)
    batch = tuple(a_shape[d] for d in lb)
    summed = tuple(a_shape[d] for d in lc)
    a_free, b_free = tuple(a_shape[d] for d in lf), tuple(b_shape[d] for d in rf)
    a_layout = batch + a_free + (1,) * len(rf) + summed
    b_layout = batch + (1,) * len(lf) + b_free + summed

    def arranged(v, perm, layout):  # the operand in the terms' layout, interval or point
        if isinstance(v, Interval):
            return _same_map(lambda u: jnp.transpose(u, perm).reshape(layout), v)
        return jnp.transpose(jnp.asarray(v, jnp.float64), perm).reshape(layout)

    a_e, b_e = arranged(invals[0], perm_a, a_layout), arranged(invals[1], perm_b, b_layout)
    axes = tuple(range(len(batch) + len(lf) + len(rf), len(a_layout)))
    terms = _terms_backward(mul(_enclosure(a_e), _enclosure(b_e)), z, axes, mode)
    wanted = [(k, own, other) for k, (own, other) in enumerate(((a_e, b_e), (b_e, a_e))) if isinstance(own, Interval)]
    factors = _factors_of(terms, *((other, own) for _, own, other in wanted))
    results = [None, None]
    for (k, own, _), factor in zip(wanted, factors):
        perm, shape = (perm_a, a_shape) if k == 0 else (perm_b, b_shape)
        inverse = tuple(int(d) for d in np.argsort(perm))
        transposed = tuple(shape[d] for d in perm)
        results[k] = _same_map(lambda u: jnp.transpose(u.reshape(transposed), inverse), _unbroadcast(factor, own.shape))
    return results


# --- backward rules: structure (the inverse map on both bounds) -----------------------------


def _same_map(fn, z: Interval) -> Interval:
    return Interval._raw(fn(z.lo), fn(z.hi))


def _identity_backward(eqn, invals, outvals, mode):
    """``z = x`` as values: ``x ∈ z``."""
    return [outvals[0]]


_IDENTITIES = rules.jax_primitives("copy_p", "stop_gradient_p")
if _IDENTITIES:
    rules.defbackward(*_IDENTITIES)(_identity_backward)


@rules.defbackward(lax.convert_element_type_p)
def _convert_backward(eqn, invals, outvals, mode):
    """float64 to float64 is the identity (lift refuses other float types); conversions
    from or to integers and booleans contract nothing."""
    if _is_float(eqn.invars[0].aval.dtype) and _is_float(eqn.params["new_dtype"]):
        return [outvals[0]]
    return [None]


@rules.defbackward(lax.reshape_p, lax.squeeze_p, *rules.jax_primitives("expand_dims_p"))
def _reshape_backward(eqn, invals, outvals, mode):
    """The elements in the same order: ``x`` is ``z`` reshaped back."""
    if eqn.primitive is lax.reshape_p and eqn.params.get("dimensions") is not None:  # it also transposes
        return [None] * len(invals)
    shape = eqn.invars[0].aval.shape
    return [_same_map(lambda v: jnp.reshape(v, shape), outvals[0])] + [None] * (len(invals) - 1)


@rules.defbackward(lax.broadcast_in_dim_p)
def _broadcast_in_dim_backward(eqn, invals, outvals, mode):
    """Each element of ``x`` is copied to several of ``z``: it lies in all of them, the
    intersection of the copies (a max of lower bounds, a min of upper bounds)."""
    (z,) = outvals
    shape = eqn.invars[0].aval.shape
    dims = eqn.params["broadcast_dimensions"]
    copied = tuple(d for d in range(z.ndim) if d not in dims) + tuple(
        d for i, d in enumerate(dims) if shape[i] == 1 and z.shape[d] != 1
    )
    lo = jnp.max(z.lo, axis=copied, keepdims=True) if copied else z.lo
    hi = jnp.min(z.hi, axis=copied, keepdims=True) if copied else z.hi
    return [Interval._raw(lo.reshape(shape), hi.reshape(shape))] + [None] * (len(invals) - 1)


@rules.defbackward(lax.transpose_p)
def _transpose_backward(eqn, invals, outvals, mode):
    inverse = tuple(int(i) for i in np.argsort(eqn.params["permutation"]))
    return [_same_map(lambda v: jnp.transpose(v, inverse), outvals[0])]


@rules.defbackward(lax.rev_p)
def _rev_backward(eqn, invals, outvals, mode):
    dims = eqn.params["dimensions"]
    return [_same_map(lambda v: lax.rev(v, dims), outvals[0])]


@rules.defbackward(lax.concatenate_p)
def _concatenate_backward(eqn, invals, outvals, mode):
    """Each operand is its piece of ``z`` along the concatenated axis."""
    (z,) = outvals
    axis = eqn.params["dimension"]
    pieces, start = [], 0
    for var in eqn.invars:
        size = var.aval.shape[axis]
        pieces.append(_same_map(lambda v, s=start, n=size: lax.slice_in_dim(v, s, s + n, axis=axis), z))
        start += size
    return pieces


_STACK = rules.jax_primitives("stack_p")
_SPLIT = rules.jax_primitives("split_p")


def _stack_backward(eqn, invals, outvals, mode):
    """``z = stack(x_0, x_1, ...)`` along ``axis``: ``x_k`` is ``z``'s slice ``k`` there."""
    axis = eqn.params["axis"]
    return [
        _same_map(lambda v, k=k: lax.index_in_dim(v, k, axis, keepdims=False), outvals[0]) for k in range(len(invals))
    ]


def _split_backward(eqn, invals, outvals, mode):
    """``split`` of ``x`` into the outputs along ``axis``: ``x`` is their concatenation."""
    axis = eqn.params["axis"]
    return [Interval._raw(*(jnp.concatenate([getattr(z, b) for z in outvals], axis) for b in ("lo", "hi")))]


if _STACK:
    rules.defbackward(*_STACK)(_stack_backward)
if _SPLIT:
    rules.defbackward(*_SPLIT)(_split_backward)


@rules.defbackward(lax.slice_p)
def _slice_backward(eqn, invals, outvals, mode):
    """``z = x[start:limit:stride]``: the sliced elements of ``x`` lie in ``z``, the others
    anywhere: ``z`` padded back to ``x``'s shape with ``[-inf, inf]`` (a pad, which stays a
    pad under ``vmap``)."""
    (z,) = outvals
    shape = eqn.invars[0].aval.shape
    strides = eqn.params["strides"] or (1,) * len(shape)
    if 0 in z.shape:
        return [None]
    config = []
    for size, start, stride, count in zip(shape, eqn.params["start_indices"], strides, z.shape):
        last = start + (count - 1) * stride
        config.append((start, size - 1 - last, stride - 1))
    return [Interval._raw(lax.pad(z.lo, -INF, config), lax.pad(z.hi, INF, config))]


@rules.defbackward(lax.dynamic_slice_p)
def _dynamic_slice_backward(eqn, invals, outvals, mode):
    """``z = x[i : i + size]`` at point indices (clamped by JAX into range, as
    ``dynamic_update_slice`` clamps them: the same elements): they lie in ``z``."""
    x, *indices = invals
    if any(isinstance(i, (Interval, BoolInterval, IntInterval)) for i in indices):
        return [None] * len(invals)
    (z,) = outvals
    shape = eqn.invars[0].aval.shape
    lo = lax.dynamic_update_slice(jnp.full(shape, -INF), z.lo, indices)
    hi = lax.dynamic_update_slice(jnp.full(shape, INF), z.hi, indices)
    return [Interval._raw(lo, hi)] + [None] * len(indices)


@rules.defbackward(lax.gather_p)
def _gather_backward(eqn, invals, outvals, mode):
    """``z = gather(x, indices)`` at point indices: the elements read lie in ``z``, written
    back by a scatter of the same dimension numbers (JAX's transpose of ``gather``) that
    keeps the largest lower and the smallest upper bound where an element was read
    several times. Out-of-range reads are dropped (``fill``) or clamped as the gather's
    ``mode`` says; a read the scatter does not match contracts nothing."""
    x, indices = invals
    if isinstance(indices, (Interval, BoolInterval, IntInterval)):
        return [None, None]
    (z,) = outvals
    params = eqn.params
    dn = params["dimension_numbers"]
    scatter_dn = lax.ScatterDimensionNumbers(
        update_window_dims=dn.offset_dims,
        inserted_window_dims=dn.collapsed_slice_dims,
        scatter_dims_to_operand_dims=dn.start_index_map,
        operand_batching_dims=dn.operand_batching_dims,
        scatter_indices_batching_dims=dn.start_indices_batching_dims,
    )
    shape = eqn.invars[0].aval.shape
    options = dict(
        indices_are_sorted=params["indices_are_sorted"], unique_indices=params["unique_indices"], mode=params["mode"]
    )
    lo = lax.scatter_max(jnp.full(shape, -INF), indices, z.lo, scatter_dn, **options)
    hi = lax.scatter_min(jnp.full(shape, INF), indices, z.hi, scatter_dn, **options)
    return [Interval._raw(lo, hi), None]


@rules.defbackward(lax.reduce_max_p)
def _reduce_max_backward(eqn, invals, outvals, mode):
    """``z = max_axes x``: every ``x_k ≤ z``."""
    x = _enclosure(invals[0])
    kept = tuple(d for d in range(x.ndim) if d not in eqn.params["axes"])
    return [Interval._raw(jnp.full(x.shape, -INF), lax.broadcast_in_dim(outvals[0].hi, x.shape, kept))]


@rules.defbackward(lax.reduce_min_p)
def _reduce_min_backward(eqn, invals, outvals, mode):
    """``z = min_axes x``: every ``x_k ≥ z``."""
    x = _enclosure(invals[0])
    kept = tuple(d for d in range(x.ndim) if d not in eqn.params["axes"])
    return [Interval._raw(lax.broadcast_in_dim(outvals[0].lo, x.shape, kept), jnp.full(x.shape, INF))]
