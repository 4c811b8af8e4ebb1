"""A model's jaxpr as a flat program: the one pass that both interpreters run first.

:mod:`ivjax.lift` (interval values) and :mod:`ivjax.taylor` (interval series) evaluate the
same thing: a function's jaxpr, equation by equation, each with its rule from the primitive
table (:mod:`ivjax.rules`). What they need before evaluating is the same too, and lives here:

- **flattening** (:func:`flatten`): call primitives (``pjit``, ``custom_jvp_call``,
  ``checkpoint``...; ``rules.entry(p).call``) are inlined, so that a model written with
  ``jax.jit`` helpers is one list of equations; variables become string keys, literals and
  the jaxpr's constants become constant keys;
- **common subexpressions** are merged while flattening: models repeat pure expressions
  (``sin(th - a)`` and ``cos(th - a)`` trace two ``sub``), and every repeated equation is a
  repeated rigorous evaluation (thousands of operations for a sine) in every kernel;
- **partner pairs** (:func:`partner_pairs`): ``sin(u)`` and ``cos(u)`` of one operand come
  from one joint evaluation (``rules.defpartners``);
- **dependence** (:func:`dependents`): which keys vary with an input;
- **static index checks** (:func:`check_static_indices`): an index known before running that
  is out of range is refused (JAX would clamp it, and the enclosure would bound a different
  function);
- **discontinuities** (:func:`discontinuities`): the primitives through which an output may
  jump as an input varies (the mean-value form needs a continuous function).

A :class:`Program` is plain data: ``ops`` is a tuple of ``(eqn, in_keys, out_keys)`` in
evaluation order, ``consts`` maps constant keys to their values. Keys are ``str``, made in a
fixed order, so that the programs the interpreters trace from them (and the persistent
compilation cache's keys) are the same in every process.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.extend.core import Literal

from . import rules

__all__ = ["Program", "flatten", "partner_pairs", "dependents", "check_static_indices", "discontinuities"]


@dataclasses.dataclass(frozen=True)
class Program:
    """A flattened jaxpr (module docstring).

    Attributes:
        ops: ``(eqn, in_keys, out_keys)`` per equation, call primitives inlined and common
            subexpressions merged; an output dropped by the jaxpr (``_``) still has a key.
        consts: constant key -> value: the jaxpr's constants and its literals (one key per
            distinct literal value and dtype).
        in_keys: the keys of the jaxpr's inputs, as given to :func:`flatten`.
        out_keys: the keys of its outputs (an input or a constant key when the jaxpr
            returns one directly).
    """

    ops: tuple
    consts: dict
    in_keys: tuple
    out_keys: tuple

    @functools.cached_property
    def partners(self) -> dict:
        """:func:`partner_pairs` over every operand, computed once per program (a lifted
        function evaluates its cached program at every trace)."""
        return partner_pairs(self.ops)


def _literal_key(val) -> tuple:
    a = np.asarray(val)
    return ("literal", str(a.dtype), a.shape, a.tobytes())  # bytes: 0.0 and -0.0 differ


def _equation_key(eqn, in_keys):
    """A hashable key of an equation's primitive, parameters and inputs, or ``None`` where it
    cannot be merged with an equal one (effects, sub-jaxpr or unhashable parameters)."""
    if eqn.effects or rules.entry(eqn.primitive).higher_order:
        return None
    try:
        key = (eqn.primitive, tuple(in_keys), tuple(sorted(eqn.params.items())))
        hash(key)
    except TypeError:
        return None
    return key


def flatten(jaxpr, consts, in_keys) -> Program:
    """The :class:`Program` of ``jaxpr`` (a ``Jaxpr`` with its ``consts``, or a
    ``ClosedJaxpr`` with ``consts=None``) whose inputs get the keys ``in_keys``."""
    if consts is None:
        jaxpr, consts = jaxpr.jaxpr, jaxpr.consts
    counter = itertools.count()
    ops: list = []
    const_env: dict = {}
    literals: dict = {}
    seen: dict = {}

    def inline(jaxpr, consts, in_keys):
        env = {}
        for v, c in zip(jaxpr.constvars, consts):
            key = f"c{next(counter)}"
            const_env[key] = c
            env[v] = key
        env.update(zip(jaxpr.invars, in_keys))

        def key_of(v):
            if isinstance(v, Literal):
                lit = _literal_key(v.val)
                if lit not in literals:
                    literals[lit] = f"c{next(counter)}"
                    const_env[literals[lit]] = v.val
                return literals[lit]
            return env[v]

        for eqn in jaxpr.eqns:
            ins = [key_of(v) for v in eqn.invars]
            if rules.entry(eqn.primitive).call:
                inner, inner_consts = rules.sub_jaxpr(eqn)
                outs = inline(inner, inner_consts, ins)
            else:
                key = _equation_key(eqn, ins)
                if key is not None and key in seen:
                    outs = seen[key]
                else:
                    outs = [f"v{next(counter)}" for _ in eqn.outvars]
                    ops.append((eqn, tuple(ins), tuple(outs)))
                    if key is not None:
                        seen[key] = outs
            env.update(zip(eqn.outvars, outs))
        return [key_of(v) for v in jaxpr.outvars]

    out_keys = inline(jaxpr, consts, list(in_keys))
    return Program(tuple(ops), const_env, tuple(in_keys), tuple(out_keys))


def dependents(ops, roots, exclude=()) -> dict:
    """The keys computed from any of ``roots`` (themselves included) and from no key of
    ``exclude``, as a dict in program order (a dict, not a set: its order, and so the
    program an interpreter traces from it, is the same in every process)."""
    dep = dict.fromkeys(roots)
    for _eqn, ins, outs in ops:
        if any(k in dep for k in ins) and not any(k in exclude for k in ins):
            dep.update(dict.fromkeys(outs))
    return dep


def partner_pairs(ops, keys=None) -> dict:
    """Equations of primitives with a partner in the table (``sin(u)`` and ``cos(u)``) on
    one operand ``u`` (among ``keys``; any operand if ``None``), paired: ``the equation's
    output key -> (the partner's output key, whether this equation, the earlier of the two,
    computes both)``. Keyed by output keys, which are unique per equation of a program (an
    equation *object* is not: a helper called twice is inlined twice)."""
    by_input: dict = {}
    for pos, (eqn, ins, outs) in enumerate(ops):
        if rules.entry(eqn.primitive).partner is not None and (keys is None or ins[0] in keys):
            by_input.setdefault(ins[0], {}).setdefault(eqn.primitive, (pos, outs[0]))
    pairs = {}
    for found in by_input.values():
        for prim, (pos, out) in found.items():
            other = found.get(rules.entry(prim).partner[0])
            if other is not None:
                pairs[out] = (other[1], pos < other[0])
    return pairs


# --- static index checks --------------------------------------------------------------


def _out_of_range(idx, size, extent) -> bool:
    return bool(np.any(idx < 0) or np.any(idx + size > extent))


@rules.defindexcheck(lax.dynamic_slice_p)
def _dynamic_slice_check(eqn, vals, fail):
    if all(x is not None for x in vals[1:]):
        shape, sizes = eqn.invars[0].aval.shape, eqn.params["slice_sizes"]
        idx = np.array([int(x) for x in vals[1:]])
        if _out_of_range(idx, np.array(sizes), np.array(shape)):
            fail("dynamic_slice", shape, idx)


@rules.defindexcheck(lax.dynamic_update_slice_p)
def _dynamic_update_slice_check(eqn, vals, fail):
    if all(x is not None for x in vals[2:]):
        shape, upd = eqn.invars[0].aval.shape, eqn.invars[1].aval.shape
        idx = np.array([int(x) for x in vals[2:]])
        if _out_of_range(idx, np.array(upd), np.array(shape)):
            fail("dynamic_update_slice", shape, idx)


def _check_index_rows(name, shape, index, axes, sizes, fail):
    if index is None or not len(axes):
        return
    idx = np.asarray(index).reshape(-1, len(axes))
    for k, axis in enumerate(axes):
        if _out_of_range(idx[:, k], sizes[k], shape[axis]):
            fail(name, shape, idx[:, k])


@rules.defindexcheck(lax.gather_p)
def _gather_check(eqn, vals, fail):
    dn, sizes = eqn.params["dimension_numbers"], eqn.params["slice_sizes"]
    axes = dn.start_index_map
    _check_index_rows("gather", eqn.invars[0].aval.shape, vals[1], axes, [sizes[a] for a in axes], fail)


@rules.defindexcheck(lax.scatter_p, lax.scatter_add_p, lax.scatter_mul_p, lax.scatter_min_p, lax.scatter_max_p)
def _scatter_check(eqn, vals, fail):
    axes = eqn.params["dimension_numbers"].scatter_dims_to_operand_dims
    _check_index_rows(eqn.primitive.name, eqn.invars[0].aval.shape, vals[1], axes, [1] * len(axes), fail)


def _index_error(what, shape, idx):
    raise IndexError(
        f"ivjax.lift: the function indexes out of range: {what} of an array of shape {tuple(shape)} "
        f"at index {np.asarray(idx).tolist()}. JAX clamps out-of-range indices, so the result would "
        "bound a different function; check the dimension of the box (e.g. x[2] needs n >= 3)."
    )


def _fold_constant(eqn, vals):
    """The outputs of ``eqn`` when all its inputs are known, else ``None``."""
    if any(x is None for x in vals) or any(k in eqn.params for k in ("jaxpr", "branches", "body_jaxpr")):
        return None
    try:
        with jax.ensure_compile_time_eval():
            out = eqn.primitive.bind(*[jnp.asarray(x) for x in vals], **eqn.params)
    except Exception:  # noqa: BLE001 - a constant we cannot fold is simply not known
        return None
    return out if eqn.primitive.multiple_results else [out]


def check_static_indices(jaxpr, consts=(), known=None) -> None:
    """Raise ``IndexError`` where ``jaxpr`` indexes out of range at an index known before
    running (a Python integer or a constant): JAX clamps such indices (``x[2]`` of a
    2-vector reads ``x[1]``), so the lifted function would bound a different function.

    A small constant propagation: equations whose inputs are all literals or constants
    are evaluated eagerly, and each primitive with an index check in the primitive table
    (``dynamic_slice``, ``dynamic_update_slice``, ``gather``, ``scatter*``) checks the
    indices it knows against the operand's shape.
    """
    env: dict = dict(known or {})
    for v, c in zip(jaxpr.constvars, consts):
        env[v] = np.asarray(c)

    def value(v):
        if isinstance(v, Literal):
            return np.asarray(v.val)
        return env.get(v)

    for eqn in jaxpr.eqns:
        info = rules.entry(eqn.primitive)
        vals = [value(v) for v in eqn.invars]
        if info.index_check is not None:
            info.index_check(eqn, vals, _index_error)
        if info.call:
            inner, inner_consts = rules.sub_jaxpr(eqn)
            if inner is not None:
                check_static_indices(inner, inner_consts, {iv: x for iv, x in zip(inner.invars, vals) if x is not None})
            continue
        outs = _fold_constant(eqn, vals)
        for v, o in zip(eqn.outvars, outs or ()):
            env[v] = np.asarray(o)


# --- discontinuities -------------------------------------------------------------------


def _is_float_dtype(dt) -> bool:
    return jnp.issubdtype(dt, jnp.floating)


def discontinuities(jaxpr, depends) -> list[str]:
    """Names of the primitives of ``jaxpr`` through which its outputs may jump as the
    inputs flagged in ``depends`` (one bool per invar) vary: rounding functions, branch
    selections and conversions to integers whose operand depends on those inputs.
    ``abs``, ``max``, ``min``, ``clamp`` are continuous (piecewise smooth) and are not listed."""
    dep = {v for v, d in zip(jaxpr.invars, depends) if d}
    found: list[str] = []

    def is_dep(v):
        return not isinstance(v, Literal) and v in dep

    for eqn in jaxpr.eqns:
        ins = [is_dep(v) for v in eqn.invars]
        prim = eqn.primitive
        if rules.entry(prim).call:
            found += discontinuities(rules.sub_jaxpr(eqn)[0], ins)
        elif prim in (lax.select_n_p, lax.cond_p) and ins[0]:
            found.append(prim.name)
        elif prim is lax.convert_element_type_p and ins[0] and not _is_float_dtype(eqn.params["new_dtype"]):
            found.append(prim.name)
        elif rules.entry(prim).jump and any(ins):
            found.append(prim.name)
        if any(ins):
            dep.update(eqn.outvars)
    return found
