"""The estimators' arguments and results say what they mean: error boxes must be boxes,
float32 inputs stand for decimals, a bad ``g`` is named, checkpoints belong to their
problem."""

import jax.numpy as jnp
import mpmath as mp
import numpy as np
import pytest

import ivjax as iv


def cubic_decay(x):  # x' = -x³
    return -(x**3)


def cubic_truth(t, x0=2.0):
    return [mp.mpf(1) / mp.sqrt(1 / mp.mpf(x0) ** 2 + 2 * mp.mpf(s)) for s in t]


T = np.linspace(0.1, 1.0, 10)
X0 = iv.Interval(np.array([1.9]), np.array([2.1]))
E = iv.Interval(np.array([-0.5]), np.array([0.5]))


def y_cubic():
    return np.array([[float(v)] for v in cubic_truth(T)])


def test_error_box_must_be_a_box():
    with pytest.raises(TypeError, match=r"e must be an ivjax.Interval.*e=\(-b, b\)"):
        iv.estimate_state(cubic_decay, X0, T, y_cubic(), np.array([0.5]), t0=0.0)
    # a (lo, hi) pair is a box
    est = iv.estimate_state(cubic_decay, X0, T, y_cubic(), (np.array([-0.5]), np.array([0.5])), t0=0.0, order=4)
    assert est.consistent


def test_float32_bounds_stand_for_the_decimals_they_round():
    lo32, hi32 = np.float32(1.1), np.float32(1.3)  # the box the user wrote: [1.1, 1.3]
    assert float(lo32) > 1.1 and float(hi32) < 1.3  # read exactly, float32 would exclude both ends
    y, wide = np.array([[1.2]]), (np.array([-0.2]), np.array([0.2]))
    t2, y = np.array([0.0, 0.01]), np.array([[1.2], [1.2]])
    est = iv.estimate_state(lambda x: -x, (np.array([lo32]), np.array([hi32])), t2, y, wide, order=4)
    assert float(est.boxes.lo[0, 0]) <= 1.1 and float(est.boxes.hi[0, 0]) >= 1.3
    # float32 measurements too: y = 1.3 in float32 with a zero error box still admits 1.3
    zero, x0 = (np.zeros(1), np.zeros(1)), (np.array([0.0]), np.array([2.0]))
    est = iv.estimate_state(lambda x: 0.0 * x, x0, t2[:1] + 1.0, np.array([[hi32]]), zero, t0=0.0, order=4)
    assert float(est.boxes.lo[1, 0]) <= 1.3 <= float(est.boxes.hi[1, 0])
    with pytest.warns(UserWarning, match="p is float32"):
        iv.estimate_state(
            lambda x, p: -p[0] * x, X0, T[:2], y_cubic()[:2], E, p=np.array([1.0], np.float32), t0=0.0, order=4
        )


def test_a_bad_observation_function_is_named():
    with pytest.raises(ValueError, match=r"calling g\(x, p\) with x of shape \(1,\).*g takes them too"):
        iv.estimate_state(lambda x, p: -p[0] * x, X0, T, y_cubic(), E, p=np.array([1.0]), g=lambda x: x, t0=0.0)
    with pytest.raises(ValueError, match="g must return real floating-point"):
        iv.estimate_state(cubic_decay, X0, T, y_cubic(), E, g=lambda x: (x > 0).astype(jnp.int32), t0=0.0)


def decay_p(x, p):
    return -p[0] * x


def test_a_checkpoint_belongs_to_its_problem(tmp_path):
    t = np.linspace(0.1, 0.5, 5)
    y = np.exp(-t)[:, None]
    x0 = iv.Interval(np.array([1.0]), np.array([1.0]))
    p0 = iv.Interval(np.array([0.5]), np.array([1.5]))
    e = iv.Interval(np.array([-0.02]), np.array([0.02]))
    ck = str(tmp_path / "ck.npz")
    kw = dict(t0=0.0, order=4, checkpoint=ck, checkpoint_every=0.0)
    first = iv.estimate_parameters(decay_p, x0, p0, t, y, e, 0.05, **kw)
    # the same problem resumes from the finished checkpoint: the same paving, and totals
    again = iv.estimate_parameters(decay_p, x0, p0, t, y, e, 0.05, **kw)
    assert np.array_equal(again.paving.inner_lo, first.paving.inner_lo)
    assert again.paving.meta["box_steps"] >= first.paving.meta["box_steps"]
    # tightened error bounds, another model constant, other data: refused, naming the file
    for change in (dict(e=e * 0.5), dict(f=lambda x, p: -1.01 * p[0] * x), dict(y=y * 1.001)):
        args = dict(f=decay_p, e=e, y=y) | change
        with pytest.raises(iv.CheckpointMismatchError, match="ck.npz"):
            iv.estimate_parameters(args["f"], x0, p0, t, args["y"], args["e"], 0.05, **kw)


def test_a_fingerprint_sees_the_program_and_its_captured_constants():
    import jax

    from ivjax._src.fingerprint import Fingerprint

    x, p = jax.ShapeDtypeStruct((2,), jnp.float64), jax.ShapeDtypeStruct((1,), jnp.float64)

    def of(fn, *extra):
        fp = Fingerprint().add_program("f", fn, x, p)
        for i, v in enumerate(extra):
            fp.add(f"v{i}", v)
        return fp.hexdigest()

    a, b = np.array([1.0, 2.0]), np.array([1.0, 2.5])
    assert of(lambda z, q: z * a) == of(lambda z, q: z * a.copy())  # the same program
    assert of(lambda z, q: z * a) != of(lambda z, q: z * b)  # a captured array's value
    assert of(lambda z, q: z * 2.0) != of(lambda z, q: z * 2.000001)  # a literal
    assert of(lambda z, q: z + q[0]) != of(lambda z, q: z - q[0])  # a primitive
    # the same bytes in another layout are another value
    assert of(None, np.zeros((2, 3))) != of(None, np.zeros((3, 2)))
    assert of(None, (1.0, 2.0)) != of(None, [1.0, (2.0,)])


def test_a_prior_must_be_a_box_and_a_scalar_pair_is_one_component():
    t = np.linspace(0.1, 0.5, 5)
    y, x0, e = np.exp(-0.5 * t)[:, None], iv.Interval(np.array([1.0]), np.array([1.0])), (-0.01, 0.01)
    with pytest.raises(TypeError, match=r"p0 must be an ivjax.Interval.*not a plain array or list.*p0=\(lo, hi\)"):
        iv.estimate_parameters(decay_p, x0, [0.1, 1.0], t, y, e, 0.1, t0=0.0, order=4)
    res = iv.estimate_parameters(decay_p, x0, (0.1, 1.0), t, y, e, 0.1, t0=0.0, order=4)
    assert res.paving.dim == 1 and res.status.code != "inconsistent"
    assert res.paving.meta["rejected_volume"] > 0.5  # the prior's width is 0.9: most of it is ruled out
    assert res.paving.contains(np.array([[0.5]]))[0] > 0


def test_one_time_alone_is_refused_with_what_is_needed():
    with pytest.raises(ValueError, match="at least two times are needed"):
        iv.estimate_state(cubic_decay, X0, np.array([0.0]), np.array([[2.0]]), E)
