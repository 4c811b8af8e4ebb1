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
from jax import lax
from jax.extend import core
from jax.interpreters import ad, batching, mlir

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
    if np.size(ref) == 0:  # an empty operand (a level of no boxes): no element to tie to
        return tree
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
# keep an unbatched index a slice. Each is a primitive of ivjax's own (one rule table
# entry per op, as jet registers its rules): its batching rule moves the batch axis first
# and binds the same primitive for the row axis one place to the right, so nested
# ``vmap`` s stay slices too; a batched index falls back to JAX's own rule. A primitive
# binds in one step where a ``custom_vmap`` traced a jaxpr of its function at every call
# (a tenth of the flight filter kernel's trace time, ~470 calls).


# The row indices are in range by construction (``0 <= i <= rows - size``): JAX's wrapping
# of negative indices would add a comparison and a select per index to the program.


def _write(S, v, i, *, axis):
    # literal zeros for the other axes: no equation each (the index is the only traced one)
    start = [np.int32(0)] * S.ndim
    start[axis] = i
    return lax.dynamic_update_slice(S, lax.expand_dims(v, (axis,)), start, allow_negative_indices=False)


def _read(S, i, *, axis):
    return lax.squeeze(_slice(S, i, axis=axis, size=1), (axis,))


def _slice(S, i, *, axis, size):
    return lax.dynamic_slice_in_dim(S, i, size, axis, allow_negative_indices=False)


def _write_shape(S, v, i, *, axis):
    return S


def _read_shape(S, i, *, axis):
    return jax.core.ShapedArray(S.shape[:axis] + S.shape[axis + 1 :], S.dtype)


def _slice_shape(S, i, *, axis, size):
    return jax.core.ShapedArray(S.shape[:axis] + (size,) + S.shape[axis + 1 :], S.dtype)


def _row_primitive(name: str, op, shape_rule):
    """The primitive ``name`` computing ``op(S, *values, i, axis=..., **static)``."""
    prim = core.Primitive(name)
    prim.def_impl(op)
    prim.def_abstract_eval(shape_rule)
    mlir.register_lowering(prim, mlir.lower_fun(op, multiple_results=False))

    def rule(args, dims, *, axis, **static):
        *arrays, i = args
        *array_dims, index_dim = dims
        if index_dim is not None:  # a batched index: JAX's own rule
            fn = functools.partial(op, axis=axis, **static)
            return jax.vmap(fn, in_axes=(*array_dims, index_dim))(*arrays, i), 0
        size = next(a.shape[d] for a, d in zip(arrays, array_dims) if d is not None)
        arrays = [batching.bdim_at_front(a, d, size) for a, d in zip(arrays, array_dims)]
        return prim.bind(*arrays, i, axis=axis + 1, **static), 0

    def jvp(primals, tangents, **params):  # linear in the arrays, the index a constant
        *arrays, i = primals
        tangents = [ad.instantiate_zeros(t) for t in tangents[:-1]]
        return prim.bind(*arrays, i, **params), prim.bind(*tangents, i, **params)

    batching.primitive_batchers[prim] = rule
    ad.primitive_jvps[prim] = jvp
    return prim


write_row_p = _row_primitive("ivjax_write_row", _write, _write_shape)
read_row_p = _row_primitive("ivjax_read_row", _read, _read_shape)
read_window_p = _row_primitive("ivjax_read_window", _slice, _slice_shape)


# Transposes (reverse mode): a read's cotangent is written into zeros, a write's splits
# into the operand's (the row zeroed) and the row's (read back).


def _zeros_of(x):
    aval = x.aval if ad.is_undefined_primal(x) else jax.core.get_aval(x)
    return jnp.zeros(aval.shape, aval.dtype)


def _write_transpose(ct, S, v, i, *, axis):
    ct = ad.instantiate_zeros(ct)
    ct_S = write_row_p.bind(ct, _zeros_of(v), i, axis=axis) if ad.is_undefined_primal(S) else None
    ct_v = read_row_p.bind(ct, i, axis=axis) if ad.is_undefined_primal(v) else None
    return ct_S, ct_v, None


def _read_transpose(ct, S, i, *, axis):
    return write_row_p.bind(_zeros_of(S), ad.instantiate_zeros(ct), i, axis=axis), None


def _window_transpose(ct, S, i, *, axis, size):
    return lax.dynamic_update_slice_in_dim(_zeros_of(S), ad.instantiate_zeros(ct), i, axis), None


ad.primitive_transposes[write_row_p] = _write_transpose
ad.primitive_transposes[read_row_p] = _read_transpose
ad.primitive_transposes[read_window_p] = _window_transpose


def _index(i):
    """The row index as one int32 scalar (a Python int as a literal)."""
    if isinstance(i, (int, np.integer)):
        return np.int32(i)
    i = jnp.asarray(i)
    return i if i.dtype == np.int32 else lax.convert_element_type(i, np.int32)


def update_row(S, v, i):
    """``S`` with row ``i`` (leading axis) replaced by ``v``; a slice update under ``vmap``."""
    v = v if jnp.shape(v) == S.shape[1:] else jnp.broadcast_to(v, S.shape[1:])
    v = v if jnp.result_type(v) == S.dtype else v.astype(S.dtype)
    return write_row_p.bind(S, jnp.asarray(v), _index(i), axis=0)


def read_row(S, i):
    """Row ``i`` (leading axis) of ``S``; a slice under ``vmap``."""
    return read_row_p.bind(S, _index(i), axis=0)


def read_window(S, i, size: int):
    """Rows ``i .. i + size - 1`` (leading axis) of ``S``; a slice under ``vmap``."""
    return read_window_p.bind(S, _index(i), axis=0, size=int(size))
