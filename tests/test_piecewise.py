"""Piecewise-smooth right-hand sides (``where``, ``abs``, ``max``, ``min``, ``clip``, ``sign``,
``softplus``): a step takes the branch its a priori enclosure decides, and is refused where
the enclosure meets a switch (so a trajectory reaching one stops there, with valid boxes)."""

import jax
import jax.numpy as jnp
import mpmath
import numpy as np

import ivjax as iv
from ivjax import Interval

T = np.linspace(0.0, 1.0, 6)


def decided(x):
    """Five decays x_k' = -x_k written with a piecewise primitive each, decided along the
    solutions from [1, 1.1] (every state stays in (0.36, 1.1])."""
    return jnp.stack(
        [
            jnp.where(x[0] > 0.0, -x[0], 1.0 - x[0]),
            -jnp.abs(x[1]),
            -jnp.maximum(x[2], 0.2 * x[3]),  # two states compared: x2 > 0.2 x3 throughout
            -jnp.clip(x[3], 0.0, 5.0),
            -jnp.sign(x[4]) * jnp.minimum(x[4], 3.0),
        ]
    )


def test_decided_branches_are_the_smooth_models_enclosures():
    x0 = Interval(np.full(5, 1.0), np.full(5, 1.1))
    res = iv.integrate(decided, x0, T, method="mean_value", order=5)  # with Jacobian tangents
    smooth = iv.integrate(lambda x: -x, x0, T, method="mean_value", order=5)
    assert np.all(np.asarray(res.status) == iv.OK)
    lo, hi = np.asarray(res.boxes.lo), np.asarray(res.boxes.hi)
    exact_lo, exact_hi = np.exp(-T)[:, None] * 1.0, np.exp(-T)[:, None] * 1.1
    assert np.all((lo <= exact_lo) & (exact_hi <= hi))
    # the same series as the smooth model: the same boxes up to the rounding of the rules
    np.testing.assert_allclose(lo, np.asarray(smooth.boxes.lo), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(hi, np.asarray(smooth.boxes.hi), rtol=1e-12, atol=1e-14)


def switching(x):  # a saturated feedback and a Coulomb friction
    return jnp.stack([-jnp.clip(x[0], 0.5, 2.0), -0.5 * jnp.sign(x[1]) - x[1]])


def test_a_trajectory_reaching_a_switch_stops_there_with_valid_boxes():
    # x0' = -x0 until x0 = 0.5 (t = ln 2 from 1, ln 2.2 from 1.1), then -0.5; the friction
    # state reaches 0 at t = ln 3 from 1: the first switch comes at ln 2
    x0 = Interval(np.array([1.0, 1.0]), np.array([1.1, 1.0]))
    t = np.linspace(0.0, 2.0, 21)
    res = iv.integrate(switching, x0, t, method="doubleton", order=4, raise_on_failure=False)
    assert res.status == iv.ENCLOSURE_FAILED
    assert 0.5 < float(res.fail_time) <= np.log(2.0) + 1e-12
    lo, hi = np.asarray(res.boxes.lo), np.asarray(res.boxes.hi)
    for k, tk in enumerate(t):
        if tk < float(res.fail_time):
            truth = np.array([[np.exp(-tk), 1.5 * np.exp(-tk) - 0.5], [1.1 * np.exp(-tk), 1.5 * np.exp(-tk) - 0.5]])
            assert np.all((lo[k] <= truth) & (truth <= hi[k])), (tk, lo[k], hi[k])
        else:  # from the failure on: no claim, the whole line
            assert np.all(np.isinf(lo[k])) and np.all(np.isinf(hi[k]))


def test_a_box_across_a_switch_is_refused_at_the_start():
    x0 = Interval(np.array([-0.1]), np.array([0.1]))
    res = iv.integrate(lambda x: -jnp.abs(x), x0, T, method="box", order=4, raise_on_failure=False)
    assert res.status == iv.ENCLOSURE_FAILED and float(res.fail_time) == 0.0


def test_softplus_is_smooth_where_its_max_is_decided():
    # x' = 1 - softplus(x) = 1 - logaddexp(x, 0): x > 0 throughout, so its max and abs are decided
    def f(x):
        return 1.0 - jax.nn.softplus(x)

    def f_mp(y):
        return [1 - mpmath.log(1 + mpmath.exp(y[0]))]

    x0 = Interval(np.array([0.5]), np.array([0.5]))
    res = iv.integrate(f, x0, T, method="box", order=4)
    with mpmath.workdps(20):
        sol = mpmath.odefun(lambda s, y: f_mp(y), 0, [mpmath.mpf("0.5")])
        exact = float(sol(mpmath.mpf(1))[0])
    lo, hi = float(res.boxes.lo[-1, 0]), float(res.boxes.hi[-1, 0])
    assert lo <= exact <= hi and hi - lo < 1e-6  # from a point: only the truncation and rounding
