"""High-accuracy point simulation for generating synthetic measurements."""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax


@functools.partial(jax.jit, static_argnums=(0, 4))
def _rk4(f, x0, t, u, substeps):
    def interval(x, j):
        h = (t[j + 1] - t[j]) / substeps

        def step(_, x):
            k1 = f(x, u[j])
            k2 = f(x + 0.5 * h * k1, u[j])
            k3 = f(x + 0.5 * h * k2, u[j])
            k4 = f(x + h * k3, u[j])
            return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)

        x = lax.fori_loop(0, substeps, step, x)
        return x, x

    _, xs = lax.scan(interval, x0, jnp.arange(t.shape[0] - 1))
    return jnp.concatenate([x0[None], xs])


def rk4_trajectory(f: Callable, x0, t, *, u=None, substeps: int = 200) -> np.ndarray:
    """Classical RK4 in float64 with ``substeps`` steps per interval of ``t``.

    ``f(x, u_j)`` with ``u`` one row per interval (``u=None``: ``f(x, None)`` is not
    called with inputs; pass a function of ``x`` alone). Returns ``(T, n)``. With 200
    sub-steps per 0.02 s interval on the flight model the global error is about 1e-13,
    far below any measurement bound: this is the "true" trajectory of the examples.
    """
    t = jnp.asarray(t, jnp.float64)
    if u is None:
        g = _drop_input(f)
        u = jnp.zeros((t.shape[0] - 1, 0))
    else:
        g = f
    return np.asarray(_rk4(g, jnp.asarray(x0, jnp.float64), t, jnp.asarray(u, jnp.float64), int(substeps)))


@functools.cache
def _drop_input(f):
    return lambda x, _u: f(x)


def bounded_noise(shape, lo, hi, seed: int) -> np.ndarray:
    """Uniform noise inside the error box ``[lo, hi]`` (broadcast over ``shape``), fixed seed."""
    rng = np.random.default_rng(seed)
    lo, hi = np.broadcast_to(lo, shape), np.broadcast_to(hi, shape)
    return lo + (hi - lo) * rng.uniform(size=shape)
