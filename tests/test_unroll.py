"""The unrolled Taylor orders (``unroll=True``): each order's Cauchy sums run over the
coefficients it reads instead of a fixed-length window. The enclosures must be those of
the order loop up to the rounding of sums with fewer (zero) terms, hence no wider, and
contain the point references; the integrator decides by batch size unless told.

Right-hand sides are module-level functions so that the compiled kernels are reused.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import jet_references, mp_solve

import ivjax as iv
from ivjax import Interval, compiler_options
from ivjax._src.cache import SMALL_BATCH
from ivjax._src.ode import resolved_for_batch
from ivjax.ode import OK
from ivjax.taylor import ConstantStates, taylor_coefficients

ORDER = 4  # the unrolled program grows with the order; the logic does not


def every_series_rule(x):
    """Every series rule with a Cauchy sum that jet has too (products, quotient, exp,
    sin/cos, log, sqrt, tanh, integer powers; atan is in ``with_parameters``)."""
    return jnp.stack(
        [
            x[1] * jnp.exp(-0.2 * x[0]) + x[1] / (2.0 + x[0] ** 2),
            -jnp.sin(x[0]) + jnp.log(2.0 + x[1] ** 2) * jnp.cos(x[1]) + jnp.sqrt(3.0 + x[0]) - jnp.tanh(x[1]),
        ]
    )


def one_state(x):
    return -(x**3) + jnp.exp(x) / (1.0 + x**2)


def with_parameters(x, p):
    return jnp.stack([x[1] * p[0] + jnp.atan(x[0]), -jnp.sin(x[0]) * jnp.exp(p[0] * p[1]) - x[1] / (2.0 + p[1])])


def van_der_pol(x):
    return jnp.stack([x[1], (1 - x[0] ** 2) * x[1] - x[0]])


@functools.cache
def coefficients_kernel(f, jacobians: bool, unroll: bool):
    # one box: compiled with the options of the library's own one-box kernels (faster to compile)
    return jax.jit(
        lambda lo, hi: taylor_coefficients(f, Interval._raw(lo, hi), ORDER, jacobians=jacobians, unroll=unroll),
        compiler_options=compiler_options(1),
    )


def coefficients_both_ways(f, box: Interval, jacobians: bool):
    """The looped and unrolled coefficients (and Jacobians) under ``jit`` with traced bounds."""
    out = []
    for unroll in (False, True):
        res = coefficients_kernel(f, jacobians, unroll)(jnp.asarray(box.lo), jnp.asarray(box.hi))
        out.append(res if jacobians else (res,))
    return out


def assert_inside_and_close(inner: Interval, outer: Interval):
    """``inner ⊆ outer`` and the same widths to rounding (sums of fewer zero terms)."""
    ilo, ihi, olo, ohi = (np.asarray(a) for a in (inner.lo, inner.hi, outer.lo, outer.hi))
    assert np.all(olo <= ilo) and np.all(ihi <= ohi)
    scale = 1.0 + np.abs(olo) + np.abs(ohi)
    assert np.all((ilo - olo) <= 1e-13 * scale) and np.all((ohi - ihi) <= 1e-13 * scale)


@pytest.mark.parametrize(
    "f, box",
    [
        (every_series_rule, Interval(np.array([0.6, -0.4]), np.array([0.8, -0.2]))),
        (one_state, Interval(np.array([0.3]), np.array([0.35]))),  # n = 1
        (every_series_rule, Interval(np.array([0.7, -0.3]), np.array([0.7, -0.3]))),  # a point
    ],
    ids=["every_rule", "n=1", "point"],
)
def test_unrolled_coefficients_are_inside_the_looped_ones_and_contain_jet(f, box):
    (looped,), (unrolled,) = coefficients_both_ways(f, box, jacobians=False)
    assert_inside_and_close(unrolled, looped)
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    for ref in jet_references(f, np.random.default_rng(0).uniform(lo, hi, (2, lo.size)), ORDER):
        tol = 1e-13 * (1 + np.abs(ref))  # jet's own float rounding
        assert np.all(np.asarray(unrolled.lo)[1:] <= ref + tol) and np.all(ref - tol <= np.asarray(unrolled.hi)[1:])


def test_unrolled_jacobians_with_constant_states_are_inside_the_looped_ones():
    g = ConstantStates(with_parameters, 2)
    box = Interval(np.array([0.3, -0.2, 0.5, 0.25]), np.array([0.31, -0.19, 0.52, 0.26]))
    looped, unrolled = coefficients_both_ways(g, box, jacobians=True)
    for a, b in zip(unrolled, looped):
        assert_inside_and_close(a, b)
    # the parameters' rows stay exactly (p, 0, ...) with tangents (e_p, 0, ...)
    c, J = unrolled
    assert np.array_equal(np.asarray(c.lo)[0], np.asarray(box.lo)) and np.all(np.asarray(c.hi)[1:, 2:] == 0)
    assert np.array_equal(np.asarray(J.lo)[0, 2:], np.eye(4)[2:]) and np.all(np.asarray(J.hi)[1:, 2:] == 0)


def test_the_integrator_unrolls_above_the_small_batch_unless_told():
    cfg = iv.IntegratorConfig()
    assert cfg.unroll is None
    assert resolved_for_batch(cfg, SMALL_BATCH).unroll is False
    assert resolved_for_batch(cfg, SMALL_BATCH + 1).unroll is True
    told = iv.IntegratorConfig(unroll=False)
    assert resolved_for_batch(told, 4096) is told
    with pytest.raises(ValueError, match="unroll must be True, False or None"):
        iv.IntegratorConfig(unroll="yes")


@pytest.mark.parametrize(
    "method, enclosure", [("doubleton", "first_order"), ("box", "taylor")], ids=["doubleton", "high_order_test"]
)
def test_unrolled_integrator_gives_the_looped_boxes_and_contains_the_flow(method, enclosure):
    c = np.array([[1.4, 2.4], [0.5, -1.0]])
    x0 = Interval(c - 5e-4, c + 5e-4)
    t = np.linspace(0.0, 1.0, 6)
    res = {}
    for unroll in (False, True):
        cfg = iv.IntegratorConfig(order=3, method=method, enclosure=enclosure, unroll=unroll)
        res[unroll] = jax.jit(
            lambda lo, hi, cfg=cfg: iv.integrate_boxes(van_der_pol, Interval._raw(lo, hi), t, config=cfg),
            compiler_options=compiler_options(2),
        )(x0.lo, x0.hi)
        assert np.all(np.asarray(res[unroll].status) == OK)
    a, b = res[True].boxes, res[False].boxes
    w = np.asarray(b.hi - b.lo)
    # another rounding of the coefficients moves the sets by ulps, not the widths
    assert np.max(np.abs(np.asarray(a.lo - b.lo)) / w[..., :]) < 1e-6
    assert np.max(np.abs(np.asarray(a.hi - b.hi)) / w[..., :]) < 1e-6
    for k, q0 in enumerate(c):
        for q in (q0 - 5e-4, q0 + 5e-4, q0 + np.array([5e-4, -5e-4])):
            p = np.array(mp_solve(lambda y: [y[1], (1 - y[0] ** 2) * y[1] - y[0]], q, 1.0))
            assert np.all(np.asarray(a.lo)[k, -1] <= p) and np.all(p <= np.asarray(a.hi)[k, -1])


def square(x):
    return x**2


def test_unrolled_coefficients_past_overflow_are_no_bound_not_a_wrong_one():
    # x' = x², x(0) = x0: x[k] = x0^(k+1), past the largest double from k = 3 at x0 = 1e100
    box = Interval(np.array([1e100]), np.array([2e100]))
    for (c,) in coefficients_both_ways(square, box, jacobians=False):
        lo, hi = np.asarray(c.lo)[:, 0], np.asarray(c.hi)[:, 0]
        for k in range(3):
            exact_lo, exact_hi = 1e100 ** (k + 1), 2e100 ** (k + 1)  # within 1 ulp: widened by 1e-15
            assert lo[k] <= exact_lo * (1 + 1e-15) and exact_hi * (1 - 1e-15) <= hi[k]
        assert not np.any(np.isfinite(hi[3:]))  # no finite (hence wrong) upper bound


def _kink_abs(x):
    return jnp.abs(x) - x


def _jump_where(x):
    return jnp.where(x > 0.3, -x, x)


def _jump_floor(x):
    return jnp.floor(x) - x


def _jump_sign(x):
    return jnp.sign(x) * x


def test_unrolled_orders_refuse_a_jump_without_a_series_rule_by_name():
    """The unrolled interpreter has the loop's rule table: a primitive without a series
    rule (no derivative over the box) is an error naming it, under ``jit`` with a traced
    box and in a batch large enough to unroll by default (n = 1), as in the loop."""
    with pytest.raises(iv.TaylorError, match="'floor'"):
        coefficients_kernel(_jump_floor, False, True)(jnp.array([0.2]), jnp.array([0.4]))
    boxes = Interval(np.full((SMALL_BATCH + 1, 1), 0.2), np.full((SMALL_BATCH + 1, 1), 0.4))
    with pytest.raises(iv.TaylorError, match="'floor'"):
        iv.integrate_boxes(_jump_floor, boxes, np.linspace(0.0, 1.0, 3))
    # and the loop's one run for the step's point, enclosure and box
    with pytest.raises(iv.TaylorError, match="'floor'"):
        iv.integrate_boxes(_jump_floor, boxes, np.linspace(0.0, 1.0, 3), config=iv.IntegratorConfig(unroll=False))


@pytest.mark.parametrize("f", [_kink_abs, _jump_where, _jump_sign], ids=["abs", "where", "sign"])
def test_unrolled_orders_give_no_finite_coefficient_across_a_switch(f):
    """Across a switch (abs and sign at 0 on [-0.1, 0.1], x > 0.3 on [0.2, 0.4]) the unrolled
    orders, like the looped ones, give the whole line from order 2 (no series), with
    tangents too; on one side of it both give the branch's coefficients."""
    lo, hi = (-0.1, 0.1) if f is not _jump_where else (0.2, 0.4)
    for c, *_ in coefficients_both_ways(f, Interval(np.array([lo]), np.array([hi])), jacobians=True):
        assert np.all(np.isinf(np.asarray(c.lo)[2:])) and np.all(np.isinf(np.asarray(c.hi)[2:]))
    side = Interval(np.array([0.35]), np.array([0.4]))
    looped, unrolled = coefficients_both_ways(f, side, jacobians=False)
    assert np.all(np.isfinite(np.asarray(looped[0].lo))) and np.all(np.isfinite(np.asarray(unrolled[0].hi)))
    assert np.all(np.asarray(unrolled[0].lo) <= np.asarray(looped[0].hi) + 1e-15)
    assert np.all(np.asarray(looped[0].lo) <= np.asarray(unrolled[0].hi) + 1e-15)
