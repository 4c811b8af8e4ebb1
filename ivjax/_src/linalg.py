"""Interval linear algebra for the Lohner step: products and a verified inverse.

``matmul`` encloses ``A @ B`` for interval (or point) matrices with one
rigorous sum per entry (:func:`ivjax.interval.interval_sum`). ``verified_inverse``
encloses the inverse of a *point* matrix ``A`` (DESIGN §5: a floating inverse
is not enough): with ``R ≈ A^{-1}`` and ``E = I - R A`` computed in interval
arithmetic, if ``‖E‖∞ <= β < 1`` then ``A^{-1} = (I - E)^{-1} R`` and
``‖A^{-1} - R‖∞ <= β ‖R‖∞ / (1 - β)``, so ``R ± δ`` (every entry) encloses
``A^{-1}``. When the test fails (``β >= 1``: ``A`` numerically singular) the
result is the whole line, which keeps every later enclosure valid.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import interval as ivm
from .interval import Interval, as_interval, interval_sum
from .rounding import INF, up

__all__ = ["matmul", "matvec", "verified_inverse"]


def matmul(A, B) -> Interval:
    """Enclosure of ``A @ B`` for ``(m, k)`` and ``(k, n)`` interval/point matrices."""
    A, B = as_interval(A), as_interval(B)
    prod = ivm.mul_fast(Interval._raw(A.lo[:, :, None], A.hi[:, :, None]), Interval._raw(B.lo[None], B.hi[None]))
    return interval_sum(prod, (1,))


def matvec(A, x) -> Interval:
    """Enclosure of ``A @ x`` for an ``(m, n)`` matrix and an ``(n,)`` vector."""
    A, x = as_interval(A), as_interval(x)
    return interval_sum(ivm.mul_fast(A, Interval._raw(x.lo[None, :], x.hi[None, :])), (1,))


def _norm_inf_upper(M: Interval) -> jnp.ndarray:
    mag = ivm.mig_mag_bounds(M.lo, M.hi)[1]
    rows = interval_sum(Interval._raw(mag, mag), (1,)).hi
    return jnp.max(rows)


def verified_inverse(A: jnp.ndarray) -> Interval:
    """Rigorous enclosure of ``A^{-1}`` for a point matrix ``A`` ``(n, n)``."""
    n = A.shape[0]
    R = jnp.linalg.inv(A)
    # an exactly singular A gives inf/NaN entries: no proof, the whole line (not an error,
    # so that the caller's kernel keeps running; the test below fails for it)
    finite = jnp.all(jnp.isfinite(R))
    R = jnp.where(finite, R, 0.0)
    Ri = Interval._raw(R, R)
    E = ivm.sub(jnp.eye(n), matmul(Ri, A))
    beta = _norm_inf_upper(E)
    rn = _norm_inf_upper(Ri)
    ok = finite & (beta < 1.0)
    delta = up(up(beta * rn) / jnp.where(ok, 1.0 - beta, 1.0) * (1.0 + 2.0**-50))
    enc = ivm.add(Ri, Interval._raw(-delta * jnp.ones((n, n)), delta * jnp.ones((n, n))))
    return Interval._raw(jnp.where(ok, enc.lo, -INF), jnp.where(ok, enc.hi, INF))
