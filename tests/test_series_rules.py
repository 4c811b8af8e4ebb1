"""The newer series rules (expm1, log1p, logistic, tan, sinh/cosh, pow, rsqrt, atan2) in
models, through the integrator: against mpmath's ODE solver or exact solutions, with the
Jacobian tangents, and where a branch cut stops a trajectory. (Each rule alone against
mpmath's Taylor coefficients: ``tests/test_ode.py``.)"""

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest
from helpers import check_contains, mp_solve, sample_corners

import ivjax as iv
from ivjax import Interval
from ivjax.taylor import TaylorError


def _mixed_primitives(x):
    return jnp.stack(
        [
            jax.nn.sigmoid(x[1]) - 0.5 + 0.1 * jnp.tan(0.3 * x[0]) + 0.05 * jnp.sinh(x[0])
            + 0.05 * jax.nn.softplus(x[0]),
            -0.5 * jnp.log1p(x[0] ** 2) + jnp.expm1(-0.2 * x[1]) - 0.05 * jnp.cosh(x[1])
            + 0.1 * (1.5 + x[0]) ** 1.5 * jax.lax.rsqrt(2.0 + x[1]) + 0.1 * jnp.arctan2(x[0] + 2.0, 1.0 - x[1]),
        ]
    )  # fmt: skip


def _mixed_primitives_mp(y):
    m = mpmath.mpf
    return [
        1 / (1 + mpmath.exp(-y[1])) - m("0.5") + m("0.1") * mpmath.tan(m("0.3") * y[0]) + m("0.05") * mpmath.sinh(y[0])
        + m("0.05") * mpmath.log(1 + mpmath.exp(y[0])),
        -m("0.5") * mpmath.log1p(y[0] ** 2) + mpmath.expm1(-m("0.2") * y[1]) - m("0.05") * mpmath.cosh(y[1])
        + m("0.1") * (m("1.5") + y[0]) ** m("1.5") / mpmath.sqrt(2 + y[1])
        + m("0.1") * mpmath.atan2(y[0] + 2, 1 - y[1]),
    ]  # fmt: skip


@pytest.mark.slow  # 80 s of compile; each rule's tangents alone: test_ode.py's series cases
def test_a_model_of_the_newer_series_rules_is_enclosed_with_its_jacobian_tangents():
    # expm1, log1p, logistic, tan, sinh, cosh, a real power, rsqrt, atan2 and softplus (its max
    # and abs decided: x0 > 0 throughout) together, through the
    # mean-value form (the series carry Jacobian tangents), against mpmath's ODE solver
    c, w, t_end = np.array([0.3, -0.2]), 1e-2, 1.0
    x0 = Interval(c - w / 2, c + w / 2)
    res = iv.integrate(_mixed_primitives, x0, np.linspace(0, t_end, 6), method="mean_value", order=5)
    check_contains(res, [mp_solve(_mixed_primitives_mp, q, t_end) for q in sample_corners(x0.lo, x0.hi, n_inner=1)])
    assert np.all(np.asarray(res.boxes.hi - res.boxes.lo)[-1] < 3 * w)  # no blow-up: the tangents worked


def test_a_point_and_an_uncertain_exponent_of_a_power_law():
    # x' = x^p: x(t) = (x0^(1-p) + (1-p) t)^(1/(1-p)), increasing in x0 and in p for x > 1
    x0 = Interval(np.array([1.0]), np.array([1.01]))
    t = np.linspace(0.0, 0.5, 6)

    def exact(x, q, s=0.5):
        return (x ** (1 - q) + (1 - q) * s) ** (1 / (1 - q))

    res = iv.integrate(lambda x, p: x ** p[0], x0, t, p=np.array([1.5]), method="box", order=4)
    lo, hi = np.asarray(res.boxes.lo)[-1, 0], np.asarray(res.boxes.hi)[-1, 0]
    assert lo <= exact(1.0, 1.5) and exact(1.01, 1.5) <= hi and hi - lo < 0.05
    # an uncertain exponent (a constant state): x ** p as exp(p log x)
    p = Interval(np.array([1.4]), np.array([1.6]))
    res = iv.integrate(lambda x, p: x ** p[0], x0, t, p=p, method="box", order=4)
    lo, hi = np.asarray(res.boxes.lo)[-1, 0], np.asarray(res.boxes.hi)[-1, 0]
    assert lo <= exact(1.0, 1.4) and exact(1.01, 1.6) <= hi
    assert hi - lo < 3 * (exact(1.01, 1.6) - exact(1.0, 1.4))
    with pytest.raises(TaylorError, match=r"jnp.exp\(y \* jnp.log\(c\)\)"):
        iv.integrate(lambda x: 2.0**x, x0, t, method="box", order=4)


def test_a_trajectory_reaching_atan2s_branch_cut_stops_there_with_valid_boxes():
    # (a, b) turns at unit speed from the angle 2.5; c' = atan2(b, a) jumps from π to -π
    # when the angle passes π (t = π - 2.5): no step may be expanded across it
    def f(x):
        return jnp.stack([-x[1], x[0], jnp.arctan2(x[1], x[0])])

    x0 = Interval(np.array([np.cos(2.5), np.sin(2.5), 0.0]), np.array([np.cos(2.5), np.sin(2.5), 0.0]))
    t = np.linspace(0.0, 1.0, 11)
    res = iv.integrate(f, x0, t, method="box", order=4, raise_on_failure=False)
    _stops_before_the_cut(res, t)
    # the Lohner methods decide over the box, the point and the a priori enclosure in one run:
    # a cut missed by the box alone once let their steps cross it with status OK
    res = iv.integrate(f, x0, t, method="doubleton", order=4, raise_on_failure=False)
    _stops_before_the_cut(res, t)


def _stops_before_the_cut(res, t):
    assert res.status != iv.OK
    cross = np.pi - 2.5
    assert float(res.fail_time) <= cross + 1e-9
    lo, hi = np.asarray(res.boxes.lo)[:, 2], np.asarray(res.boxes.hi)[:, 2]
    for k, tk in enumerate(t):
        if tk < float(res.fail_time):  # the boxes before the failure hold c(t) = 2.5 t + t^2 / 2
            assert lo[k] <= 2.5 * tk + tk**2 / 2 <= hi[k], (tk, lo[k], hi[k])


def test_a_draining_tank_h_prime_equals_q_minus_k_h_to_the_three_halves():
    # Torricelli's tank: h' = q - k h^1.5, filling from h = 0.3 towards (q / k)^(2/3)
    q, k = 0.5, 0.8
    x0 = Interval(np.array([0.3]), np.array([0.31]))
    res = iv.integrate(lambda h: q - k * h**1.5, x0, np.linspace(0.0, 2.0, 9), method="mean_value", order=5)
    lo, hi = np.asarray(res.boxes.lo)[-1, 0], np.asarray(res.boxes.hi)[-1, 0]
    for h0 in (0.3, 0.305, 0.31):
        exact = mp_solve(lambda y: [mpmath.mpf(q) - mpmath.mpf(k) * y[0] ** mpmath.mpf(1.5)], [h0], 2.0)[0]
        assert lo <= exact <= hi
    assert hi - lo < 0.01  # contracting towards the equilibrium: the box shrinks
