"""A one-state model for the sweep example: ``x' = -p0 x + p1``."""

import jax.numpy as jnp


def rhs(x, p):
    return jnp.stack([-p[0] * x[0] + p[1]])
