"""Helpers shared by the test modules (``tests/`` is on ``sys.path`` under pytest)."""

import functools

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
from jax.experimental import jet


def jet_coefficients(f, x0, order):
    """Point reference: the normalised ODE Taylor coefficients ``x[1..order]`` of
    ``x' = f(x)`` at ``x0`` by ``jax.experimental.jet`` (float64, no intervals)."""
    cs = [f(x0)]
    for k in range(1, order):
        _, ys = jet.jet(f, (x0,), (cs,), factorial_scaled=False)
        cs.append(ys[k - 1] / (k + 1))
    return jnp.stack(cs)


@functools.cache
def _jet_kernel(f, order):
    return jax.jit(jax.vmap(lambda x0: jet_coefficients(f, x0, order)))


def jet_references(f, points, order):
    """:func:`jet_coefficients` at each row of ``points`` ``(k, n)``, as ``(k, order, n)``:
    one compiled call (per ``f``, ``order`` and ``k``) instead of ``jet`` run eagerly,
    primitive by primitive, at each point (about a second a point for a small model)."""
    return np.asarray(_jet_kernel(f, order)(jnp.asarray(points, jnp.float64)))


def mp_solution(f_mp, x0, times):
    """High-precision point reference: ``x(t)`` of ``x' = f_mp(x)`` from ``x0`` at each of
    ``times`` ``(T,)``, as doubles ``(T, n)``, by mpmath's Taylor ODE solver (``f_mp``
    written with mpmath functions; one solve for all the times). Solved to 20 digits and
    rounded to doubles: five digits beyond a double, so the same doubles as at 30 digits
    (checked on the suite's systems) in under half the time. A reference rounded to
    nearest lies in a box with double bounds iff the exact point does, unless the box
    misses it by less than half an ulp."""
    with mpmath.workdps(20):
        sol = mpmath.odefun(lambda t, y: f_mp(y), 0, [mpmath.mpf(float(v)) for v in x0])
        return np.array([[float(v) for v in sol(mpmath.mpf(float(t)))] for t in times])


def mp_solve(f_mp, x0, t_end):
    """:func:`mp_solution` at the one time ``t_end``, as a list of doubles."""
    return list(mp_solution(f_mp, x0, [t_end])[0])


def sample_corners(lo, hi, n_inner=3, seed=0):
    """The corners of the box ``[lo, hi]``, ``n_inner`` random points of it and its centre."""
    lo, hi = np.asarray(lo), np.asarray(hi)
    d = lo.shape[0]
    corners = [lo + (hi - lo) * np.array([(k >> i) & 1 for i in range(d)]) for k in range(2**d)]
    inner = list(np.random.default_rng(seed).uniform(lo, hi, (n_inner, d)))
    return corners + inner + [(lo + hi) / 2]


def check_contains(res, pts_at_end, k=-1):
    """Every point lies in the result's box at output ``k``."""
    lo, hi = np.asarray(res.boxes.lo)[k], np.asarray(res.boxes.hi)[k]
    for p in pts_at_end:
        assert np.all(lo <= p) and np.all(p <= hi), (lo, hi, p)
