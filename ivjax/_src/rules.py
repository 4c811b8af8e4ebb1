"""The primitive table: one entry per JAX primitive, shared by the interval interpreter
(:mod:`ivjax.lift`) and the series interpreter (:mod:`ivjax.taylor`).

In the style of :mod:`jax.experimental.jet`, a rule and the kind of its primitive are
registered in one line next to the rule's code, and both interpreters read the same
entry:

=====================  ============================================================
registration           meaning
=====================  ============================================================
``definterval(p)``     ``rule(eqn, invals) -> outvals``: the natural interval
                       extension of ``p`` (``lift``).
``definterval(p,       the same without proving exact results exact (every result
fast=True)``           widened by one ulp): what ``lift(f, tight=False)`` uses.
``definterval(p,       finite-operand kernels, a NaN bound (from an infinite or empty
bulk=True)``           operand) made infinite: what ``lift(f, bulk=True)`` uses.
``defexact(p)``        ``p`` is exact on points of any dtype (structure, comparisons,
                       ``floor``...): on point inputs ``lift`` binds it as it is.
``defcall(p)``         ``p`` calls a sub-jaxpr (``pjit``, ``custom_jvp_call``...):
                       both interpreters inline it.
``defcontrol(p)``      higher-order control flow (``cond``, ``while``, ``scan``):
                       never bound on points, even integer ones, without its rule.
``defjump(p)``         ``p``'s output can jump as a float input varies (``floor``,
                       ``sign``...): ``centered`` falls back to the natural form.
``deflinear(p)``       Taylor coefficient ``i`` of the output is ``p`` applied to
                       the inputs' coefficients ``i``: the series interpreter uses
                       the interval rule coefficient by coefficient.
``defseries(p)``       ``rule(ctx, eqn, ins, outs, i)``: coefficient ``i`` of the
                       output series; ``hidden(eqn) -> {tag: shape}`` declares the
                       auxiliary series the rule keeps (``cos`` next to ``sin``);
                       ``reads(ins, outs, is_const)`` names the operands and outputs
                       whose whole series the rule reads (default: all), the others
                       keeping only their current coefficient.
``defindexcheck(p)``   ``check(eqn, values, fail)``: refuse out-of-range indices that
                       are known before running (JAX would clamp them).
``defpartners(p, q,    ``p(u)`` and ``q(u)`` of one argument come from one joint
joint)``               evaluation ``joint(x, tight) -> (p(x), q(x))`` (``sin``, ``cos``):
                       ``lift`` evaluates the pair once; the Taylor interpreter keeps one
                       pair of series.
=====================  ============================================================

The public registration functions are re-exported by :mod:`ivjax.rules`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

__all__ = [
    "PRIMITIVES",
    "PrimitiveEntry",
    "entry",
    "definterval",
    "defexact",
    "defcall",
    "defcontrol",
    "defjump",
    "deflinear",
    "defseries",
    "defindexcheck",
    "defpartners",
]


@dataclasses.dataclass
class PrimitiveEntry:
    """What ivjax knows about one primitive (see the module docstring for each field)."""

    interval: Callable | None = None
    interval_fast: Callable | None = None
    interval_bulk: Callable | None = None
    exact_on_points: bool = False
    call: bool = False
    control: bool = False
    jump: bool = False
    linear: bool = False
    series: Callable | None = None
    hidden: Callable | None = None
    series_reads: Callable | None = None
    index_check: Callable | None = None
    partner: tuple | None = None

    @property
    def higher_order(self) -> bool:
        return self.call or self.control


PRIMITIVES: dict[str, PrimitiveEntry] = {}
"""Primitive name -> :class:`PrimitiveEntry`."""

_EMPTY = PrimitiveEntry()


def entry(name: str) -> PrimitiveEntry:
    """The entry of primitive ``name`` (an empty one, not stored, if none is registered)."""
    return PRIMITIVES.get(name, _EMPTY)


def _entry_for_update(name: str) -> PrimitiveEntry:
    return PRIMITIVES.setdefault(name, PrimitiveEntry())


def _set_flag(field: str, names) -> None:
    for n in names:
        setattr(_entry_for_update(n), field, True)


def _rule_decorator(field: str, names, **extra):
    if not names or not all(isinstance(n, str) for n in names):
        raise TypeError(f"ivjax.rules: give the primitive names as strings, e.g. def{field}('sin')")

    def deco(fn):
        for n in names:
            e = _entry_for_update(n)
            setattr(e, field, fn)
            for k, v in extra.items():
                setattr(e, k, v)
        return fn

    return deco


def definterval(*names: str, fast: bool = False, bulk: bool = False):
    """Decorator: ``rule(eqn, invals) -> list of outvals`` is the interval rule of the
    primitives ``names``. ``invals`` are points (arrays), :class:`~ivjax.Interval`\\ s or
    the uncertain booleans/integers of :mod:`ivjax.lift`; the outputs must enclose the
    primitive's value at every point of the inputs, rounding included. ``fast=True``
    registers the variant that ``lift(f, tight=False)`` uses (as rigorous, possibly an
    ulp wider, a smaller program); without one, that mode uses the tight rule.
    ``bulk=True`` registers the variant of ``lift(f, bulk=True)`` (finite-operand
    kernels whose NaN bounds are made infinite: an enclosure for any operands); without
    one, that mode uses the fast rule."""
    return _rule_decorator("interval_bulk" if bulk else "interval_fast" if fast else "interval", names)


def defseries(*names: str, hidden: Callable | None = None, reads: Callable | None = None):
    """Decorator: ``rule(ctx, eqn, ins, outs, i)`` returns coefficient ``i`` of the output
    series of the primitives ``names`` (see :mod:`ivjax.taylor`); ``hidden(eqn)`` returns
    ``{tag: shape}``, the auxiliary series the rule reads and writes through ``ctx``;
    ``reads(ins, outs, is_const)`` returns the keys among ``ins`` and ``outs`` whose whole
    series (other coefficients than ``i``) the rule reads, ``None`` for all of them."""
    return _rule_decorator("series", names, hidden=hidden, series_reads=reads)


def defindexcheck(*names: str):
    """Decorator: ``check(eqn, values, fail)``, where ``values`` holds the operands known
    before running (``None`` otherwise), calls ``fail(what, shape, index)`` on an index out
    of range."""
    return _rule_decorator("index_check", names)


def defexact(*names: str) -> None:
    """The primitives ``names`` are exact on points of any dtype."""
    _set_flag("exact_on_points", names)


def defcall(*names: str) -> None:
    """The primitives ``names`` call a sub-jaxpr; both interpreters inline it."""
    _set_flag("call", names)


def defcontrol(*names: str) -> None:
    """The primitives ``names`` are higher-order control flow, interpreted by their rule."""
    _set_flag("control", names)


def defjump(*names: str) -> None:
    """The outputs of the primitives ``names`` may jump as a float input varies."""
    _set_flag("jump", names)


def deflinear(*names: str) -> None:
    """The primitives ``names`` act on Taylor coefficients one order at a time."""
    _set_flag("linear", names)


def defpartners(first: str, second: str, joint: Callable) -> None:
    """``first(u)`` and ``second(u)`` are computed together by ``joint(x, tight)``, which
    returns them in that order (each exactly as the primitive's own rule would)."""
    _entry_for_update(first).partner = (second, joint, 0)
    _entry_for_update(second).partner = (first, joint, 1)


def sub_jaxpr(eqn):
    """``(jaxpr, consts)`` of the sub-jaxpr a call primitive's equation calls."""
    inner = eqn.params.get("jaxpr", eqn.params.get("call_jaxpr", eqn.params.get("fun_jaxpr")))
    return getattr(inner, "jaxpr", inner), getattr(inner, "consts", ())


def equation_key(eqn, in_keys):
    """A hashable key of an equation's primitive, parameters and (canonical) inputs, or
    ``None`` where it cannot be common-subexpression-eliminated (effects, unhashable or
    sub-jaxpr parameters)."""
    if eqn.effects or entry(eqn.primitive.name).higher_order:
        return None
    try:
        key = (eqn.primitive.name, tuple(in_keys), tuple(sorted(eqn.params.items())))
        hash(key)
    except TypeError:
        return None
    return key


defcall(
    "pjit",
    "jit",
    "closed_call",
    "core_call",
    "remat",
    "checkpoint",
    "custom_jvp_call",
    "custom_vjp_call",
    "custom_vjp_call_jaxpr",
)
defcontrol("cond", "while", "scan")
