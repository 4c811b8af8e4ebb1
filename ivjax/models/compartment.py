r"""Two-compartment model: a small, fast system for examples and tests.

``x1' = -(p0 + p2) x1``, ``x2' = p0 x1 - p1 x2``: transfer from compartment 1 to 2 at rate
``p0``, elimination from 2 at rate ``p1`` and (three-parameter version) from 1 at rate
``p2``; both compartments measured. The classic test case of bounded-error parameter
estimation (Walter & Pronzato).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..interval import Interval
from ._simulate import bounded_noise, rk4_trajectory

__all__ = ["rhs", "rhs3", "P_TRUE", "P3_TRUE", "X0_TRUE", "simulate"]

P_TRUE = np.array([0.6, 0.15])
P3_TRUE = np.array([0.6, 0.15, 0.1])
X0_TRUE = np.array([1.0, 0.0])


def rhs(x, p):
    """Two parameters ``p = (p0, p1)``."""
    return jnp.stack([-p[0] * x[0], p[0] * x[0] - p[1] * x[1]])


def rhs3(x, p):
    """Three parameters ``p = (p0, p1, p2)``."""
    return jnp.stack([-(p[0] + p[2]) * x[0], p[0] * x[0] - p[1] * x[1]])


def simulate(p=P_TRUE, n: int = 10, t_end: float = 5.0, noise: float = 0.01, seed: int = 0):
    """Measurements of both states at ``n`` times in ``(0, t_end]`` with uniform noise in
    ``[-noise, noise]``. Returns ``dict(t, x_true (n+1, 2) on [0, t], y (n, 2), e)``."""
    p = np.asarray(p, dtype=np.float64)
    f = rhs if p.size == 2 else rhs3
    grid = np.linspace(0.0, t_end, n + 1)
    traj = rk4_trajectory(lambda x: f(x, p), X0_TRUE, grid)
    e = Interval(np.full(2, -noise), np.full(2, noise))
    y = traj[1:] + bounded_noise(traj[1:].shape, -noise, noise, seed)
    return {"t0": 0.0, "t": grid[1:], "grid": grid, "x_true": traj, "y": y, "e": e}
