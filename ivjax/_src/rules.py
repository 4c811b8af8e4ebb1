"""The primitive table: one entry per JAX primitive, shared by the interval interpreter
(:mod:`ivjax.lift`) and the series interpreter (:mod:`ivjax.taylor`).

In the style of :mod:`jax.experimental.jet`, a rule and the kind of its primitive are
registered in one line next to the rule's code, and both interpreters read the same
entry:

=====================  ============================================================
registration           meaning
=====================  ============================================================
``definterval(p)``     ``rule(eqn, invals, mode) -> outvals``: the natural interval
                       extension of ``p`` (``lift``) in the arithmetic ``mode``
                       (an :class:`Arithmetic`; a rule of two parameters,
                       ``rule(eqn, invals)``, is the same in every mode).
``definterval(p,       the rule of ``p`` in :attr:`Arithmetic.FAST`, without proving
fast=True)``           exact results exact (every result widened by one ulp): what
                       ``lift(f, tight=False)`` uses.
``definterval(p,       the rule in :attr:`Arithmetic.BULK`: finite-operand kernels, a
bulk=True)``           NaN bound (from an infinite or empty operand) made infinite:
                       what ``lift(f, bulk=True)`` uses.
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
joint)``               evaluation ``joint(x, mode) -> (p(x), q(x))`` (``sin``, ``cos``):
                       ``lift`` evaluates the pair once; the Taylor interpreter keeps one
                       pair of series.
``defbackward(p)``     ``rule(eqn, invals, outvals, mode) -> new invals``: the backward
                       (projection) rule of ``p`` for the contractors (:mod:`ivjax.contractor`):
                       enclosures of the inputs' values whose image lies in ``outvals``.
=====================  ============================================================

The table is keyed by :class:`jax.extend.core.Primitive` objects (as ``jet_rules[lax.exp_p]``
in :mod:`jax.experimental.jet`), and an equation's rule is found by its ``eqn.primitive``
object, never by name: a third-party primitive that happens to be named ``exp`` does not
get the exponential's rule. Each registration function takes primitive objects
(``lax.exp_p``; a primitive of your own, ``Primitive("my_clip01")``); a string is accepted
only as the name of a primitive that JAX itself exports (``"sin"`` for ``lax.sin_p``),
resolved to that object once, at registration, and any other string is refused. Primitives
whose Python object moved between JAX versions (``jit_p`` / ``pjit_p``) are found once, at
import, by :func:`jax_primitives`, which skips those the running JAX does not have.

The arithmetic is a value, :class:`Arithmetic`, passed to every interval rule (as
IntervalArithmetic.jl passes its rounding type), so a rule that evaluates a sub-jaxpr
(``cond``, a call) evaluates it in its caller's arithmetic: no global or context state.

The public registration functions are re-exported by :mod:`ivjax.rules`.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import importlib
import inspect
from collections.abc import Callable

from jax.extend.core import Primitive

__all__ = [
    "Arithmetic",
    "PRIMITIVES",
    "PrimitiveEntry",
    "entry",
    "resolve",
    "jax_primitives",
    "definterval",
    "defexact",
    "defcall",
    "defcontrol",
    "defjump",
    "deflinear",
    "defseries",
    "defindexcheck",
    "defpartners",
    "defbackward",
]


class Arithmetic(enum.Enum):
    """The interval arithmetic a lifted evaluation runs in (:func:`ivjax.lift`).

    ``TIGHT`` proves exact results exact (``[1, 2] + [3, 4] = [4, 6]``, IEEE 1788's
    tightness); ``FAST`` widens every ``+ - *`` result by one ulp instead (as rigorous,
    fewer operations); ``BULK`` uses the finite-operand kernels of :mod:`ivjax.interval`,
    a NaN bound made infinite (the smallest programs, for kernels that reject non-finite
    results anyway). A rule registered for one mode serves the wider ones that have none:
    ``BULK`` falls back to ``FAST``, ``FAST`` to ``TIGHT``.
    """

    TIGHT = "tight"
    FAST = "fast"
    BULK = "bulk"

    @classmethod
    def of(cls, tight: bool = True, bulk: bool = False) -> Arithmetic:
        """The mode of ``lift``'s flags ``tight`` and ``bulk``."""
        return cls.BULK if bulk else cls.TIGHT if tight else cls.FAST


# the modes whose rule serves a mode without its own, the mode itself first
_FALLBACK = {
    Arithmetic.TIGHT: (Arithmetic.TIGHT,),
    Arithmetic.FAST: (Arithmetic.FAST, Arithmetic.TIGHT),
    Arithmetic.BULK: (Arithmetic.BULK, Arithmetic.FAST, Arithmetic.TIGHT),
}


@dataclasses.dataclass
class PrimitiveEntry:
    """What ivjax knows about one primitive (see the module docstring for each field).

    ``intervals`` maps an :class:`Arithmetic` to the interval rule registered for it,
    each taking ``(eqn, invals, mode)``; :meth:`interval_rule` picks the one a mode uses."""

    intervals: dict = dataclasses.field(default_factory=dict)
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
    backward: Callable | None = None

    @property
    def higher_order(self) -> bool:
        return self.call or self.control

    @property
    def interval(self) -> Callable | None:
        """The tight interval rule (the one every mode falls back to), or ``None``."""
        return self.intervals.get(Arithmetic.TIGHT)

    def interval_rule(self, mode: Arithmetic) -> Callable | None:
        """The rule ``rule(eqn, invals, mode)`` that evaluates the primitive in ``mode``:
        the one registered for ``mode``, else for the nearest tighter mode, else ``None``."""
        for m in _FALLBACK[mode]:
            rule = self.intervals.get(m)
            if rule is not None:
                return rule
        return None


PRIMITIVES: dict[Primitive, PrimitiveEntry] = {}
"""Primitive object -> :class:`PrimitiveEntry`."""

_EMPTY = PrimitiveEntry()

# Where JAX keeps its primitive objects (public modules first); the private ones hold the
# primitives that moved between versions (``pjit_p``, ``remat_p``, ``custom_vjp_call_jaxpr_p``).
_JAX_MODULES = (
    "jax.lax",
    "jax.extend.core.primitives",
    "jax._src.lax.lax",
    "jax._src.lax.slicing",
    "jax._src.pjit",
    "jax._src.core",
    "jax._src.ad_util",
    "jax._src.custom_derivatives",
    "jax._src.ad_checkpoint",
)


@functools.cache
def _jax_module(name: str):
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


def jax_primitives(*attributes: str) -> tuple[Primitive, ...]:
    """JAX's primitive objects found under the attribute names ``attributes`` (``"jit_p"``,
    ``"pjit_p"``...) in the modules where JAX keeps them, each once; a name the running JAX
    does not have is skipped. For registering, once at import, primitives whose object
    moved between JAX versions."""
    found: dict[int, Primitive] = {}
    for attr in attributes:
        for name in _JAX_MODULES:
            obj = getattr(_jax_module(name), attr, None)
            if isinstance(obj, Primitive):
                found.setdefault(id(obj), obj)
                break
    return tuple(found.values())


# groups that both interpreters name, whose objects moved between JAX versions
#: the sum of tangents JAX's autodiff writes (``ad_util.add_jaxvals_p`` in older JAX)
ADD_ANY = jax_primitives("add_any_p", "add_jaxvals_p")
#: ``x * x`` as one primitive (newer JAX)
SQUARE = jax_primitives("square_p")
#: structural primitives some JAX versions lack or keep elsewhere ("expand_dims" is no
#: primitive now)
MOVED_STRUCTURAL = jax_primitives("expand_dims_p", "copy_p", "stack_p", "split_p")


@functools.cache
def _exported_by_name() -> dict[str, Primitive | None]:
    """Primitive name -> the primitive object JAX exports under it (``None`` where two
    different objects share the name)."""
    table: dict[str, Primitive | None] = {}
    for name in _JAX_MODULES:
        mod = _jax_module(name)
        for obj in vars(mod).values() if mod is not None else ():
            if isinstance(obj, Primitive):
                table[obj.name] = obj if table.get(obj.name, obj) is obj else None
    return table


def resolve(primitive: Primitive | str) -> Primitive:
    """The primitive object that ``primitive`` stands for: itself, or for a string the
    primitive of that name that JAX exports (``"sin"`` -> ``lax.sin_p``)."""
    if isinstance(primitive, Primitive):
        return primitive
    if isinstance(primitive, str):
        found = _exported_by_name().get(primitive)
        if found is None:
            raise TypeError(
                f"ivjax.rules: {primitive!r} is not the name of a primitive that JAX exports (or it names several); "
                f"the table is keyed by Primitive objects: pass the Primitive object itself, e.g. "
                f"my_p = jax.extend.core.Primitive({primitive!r}); @ivjax.rules.definterval(my_p)"
            )
        return found
    raise TypeError(
        f"ivjax.rules: give the primitives as jax.extend.core.Primitive objects, e.g. definterval(lax.sin_p) "
        f"(JAX's own primitive names, such as 'sin', are accepted too), not {primitive!r}"
    )


def entry(primitive: Primitive | str) -> PrimitiveEntry:
    """The entry of ``primitive`` (an equation's ``eqn.primitive``; a string is resolved by
    :func:`resolve`), an empty one, not stored, if none is registered."""
    if not isinstance(primitive, Primitive):
        primitive = resolve(primitive)
    return PRIMITIVES.get(primitive, _EMPTY)


def _entry_for_update(primitive: Primitive) -> PrimitiveEntry:
    return PRIMITIVES.setdefault(primitive, PrimitiveEntry())


def _resolve_all(field: str, primitives) -> list[Primitive]:
    if not primitives:
        raise TypeError(f"ivjax.rules: give the primitives as Primitive objects, e.g. def{field}(lax.sin_p)")
    return [resolve(p) for p in primitives]


def _set_flag(field: str, primitives) -> None:
    for p in _resolve_all(field, primitives):
        setattr(_entry_for_update(p), field, True)


def _rule_decorator(field: str, primitives, **extra):
    resolved = _resolve_all(field, primitives)

    def deco(fn):
        for p in resolved:
            e = _entry_for_update(p)
            setattr(e, field, fn)
            for k, v in extra.items():
                setattr(e, k, v)
        return fn

    return deco


def _takes_mode(fn: Callable) -> bool:
    """Whether ``fn`` accepts ``(eqn, invals, mode)``; ``False`` for ``(eqn, invals)``."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):  # a builtin or C callable: assume the full contract
        return True
    try:
        sig.bind(None, None, None)
        return True
    except TypeError:
        pass
    try:
        sig.bind(None, None)
    except TypeError:
        raise TypeError(
            f"ivjax.rules.definterval: the rule {fn!r} must take (eqn, invals, mode) or (eqn, invals); "
            f"its signature is {sig}"
        ) from None
    return False


def definterval(*primitives: Primitive | str, fast: bool = False, bulk: bool = False):
    """Decorator: ``rule(eqn, invals, mode) -> list of outvals`` is the interval rule of the
    ``primitives``. ``invals`` are points (arrays), :class:`~ivjax.Interval`\\ s or
    the uncertain booleans/integers of :mod:`ivjax.lift`; ``mode`` is the
    :class:`Arithmetic` of the evaluation (a rule that evaluates a sub-jaxpr passes it
    on). A rule may omit ``mode``, ``rule(eqn, invals)``: it is then the same in every
    mode. The outputs must enclose the primitive's value at every point of the inputs,
    rounding included. ``fast=True`` registers the rule of :attr:`Arithmetic.FAST`
    (``lift(f, tight=False)``: as rigorous, possibly an ulp wider, a smaller program);
    without one, that mode uses the tight rule. ``bulk=True`` registers the rule of
    :attr:`Arithmetic.BULK` (``lift(f, bulk=True)``: finite-operand kernels whose NaN
    bounds are made infinite, an enclosure for any operands); without one, that mode
    uses the fast rule."""
    mode = Arithmetic.BULK if bulk else Arithmetic.FAST if fast else Arithmetic.TIGHT
    resolved = _resolve_all("interval", primitives)

    def deco(fn):
        rule = fn if _takes_mode(fn) else functools.wraps(fn)(lambda eqn, invals, mode: fn(eqn, invals))
        for p in resolved:
            _entry_for_update(p).intervals[mode] = rule
        return fn

    return deco


def defseries(*primitives: Primitive | str, hidden: Callable | None = None, reads: Callable | None = None):
    """Decorator: ``rule(ctx, eqn, ins, outs, i)`` returns coefficient ``i`` of the output
    series of the ``primitives`` (see :mod:`ivjax.taylor`); ``hidden(eqn)`` returns
    ``{tag: shape}``, the auxiliary series the rule reads and writes through ``ctx``;
    ``reads(ins, outs, is_const)`` returns the keys among ``ins`` and ``outs`` whose whole
    series (other coefficients than ``i``) the rule reads, ``None`` for all of them."""
    return _rule_decorator("series", primitives, hidden=hidden, series_reads=reads)


def defindexcheck(*primitives: Primitive | str):
    """Decorator: ``check(eqn, values, fail)``, where ``values`` holds the operands known
    before running (``None`` otherwise), calls ``fail(what, shape, index)`` on an index out
    of range."""
    return _rule_decorator("index_check", primitives)


def defexact(*primitives: Primitive | str) -> None:
    """The ``primitives`` are exact on points of any dtype."""
    _set_flag("exact_on_points", primitives)


def defcall(*primitives: Primitive | str) -> None:
    """The ``primitives`` call a sub-jaxpr; both interpreters inline it."""
    _set_flag("call", primitives)


def defcontrol(*primitives: Primitive | str) -> None:
    """The ``primitives`` are higher-order control flow, interpreted by their rule."""
    _set_flag("control", primitives)


def defjump(*primitives: Primitive | str) -> None:
    """The outputs of the ``primitives`` may jump as a float input varies."""
    _set_flag("jump", primitives)


def deflinear(*primitives: Primitive | str) -> None:
    """The ``primitives`` act on Taylor coefficients one order at a time."""
    _set_flag("linear", primitives)


def defpartners(first: Primitive | str, second: Primitive | str, joint: Callable) -> None:
    """``first(u)`` and ``second(u)`` are computed together by ``joint(x, mode)`` (``mode``
    an :class:`Arithmetic`), which returns them in that order (each exactly as the
    primitive's own rule would in that mode)."""
    first, second = resolve(first), resolve(second)
    _entry_for_update(first).partner = (second, joint, 0)
    _entry_for_update(second).partner = (first, joint, 1)


def defbackward(*primitives: Primitive | str):
    """Decorator: ``rule(eqn, invals, outvals, mode) -> new invals`` is the backward
    (projection) rule of the ``primitives``, what the forward-backward contractors of
    :mod:`ivjax.contractor` use. ``invals`` are enclosures of the inputs (intervals, points,
    uncertain booleans/integers, as :mod:`ivjax.lift` holds them), ``outvals`` contracted
    enclosures of the outputs, ``mode`` the :class:`Arithmetic` of the contraction. The
    rule returns one entry per input: an :class:`~ivjax.Interval` enclosing every value of
    that input, within its enclosure, for which some choice of the other inputs within
    theirs gives outputs within ``outvals`` (rounding included; it may have the outputs'
    broadcast shape, and need not be intersected with the input), or ``None`` for no
    contraction. A primitive without one contracts nothing."""
    return _rule_decorator("backward", primitives)


def sub_jaxpr(eqn):
    """``(jaxpr, consts)`` of the sub-jaxpr a call primitive's equation calls."""
    inner = eqn.params.get("jaxpr", eqn.params.get("call_jaxpr", eqn.params.get("fun_jaxpr")))
    return getattr(inner, "jaxpr", inner), getattr(inner, "consts", ())


#: the primitives that call a sub-jaxpr, inlined by both interpreters
CALLS = jax_primitives(
    "jit_p",
    "pjit_p",
    "closed_call_p",
    "core_call_p",
    "remat_p",
    "custom_jvp_call_p",
    "custom_vjp_call_p",
    "custom_vjp_call_jaxpr_p",
)
defcall(*CALLS)
defcontrol(*jax_primitives("cond_p", "while_p", "scan_p"))
