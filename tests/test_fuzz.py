"""Containment (against mpmath / exact rationals) and tightness of every interval function.

The normal suite runs 20 000 random intervals per function (100 000 sample
points); ``benchmarks/fuzz_full.py`` runs the same checks with 10^5
intervals per function (500 000 points).
"""

import os
from fractions import Fraction

import fuzz  # tests/ is on sys.path under pytest
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ivjax
import ivjax as iv
from ivjax._src import interval as ivm

N = int(os.environ.get("IVJAX_FUZZ_N", "20000"))

UNARY = fuzz.UNARY_BASE  # erf, erfc, cbrt, asinh, acosh, atanh: tests/test_more_primitives.py

# Measured worst excess (ulps of the true bound) over well-conditioned random intervals,
# with a little headroom; the table in ivjax/elementary.py states the same numbers.
TIGHTNESS_ULPS = {
    "exp": 6,
    "expm1": 8,
    "log": 8,
    "log1p": 12,
    "sqrt": 2,
    "sin": 7,
    "cos": 7,
    "atan": 5,
    "tanh": 9,
    "sinh": 10,
    "cosh": 7,
    "asin": 9,
    "acos": 9,
}


@pytest.mark.parametrize("fname", UNARY)
def test_unary_containment(fname):
    rep = fuzz.check_unary(fname, N, seed=11)
    assert rep.points > N  # the domain was actually sampled
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


@pytest.mark.parametrize("op", ["add", "sub", "mul", "div"])
def test_binary_containment(op):
    rep = fuzz.check_binary(op, N, seed=12)
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


# An eager call runs ivjax's own compiled program (small-batch options); a user's ``jit``
# (and every kernel of more than 128 boxes) compiles with XLA's default emitters, whose
# fusions and rewrites differ: the containment fuzz once more through such a program.
N_JIT = max(N // 5, 1000)


@pytest.mark.parametrize("fname", UNARY)
def test_unary_containment_under_a_users_jit(fname):
    fn = getattr(ivjax, fname)
    rep = fuzz.check_unary(fname, N_JIT, seed=21, impl=jax.jit(lambda x: fn(x)))
    assert rep.points > N_JIT
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


@pytest.mark.parametrize("op", ["add", "sub", "mul", "div"])
def test_binary_containment_under_a_users_jit(op):
    ops = {"add": lambda a, b: a + b, "sub": lambda a, b: a - b, "mul": lambda a, b: a * b, "div": lambda a, b: a / b}
    impl = jax.jit(ops[op])
    rep = fuzz.check_binary(op, N_JIT, seed=22, impl=impl)
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


# the kernels without exactness proofs that the integrator and the estimators run on
FAST = {"add": "add_fast", "sub": "sub_fast", "mul": "mul_fast", "div": "div_fast"}
BULK = {"add": "add_bulk", "sub": "sub_bulk", "mul": "mul_bulk", "div": "div_bulk"}


@pytest.mark.parametrize("op", sorted(FAST))
def test_fast_kernels_containment(op):
    rep = fuzz.check_binary(op, N // 2, seed=16, impl=getattr(ivm, FAST[op]))
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


@pytest.mark.parametrize("op", sorted(BULK))
def test_bulk_kernels_containment_on_finite_operands(op):
    rep = fuzz.check_binary(op, N // 2, seed=17, impl=getattr(ivm, BULK[op]), finite_operands=True)
    assert rep.points > N // 4  # most results are finite and were checked
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


def test_bulk_division_is_the_whole_line_where_the_denominator_contains_zero():
    """The quotient is unbounded there: the four end-point quotients are finite (or NaN)
    but bound nothing, so the kernel must not return them. An infinite end of a
    denominator that excludes 0 gives the limit ``x / inf = 0``, a valid bound."""
    x = ivm.Interval(np.array([1.0, -2.0, 1.0, 0.0, 1.0, 1.0]), np.array([2.0, 3.0, 2.0, 0.0, 2.0, 2.0]))
    y = ivm.Interval(np.array([-1.0, 0.0, -1e-300, -1.0, 1.0, -np.inf]), np.array([1.0, 1.0, 0.0, 1.0, np.inf, -1.0]))
    q = ivm.div_bulk(x, y)
    lo, hi = np.asarray(q.lo), np.asarray(q.hi)
    assert np.all(lo[:4] == -np.inf) and np.all(hi[:4] == np.inf)
    assert lo[4] <= 0.0 and hi[4] >= 2.0 and np.isfinite(hi[4])  # [1, 2] / [1, inf] = [0, 2]
    assert lo[5] <= -2.0 and hi[5] >= 0.0 and np.isfinite(lo[5])  # [1, 2] / [-inf, -1] = [-2, 0]
    # overflow: quotients beyond the largest double give a non-finite bound (rejected by
    # the caller), never a finite box that misses the true 1e600
    big = ivm.div_bulk(
        ivm.Interval(np.array([1e300]), np.array([2e300])), ivm.Interval(np.array([1e-300]), np.array([2e-300]))
    )
    assert not (np.isfinite(np.asarray(big.lo)[0]) and np.isfinite(np.asarray(big.hi)[0]))


def test_bulk_scale_and_division_by_a_positive_point_contain_the_exact_results():
    rng = np.random.default_rng(18)
    lo, hi = fuzz.random_intervals(N // 2, rng)
    keep = np.isfinite(lo) & np.isfinite(hi)
    lo, hi = lo[keep], hi[keep]
    c = rng.choice([3.0, 0.1, 1e-300, 7e300, 1.0 / 3.0], lo.size) * rng.choice([-1.0, 1.0], lo.size)
    x = ivm.Interval(lo, hi)
    for name, res, exact in (
        ("scale", ivm.scale_bulk(x, c), lambda a, k: a * k),
        ("div_by_positive", ivm.div_by_positive_bulk(x, np.abs(c)), lambda a, k: a / abs(k)),
    ):
        rlo, rhi = np.asarray(res.lo), np.asarray(res.hi)
        ok = np.isfinite(rlo) & np.isfinite(rhi)
        assert ok.mean() > 0.5, name
        for i in np.nonzero(ok)[0][:4000]:
            for a in (lo[i], hi[i]):
                v = exact(Fraction(float(a)), Fraction(float(c[i])))
                assert Fraction(float(rlo[i])) <= v <= Fraction(float(rhi[i])), (name, a, c[i], rlo[i], rhi[i])


@pytest.mark.parametrize("which", [0, 1])
def test_kernel_sincos_with_a_widened_reduction_contains_the_truth(which):
    from ivjax._src.elementary import sincos

    rep = fuzz.check_unary(["sin", "cos"][which], N, seed=19, impl=lambda x: sincos(x, tight=False)[which])
    assert rep.points > N
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, -1, -2, -3])
def test_pown_containment(n):
    rep = fuzz.check_pown(n, N // 4, seed=13)
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


def test_atan2_containment_and_tightness():
    rep = fuzz.check_atan2(N // 4, seed=18)
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"
    # tight in the first quadrant: the hull of the corners' angles, up to a few ulps
    rng = np.random.default_rng(19)
    lo = rng.uniform(0.1, 3, (200, 2))
    hi = lo + rng.uniform(0, 1, (200, 2))
    res = iv.elementary.atan2(iv.Interval(lo[:, 0], hi[:, 0]), iv.Interval(lo[:, 1], hi[:, 1]))
    exact_lo = np.arctan2(lo[:, 0], hi[:, 1])
    exact_hi = np.arctan2(hi[:, 0], lo[:, 1])
    assert np.all(np.asarray(res.lo) <= exact_lo) and np.all(np.asarray(res.hi) >= exact_hi)
    assert np.all(exact_lo - np.asarray(res.lo) <= 8 * np.spacing(exact_hi))
    assert np.all(np.asarray(res.hi) - exact_hi <= 8 * np.spacing(exact_hi))


def test_pow_containment():
    rep = fuzz.check_pow(N // 2, seed=14)
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


@pytest.mark.parametrize("fname", sorted(TIGHTNESS_ULPS))
def test_tightness(fname):
    # in the containment test's batch of N: its compiled program, not a new one
    worst = fuzz.tightness_ulps(fname, 400, seed=15, batch=N)
    assert worst <= TIGHTNESS_ULPS[fname], f"{fname}: {worst:.2f} ulps"


@pytest.mark.parametrize("name", ["mul_bulk", "add_bulk", "sub_bulk", "div_bulk", "scale_bulk"])
def test_bulk_kernels_bind_the_same_arithmetic_on_jax_arrays_as_on_numpy_ones(name):
    """On float64 JAX arrays of one rank the bulk kernels bind ``lax`` directly (size-1
    axes broadcast by hand); on numpy arrays they take the ``jnp`` code. Both must give
    the same bounds, broadcasting included, under ``jit`` too."""
    rng = np.random.default_rng(21)
    a = rng.uniform(-3, 3, (4, 1, 5))
    b = rng.uniform(0.5, 3, (4, 3, 1)) * rng.choice([-1.0, 1.0], (4, 3, 1))
    x = ivm.Interval(np.minimum(a, a + 0.1), a + 0.1)
    y = ivm.Interval(b, b + 0.05)
    fn = getattr(ivm, name)
    other = b if name == "scale_bulk" else y
    ref = fn(x, other)
    jx = ivm.Interval._raw(jnp.asarray(x.lo), jnp.asarray(x.hi))
    jy = jnp.asarray(b) if name == "scale_bulk" else ivm.Interval._raw(jnp.asarray(y.lo), jnp.asarray(y.hi))
    for got in (fn(jx, jy), jax.jit(fn)(jx, jy)):
        assert got.shape == ref.shape == (4, 3, 5)
        np.testing.assert_array_equal(np.asarray(got.lo), np.asarray(ref.lo))
        np.testing.assert_array_equal(np.asarray(got.hi), np.asarray(ref.hi))


@pytest.mark.parametrize("fname", ["exp", "sin"])
def test_the_oracle_reports_enclosures_one_ulp_too_tight(fname):
    # the fuzz itself: an enclosure pulled in by one ulp at each end (where it stays an
    # interval) must fail, whether Arb or mpmath judges the points
    def too_tight(x):
        r = getattr(ivjax, fname)(x)
        lo, hi = np.asarray(r.lo), np.asarray(r.hi)
        with np.errstate(over="ignore"):  # a lower bound at the largest double steps to inf
            lo2, hi2 = np.nextafter(lo, np.inf), np.nextafter(hi, -np.inf)
        keep = lo2 <= hi2
        return ivjax.Interval(np.where(keep, lo2, lo), np.where(keep, hi2, hi))

    rep = fuzz.check_unary(fname, 2000, seed=11, impl=too_tight)
    assert len(rep.failures) >= 10, rep
