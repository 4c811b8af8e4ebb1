"""Uncertain parameters as constant states (``ConstantStates``): the Taylor interpreter
evaluates what depends on the parameters alone once, with its tangents, instead of as
series. Its coefficients and Jacobians must enclose the point references at every
sample of the box (Lie derivatives by ``jvp``, and their ``jacfwd``) and be no wider than those of the same
right-hand side without the structure."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ivjax import Interval, compiler_options
from ivjax._src.taylor import coefficients_with_jacobians_and_values
from ivjax.taylor import ConstantStates, TaylorError, extend_parameters, taylor_coefficients

ORDER = 3  # the looped program does not grow with the order; the references (nested jvp) do


def every_rule(x, p):
    """Parameters through every series rule that has a constant-operand path."""
    return jnp.stack(
        [
            x[1] * p[0] + jnp.sin(p[1]) - jnp.atan(p[0]) * x[0],
            -jnp.sin(x[0]) * jnp.exp(p[0] * p[1]) - x[1] / (2.0 + p[0]) + jnp.sqrt(p[1]) * jnp.tanh(p[0]),
            p[1] ** 2 - x[0] * x[1] + jnp.dot(p, x[:2]) + jnp.log(2.0 + p[0]) * jnp.cos(x[2]),
        ]
    )


def lie_coefficients(f, z, order):
    """Point reference for any differentiable ``f`` (``jet`` has no rule for ``atan``):
    ``x[k] = (L_f^{k-1} f)(z) / k!`` with the Lie derivative ``L_f g = g' f`` by ``jvp``."""
    derivs, g = [], f
    for _ in range(order):
        derivs.append(g)
        g = (lambda h: lambda w: jax.jvp(h, (w,), (f(w),))[1])(g)
    fact = np.cumprod(np.arange(1, order + 1, dtype=float))
    return jnp.stack([d(z) / fact[k] for k, d in enumerate(derivs)])


@functools.cache
def _references_kernel(f, order):
    coef = lambda w: lie_coefficients(f, w, order)  # noqa: E731
    return jax.jit(jax.vmap(lambda w: (coef(w), jax.jacfwd(coef)(w))))


def references(f, zs, order):
    """``lie_coefficients`` and their Jacobians at the rows of ``zs``, compiled once per
    ``f`` and number of rows."""
    return [np.asarray(a) for a in _references_kernel(f, order)(jnp.asarray(zs))]


@functools.cache
def _coefficients_kernel(f, jacobians):
    # one box: compiled with the options of the library's own one-box kernels
    return jax.jit(
        lambda lo, hi: taylor_coefficients(f, Interval._raw(lo, hi), ORDER, jacobians=jacobians),
        compiler_options=compiler_options(1),
    )


def jit_coefficients(f, box, jacobians):
    """The coefficients (and Jacobians) under ``jit`` with a traced box, compiled once per ``f``."""
    return _coefficients_kernel(f, jacobians)(jnp.asarray(box.lo), jnp.asarray(box.hi))


@functools.cache
def flat(f, n):
    """The same right-hand side as one function of ``z`` (no structure for the interpreter;
    one function per ``f``, so that what is compiled for it is reused)."""
    return lambda z: jnp.concatenate([f(z[:n], z[n:]), jnp.zeros_like(z[n:])])


BOX = Interval(np.array([0.3, -0.2, 0.1, 0.5, 0.25]), np.array([0.31, -0.19, 0.11, 0.52, 0.26]))


def samples(box, k, seed=0):
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    return np.random.default_rng(seed).uniform(lo, hi, (k, lo.size))


def assert_encloses(enc: Interval, ref, rel=1e-12):
    tol = rel * (1 + np.abs(ref))  # the references' own float rounding
    assert np.all(np.asarray(enc.lo) <= ref + tol) and np.all(ref - tol <= np.asarray(enc.hi))


def test_coefficients_and_jacobians_enclose_the_point_series():
    g = ConstantStates(every_rule, 3)
    c, J = jit_coefficients(g, BOX, jacobians=True)
    plain = jit_coefficients(g, BOX, jacobians=False)
    for ref, jref in zip(*references(g, samples(BOX, 6), ORDER)):
        assert_encloses(Interval(np.asarray(c.lo)[1:], np.asarray(c.hi)[1:]), ref)
        assert_encloses(Interval(np.asarray(plain.lo)[1:], np.asarray(plain.hi)[1:]), ref)
        assert_encloses(Interval(np.asarray(J.lo)[1:], np.asarray(J.hi)[1:]), jref)
    # the parameters' own rows: exactly (p, 0, ...) with tangents (e_p, 0, ...)
    assert np.array_equal(np.asarray(c.lo)[0], np.asarray(BOX.lo))
    assert np.all(np.asarray(c.lo)[1:, 3:] == 0) and np.all(np.asarray(c.hi)[1:, 3:] == 0)
    assert np.array_equal(np.asarray(J.lo)[0, 3:], np.eye(5)[3:]) and np.all(np.asarray(J.hi)[1:, 3:] == 0)
    assert np.array_equal(np.asarray(J.hi)[0, 3:], np.eye(5)[3:]) and np.all(np.asarray(J.lo)[1:, 3:] == 0)


@pytest.mark.slow  # a measure of tightness (a third compile); containment is the test above
def test_coefficients_and_jacobians_are_no_wider_than_without_the_structure():
    g = ConstantStates(every_rule, 3)
    c, J = jit_coefficients(g, BOX, jacobians=True)
    c_flat, J_flat = jit_coefficients(flat(every_rule, 3), BOX, jacobians=True)
    plain = jit_coefficients(g, BOX, jacobians=False)
    # no wider than the series of the unstructured right-hand side (a product with a
    # constant is one term instead of a Cauchy sum whose other terms are zeros)
    for a, b in ((c, c_flat), (plain, c_flat), (J, J_flat)):
        wa, wb = np.asarray(a.hi - a.lo), np.asarray(b.hi - b.lo)
        assert np.all(wa <= wb * (1 + 1e-9) + 1e-300)


def no_structure(z):
    """Tangents on both operands of products, a quotient, ``dot_general``, ``exp``, ``sin``
    and ``log`` (each unary rule's order 0 is ``exp``'s or ``sin``'s path), and float
    constants beside the state in linear primitives (``concatenate``, ``pad``, ``select_n``)."""
    a = jnp.where(jnp.array([True, False, True]), jnp.concatenate([z[:2], jnp.array([0.5])]), 2.0)
    return jnp.stack(
        [
            z[1] * jnp.exp(-0.2 * z[0]) + z[1] / (2.0 + z[0] ** 2),
            -jnp.sin(z[0]) + jnp.dot(z[:2], z[1:]),
            jnp.log(2.0 + z[2] ** 2) * z[0],
        ]
    ) + a * jnp.pad(z[1:], (0, 1), constant_values=0.25)


BOX3 = Interval(np.array([0.3, -0.2, 0.1]), np.array([0.31, -0.19, 0.12]))


def one_state_one_parameter(x, p):
    return -p * x + jnp.exp(p) / (1.0 + x**2)


def assert_same_to_rounding(a: Interval, b: Interval):
    """The same enclosure up to the rounding of another fusion of the program."""
    alo, ahi, blo, bhi = (np.asarray(v) for v in (a.lo, a.hi, b.lo, b.hi))
    scale = 1.0 + np.abs(blo) + np.abs(bhi)
    assert np.all(np.abs(alo - blo) <= 1e-13 * scale) and np.all(np.abs(ahi - bhi) <= 1e-13 * scale)


@pytest.mark.parametrize(
    "f, reference, box",
    [
        (ConstantStates(every_rule, 3), ConstantStates(every_rule, 3), BOX),
        (no_structure, no_structure, BOX3),
        (
            ConstantStates(one_state_one_parameter, 1),
            ConstantStates(one_state_one_parameter, 1),
            Interval(np.array([0.5, -0.3]), np.array([0.6, -0.25])),
        ),
    ],
    ids=["constant_states", "no_structure", "n=1"],
)
def test_one_run_gives_the_box_its_jacobians_and_each_other_box_its_own_coefficients(f, reference, box):
    """What a validated step asks of one looped run: the coefficients and Jacobians over
    the box, and the coefficients at a point and over a wider box (the a priori
    enclosure) in the value slots beside them. Each must contain the point references
    over its own box and be the enclosure a separate run gives it, under ``jit``."""
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    point, w = (lo + hi) / 2, hi - lo
    others = Interval(np.stack([point, lo - w / 2]), np.stack([point, hi + w / 2]))
    run = jax.jit(
        lambda lo, hi, olo, ohi: coefficients_with_jacobians_and_values(
            f, Interval._raw(lo, hi), Interval._raw(olo, ohi), ORDER
        ),
        compiler_options=compiler_options(1),
    )
    c, J, oc = run(box.lo, box.hi, others.lo, others.hi)
    assert oc.shape == (2, ORDER + 1, lo.size) and J.shape == (ORDER + 1, lo.size, lo.size)
    c_alone, J_alone = jit_coefficients(f, box, jacobians=True)
    assert_same_to_rounding(c, c_alone)
    assert_same_to_rounding(J, J_alone)
    # the references at samples of the box, at the point and at samples of the wider box, in one compiled call
    qs = [samples(box, 2), point[None], samples(Interval(others.lo[1], others.hi[1]), 3, seed=2)]
    refs, jrefs = references(reference, np.concatenate(qs), ORDER)
    for ref, jref in zip(refs[:2], jrefs[:2]):
        assert_encloses(Interval(np.asarray(c.lo)[1:], np.asarray(c.hi)[1:]), ref)
        assert_encloses(Interval(np.asarray(J.lo)[1:], np.asarray(J.hi)[1:]), jref)
    for e, own_refs in ((0, refs[2:3]), (1, refs[3:])):
        mine = Interval(np.asarray(oc.lo)[e], np.asarray(oc.hi)[e])
        assert_same_to_rounding(mine, jit_coefficients(f, Interval(others.lo[e], others.hi[e]), jacobians=False))
        for ref in own_refs:
            assert_encloses(Interval(np.asarray(mine.lo)[1:], np.asarray(mine.hi)[1:]), ref)
        assert np.array_equal(np.asarray(mine.lo)[0], np.asarray(others.lo)[e])  # coefficient 0: the box


def test_one_state_one_parameter_under_jit_with_a_traced_box():
    g = ConstantStates(lambda x, p: -p * x + jnp.exp(p), 1)

    @jax.jit
    def coefficients(lo, hi):
        return taylor_coefficients(g, Interval._raw(lo, hi), ORDER, jacobians=True)

    lo, hi = jnp.array([0.5, -0.3]), jnp.array([0.6, -0.25])
    c, J = coefficients(lo, hi)
    c_eager, J_eager = taylor_coefficients(g, Interval(np.asarray(lo), np.asarray(hi)), ORDER, jacobians=True)
    assert np.array_equal(np.asarray(c.lo), np.asarray(c_eager.lo))
    assert np.array_equal(np.asarray(J.hi), np.asarray(J_eager.hi))
    for ref, jref in zip(*references(g, samples(Interval(np.asarray(lo), np.asarray(hi)), 6, seed=1), ORDER)):
        assert_encloses(Interval(np.asarray(c.lo)[1:], np.asarray(c.hi)[1:]), ref)
        assert_encloses(Interval(np.asarray(J.lo)[1:], np.asarray(J.hi)[1:]), jref)


def test_a_right_hand_side_of_the_parameters_alone():
    """``x' = p²``: the output is itself a constant series, ``x(t) = x0 + p² t``."""
    g = ConstantStates(lambda x, p: p**2, 1)
    c, J = taylor_coefficients(g, Interval(np.array([1.0, 3.0]), np.array([1.0, 3.0])), 4, jacobians=True)
    assert np.asarray(c.lo)[0, 0] == 1.0 == np.asarray(c.hi)[0, 0]
    assert np.asarray(c.lo)[1, 0] <= 9.0 <= np.asarray(c.hi)[1, 0] < 9.0 + 1e-13
    assert np.all(np.abs(np.asarray(c.lo)[2:]) < 1e-300) and np.all(np.abs(np.asarray(c.hi)[2:]) < 1e-300)
    assert np.asarray(J.lo)[1, 0, 1] <= 6.0 <= np.asarray(J.hi)[1, 0, 1]  # d(p²)/dp
    assert np.all(np.abs(np.asarray(J.lo)[2:]) < 1e-300) and np.all(np.abs(np.asarray(J.hi)[2:]) < 1e-300)


def test_extend_parameters_is_the_structured_right_hand_side():
    g = extend_parameters(every_rule, 3)
    assert isinstance(g, ConstantStates)
    z = jnp.asarray(samples(BOX, 1)[0])
    assert np.array_equal(np.asarray(g(z)), np.asarray(flat(every_rule, 3)(z)))


def test_a_jump_in_the_parameters_is_refused_by_name():
    """A jump with no series rule (floor) is refused, not treated as a constant."""
    with pytest.raises(TaylorError, match="'floor'"):
        box = Interval(np.array([1.0, 0.5]), np.array([1.1, 0.6]))
        taylor_coefficients(ConstantStates(lambda x, p: jnp.floor(p) * x, 1), box, 3)


@pytest.mark.parametrize(
    "rhs, decided",
    [
        (lambda x, p: -jnp.abs(p) * x, True),  # p > 0 on the box: abs(p) = p
        (lambda x, p: jnp.where(p > 0.55, 1.0, 0.0) * x, False),
        (lambda x, p: jnp.sign(p - 0.55) * x, False),
        (lambda x, p: -jnp.maximum(p, 0.2) * x, True),
    ],
)
def test_a_kink_or_jump_in_the_parameters_takes_its_branch_or_gives_no_bound(rhs, decided):
    """A switch the parameter box decides is its branch (the smooth model's coefficients);
    one inside the box gives no finite coefficient (with tangents too): never a constant
    that would be false on part of the box."""
    box = Interval(np.array([1.0, 0.5]), np.array([1.1, 0.6]))
    for jacobians in (False, True):
        res = taylor_coefficients(ConstantStates(rhs, 1), box, 3, jacobians=jacobians)
        c = res[0] if jacobians else res
        lo, hi = np.asarray(c.lo)[1:, 0], np.asarray(c.hi)[1:, 0]
        if decided:
            smooth = taylor_coefficients(ConstantStates(lambda x, p: -p * x, 1), box, 3, jacobians=jacobians)
            s = smooth[0] if jacobians else smooth
            np.testing.assert_allclose(lo, np.asarray(s.lo)[1:, 0], rtol=1e-12)
            np.testing.assert_allclose(hi, np.asarray(s.hi)[1:, 0], rtol=1e-12)
        else:
            assert np.all(np.isinf(lo) | np.isinf(hi)), (lo, hi)


def test_a_switch_of_the_parameters_selecting_state_terms_keeps_every_branch_and_no_false_tangent():
    """``where(p > 0.55, x, -x)`` on p in [0.5, 0.6]: each parameter keeps one branch for all
    time, so without tangents the coefficients are the hull of both branches'; with
    tangents in p (the mean-value and Lohner steps) the jump has no derivative, so no
    finite tangent; on [0.56, 0.6] the branch itself."""
    f = ConstantStates(lambda x, p: jnp.where(p > 0.55, x, -x), 1)
    box = Interval(np.array([1.0, 0.5]), np.array([1.1, 0.6]))
    hull = taylor_coefficients(f, box, 3)
    for sign in (1.0, -1.0):
        branch = taylor_coefficients(ConstantStates(lambda x, p, s=sign: s * x, 1), box, 3)
        slack = 1e-15 * np.abs(np.asarray(branch.hi))  # the branch's own product with s rounds outward
        assert np.all(np.asarray(hull.lo) <= np.asarray(branch.lo) + slack)
        assert np.all(np.asarray(branch.hi) - slack <= np.asarray(hull.hi))
    c, J = taylor_coefficients(f, box, 3, jacobians=True)
    assert np.all(np.isinf(np.asarray(J.lo)[1:, 0])) and np.all(np.isinf(np.asarray(J.hi)[1:, 0]))
    decided = Interval(np.array([1.0, 0.56]), np.array([1.1, 0.6]))
    c, J = taylor_coefficients(f, decided, 3, jacobians=True)
    ref, Jref = taylor_coefficients(ConstantStates(lambda x, p: x, 1), decided, 3, jacobians=True)
    np.testing.assert_allclose(np.asarray(c.lo), np.asarray(ref.lo), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(J.hi), np.asarray(Jref.hi), rtol=1e-14, atol=1e-300)
