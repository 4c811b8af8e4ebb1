"""One configuration vocabulary: ``config=`` or the same keywords everywhere, and what
``raise_on_failure`` does eagerly and under ``jit``."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ivjax as iv


def decay(x):
    return -x


def square(x):
    return x * x


X0 = iv.Interval(np.array([1.0]), np.array([1.0]))
T = np.linspace(0.0, 1.0, 3)


def test_config_and_keywords_are_the_same_settings():
    cfg = iv.IntegratorConfig(order=4, method="box", remainder_tol=1e-2)
    a = iv.integrate(decay, X0, T, config=cfg)
    b = iv.integrate(decay, X0, T, order=4, method="box", remainder_tol=1e-2)
    assert np.array_equal(np.asarray(a.boxes.lo), np.asarray(b.boxes.lo))
    assert np.array_equal(np.asarray(a.boxes.hi), np.asarray(b.boxes.hi))
    c = iv.integrate_boxes(decay, iv.Interval(X0.lo[None], X0.hi[None]), T, order=4, method="box", remainder_tol=1e-2)
    assert np.array_equal(np.asarray(c.boxes.hi)[0], np.asarray(a.boxes.hi))
    for call in (
        lambda: iv.integrate(decay, X0, T, config=cfg, order=6),
        lambda: iv.estimate_state(decay, X0, T, np.ones((3, 1)), (-1.0, 1.0), config=cfg, order=6),
    ):
        with pytest.raises(TypeError, match="either as config= or as keywords"):
            call()


@pytest.mark.parametrize(
    "call",
    [
        lambda: iv.integrate(decay, X0, T, ordr=4),
        lambda: iv.integrate_boxes(decay, iv.Interval(X0.lo[None], X0.hi[None]), T, ordr=4),
        lambda: iv.estimate_state(decay, X0, T, np.ones((3, 1)), (-1.0, 1.0), ordr=4),
        lambda: iv.estimate_parameters(
            lambda x, p: -p[0] * x,
            X0,
            (np.array([0.5]), np.array([1.5])),
            T,
            np.ones((3, 1)),
            (-1.0, 1.0),
            0.1,
            ordr=4,
        ),
    ],
)
def test_an_unknown_option_is_refused_by_name(call):
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['ordr'\]; the integrator's options are \['order'"):
        call()


def test_raise_on_failure_eagerly_and_under_jit():
    t = np.array([0.0, 0.5, 1.5])  # x' = x², x(0) = 1 blows up at t = 1
    with pytest.raises(iv.EnclosureError, match="t = 0.9"):
        iv.integrate(square, X0, t, order=4, method="box")
    res = iv.integrate(square, X0, t, order=4, method="box", raise_on_failure=False)
    assert int(res.status) != iv.OK
    # under jit the default returns the status; True refuses to run where it could not raise
    st = jax.jit(lambda tt: iv.integrate(square, X0, tt, order=4, method="box").status)(jnp.asarray(t))
    assert int(st) != iv.OK
    with pytest.raises(TypeError, match="raise_on_failure=True cannot raise under jax.jit"):
        jax.jit(lambda tt: iv.integrate(square, X0, tt, order=4, method="box", raise_on_failure=True).status)(
            jnp.asarray(t)
        )
    with pytest.raises(ValueError, match="raise_on_failure must be None, True or False"):
        iv.integrate(square, X0, t, order=4, method="box", raise_on_failure="yes")
