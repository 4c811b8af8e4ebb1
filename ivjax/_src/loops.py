"""Loop carries that ``vmap`` batches in one pass (the integrator's trace time).

``vmap`` of a ``while_loop`` or ``scan`` finds which carry entries are batched by a
fixpoint: it batches the loop body once, and again each time a carry entry that
started unbatched (a counter, a zero series, an empty tube) comes out batched; a
``while_loop`` then batches its body once more with the final axes. Loops nested
inside such a body are re-batched in every pass, so the passes multiply with the
depth: the validated integrator (outputs ⊃ step control ⊃ a priori test and Taylor
orders) spent 8.5 of its 10.6 s of profiled tracing in these passes. A carry whose
entries all depend on a batched value reaches the fixpoint at once, and the final
pass of a ``while_loop`` then has the same key as the first (JAX caches it).

Every loop of the kernels goes through :func:`batched_while_loop`,
:func:`batched_scan` or :func:`batched_fori_loop`, which apply :func:`batched_like`
to the carry: a new loop cannot forget it (``tests/test_structure.py`` checks that no
other module calls ``lax``'s loops).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import custom_batching, lax

__all__ = [
    "batched_like",
    "batched_while_loop",
    "batched_scan",
    "batched_fori_loop",
    "update_row",
    "read_row",
    "read_window",
]


def batched_like(tree, ref):
    """``tree`` with every leaf made data-dependent on ``ref`` (values unchanged).

    Under ``vmap`` with ``ref`` batched every leaf comes out batched; outside ``vmap``
    it is the identity. The dependency is ``select(r == r, a, a)``, which XLA folds
    away (``r`` is an element of ``ref``; a NaN ``r`` selects the same ``a``).
    """
    r = jnp.ravel(ref)[0]
    same = r == r

    def tie(a):
        a = jnp.asarray(a)
        return lax.select(jnp.broadcast_to(same, a.shape), a, a)

    return jax.tree_util.tree_map(tie, tree)


def batched_while_loop(cond, body, init, *, like):
    """``lax.while_loop(cond, body, init)`` with the carry batched like ``like``."""
    return lax.while_loop(cond, body, batched_like(init, like))


def batched_scan(body, init, xs, *, like):
    """``lax.scan(body, init, xs)`` with the carry batched like ``like``."""
    return lax.scan(body, batched_like(init, like), xs)


def batched_fori_loop(lower: int, upper: int, body, init, *, like):
    """``lax.fori_loop(lower, upper, body, init)`` with the carry batched like ``like``."""
    return lax.fori_loop(lower, upper, body, batched_like(init, like))


# --- row reads and writes that stay slices under vmap --------------------------------------
#
# ``vmap`` turns ``dynamic_update_slice`` into a scatter and ``dynamic_slice`` into a
# gather, even when the index is not batched; XLA CPU expands every scatter into a while
# loop of its own (the Taylor interpreter writes one coefficient row per series per
# order: ~80 scatters in a small integrator, each a loop to compile). These versions
# keep an unbatched index a slice: the batching rule moves the row axis one place to
# the right (the batch axis goes first) and calls the same function for that axis, so
# nested ``vmap`` s stay slices too. A batched index falls back to JAX's own rule.


# The row indices are in range by construction (``0 <= i <= rows - size``): JAX's wrapping
# of negative indices would add a comparison and a select per index to the program.


def _write(S, v, i, axis):
    # literal zeros for the other axes: no equation each (the index is the only traced one)
    start = [np.int32(0)] * S.ndim
    start[axis] = i
    return lax.dynamic_update_slice(S, lax.expand_dims(v, (axis,)), start, allow_negative_indices=False)


def _read(S, i, axis):
    return lax.squeeze(_slice(S, i, axis, 1), (axis,))


def _slice(S, i, axis, size):
    return lax.dynamic_slice_in_dim(S, i, size, axis, allow_negative_indices=False)


@functools.cache
def _row_op(op, axis: int, *static):
    """``op(S, *values, i, axis, *static)`` (``_write``, ``_read`` or ``_slice``) as a
    ``custom_vmap`` whose rule puts the batch axis first and calls the same op for row
    axis ``axis + 1``."""

    @custom_batching.custom_vmap
    def fn(S, *rest):
        return op(S, *rest, axis, *static)

    @fn.def_vmap
    def rule(axis_size, in_batched, S, *rest):
        *vals, i = rest
        args = [_batch(a, b, axis_size) for a, b in zip((S, *vals), in_batched)]
        if in_batched[-1]:  # a batched index: JAX's own rule
            return jax.vmap(lambda *a: op(*a, axis, *static))(*args, i), True
        return _row_op(op, axis + 1, *static)(*args, i), True

    return fn


def _batch(a, batched: bool, size: int):
    return a if batched else jnp.broadcast_to(a, (size,) + jnp.shape(a))


def _index(i):
    """The row index as one int32 scalar (a Python int as a literal)."""
    return np.int32(i) if isinstance(i, int) else jnp.asarray(i, jnp.int32)


def update_row(S, v, i):
    """``S`` with row ``i`` (leading axis) replaced by ``v``; a slice update under ``vmap``."""
    v = v if jnp.shape(v) == S.shape[1:] else jnp.broadcast_to(v, S.shape[1:])
    return _row_op(_write, 0)(S, v if jnp.result_type(v) == S.dtype else v.astype(S.dtype), _index(i))


def read_row(S, i):
    """Row ``i`` (leading axis) of ``S``; a slice under ``vmap``."""
    return _row_op(_read, 0)(S, _index(i))


def read_window(S, i, size: int):
    """Rows ``i .. i + size - 1`` (leading axis) of ``S``; a slice under ``vmap``."""
    return _row_op(_slice, 0, size)(S, _index(i))
