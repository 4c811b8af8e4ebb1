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
    with pytest.raises(TypeError, match=r"unknown option\(s\) \['ordr'\] \('ordr': did you mean 'order'\?\)"):
        call()


def test_a_misspelled_keyword_of_the_function_itself_is_suggested():
    with pytest.raises(TypeError, match=r"'casual': did you mean 'causal'\?.*own keywords"):
        iv.estimate_state(decay, X0, T, np.ones((3, 1)), (-1.0, 1.0), casual=False)
    with pytest.raises(TypeError, match=r"'raise_on_falure': did you mean 'raise_on_failure'\?"):
        iv.integrate(decay, X0, T, raise_on_falure=False)


def test_numpy_scalars_are_settings_and_jit_must_be_on():
    cfg = iv.IntegratorConfig(order=np.int32(4), min_step=np.float32(1e-6), remainder_tol=np.float32(0.01))
    assert cfg.order == 4
    with pytest.raises(ValueError, match="min_step must be a finite Python or NumPy number"):
        iv.IntegratorConfig(min_step=jnp.float64(1e-6))
    with jax.disable_jit(), pytest.raises(RuntimeError, match="does not run under jax.disable_jit"):
        iv.integrate(decay, X0, T, order=4, method="box")


def test_raise_on_failure_eagerly_and_under_jit():
    t = np.array([0.0, 0.5, 1.5])  # x' = x², x(0) = 1 blows up at t = 1
    with pytest.raises(iv.EnclosureError, match="t = 0.9"):
        iv.integrate(square, X0, t, order=4, method="box")
    for never in (False, np.False_):
        res = iv.integrate(square, X0, t, order=4, method="box", raise_on_failure=never)
        assert int(res.status) == iv.SUBSTEPS_EXHAUSTED
    with pytest.raises(iv.EnclosureError, match="towards a blow-up"):
        iv.integrate(square, X0, t, order=4, method="box", raise_on_failure=np.True_)
    # under jit the default returns the status; True refuses to run where it could not raise
    st = jax.jit(lambda tt: iv.integrate(square, X0, tt, order=4, method="box").status)(jnp.asarray(t))
    assert int(st) != iv.OK
    with pytest.raises(TypeError, match="raise_on_failure=True cannot raise under jax.jit"):
        jax.jit(lambda tt: iv.integrate(square, X0, tt, order=4, method="box", raise_on_failure=True).status)(
            jnp.asarray(t)
        )
    for bad in ("yes", 0, 1):
        with pytest.raises(ValueError, match="raise_on_failure must be None, True or False"):
            iv.integrate(square, X0, t, order=4, method="box", raise_on_failure=bad)


def test_centered_names_a_user_primitive_without_a_derivative():
    from jax.extend.core import Primitive
    from jax.interpreters import mlir

    my_sq = Primitive("ivjax_test_sq_no_jvp")
    my_sq.def_impl(lambda x: x * x)
    my_sq.def_abstract_eval(lambda x: x)
    mlir.register_lowering(my_sq, mlir.lower_fun(lambda x: x * x, multiple_results=False))

    @iv.rules.definterval(my_sq)
    def _rule(eqn, invals):
        return [iv.sqr(invals[0])]

    box = iv.Interval(np.array([1.0]), np.array([2.0]))
    assert float(iv.lift(lambda v: my_sq.bind(v))(box).hi[0]) >= 4.0
    with pytest.raises(iv.LiftError, match=r"centered: the mean-value form needs the derivative.*defjump"):
        iv.centered(lambda v: my_sq.bind(v))(box)
