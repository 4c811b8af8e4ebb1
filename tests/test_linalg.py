"""Interval linear algebra and the rigorous sum against exact rational results."""

from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ivjax as iv
from ivjax import Interval
from ivjax._src.interval import interval_sum_bulk
from ivjax._src.linalg import (
    approximate_inverse,
    householder_q,
    inverse_product,
    matmul_bulk,
    matvec_bulk,
    verified_inverse_parts,
)
from ivjax.interval import interval_sum
from ivjax.linalg import matmul, matvec, verified_inverse


def encloses_exact(enc: Interval, exact):
    """Every entry of ``exact`` (Fractions) lies in ``enc``, compared exactly."""
    lo, hi = np.asarray(enc.lo), np.asarray(enc.hi)
    for idx in np.ndindex(lo.shape):
        assert Fraction(float(lo[idx])) <= exact[idx] <= Fraction(float(hi[idx])), (idx, lo[idx], hi[idx])


def fractions(a):
    return np.vectorize(lambda v: Fraction(float(v)), otypes=[object])(np.asarray(a))


def test_matmul_of_small_integers_is_exact_and_of_decimals_encloses_the_rational_product():
    A = np.array([[1.0, 2.0, -3.0], [4.0, 0.5, 6.0]])
    B = np.array([[2.0, -1.0], [0.25, 3.0], [1.0, 1.0]])
    P = matmul(A, B)
    # products and sums of these dyadic numbers are exact in float64: the enclosure may
    # only widen by the summation error bound, a few ulps of sum(|a_ik b_kj|)
    encloses_exact(P, fractions(A) @ fractions(B))
    assert np.all(np.asarray(P.hi - P.lo) <= 1e-14 * (np.abs(A) @ np.abs(B)))
    # 0.1, 0.2, 0.3 are not representable: the exact rational product of the stored
    # floats must still be inside
    C = np.array([[0.1, 0.2], [0.3, -0.7]])
    encloses_exact(matmul(C, C), fractions(C) @ fractions(C))


def test_matmul_and_matvec_of_intervals_enclose_every_corner_product():
    A = Interval(np.array([[1.0, -2.0], [0.5, 3.0]]), np.array([[1.5, -1.0], [0.5, 4.0]]))
    x = Interval(np.array([-1.0, 2.0]), np.array([1.0, 2.5]))
    y = matvec(A, x)
    alo, ahi, xlo, xhi = (np.asarray(v) for v in (A.lo, A.hi, x.lo, x.hi))
    # exact hull of a row: each term a_ij x_j ranges over [min, max] of its corner products
    for i in range(2):
        corners = [
            [Fraction(float(a)) * Fraction(float(b)) for a in (alo[i, j], ahi[i, j]) for b in (xlo[j], xhi[j])]
            for j in range(2)
        ]
        lo, hi = sum(min(c) for c in corners), sum(max(c) for c in corners)
        assert Fraction(float(y.lo[i])) <= lo and hi <= Fraction(float(y.hi[i]))
        # tight: the interval sum adds at most its rounding bound
        assert float(y.lo[i]) >= float(lo) - 1e-13 and float(y.hi[i]) <= float(hi) + 1e-13
    M = matmul(A, Interval(x.lo[:, None], x.hi[:, None]))
    np.testing.assert_array_equal(np.asarray(M.lo)[:, 0], np.asarray(y.lo))
    np.testing.assert_array_equal(np.asarray(M.hi)[:, 0], np.asarray(y.hi))


def test_bulk_products_of_points_and_intervals_enclose_the_exact_products_and_equal_the_general_ones():
    """The Lohner step's products: a point operand is exact (two products per element, one
    for two points); each kind encloses the exact rational result of every corner and is
    within a few ulps of the general ``matmul`` / ``matvec``."""
    rng = np.random.default_rng(5)
    P = rng.normal(size=(4, 4)) * 10.0 ** rng.integers(-5, 5, (4, 4))
    Q = rng.normal(size=(4, 4))
    mid, rad = rng.normal(size=(4, 4)), np.abs(rng.normal(size=(4, 4))) * 1e-3
    X = Interval(mid - rad, mid + rad)
    x = Interval(mid[:, 0] - rad[:, 0], mid[:, 0] + rad[:, 0])
    for a, b in ((P, Q), (P, X), (X, Q), (X, X)):
        got, general = matmul_bulk(a, b), matmul(a, b)
        al, ah = (np.asarray(a.lo), np.asarray(a.hi)) if isinstance(a, Interval) else (a, a)
        bl, bh = (np.asarray(b.lo), np.asarray(b.hi)) if isinstance(b, Interval) else (b, b)
        for i, j in np.ndindex(4, 4):
            terms = [
                [Fraction(float(u)) * Fraction(float(v)) for u in (al[i, k], ah[i, k]) for v in (bl[k, j], bh[k, j])]
                for k in range(4)
            ]
            lo, hi = sum(min(t) for t in terms), sum(max(t) for t in terms)
            assert Fraction(float(got.lo[i, j])) <= lo and hi <= Fraction(float(got.hi[i, j]))
        scale = np.abs(np.asarray(general.lo)) + np.abs(np.asarray(general.hi))
        assert np.all(np.abs(np.asarray(got.lo) - np.asarray(general.lo)) <= 1e-14 * scale)
        assert np.all(np.abs(np.asarray(got.hi) - np.asarray(general.hi)) <= 1e-14 * scale)
    for a in (P, X):
        y = matvec_bulk(a, x)
        Y = matmul_bulk(a, Interval(x.lo[:, None], x.hi[:, None]))
        np.testing.assert_array_equal(np.asarray(y.lo), np.asarray(Y.lo)[:, 0])
        np.testing.assert_array_equal(np.asarray(y.hi), np.asarray(Y.hi)[:, 0])


def test_bulk_sum_encloses_the_exact_sum_and_is_as_tight_as_the_general_one_to_its_error_bound():
    rng = np.random.default_rng(4)
    for _ in range(5):
        # magnitudes from subnormal to huge, both signs, cancellation
        x = rng.uniform(-1, 1, 300) * 10.0 ** rng.integers(-310, 300, 300)
        x = np.concatenate([x, [1e300, -1e300, 5e-324, 0.1]])
        w = np.abs(x) * 2.0**-30
        lo, hi = x - w, x + w
        exact_lo, exact_hi = sum(Fraction(float(v)) for v in lo), sum(Fraction(float(v)) for v in hi)
        s, g = interval_sum_bulk(Interval(lo, hi), (0,)), interval_sum(Interval(lo, hi), (0,))
        assert Fraction(float(s.lo)) <= exact_lo and exact_hi <= Fraction(float(s.hi))
        # its one magnitude sum bounds both ends: within the larger of the two error bounds
        # of the general sum's ends (its one variadic reduction may add in another order,
        # so an end can also come out a little inside the general one's)
        err = 2 * 310 * 2.0**-53 * float(np.sum(np.maximum(np.abs(lo), np.abs(hi)))) + 1e-300
        assert abs(float(s.lo) - float(g.lo)) <= err and abs(float(s.hi) - float(g.hi)) <= err
    # one term, and a batch axis under jit
    one = interval_sum_bulk(Interval(np.array([[0.5]]), np.array([[0.75]])), (1,))
    assert float(one.lo[0]) == 0.5 and float(one.hi[0]) == 0.75
    X = jnp.asarray(rng.normal(size=(3, 7)))
    r = jax.jit(lambda a: interval_sum_bulk(Interval._raw(a, a), (1,)))(X)
    for i in range(3):
        exact = sum(Fraction(float(v)) for v in np.asarray(X[i]))
        assert Fraction(float(r.lo[i])) <= exact <= Fraction(float(r.hi[i]))


@pytest.mark.parametrize(
    "A, inverse",
    [
        ([[2.0, 1.0], [1.0, 1.0]], [[1, -1], [-1, 2]]),  # an exactly representable inverse
        ([[4.0, 1.0], [2.0, 3.0]], [[Fraction(3, 10), Fraction(-1, 10)], [Fraction(-1, 5), Fraction(2, 5)]]),
        ([[1.0, 0.5, 0.25], [0.5, 1.0, 0.5], [0.25, 0.5, 1.0]], None),  # a 3x3 by exact elimination
    ],
)
def test_verified_inverse_encloses_the_exact_rational_inverse_tightly(A, inverse):
    A = np.array(A)
    if inverse is None:
        inverse = _exact_inverse(fractions(A))
    inverse = np.array(inverse, dtype=object)
    enc = verified_inverse(jnp.asarray(A))
    encloses_exact(enc, np.vectorize(Fraction, otypes=[object])(inverse))
    # tight: a few tens of ulps of the inverse's norm (the bound is beta ||R|| / (1 - beta))
    norm = float(max(sum(abs(v) for v in row) for row in inverse))
    assert np.all(np.asarray(enc.hi - enc.lo) < 64 * 2.0**-52 * norm)
    # the same under jit (the test on ||I - RA|| is traced)
    enc_jit = jax.jit(verified_inverse)(jnp.asarray(A))
    np.testing.assert_array_equal(np.asarray(enc_jit.lo), np.asarray(enc.lo))


def _exact_inverse(A):
    n = A.shape[0]
    M = np.concatenate([A, np.eye(n, dtype=int).astype(object) * Fraction(1)], axis=1)
    for c in range(n):
        p = next(r for r in range(c, n) if M[r, c] != 0)  # exact arithmetic: any nonzero pivot
        M[[c, p]] = M[[p, c]]
        M[c] = M[c] / M[c, c]
        for r in range(n):
            if r != c:
                M[r] = M[r] - M[r, c] * M[c]
    return M[:, n:]


def test_inverse_parts_bound_the_exact_inverse_and_their_products_enclose_every_product_of_the_set():
    """``(R, δ)``: ``|A^{-1} - R| <= δ`` against the exact rational inverse, for an orthogonal
    ``A`` verified around ``A^T`` (the Lohner QR set) and a general one; ``inverse_product``
    encloses ``X Y`` for every ``X`` with ``|X - R| <= δ`` and ``Y`` in the interval
    operand: corners of both sets (``X = R ± δ`` entrywise, ``Y`` at its bounds), compared
    exactly. Under ``jit``, traced; a singular matrix gives ``δ = inf`` and a non-finite
    product (the step then rejects the set)."""
    rng = np.random.default_rng(11)
    Q = np.asarray(householder_q(jnp.asarray(rng.normal(size=(3, 3)))))
    for A, approx in ((Q, Q.T), (np.array([[4.0, 1.0, 0.5], [2.0, 3.0, 0.25], [0.1, 0.2, 5.0]]), None)):
        R, delta = jax.jit(verified_inverse_parts)(jnp.asarray(A), None if approx is None else jnp.asarray(approx))
        R, d = np.asarray(R), Fraction(float(delta))
        exact = _exact_inverse(fractions(A))
        assert all(abs(exact[idx] - Fraction(float(R[idx]))) <= d for idx in np.ndindex(R.shape))
        assert float(delta) < 1e-14 * max(1.0, np.abs(R).max())  # tight: rounding level
        Y = Interval(rng.uniform(-2, 1, (3, 2)), rng.uniform(1, 3, (3, 2)))
        y = Interval(np.asarray(Y.lo[:, 0]), np.asarray(Y.hi[:, 0]))
        P = jax.jit(inverse_product)(jnp.asarray(R), delta, Y)
        p = jax.jit(inverse_product)(jnp.asarray(R), delta, y)
        assert P.shape == (3, 2) and p.shape == (3,)
        lo, hi = np.asarray(P.lo), np.asarray(P.hi)
        for _ in range(40):
            sx = rng.choice([-1, 0, 1], size=(3, 3))
            X = fractions(R) + np.vectorize(lambda s: s * d, otypes=[object])(sx)
            Yc = np.where(rng.random((3, 2)) < 0.5, np.asarray(Y.lo), np.asarray(Y.hi))
            XY = X.dot(fractions(Yc))
            for idx in np.ndindex(XY.shape):
                assert Fraction(float(lo[idx])) <= XY[idx] <= Fraction(float(hi[idx])), idx
            xy = X.dot(fractions(Yc[:, 0]))
            for i in range(3):
                assert Fraction(float(p.lo[i])) <= xy[i] <= Fraction(float(p.hi[i])), i
    # n = 1: 1/3 is not a double, R ± δ still holds it
    R, delta = verified_inverse_parts(jnp.array([[3.0]]))
    assert abs(Fraction(1, 3) - Fraction(float(R[0, 0]))) <= Fraction(float(delta))
    p = inverse_product(R, delta, Interval(np.array([3.0]), np.array([6.0])))
    assert float(p.lo[0]) <= 1.0 and 2.0 <= float(p.hi[0]) and float(p.hi[0] - p.lo[0]) < 1.0 + 1e-14
    R, delta = verified_inverse_parts(jnp.array([[1.0, 2.0], [2.0, 4.0]]))
    assert float(delta) == np.inf
    P = inverse_product(R, delta, Interval(np.zeros((2, 2)) + 1.0, np.zeros((2, 2)) + 2.0))
    assert not np.any(np.isfinite(np.asarray(P.lo))) and not np.any(np.isfinite(np.asarray(P.hi)))


def test_verified_inverse_of_a_singular_matrix_is_the_whole_line():
    enc = verified_inverse(jnp.array([[1.0, 2.0], [2.0, 4.0]]))
    assert np.all(np.asarray(enc.lo) == -np.inf) and np.all(np.asarray(enc.hi) == np.inf)


def test_interval_sum_encloses_the_exact_sum_whatever_the_order():
    rng = np.random.default_rng(3)
    # terms of very different magnitudes and signs: a float sum in any order is wrong
    x = np.concatenate([rng.uniform(-1, 1, 500) * 10.0 ** rng.integers(-20, 20, 500), [1e20, -1e20, 0.1]])
    exact = sum(Fraction(float(v)) for v in x)
    for perm in (np.arange(x.size), rng.permutation(x.size), np.argsort(x)):
        s = interval_sum(Interval(x[perm], x[perm]), (0,))
        assert Fraction(float(s.lo)) <= exact <= Fraction(float(s.hi))
    # integers: the sum is exact, and the bound stays within the error of n terms
    k = np.arange(1.0, 1001.0)
    s = interval_sum(Interval(k, k), (0,))
    assert float(s.lo) <= 500500.0 <= float(s.hi) and float(s.hi - s.lo) <= 1000 * 2.0**-52 * 500500.0 * 2
    # an empty element makes the sum empty
    e = Interval._raw(jnp.array([0.0, jnp.inf]), jnp.array([1.0, -jnp.inf]))
    assert bool(iv.is_empty(interval_sum(e, (0,))))


# compiled once per size for the conditionings below (op by op, each call compiled its loops)
_householder_q, _verified_inverse = jax.jit(householder_q), jax.jit(verified_inverse)


@pytest.mark.parametrize("n", [1, 2, 5, 8])
@pytest.mark.parametrize("cond", [1.0, 1e8, 1e14])
def test_householder_q_is_orthogonal_and_triangularises_whatever_the_conditioning(n, cond):
    rng = np.random.default_rng(n)
    U, _ = np.linalg.qr(rng.normal(size=(n, n)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    M = U @ np.diag(np.logspace(0, np.log10(cond), n)) @ V.T
    Q = np.asarray(_householder_q(jnp.asarray(M)))
    assert np.abs(Q.T @ Q - np.eye(n)).max() <= 8 * n * 2.0**-52
    R = Q.T @ M  # upper triangular up to rounding, relative to the matrix
    assert np.abs(np.tril(R, -1)).max() <= 8 * n * 2.0**-52 * np.abs(M).max()
    # its transpose is verified as the inverse to within a few ulps
    enc = _verified_inverse(jnp.asarray(Q), jnp.asarray(Q.T))
    assert np.all(np.isfinite(np.asarray(enc.lo))) and np.all(np.asarray(enc.hi - enc.lo) < 64 * n * 2.0**-52)
    encloses_exact(enc, _exact_inverse(fractions(Q)))


def test_householder_q_of_zero_of_a_permutation_and_of_huge_or_tiny_columns():
    np.testing.assert_array_equal(np.asarray(householder_q(jnp.zeros((3, 3)))), np.eye(3))
    M = np.array([[1.0, 2.0, 0.5], [3.0, -1.0, 2.0], [0.5, 4.0, 1.0]])
    Q1 = np.asarray(householder_q(jnp.asarray(M)))
    for scale in (2.0**1000, 2.0**-1000):  # squares would overflow / flush to zero
        np.testing.assert_array_equal(np.asarray(householder_q(jnp.asarray(M * scale))), Q1)
    P = np.array([[0.0, 1.0], [1.0, 0.0]])
    Q = np.asarray(householder_q(jnp.asarray(P)))
    np.testing.assert_array_equal(np.abs(Q), P)


def test_approximate_inverse_pivots_and_a_wrong_approximation_still_gives_a_true_enclosure():
    # a zero leading entry needs the row swap
    A = np.array([[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]])
    R = np.asarray(approximate_inverse(jnp.asarray(A)))
    assert np.abs(R @ A - np.eye(3)).max() < 1e-15
    assert not np.all(np.isfinite(np.asarray(approximate_inverse(jnp.array([[1.0, 2.0], [2.0, 4.0]])))))
    # the proof is about what it is given: a poor approximation gives a wider, still
    # true, enclosure; a useless one the whole line
    exact = _exact_inverse(fractions(A))
    rough = verified_inverse(jnp.asarray(A), jnp.asarray(R * (1 + 1e-6)))
    encloses_exact(rough, exact)
    assert np.all(np.asarray(rough.hi - rough.lo) > 1e-8)
    useless = verified_inverse(jnp.asarray(A), jnp.zeros((3, 3)))
    assert np.all(np.asarray(useless.lo) == -np.inf) and np.all(np.asarray(useless.hi) == np.inf)


def test_the_lohner_kernels_call_no_lapack_kernel():
    # jaxlib's batched LAPACK kernels wait for their parts inside XLA's thread pool: two
    # devices each running one deadlocked the pool (linalg module notes)
    def f(x):
        return jnp.stack([x[1], -jnp.sin(x[0])])

    boxes = Interval(np.zeros((4, 2)), np.full((4, 2), 1e-3))
    for method in ("hybrid", "doubleton"):
        cfg = iv.IntegratorConfig(method=method, order=3)
        text = (
            jax.jit(
                lambda lo, hi, cfg=cfg: (
                    iv.integrate_boxes(f, Interval._raw(lo, hi), jnp.linspace(0, 0.1, 3), config=cfg).boxes
                )
            )
            .lower(boxes.lo, boxes.hi)
            .as_text()
        )
        assert "custom_call" not in text, f"{method}: a library kernel in the integrator"


def test_the_floating_factorisations_and_the_proof_under_jit_with_traced_matrices():
    # the checks are array code, not host checks: under jit a singular or non-finite
    # traced matrix still gives the whole line, and a traced approximation is verified
    A = jnp.array([[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]])
    Q = jax.jit(householder_q)(A)
    np.testing.assert_array_equal(np.asarray(Q), np.asarray(householder_q(A)))
    enc = jax.jit(verified_inverse)(Q, Q.T)
    encloses_exact(enc, _exact_inverse(fractions(Q)))
    np.testing.assert_array_equal(np.asarray(jax.jit(approximate_inverse)(A)), np.asarray(approximate_inverse(A)))
    for bad in (jnp.array([[1.0, 2.0], [2.0, 4.0]]), jnp.array([[jnp.inf, 0.0], [0.0, 1.0]])):
        enc = jax.jit(verified_inverse)(bad)
        assert np.all(np.asarray(enc.lo) == -np.inf) and np.all(np.asarray(enc.hi) == np.inf)
    # n = 1 and a batch under vmap (what the integrator runs)
    one = jax.jit(jax.vmap(verified_inverse))(jnp.array([[[4.0]], [[-0.5]]]))
    encloses_exact(one, np.array([[[Fraction(1, 4)]], [[Fraction(-2)]]], dtype=object))
