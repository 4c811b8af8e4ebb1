"""Containment (against mpmath / exact rationals) and tightness of every interval function.

The normal suite runs 20 000 random intervals per function (100 000 sample
points); ``benchmarks/fuzz_full.py`` runs the same checks with 10^5
intervals per function (500 000 points).
"""

import os

import fuzz  # tests/ is on sys.path under pytest
import pytest

N = int(os.environ.get("IVJAX_FUZZ_N", "20000"))

UNARY = [
    "exp",
    "expm1",
    "log",
    "log1p",
    "sqrt",
    "sin",
    "cos",
    "tan",
    "atan",
    "tanh",
    "sinh",
    "cosh",
    "asin",
    "acos",
    "sqr",
    "abs",
]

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


@pytest.mark.parametrize("n", [2, 3, 4, 5, 7, -1, -2, -3])
def test_pown_containment(n):
    rep = fuzz.check_pown(n, N // 4, seed=13)
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


def test_pow_containment():
    rep = fuzz.check_pow(N // 2, seed=14)
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


@pytest.mark.parametrize("fname", sorted(TIGHTNESS_ULPS))
def test_tightness(fname):
    worst = fuzz.tightness_ulps(fname, 400, seed=15)
    assert worst <= TIGHTNESS_ULPS[fname], f"{fname}: {worst:.2f} ulps"
