"""Right-hand sides that depend on the time explicitly (``time_dependent=True``): the time is
carried as an extra state ``τ' = 1``, so inside a step ``f`` sees the step's time interval."""

import mpmath
import numpy as np
import pytest
from jax import numpy as jnp

import ivjax as iv
from ivjax import Interval


def duffing(t, x):  # forced Duffing: x'' + 0.2 x' - x + x^3 = 0.3 cos(1.2 t)
    return jnp.stack([x[1], -0.2 * x[1] + x[0] - x[0] ** 3 + 0.3 * jnp.cos(1.2 * t)])


def duffing_mp(s, y):
    m = mpmath.mpf
    return [y[1], -m("0.2") * y[1] + y[0] - y[0] ** 3 + m("0.3") * mpmath.cos(m("1.2") * s)]


def mp_at(x0, t0, t1):
    with mpmath.workdps(20):
        sol = mpmath.odefun(duffing_mp, mpmath.mpf(t0), [mpmath.mpf(float(v)) for v in x0])
        return np.array([float(v) for v in sol(mpmath.mpf(t1))])


X0 = Interval(np.array([0.99, -0.01]), np.array([1.01, 0.01]))
T = np.linspace(0.5, 3.5, 11)  # starts at t = 0.5: the forcing's phase matters


def test_a_forced_duffing_oscillator_is_enclosed_forward_and_backward():
    res = iv.integrate(duffing, X0, T, time_dependent=True, order=6)
    lo, hi = np.asarray(res.boxes.lo)[-1], np.asarray(res.boxes.hi)[-1]
    for c in ([0.99, -0.01], [1.01, 0.01], [0.99, 0.01], [1.01, -0.01], [1.0, 0.0]):
        exact = mp_at(c, T[0], T[-1])
        assert np.all((lo <= exact) & (exact <= hi)), (c, exact, lo, hi)
    assert np.all(hi - lo < 0.05)
    # the autonomous reading of the same f (the forcing frozen at t = 0) ends elsewhere: the
    # time reached f
    frozen = mp_at([1.0, 0.0], 0.0, 3.0)
    assert not np.all((lo <= frozen) & (frozen <= hi))
    # backward from the final box, on the reversed grid, back to the start time
    back = iv.integrate(duffing, Interval(lo, hi), T[::-1], time_dependent=True, order=6)
    assert np.all(np.asarray(back.boxes.lo)[-1] <= np.asarray(X0.lo))
    assert np.all(np.asarray(back.boxes.hi)[-1] >= np.asarray(X0.hi))


def test_integrate_boxes_takes_the_time_under_jit():
    import jax

    run = jax.jit(lambda b, t: iv.integrate_boxes(duffing, b, t, time_dependent=True, method="box", order=4))
    boxes = Interval(np.stack([X0.lo, X0.lo + 0.005]), np.stack([X0.hi, X0.hi + 0.005]))
    res = run(boxes, T)
    assert res.boxes.shape == (2, T.size, 2)
    assert np.all(np.asarray(res.status) == iv.OK)
    exact = mp_at([1.0, 0.0], T[0], T[-1])
    assert np.all((np.asarray(res.boxes.lo)[0, -1] <= exact) & (exact <= np.asarray(res.boxes.hi)[0, -1]))


# x' = -p x + sin t: x(t) = C e^{-p t} + (p sin t - cos t) / (p² + 1), C from x(0) = 1
P_TRUE = 0.5
T_DATA = np.linspace(0.5, 6.0, 12)


def forced_decay(t, x, p):
    return -p[0] * x + jnp.sin(t)


def exact_decay(t, p=P_TRUE):
    c = 1.0 + 1.0 / (p**2 + 1)
    return c * np.exp(-p * t) + (p * np.sin(t) - np.cos(t)) / (p**2 + 1)


def data():
    rng = np.random.default_rng(4)
    return (exact_decay(T_DATA) + rng.uniform(-0.02, 0.02, T_DATA.size))[:, None]


def test_state_and_parameter_estimation_of_a_forced_model():
    y, e = data(), (-0.02, 0.02)
    x0 = Interval(np.array([0.95]), np.array([1.05]))
    # p as a zero-width uncertain parameter and the parameter estimator's chunk: one kernel
    # for both estimators
    point_p = Interval(np.array([P_TRUE]), np.array([P_TRUE]))
    est = iv.estimate_state(
        forced_decay, x0, T_DATA, y, e, p=point_p, t0=0.0, time_dependent=True, order=4,
        chunk_size=iv.estimation.CHUNK_SIZE,
    )  # fmt: skip
    truth = exact_decay(np.concatenate([[0.0], T_DATA]))
    lo, hi = np.asarray(est.boxes.lo)[:, 0], np.asarray(est.boxes.hi)[:, 0]
    assert est.boxes.shape == (T_DATA.size + 1, 1) and est.consistent
    assert np.all((lo <= truth) & (truth <= hi))
    assert np.all((hi - lo)[1:] <= 0.04 + 1e-9)  # the measurements' ±0.02 bound every box
    res = iv.estimate_parameters(
        forced_decay,
        Interval(np.array([1.0]), np.array([1.0])),
        Interval(np.array([0.1]), np.array([1.0])),
        T_DATA,
        y,
        e,
        0.005,
        t0=0.0,
        time_dependent=True,
        order=4,
    )
    pav = res.paving
    assert pav.contains(np.array([[P_TRUE]]))[0] > 0
    hull = pav.hull()
    assert float(hull.hi[0] - hull.lo[0]) < 0.2  # the data pin p down
    # the inner boxes hold: every p in them explains every measurement
    for lo_, hi_ in zip(pav.inner_lo[:, 0], pav.inner_hi[:, 0]):
        for q in (lo_, hi_, 0.5 * (lo_ + hi_)):
            assert np.all(np.abs(exact_decay(T_DATA, q)[:, None] - y) <= 0.02 + 1e-9)


@pytest.mark.slow  # a second filter to compile; the Duffing test shows the time reaching f too
def test_the_forced_data_read_without_the_forcing_are_inconsistent():
    y, e = data(), (-0.02, 0.02)
    unforced = iv.estimate_parameters(
        lambda x, p: -p[0] * x,
        Interval(np.array([1.0]), np.array([1.0])),
        Interval(np.array([0.1]), np.array([1.0])),
        T_DATA,
        y,
        e,
        0.01,
        t0=0.0,
        order=4,
    )
    assert unforced.status.proved_inconsistent


def test_a_time_dependent_model_in_the_wrong_form_is_refused_clearly():
    with pytest.raises(ValueError, match=r"f takes the time first"):
        iv.integrate(lambda x: -x, Interval(np.array([1.0]), np.array([1.1])), T, time_dependent=True)
    with pytest.raises(TypeError, match="time_dependent must be True or False"):
        iv.integrate(duffing, X0, T, time_dependent="yes")
    with pytest.raises(ValueError, match="bisect_x0=True with time_dependent=True"):
        iv.estimate_parameters(
            forced_decay, Interval(1.0, 1.1), Interval(0.1, 1.0), T_DATA, data(), (-0.02, 0.02), 0.1, t0=0.0,
            time_dependent=True, bisect_x0=True,
        )  # fmt: skip
