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
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["batched_like"]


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
