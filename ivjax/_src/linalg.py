"""Interval linear algebra for the Lohner step: products and a verified inverse.

``matmul`` encloses ``A @ B`` for interval (or point) matrices with one
rigorous sum per entry (:func:`ivjax.interval.interval_sum`). ``verified_inverse``
encloses the inverse of a *point* matrix ``A`` (DESIGN §5: a floating inverse
is not enough): with ``R ≈ A^{-1}`` and ``E = I - R A`` computed in interval
arithmetic, if ``‖E‖∞ <= β < 1`` then ``A^{-1} = (I - E)^{-1} R`` and
``‖A^{-1} - R‖∞ <= β ‖R‖∞ / (1 - β)``, so ``R ± δ`` (every entry) encloses
``A^{-1}``. When the test fails (``β >= 1``: ``A`` numerically singular) the
result is the whole line, which keeps every later enclosure valid.

The floating-point factorisations the Lohner step needs (the orthogonal factor of a
QR decomposition, an approximate inverse) are written here in ``jax.numpy``
(:func:`householder_q`, :func:`approximate_inverse`) rather than taken from
``jnp.linalg``: neither needs to be exact (the inverse is verified afterwards, and
any nonsingular ``Q`` is a valid coordinate system), and LAPACK's batched kernels in
jaxlib split a large batch over XLA's intra-op thread pool and wait for the parts
from inside that pool. With two host devices, each device's QR then blocked one of
the two pool threads, waiting for work that no free thread could run: the
validated integrator hung at 2048 boxes per device (native stacks:
``jax::ParallelBatchMap`` in ``lapack_dgeqrf_ffi`` on both pool threads). Written
as elementwise array code they also vectorise across the batch.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import interval as ivm
from .cache import compiled_when_eager
from .interval import (
    Interval,
    as_interval,
    compiled_on_intervals,
    interval_sum,
    interval_sum_bulk,
    magnitude_sum_upper,
)
from .loops import batched_fori_loop, read_row
from .rounding import INF, down_finite, select, up, up_finite

__all__ = [
    "matmul",
    "matvec",
    "verified_inverse",
    # not exported: the integrator kernels' parts matmul_bulk, matvec_bulk,
    # verified_inverse_parts, inverse_product, householder_q and approximate_inverse (the
    # package and its tests import them from ivjax._src.linalg)
]


@compiled_on_intervals(2)
def matmul(A, B) -> Interval:
    """Enclosure of ``A @ B`` for ``(m, k)`` and ``(k, n)`` interval/point matrices."""
    A, B = as_interval(A), as_interval(B)
    prod = ivm.mul_fast(Interval._raw(A.lo[:, :, None], A.hi[:, :, None]), Interval._raw(B.lo[None], B.hi[None]))
    return interval_sum(prod, (1,))


@compiled_on_intervals(2)
def matvec(A, x) -> Interval:
    """Enclosure of ``A @ x`` for an ``(m, n)`` matrix and an ``(n,)`` vector."""
    A, x = as_interval(A), as_interval(x)
    return interval_sum(ivm.mul_fast(A, Interval._raw(x.lo[None, :], x.hi[None, :])), (1,))


# --- bulk products, for the Lohner step's finite operands -----------------------------
#
# A point matrix of the Lohner algebra (``A``, ``Q``, ``C = mid([S] C)``) is exact: a
# product with it needs two floating products per element, not four, and a product of two
# points one. These use the bulk kernels of ``ivjax.interval`` (no IEEE 1788 special
# cases): a non-finite operand gives a non-finite or NaN result, which the integrator's
# step rejects (it proves nothing from a box that is not finite).


def _product_bulk(a, b) -> Interval:
    """Elementwise ``a * b`` of finite operands, each an :class:`Interval` or a point array."""
    if isinstance(a, Interval) and isinstance(b, Interval):
        return ivm.mul_bulk(a, b)
    if isinstance(a, Interval) or isinstance(b, Interval):
        x, c = (a, b) if isinstance(a, Interval) else (b, a)
        return ivm.scale_bulk(x, c)
    p = a * b
    return Interval._raw(down_finite(p), up_finite(p))


def _expand(a, index) -> Interval | jnp.ndarray:
    return Interval._raw(a.lo[index], a.hi[index]) if isinstance(a, Interval) else a[index]


def matmul_bulk(A, B, one_reduction: bool = False) -> Interval:
    """``A @ B`` like :func:`matmul` for finite operands; a point operand (array) is exact
    and costs half the products. ``one_reduction``: as for
    :func:`ivjax._src.interval.interval_sum_bulk` (what the unrolled integrator uses)."""
    prod = _product_bulk(_expand(A, (slice(None), slice(None), None)), _expand(B, (None,)))
    return interval_sum_bulk(prod, (1,), one_reduction)


def matvec_bulk(A, x, one_reduction: bool = False) -> Interval:
    """``A @ x`` like :func:`matvec` for finite operands (point operands and
    ``one_reduction`` as in :func:`matmul_bulk`)."""
    return interval_sum_bulk(_product_bulk(A, _expand(x, (None, slice(None)))), (1,), one_reduction)


def _norm_inf_upper(M: Interval) -> jnp.ndarray:
    return jnp.max(magnitude_sum_upper(ivm.mig_mag_bounds(M.lo, M.hi)[1], (1,)))


@compiled_when_eager
def householder_q(M: jnp.ndarray) -> jnp.ndarray:
    """The orthogonal factor ``Q`` of ``M = Q R`` (``(n, n)``, floating point).

    Householder reflections ``H_k = I - 2 v v^T / (v^T v)``, ``v = x - α e_k`` with
    ``x`` the part of column ``k`` on and below the diagonal and
    ``α = -sign(x_k) ‖x‖`` (no cancellation in ``x_k - α``); ``Q = H_0 ⋯ H_{n-2}``
    is orthogonal to rounding error whatever the conditioning of ``M``. A zero
    column gives ``H_k = I``. One loop over the columns (one copy of the body in the
    compiled program, whatever ``n``).
    """
    n = M.shape[0]
    rows = jnp.arange(n)

    def body(k, RQ):
        R, Q = RQ
        x = select(rows >= k, read_row(R.T, k), 0.0)
        # H only depends on the direction of v: scale the column by a power of two (exact)
        # so that its squares neither overflow nor flush to zero
        x = jnp.ldexp(x, -jnp.frexp(jnp.max(jnp.abs(x)))[1])
        norm = jnp.sqrt(jnp.sum(x * x))
        alpha = select(jnp.sum(select(rows == k, x, 0.0)) >= 0, -norm, norm)
        v = x - select(rows == k, alpha, 0.0)
        vv = jnp.sum(v * v)
        w = v * select(vv > 0, 2.0 / select(vv > 0, vv, 1.0), 0.0)  # H = I - w v^T
        # products as elementwise sums, not dots: no library kernel inside the batch
        R = R - w[:, None] * jnp.sum(v[:, None] * R, axis=0)[None, :]
        Q = Q - jnp.sum(Q * v[None, :], axis=1)[:, None] * w[None, :]
        return R, Q

    return batched_fori_loop(0, n - 1, body, (M, jnp.eye(n, dtype=M.dtype)), like=M)[1]


@compiled_when_eager
def approximate_inverse(A: jnp.ndarray) -> jnp.ndarray:
    """``≈ A^{-1}`` for ``A`` ``(n, n)`` by Gauss–Jordan elimination with partial pivoting.

    Floating point (:func:`verified_inverse` proves how close it is). Rows are swapped
    by one-hot selections, not by indexing with the pivot, so that under ``vmap`` it
    stays elementwise code. A singular ``A`` gives non-finite entries. One loop over
    the columns.
    """
    n = A.shape[0]
    rows = jnp.arange(n)

    def body(k, M):
        col = read_row(M.T, k)
        p = jnp.argmax(select(rows >= k, jnp.abs(col), -1.0))
        at_p, at_k = (rows == p)[:, None], (rows == k)[:, None]
        row_p = jnp.sum(select(at_p, M, 0.0), axis=0)
        pivot_row = row_p / jnp.sum(select(rows == p, col, 0.0))
        # swap rows k and p; row k's multiplier then sits at row p
        M = select(at_p, read_row(M, k)[None, :], M)
        factor = select(rows == p, jnp.sum(select(rows == k, col, 0.0)), col)
        M = M - factor[:, None] * pivot_row[None, :]
        return select(at_k, pivot_row[None, :], M)

    M0 = jnp.concatenate([A, jnp.eye(n, dtype=A.dtype)], axis=1)
    return batched_fori_loop(0, n, body, M0, like=A)[:, n:]


@compiled_when_eager
def verified_inverse(A: jnp.ndarray, approx: jnp.ndarray | None = None) -> Interval:
    """Rigorous enclosure of ``A^{-1}`` for a point matrix ``A`` ``(n, n)``.

    ``approx`` is an approximate inverse to verify (e.g. ``Q^T`` for an orthogonal
    ``Q``); by default :func:`approximate_inverse`. Only its quality matters, not its
    correctness: the enclosure is proved around whatever is given.
    """
    R, delta = verified_inverse_parts(A, approx)
    n = A.shape[0]
    enc = ivm.add(Interval._raw(R, R), Interval._raw(-delta * jnp.ones((n, n)), delta * jnp.ones((n, n))))
    ok = jnp.isfinite(delta)
    return Interval._raw(select(ok, enc.lo, -INF), select(ok, enc.hi, INF))


@compiled_when_eager
def verified_inverse_parts(A: jnp.ndarray, approx: jnp.ndarray | None = None, one_reduction: bool = False):
    """``(R, δ)`` with ``|A^{-1} - R| <= δ`` entrywise (real arithmetic): the midpoint and
    radius of :func:`verified_inverse`'s enclosure, ``δ = inf`` where nothing is proved.

    A product with the inverse then costs a point product and one magnitude sum
    (:func:`inverse_product`) instead of an interval product.
    """
    n = A.shape[0]
    R = approximate_inverse(A) if approx is None else approx
    # an exactly singular A gives inf/NaN entries: no proof, the whole line (not an error,
    # so that the caller's kernel keeps running; the test below fails for it)
    finite = jnp.all(jnp.isfinite(R)) & jnp.all(jnp.isfinite(A))
    R, A = select(finite, R, 0.0), select(finite, A, 0.0)
    Ri = Interval._raw(R, R)
    E = ivm.sub(jnp.eye(n), matmul_bulk(R, A, one_reduction))  # finite point operands: one product each
    beta = _norm_inf_upper(E)
    rn = _norm_inf_upper(Ri)
    ok = finite & (beta < 1.0)
    delta = up(up(beta * rn) / select(ok, 1.0 - beta, 1.0) * (1.0 + 2.0**-50))
    return R, select(ok, delta, INF)


@compiled_when_eager
def inverse_product(R: jnp.ndarray, delta, M: Interval, one_reduction: bool = False) -> Interval:
    r"""An enclosure of ``{X Y : |X - R| <= δ, Y ∈ [M]}`` (``M`` a matrix or a vector), finite operands.

    ``X Y = R Y + (X - R) Y`` and ``|((X - R) Y)_{ij}| <= δ Σ_k |Y_{kj}| <= δ Σ_k mag([M]_{kj})``:
    the point product :func:`matmul_bulk` (two floating products per term) plus a
    radius per column, rounded up. A non-finite ``δ`` gives a non-finite result.
    """
    vector = M.ndim == 1
    M2 = Interval._raw(M.lo[:, None], M.hi[:, None]) if vector else M
    RM = matmul_bulk(R, M2, one_reduction)
    e = up(delta * magnitude_sum_upper(ivm.mig_mag_bounds(M2.lo, M2.hi)[1], (0,)))[None, :]
    out = ivm.add_bulk(RM, Interval._raw(-e, e))
    return Interval._raw(out.lo[:, 0], out.hi[:, 0]) if vector else out
