"""The values of the interval interpreter besides intervals: points, and the uncertain
booleans and integers that comparisons and branch indices give (DESIGN §3).

Inside :mod:`ivjax.lift`'s interpreter a variable holds a *point* (a plain array: exact,
from the caller, a literal or a structural operation on points), an
:class:`~ivjax.Interval`, a :class:`BoolInterval` (``certain`` ⇒ true, ``possible`` ⇐
true) or an :class:`IntInterval` (``[lo, hi]``). All are pytrees, so interpreted
functions stay ``jit``/``vmap``-able.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .interval import Interval, as_interval

__all__ = ["BoolInterval", "IntInterval", "UNCERTAIN", "is_point", "is_float_dtype", "to_interval", "bounds_apply"]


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


UNCERTAIN = (Interval, BoolInterval, IntInterval)


def is_point(v) -> bool:
    return not isinstance(v, UNCERTAIN)


def is_float_dtype(dt) -> bool:
    return jnp.issubdtype(dt, jnp.floating)


def to_interval(v) -> Interval:
    if isinstance(v, Interval):
        return v
    if isinstance(v, (BoolInterval, IntInterval)):
        return Interval._raw(
            jnp.asarray(v.lo if isinstance(v, IntInterval) else v.certain, jnp.float64),
            jnp.asarray(v.hi if isinstance(v, IntInterval) else v.possible, jnp.float64),
        )
    return as_interval(v)


def bounds_apply(fn, v):
    """Apply an exact, monotone (order-preserving) map to both bounds."""
    if isinstance(v, Interval):
        return Interval._raw(fn(v.lo), fn(v.hi))
    if isinstance(v, IntInterval):
        return IntInterval(fn(v.lo), fn(v.hi))
    if isinstance(v, BoolInterval):
        return BoolInterval(fn(v.certain), fn(v.possible))
    return fn(v)
