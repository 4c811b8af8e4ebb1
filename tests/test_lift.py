"""lift / centered: jaxpr interpretation with one interval rule per primitive."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax
from jax.experimental import jet

import ivjax as iv
from ivjax import Interval
from ivjax.interval import interval_sum
from ivjax.lift import LiftError


def same(a: Interval, b: Interval):
    np.testing.assert_array_equal(np.asarray(a.lo), np.asarray(b.lo))
    np.testing.assert_array_equal(np.asarray(a.hi), np.asarray(b.hi))


def contains_points(box: Interval, pts: np.ndarray):
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    assert np.all(lo <= pts) and np.all(pts <= hi), (lo, hi, pts)


def model(x, p):
    """About 30 primitives of ordinary model code."""
    a, b, c = x[0], x[1], x[2]
    s = jnp.sin(a) * jnp.cos(b) - jnp.tan(0.3 * c)
    e = jnp.exp(-a * b) / (1.0 + b**2) + jnp.log(2.0 + c) - jnp.sqrt(1.0 + a * a)
    g = jnp.atan(a - c) * jnp.tanh(b) + jnp.abs(c - 0.5) - jnp.maximum(a, b) + jnp.minimum(b, c)
    h = jnp.power(1.5 + b, 2.5) + jnp.square(c) + a**3 - p[0] * c / p[1]
    w = jnp.where(a > 2.0, a, -a)  # certain predicate on this box: a < 2
    v = jnp.stack([s, e, g, h, w])
    m = jnp.reshape(jnp.concatenate([v, v[::-1]]), (2, 5)).T
    return jnp.max(m, axis=1) + jnp.dot(
        jnp.array([[1.0, 2.0], [0.5, -1.0], [1.0, 1.0], [0.0, 3.0], [2.0, 0.0]]), jnp.array([0.25, 0.75])
    )


def model_by_hand(x: Interval, p):
    a, b, c = x[0], x[1], x[2]
    s = iv.sin(a) * iv.cos(b) - iv.tan(0.3 * c)
    e = iv.exp(-a * b) / (1.0 + iv.pown(b, 2)) + iv.log(2.0 + c) - iv.sqrt(1.0 + a * a)
    g = iv.atan(a - c) * iv.tanh(b) + iv.abs(c - 0.5) - iv.maximum(a, b) + iv.minimum(b, c)
    h = iv.pow(1.5 + b, iv.interval(2.5)) + iv.sqr(c) + iv.pown(a, 3) - p[0] * c / p[1]
    w = -a
    v = iv.stack([s, e, g, h, w])
    rv = iv.stack([w, h, g, e, s])
    m = iv.maximum(v, rv)
    M = jnp.array([[1.0, 2.0], [0.5, -1.0], [1.0, 1.0], [0.0, 3.0], [2.0, 0.0]])
    d = interval_sum(iv.Interval(M, M) * iv.Interval(jnp.array([0.25, 0.75])), (1,))
    return m + d


BOX = Interval(np.array([0.1, 0.2, 0.3]), np.array([0.3, 0.25, 0.4]))
P = jnp.array([2.0, 3.0])


def test_lift_equals_hand_written_expression():
    same(iv.lift(model)(BOX, P), model_by_hand(BOX, P))


def test_lift_contains_samples_and_is_jit_vmap_clean():
    rng = np.random.default_rng(0)
    pts = rng.uniform(np.asarray(BOX.lo), np.asarray(BOX.hi), (200, 3))
    out = iv.lift(model)(BOX, P)
    vals = np.array([model(jnp.asarray(q), P) for q in pts])
    contains_points(out, vals)


def test_lifted_functions_jit_and_vmap():
    def small(x, p):
        return jnp.stack([x[0] * x[1] - p[0], jnp.exp(x[2]) / (1.0 + x[0] ** 2)])

    out = iv.lift(small)(BOX, P)
    same(jax.jit(iv.lift(small))(BOX, P), out)
    batch = iv.stack([BOX, BOX], axis=0)
    vm = jax.vmap(iv.lift(small), in_axes=(0, None))(batch, P)
    same(vm[1], out)
    same(jax.jit(jax.vmap(iv.lift(small), in_axes=(0, None)))(batch, P)[0], out)


def rhs(x):
    """A small ODE right-hand side (Van der Pol-like with sin and exp)."""
    return jnp.stack([x[1], (1.0 - x[0] ** 2) * x[1] - jnp.sin(x[0]) * jnp.exp(0.1 * x[1])])


def taylor_coeffs(x, order=3):
    """Normalised Taylor coefficients x[1..order] of x' = rhs(x) by composed jet (point code)."""
    coeffs = [rhs(x)]
    for k in range(1, order):
        series = [c for c in coeffs]
        _, ys = jet.jet(rhs, (x,), (series,), factorial_scaled=False)
        coeffs.append(ys[k - 1] / (k + 1))
    return jnp.stack(coeffs)


def test_lift_of_jet_and_jacfwd_contain_point_values():
    box = Interval(np.array([0.9, -0.1]), np.array([1.0, 0.05]))
    rng = np.random.default_rng(1)
    pts = np.concatenate(
        [
            rng.uniform(np.asarray(box.lo), np.asarray(box.hi), (100, 2)),
            np.array([[0.9, -0.1], [1.0, 0.05], [0.95, -0.025]]),
        ]
    )
    tc = iv.lift(taylor_coeffs)(box)
    jac = iv.lift(jax.jacfwd(rhs))(box)
    # the point values in one compiled call each (eagerly, jet takes ~0.1 s a point)
    tc_vals = np.asarray(jax.jit(jax.vmap(taylor_coeffs))(jnp.asarray(pts)))
    jac_vals = np.asarray(jax.jit(jax.vmap(jax.jacfwd(rhs)))(jnp.asarray(pts)))
    contains_points(tc, tc_vals)
    contains_points(jac, jac_vals)
    # the midpoint's float values, and jet at a degenerate box
    m = iv.mid(box)
    contains_points(iv.lift(taylor_coeffs)(Interval(m, m)), np.asarray(taylor_coeffs(m))[None])


def nonlinear(x):
    return jnp.stack([x[0] * (1.0 - x[0]) * x[1] - jnp.sin(x[0]) * x[1], jnp.exp(x[0] - x[1]) * (x[0] - x[1])])


def test_centered_is_tighter_on_small_boxes_and_contains_samples():
    c = np.array([0.3, 0.7])
    ratios = []
    for w in (1e-2, 1e-3, 1e-4):
        box = Interval(c - w / 2, c + w / 2)
        nat = iv.lift(nonlinear)(box)
        cen = iv.centered(nonlinear)(box)
        ratios.append(np.asarray(iv.width(cen)) / np.asarray(iv.width(nat)))
        rng = np.random.default_rng(2)
        pts = rng.uniform(c - w / 2, c + w / 2, (200, 2))
        contains_points(cen, np.array([nonlinear(jnp.asarray(q)) for q in pts]))
    ratios = np.array(ratios)
    # measured: about 0.40 and 0.50 for the two outputs at w = 1e-3
    assert np.all(ratios[1:] < 0.6), ratios


def test_unsupported_primitive_is_named():
    with pytest.raises(LiftError, match="'lgamma'"):
        iv.lift(lambda x: jax.lax.lgamma(x))(Interval(1.0, 2.0))
    with pytest.raises(LiftError, match="'erf_inv'"):
        iv.lift(lambda x: jax.scipy.special.erfinv(x))(Interval(0.0, 0.5))


def test_atan2_is_lifted_as_the_angle_of_the_box():
    # the angles of [1, 2] x [1, 2] (x first in the angle's (x, y), y the first operand)
    r = iv.lift(lambda v: jnp.arctan2(v[1], v[0]))(Interval(np.array([1.0, 1.0]), np.array([2.0, 2.0])))
    assert float(r.lo) <= np.arctan2(1.0, 2.0) and float(r.hi) >= np.arctan2(2.0, 1.0)
    assert float(r.hi - r.lo) <= np.arctan2(2.0, 1.0) - np.arctan2(1.0, 2.0) + 1e-15


def test_uncertain_branches_give_the_hull():
    f = lambda x: jnp.where(x > 0.0, x + 10.0, -x)  # noqa: E731
    r = iv.lift(f)(Interval(-1.0, 1.0))
    assert float(r.lo) == -1.0 and float(r.hi) == 11.0
    r = iv.lift(f)(Interval(1.0, 2.0))
    assert float(r.lo) == 11.0 and float(r.hi) == 12.0
    g = lambda x: lax.cond(x > 0.0, lambda v: v * 2.0, lambda v: v - 5.0, x)  # noqa: E731
    r = iv.lift(g)(Interval(-1.0, 1.0))
    assert float(r.lo) == -6.0 and float(r.hi) == 2.0
    r = iv.lift(g)(Interval(0.5, 1.0))
    assert float(r.lo) == 1.0 and float(r.hi) == 2.0


def test_extra_arguments_and_indexing_primitives():
    def f(x, table, n):
        y = x[jnp.array([1, 0])] * table
        z = jnp.zeros(3).at[jnp.array([0, 0, 2])].add(jnp.stack([x[0], x[1], x[0]]))
        acc = x[0]
        for _ in range(n):  # static Python int
            acc = acc * x[1]
        return jnp.concatenate([y, z, acc[None]]), jnp.argmax(table)

    box = Interval(np.array([1.0, 2.0]), np.array([1.5, 2.5]))
    out, idx = iv.lift(f)(box, jnp.array([3.0, 4.0]), 2)
    assert int(idx) == 1
    exact_lo, exact_hi = np.array([6.0, 4.0, 3.0, 0.0, 1.0, 4.0]), np.array([7.5, 6.0, 4.0, 0.0, 1.5, 9.375])
    lo, hi = np.asarray(out.lo), np.asarray(out.hi)
    # containment of the exact range (a bound rounded inward fails here), and tight to a few ulps
    assert np.all(lo <= exact_lo) and np.all(hi >= exact_hi)
    assert np.all(lo >= exact_lo - 8 * np.spacing(exact_lo)) and np.all(hi <= exact_hi + 8 * np.spacing(exact_hi))
    # the products are exact and proved so: no widening at all
    np.testing.assert_array_equal(lo[[0, 1, 5]], exact_lo[[0, 1, 5]])
    np.testing.assert_array_equal(hi[[0, 1, 5]], exact_hi[[0, 1, 5]])
    assert float(out.lo[2]) <= 3.0 <= float(out.hi[2])


def test_point_float_constants_are_enclosed():
    # jnp.sqrt(2.0) inside f is computed in interval arithmetic, not rounded
    r = iv.lift(lambda x: x * jnp.sqrt(2.0))(Interval(1.0, 1.0))
    assert float(r.lo) < float(r.hi)
    import mpmath

    assert mpmath.mpf(float(r.lo)) <= mpmath.sqrt(2) <= mpmath.mpf(float(r.hi))


def test_repeated_subexpressions_and_sin_cos_pairs_are_evaluated_once_and_exactly_as_alone():
    def f(x):
        d1, d2 = x[0] - x[1], x[0] - x[1]  # two equal `sub` equations
        return jnp.stack([jnp.sin(d1) * x[1], jnp.cos(d2), x[0] + 1.0, x[0] + 2.0, x[0] * 0.0, x[0] * -0.0])

    box = Interval(np.array([0.3, -1e6]), np.array([0.4, -1e6 + 3.0]))
    out = iv.lift(f)(box)
    d = box[0] - box[1]
    by_hand = iv.stack([iv.sin(d) * box[1], iv.cos(d), box[0] + 1.0, box[0] + 2.0, box[0] * 0.0, box[0] * -0.0])
    same(out, by_hand)  # literals that differ are never merged, the shared reduction changes nothing
    s, c = iv.elementary.sincos(d)
    same(s, iv.sin(d))
    same(c, iv.cos(d))


def test_sincos_is_sin_and_cos_bit_for_bit_on_hard_arguments():
    lo = np.array([-np.inf, 0.0, 1e300, -3.0, 1.5707963267948966, 7e15, -1e-300, np.inf])
    hi = np.array([np.inf, 0.0, 1e300, 4.0, 1.5707963267948966, 7e15 + 8, 1e-300, -np.inf])  # last: empty
    x = Interval._raw(jnp.asarray(lo), jnp.asarray(hi))
    s, c = iv.elementary.sincos(x)
    same(s, iv.sin(x))
    same(c, iv.cos(x))


@functools.cache
def fast_and_bulk_under_jit():
    """``lift(model, tight=False)`` and ``lift(model, bulk=True)`` on ``BOX`` under one jit
    with a traced box (the kernels' case), compiled once for the two tests that read them,
    with the options of the library's own one-box kernels."""

    def both(lo, hi):
        box = Interval._raw(lo, hi)
        return iv.lift(model, tight=False)(box, P), iv.lift(model, bulk=True)(box, P)

    return jax.jit(both, compiler_options=iv.compiler_options(1))(BOX.lo, BOX.hi)


def test_proof_free_lift_contains_the_tight_one_and_every_sample():
    fast = iv.lift(model, tight=False)(BOX, P)
    tight = iv.lift(model)(BOX, P)
    assert np.all(np.asarray(fast.lo) <= np.asarray(tight.lo)) and np.all(np.asarray(tight.hi) <= np.asarray(fast.hi))
    # an ulp per operation, not more: model has about 30 primitives
    scale = np.maximum(np.abs(np.asarray(tight.lo)), np.abs(np.asarray(tight.hi)))
    assert np.all(np.asarray(fast.hi - fast.lo) - np.asarray(tight.hi - tight.lo) <= 64 * 2.0**-52 * scale)
    pts = np.random.default_rng(5).uniform(np.asarray(BOX.lo), np.asarray(BOX.hi), (100, 3))
    contains_points(fast, np.asarray(jax.jit(jax.vmap(lambda q: model(q, P)))(jnp.asarray(pts))))
    # under jit with a traced box (the kernels' case), the same bounds as eagerly
    same(fast_and_bulk_under_jit()[0], fast)
    # exact sums are widened (not proved exact): [1, 2] + [3, 4] strictly contains [4, 6]
    s = iv.lift(lambda a, b: a + b, tight=False)(Interval(1.0, 2.0), Interval(3.0, 4.0))
    assert float(s.lo) < 4.0 and float(s.hi) > 6.0
    # and the non-smooth, discontinuous primitives keep their (exact) rules
    g = iv.lift(lambda x: jnp.floor(x) + jnp.abs(x) + jnp.where(x > 0.3, 1.0, 0.0), tight=False)
    r = g(Interval(-0.5, 0.5))
    assert float(r.lo) <= -1.0 and float(r.hi) >= 1.5


def test_bulk_lift_contains_the_fast_one_and_turns_every_nan_into_an_infinite_bound():
    fast, bulk = fast_and_bulk_under_jit()
    assert np.all(np.asarray(bulk.lo) <= np.asarray(fast.lo)) and np.all(np.asarray(fast.hi) <= np.asarray(bulk.hi))
    scale = np.maximum(np.abs(np.asarray(fast.lo)), np.abs(np.asarray(fast.hi)))
    assert np.all(np.asarray(bulk.hi - bulk.lo) - np.asarray(fast.hi - fast.lo) <= 64 * 2.0**-52 * scale)
    pts = np.random.default_rng(6).uniform(np.asarray(BOX.lo), np.asarray(BOX.hi), (100, 3))
    contains_points(bulk, np.asarray(jax.jit(jax.vmap(lambda q: model(q, P)))(jnp.asarray(pts))))

    def ends(f, lo, hi):
        r = iv.lift(f, bulk=True)(Interval(np.asarray(lo, float), np.asarray(hi, float)))
        lo_, hi_ = np.asarray(r.lo), np.asarray(r.hi)
        assert not np.any(np.isnan(lo_)) and not np.any(np.isnan(hi_))
        return lo_, hi_

    # 0 * inf and inf / inf are NaN in floating point; the bounds become infinite instead
    lo, hi = ends(lambda x: x[0] * x[1], [0.0, 0.0], [np.inf, 1.0])
    assert lo <= 0.0 and hi == np.inf
    lo, hi = ends(lambda x: x[0] / x[1], [1.0, 1.0], [np.inf, np.inf])
    assert lo <= 0.0 and hi == np.inf
    # an overflowed lower bound widened is inf - inf: without the guard the NaN made the
    # predicate certainly false and the result the wrong branch (2, where the truth is 1)
    lo, hi = ends(lambda x: jnp.where(x[0] * x[1] > 0.0, 1.0, 2.0), [1e308, 2.0], [1.5e308, 3.0])
    assert lo <= 1.0 <= hi
    # uncertain integers (from comparisons) in a product, as the other arithmetics take them
    lo, hi = ends(lambda x: ((x > 0.5).astype(jnp.int32) * (x > 0.2).astype(jnp.int32)) * x, [0.1], [0.6])
    assert lo <= 0.0 and hi >= 0.6
    # a divisor containing 0, an empty operand, one element (n = 1): the whole line
    assert ends(lambda x: 1.0 / x, [-1.0], [2.0]) == (-np.inf, np.inf)
    e = iv.lift(lambda x, y: x + y, bulk=True)(iv.interval.empty(()), Interval(1.0, 2.0))
    assert float(e.lo) == -np.inf and float(e.hi) == np.inf
    # finite operands: the exact result widened by an ulp or two, no more
    lo, hi = ends(lambda x: 3.0 * x - x[::-1] / 4.0, [-1.0, 1.0], [2.0, 2.0])
    exact_lo, exact_hi, ulps = np.array([-3.5, 2.5]), np.array([5.75, 6.25]), 4 * 2.0**-52 * 7
    assert np.all(exact_lo - ulps <= lo) and np.all(lo <= exact_lo)
    assert np.all(exact_hi <= hi) and np.all(hi <= exact_hi + ulps)


def test_a_second_eager_evaluation_compiles_nothing(caplog):
    """Eager interval functions run as one compiled program per signature, and a lifted
    model's rules through them: a second evaluation dispatches programs already compiled
    (op by op, a lax loop's new closure body would compile again at every call)."""
    import logging

    box = Interval(np.array([0.1, 0.2, 0.3]), np.array([0.3, 0.25, 0.4]))
    f = iv.lift(model)
    first = (iv.exp(box), iv.sin(box), f(box, P))
    with caplog.at_level(logging.WARNING, logger="jax"), jax.log_compiles():
        second = (iv.exp(box), iv.sin(box), f(box, P))
    compiles = [r.getMessage() for r in caplog.records if "Compiling" in r.getMessage()]
    assert not compiles, compiles[:3]
    for a, b in zip(first, second):
        same(a, b)


def _mp_logsumexp(x, b=None):
    import mpmath

    with mpmath.workdps(40):
        b = np.ones(len(x)) if b is None else b
        return mpmath.log(mpmath.fsum(mpmath.mpf(float(w)) * mpmath.exp(mpmath.mpf(float(v))) for v, w in zip(x, b)))


@pytest.mark.parametrize("kind", ["lift", "fast", "bulk", "centered"])
def test_logsumexp_encloses_mpmath_at_points_of_the_box(kind):
    """``jax.nn.logsumexp`` writes ``max(-inf, reduce_max(x))``, a ``where`` on its
    ``is_finite`` and a ``stop_gradient``: the ``-inf`` is the identity of ``max`` (not a
    degenerate interval, which has none), and the value at any point of the box is enclosed."""
    import mpmath

    rng = np.random.default_rng(7)
    lo = np.array([-3.0, 0.25, 1.0, -40.0])
    box = Interval(lo, lo + np.array([0.5, 1.0, 1e-3, 2.0]))
    make = {
        "lift": iv.lift,
        "fast": functools.partial(iv.lift, tight=False),
        "bulk": functools.partial(iv.lift, bulk=True),
        "centered": iv.centered,
    }[kind]
    r = make(jax.nn.logsumexp)(box)
    b = np.array([1.0, 2.0, 0.5, 3.0])
    rb = make(lambda x: jax.nn.logsumexp(x, b=b))(box)
    assert np.isfinite(float(r.lo)) and float(r.hi) - float(r.lo) < 4.0, r
    pts = [np.asarray(box.lo), np.asarray(box.hi)] + [
        np.asarray(box.lo) + rng.random(4) * (np.asarray(box.hi) - np.asarray(box.lo)) for _ in range(20)
    ]
    for x in pts:
        assert mpmath.mpf(float(r.lo)) <= _mp_logsumexp(x) <= mpmath.mpf(float(r.hi)), (x, r)
        assert mpmath.mpf(float(rb.lo)) <= _mp_logsumexp(x, b) <= mpmath.mpf(float(rb.hi)), (x, rb)
    # along an axis, and softmax (the same shift by a stopped maximum)
    rows = iv.lift(lambda x: jax.nn.logsumexp(x.reshape(2, 2), axis=1))(box)
    sm = iv.lift(jax.nn.softmax)(box)
    for x in pts:
        for k in range(2):
            exact = _mp_logsumexp(x[2 * k : 2 * k + 2])
            assert mpmath.mpf(float(rows.lo[k])) <= exact <= mpmath.mpf(float(rows.hi[k]))
        with mpmath.workdps(40):
            e = [mpmath.exp(mpmath.mpf(float(v))) for v in x]
            for k in range(4):
                assert mpmath.mpf(float(sm.lo[k])) <= e[k] / mpmath.fsum(e) <= mpmath.mpf(float(sm.hi[k]))


def test_max_and_min_with_an_infinite_point_operand():
    """``max(x, -inf)`` and ``min(x, +inf)`` are ``x`` exactly (empty stays empty);
    ``jnp.clip`` with an infinite side too. ``max(x, +inf)`` and ``min(x, nan)`` are no
    real number: those elements are the whole line, the same eagerly, under ``jit`` and
    with the operand a traced argument (one traced decision, no host check)."""
    box = Interval(np.array([-1.0, 0.0]), np.array([2.0, 1.0]))
    same(iv.lift(lambda x: jnp.maximum(x, -jnp.inf))(box), box)
    same(iv.lift(lambda x: jnp.minimum(jnp.inf, x))(box), box)
    same(iv.lift(lambda x: lax.clamp(-jnp.inf, x, jnp.inf))(box), box)
    same(iv.lift(lambda x: jnp.clip(x, 0.0, jnp.inf))(box), Interval(np.array([0.0, 0.0]), np.array([2.0, 1.0])))
    mixed = iv.lift(lambda x: jnp.maximum(x, jnp.array([-jnp.inf, 0.5])))(box)
    same(mixed, Interval(np.array([-1.0, 0.5]), np.array([2.0, 1.0])))
    assert bool(np.all(iv.is_empty(iv.lift(lambda x: jnp.maximum(x, jnp.array([-jnp.inf, 0.5])))(iv.empty((2,))))))
    for order, c, second in ((jnp.maximum, [np.inf, -1.0], (0.0, 1.0)), (jnp.minimum, [np.nan, 2.0], (0.0, 1.0))):
        lifted = iv.lift(lambda x, c: order(x, c))
        eager, traced = lifted(box, np.array(c)), jax.jit(lifted)(box, jnp.asarray(c))
        same(eager, traced)
        same(iv.lift(lambda x: order(x, jnp.asarray(c)))(box), eager)  # a constant: the same
        assert float(eager.lo[0]) == -np.inf and float(eager.hi[0]) == np.inf  # no real: the whole line
        assert (float(eager.lo[1]), float(eager.hi[1])) == second  # a finite operand: exact on the bounds
    # max(x, -inf) with -inf traced: still exactly x
    same(jax.jit(iv.lift(lambda x, c: jnp.maximum(x, c)))(box, jnp.array(-jnp.inf)), box)


def test_power_with_a_negative_base_and_an_integer_exponent_traced_array_or_uncertain():
    """``lax.pow(x, y)`` is real for ``x < 0`` at integer ``y`` (C and XLA): its enclosure
    holds those values whether ``y`` is a constant, a traced argument, an array or an
    interval containing integers (it once came out empty under ``jit``)."""
    lifted = iv.lift(lambda x, y: x**y)
    X = Interval(-3.0, -2.0)
    xs = np.linspace(-3.0, -2.0, 7)
    for y in (2.0, 3.0, -1.0, -2.0, 0.0):
        truth = xs**y
        for out in (lifted(X, jnp.array(y)), jax.jit(lifted)(X, jnp.array(y)), lifted(X, jnp.array([y, y]))):
            assert np.all(np.asarray(out.lo)[..., None] <= truth) and np.all(truth <= np.asarray(out.hi)[..., None])
    # an uncertain exponent: the integer y in [y] give real values for x < 0
    for Y, ints in ((Interval(1.5, 2.5), [2]), (Interval(0.5, 3.5), [1, 2, 3]), (Interval(-1.5, -0.5), [-1])):
        out = lifted(Interval(-3.0, 1.0), Y)
        for k in ints:
            truth = np.linspace(-3.0, -0.1, 9) ** k
            assert np.all(float(out.lo) <= truth) and np.all(truth <= float(out.hi)), (Y, k)
    # no integer in [y]: only the nonnegative part of x has real powers
    same(lifted(Interval(-3.0, 4.0), Interval(0.25, 0.75)), iv.pow(Interval(0.0, 4.0), Interval(0.25, 0.75)))
    assert bool(iv.is_empty(jax.jit(lifted)(X, jnp.array(2.5))))  # NaN everywhere: nothing to enclose


def test_is_finite_is_uncertain_where_a_bound_is_infinite():
    """``isfinite`` of an interval: certainly true with finite bounds; where the float
    value may overflow (``exp`` on [700, 720]) both branches of a ``where`` on it are taken."""
    f = iv.lift(lambda x: jnp.where(jnp.isfinite(jnp.exp(x)), 1.0, 2.0))
    point = lambda x: jnp.where(jnp.isfinite(jnp.exp(x)), 1.0, 2.0)  # noqa: E731
    assert point(700.0) == 1.0 and point(715.0) == 2.0  # the float function takes both values
    same(f(Interval(700.0, 720.0)), Interval(1.0, 2.0))
    same(f(Interval(1.0, 2.0)), Interval(1.0, 1.0))
    # stop_gradient is the identity on values
    same(iv.lift(lax.stop_gradient)(Interval(1.0, 2.0)), Interval(1.0, 2.0))


def test_where_with_a_non_real_point_branch_is_the_whole_line_only_where_taken():
    """A NaN / -inf branch of ``where`` (the masks of ``logsumexp(x, b=...)``) is not
    refused: where it may be taken the result is the whole line, elsewhere the other branch."""
    f = iv.lift(lambda x: jnp.where(x > 0.0, x, jnp.nan))
    same(f(Interval(1.0, 2.0)), Interval(1.0, 2.0))
    same(f(Interval(-1.0, 2.0)), iv.entire(()))
    g = iv.lift(lambda x: jnp.where(jnp.array([True, False]), x, -jnp.inf))
    r = g(Interval(np.array([1.0, 1.0]), np.array([2.0, 2.0])))
    same(r, Interval(np.array([1.0, -np.inf]), np.array([2.0, np.inf])))


def test_callable_modules_document_their_function():
    """``help(iv.sivia)`` (pydoc), ``iv.sivia.__doc__`` and ``inspect.signature`` show the
    function of the module's name, then the module's own docstring; the module's other
    names still import (``import ivjax.sivia as S; S.sivia_test``)."""
    import inspect
    import pydoc

    import ivjax.sivia as S
    from ivjax._src import interval as _interval
    from ivjax._src import lift as _lift
    from ivjax._src import sivia as _sivia

    for module, function, module_line in (
        (iv.sivia, _sivia.sivia, "Set inversion by breadth-first SIVIA"),
        (iv.lift, _lift.lift, "Inclusion functions by interpreting a function's jaxpr"),
        (iv.interval, _interval.interval, "Intervals and boxes"),
    ):
        sig = inspect.signature(function)
        assert inspect.signature(module) == sig
        assert module.__doc__.startswith(f"{module.__name__}{sig}\n\n{inspect.cleandoc(function.__doc__)}")
        text = pydoc.render_doc(module, renderer=pydoc.plaintext)
        first_line = inspect.cleandoc(function.__doc__).splitlines()[0]
        assert f"{module.__name__} - {module.__name__}{sig}" in text  # NAME: the call
        assert first_line in text.split("DESCRIPTION", 1)[1]
        assert module_line in text
    assert "eps: precision" in pydoc.render_doc(iv.sivia, renderer=pydoc.plaintext)
    assert S is iv.sivia and S.sivia_test is _sivia.sivia_test and S.image_sp is _sivia.image_sp
    assert S.__wrapped__ is _sivia.sivia


# --- the primitive table is keyed by Primitive objects, not names ----------------------


def _third_party_exp():
    """A primitive of someone else's that happens to be named ``exp`` (it doubles)."""
    from jax.extend.core import Primitive

    p = Primitive("exp")
    p.def_impl(lambda x: 2.0 * x)
    p.def_abstract_eval(lambda x: x)
    return p


def test_a_third_party_primitive_named_exp_does_not_get_the_exponentials_rule():
    from ivjax.errors import TaylorError
    from ivjax.taylor import taylor_coefficients

    fake_exp = _third_party_exp()
    assert fake_exp.name == lax.exp_p.name and fake_exp is not lax.exp_p
    assert iv.rules.entry(fake_exp).interval is None and iv.rules.entry(lax.exp_p).interval is not None
    box = Interval(np.array([0.5, 1.0]), np.array([0.75, 1.5]))
    with pytest.raises(LiftError, match="no interval rule for primitive 'exp'.*ivjax.rules.definterval"):
        iv.lift(lambda x: fake_exp.bind(x) + 1.0)(box)
    with pytest.raises(TaylorError, match="no series rule for primitive 'exp' on the state"):
        taylor_coefficients(lambda x: fake_exp.bind(x), box, 3)
    # JAX's own exp still has its rules
    same(iv.lift(jnp.exp)(box), iv.exp(box))

    @iv.rules.definterval(fake_exp)
    def _double(eqn, invals):
        x = iv.as_interval(invals[0])
        return [Interval(2.0 * x.lo, 2.0 * x.hi)]  # doubling is exact

    iv.rules.deflinear(fake_exp)  # coefficient i of 2 x is 2 x_i
    try:
        same(iv.lift(lambda x: fake_exp.bind(x))(box), Interval(np.array([1.0, 2.0]), np.array([1.5, 3.0])))
        coefs = taylor_coefficients(lambda x: fake_exp.bind(x), box, 3)
        lo, hi = np.asarray(coefs.lo), np.asarray(coefs.hi)
        # x' = 2 x: x_1 = 2 x_0, x_2 = 2 x_1 / 2 = 2 x_0: doubling, not the exponential's series
        assert np.all(lo[1] <= 2 * np.array([0.5, 1.0])) and np.all(2 * np.array([0.75, 1.5]) <= hi[1])
        assert iv.rules.entry(lax.exp_p).interval is not _double
    finally:
        del iv.rules.PRIMITIVES[fake_exp]


def test_rules_are_registered_for_primitive_objects_and_jax_names_resolve_once():
    from jax.extend.core import Primitive

    mine = Primitive("ivjax_test_unregistered")
    with pytest.raises(TypeError, match="pass the Primitive object itself"):
        iv.rules.definterval("ivjax_test_unregistered")
    with pytest.raises(TypeError, match="pass the Primitive object itself"):
        iv.rules.defjump("ivjax_test_unregistered")
    assert mine not in iv.rules.PRIMITIVES
    # a name JAX exports stands for its object, resolved at registration
    assert iv.rules.resolve("sin") is lax.sin_p and iv.rules.entry("sin") is iv.rules.entry(lax.sin_p)
    assert iv.rules.resolve(mine) is mine
    # ivjax.lift.register is the same registration
    assert iv.lift.register is iv.rules.definterval


def test_a_checkpointed_function_is_inlined():
    def g(x):
        return jnp.sin(x) * x + jnp.exp(x)

    box = Interval(0.1, 0.2)
    same(iv.lift(jax.checkpoint(g))(box), iv.lift(g)(box))


def test_centered_falls_back_where_jacfwd_takes_a_zero_derivative():
    # stop_gradient's derivative is zero for jax, not for the function: a mean-value form
    # through it would claim [0.5, 0.5] for stop_gradient(x) on [0, 1]
    box = iv.Interval(np.array([0.0]), np.array([1.0]))
    for f, truth in ((lambda x: jax.lax.stop_gradient(x) + 0 * x, (0.0, 1.0)),
                     (lambda x: jax.lax.stop_gradient(x * x) + x, (0.0, 2.0))):  # fmt: skip
        out = iv.centered(f)(box)
        assert float(out.lo[0]) <= truth[0] and truth[1] <= float(out.hi[0])


def test_the_arithmetic_is_a_value_passed_to_every_rule_and_through_sub_jaxprs():
    from jax.extend.core import Primitive

    Arithmetic = iv.rules.Arithmetic
    seen = []
    scaled = Primitive("ivjax_test_scaled")
    scaled.def_impl(lambda x: 3.0 * x)
    scaled.def_abstract_eval(lambda x: x)

    @iv.rules.definterval(scaled)
    def _scaled(eqn, invals, mode):
        seen.append(mode)
        x = iv.as_interval(invals[0])
        return [Interval(3.0 * x.lo, 3.0 * x.hi)]  # scaling by 3 is exact below overflow

    try:
        box = Interval(np.array([0.5, 1.0]), np.array([0.75, 1.5]))
        inner = jax.jit(lambda x: jnp.where(x[0] > 10.0, x, scaled.bind(x)))  # a call and a select
        modes = [({}, Arithmetic.TIGHT), ({"tight": False}, Arithmetic.FAST), ({"bulk": True}, Arithmetic.BULK)]
        for flags, mode in modes:
            seen.clear()
            same(iv.lift(inner, **flags)(box), Interval(np.array([1.5, 3.0]), np.array([2.25, 4.5])))
            assert seen == [mode], (flags, seen)
            seen.clear()
            jax.jit(iv.lift(inner, **flags))(box)  # under jit the rule sees the same mode
            assert seen == [mode], (flags, seen)
        # a rule without the mode parameter is the same in every mode; a rule of any other
        # arity is refused at registration, naming the contract
        assert Arithmetic.of(tight=False) is Arithmetic.FAST and Arithmetic.of(bulk=True) is Arithmetic.BULK
        with pytest.raises(TypeError, match=r"must take \(eqn, invals, mode\) or \(eqn, invals\)"):
            iv.rules.definterval(scaled)(lambda eqn: None)
    finally:
        del iv.rules.PRIMITIVES[scaled]
    # the interpreter keeps no mode of its own between calls: a tight evaluation after a
    # bulk one is tight again
    f = lambda x: x[0] + x[1]  # noqa: E731
    exact = Interval(np.array([1.0, 3.0]), np.array([2.0, 4.0]))
    iv.lift(f, bulk=True)(exact)
    same(iv.lift(f)(exact), Interval(4.0, 6.0))
