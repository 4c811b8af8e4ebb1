"""Interval Taylor coefficients and validated integration (chapter III)."""

import math
from fractions import Fraction

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest
from helpers import check_contains, jet_coefficients, jet_references, mp_solve, sample_corners

import ivjax as iv
from ivjax import Interval
from ivjax.taylor import TaylorError, extend_time, ode_taylor_kernel, taylor_coefficients

mpmath.mp.dps = 30


def contains_exact(enc: Interval, values):
    lo, hi = np.asarray(enc.lo), np.asarray(enc.hi)
    for idx in np.ndindex(lo.shape):
        v = values[idx] if not isinstance(values, (int, float, Fraction)) else values
        assert mpmath.mpf(float(lo[idx])) <= mpmath.mpf(v) <= mpmath.mpf(float(hi[idx])), (idx, lo[idx], hi[idx], v)


def point(*v):
    a = np.array(v, dtype=float)
    return Interval(a, a)


# --- coefficients -------------------------------------------------------------------------


def test_coefficients_exp_and_riccati():
    c = taylor_coefficients(lambda x: x, point(1.0), 10)
    contains_exact(c, np.array([[mpmath.mpf(1) / math.factorial(i)] for i in range(11)], dtype=object))
    c = taylor_coefficients(lambda x: -(x**2), point(1.0), 10)  # x = 1/(1+t)
    contains_exact(c, np.array([[(-1) ** i] for i in range(11)], dtype=object))
    c = taylor_coefficients(lambda x: -x * x, point(2.0), 6)  # x = 2/(1+2t): (-2)^i 2
    contains_exact(c, np.array([[2 * (-2) ** i] for i in range(7)], dtype=object))


def test_coefficients_rotation_and_lotka_volterra():
    rot = lambda x: jnp.stack([x[1], -x[0]])  # noqa: E731
    c = taylor_coefficients(rot, point(0.0, 1.0), 8)  # x = sin t, y = cos t
    exact = np.zeros((9, 2), dtype=object)
    for i in range(9):
        exact[i, 0] = [0, 1, 0, -1][i % 4] / mpmath.mpf(math.factorial(i))
        exact[i, 1] = [1, 0, -1, 0][i % 4] / mpmath.mpf(math.factorial(i))
    contains_exact(c, exact)
    # Lotka-Volterra against an mpmath Taylor expansion (recurrence in 30-digit arithmetic)
    a, b = mpmath.mpf("1.5"), mpmath.mpf(3)
    X, Y = [mpmath.mpf(5)], [mpmath.mpf(2)]
    for i in range(6):
        xy = sum(X[j] * Y[i - j] for j in range(i + 1))
        X.append((a * X[i] - xy) / (i + 1))
        Y.append((-b * Y[i] + xy) / (i + 1))
    lv = lambda x, p: jnp.stack([p[0] * x[0] - x[0] * x[1], -p[1] * x[1] + x[0] * x[1]])  # noqa: E731
    c = taylor_coefficients(lv, point(5.0, 2.0), 6, jnp.array([1.5, 3.0]))
    contains_exact(c, np.array([[X[i], Y[i]] for i in range(7)], dtype=object))


SERIES_CASES = {
    # name: (g on jnp, g on mpmath, t0); each series rule alone, on a quadrature y' = g(t)
    "atan": (jnp.arctan, mpmath.atan, 0.7),
    "cos": (jnp.cos, mpmath.cos, 1.3),
    "sin": (jnp.sin, mpmath.sin, -0.4),
    "negative power": (lambda t: t**-3, lambda t: t**-3, 1.5),
    "square": (jnp.square, lambda t: t**2, -0.8),
    "tanh": (jnp.tanh, mpmath.tanh, 0.3),
    "exp": (jnp.exp, mpmath.exp, 0.2),
    "log": (jnp.log, mpmath.log, 2.5),
    "sqrt": (jnp.sqrt, mpmath.sqrt, 0.9),
    "div": (lambda t: 1.0 / (1.0 + t), lambda t: 1 / (1 + t), 0.25),
    "expm1": (jnp.expm1, mpmath.expm1, -0.6),
    "log1p": (jnp.log1p, mpmath.log1p, 0.4),
    "logistic": (jax.nn.sigmoid, lambda t: 1 / (1 + mpmath.exp(-t)), 0.8),
    "tan": (jnp.tan, mpmath.tan, 0.5),
    "sinh": (jnp.sinh, mpmath.sinh, -0.9),
    "cosh": (jnp.cosh, mpmath.cosh, 0.6),
    "real power": (lambda t: t**1.5, lambda t: t ** mpmath.mpf(1.5), 0.7),
    "negative real power": (lambda t: t**-0.3, lambda t: t ** mpmath.mpf(-0.3), 2.2),
    "rsqrt": (jax.lax.rsqrt, lambda t: 1 / mpmath.sqrt(t), 1.4),
    "float integer power": (lambda t: jnp.power(t, jnp.float64(3.0)), lambda t: t**3, -1.2),
    "power with a varying exponent": (lambda t: t ** (0.5 + t), lambda t: t ** (mpmath.mpf("0.5") + t), 1.3),
    "atan2 left of the origin": (
        lambda t: jnp.arctan2(jnp.sin(t), -1.0 + 0.2 * t),
        lambda t: mpmath.atan2(mpmath.sin(t), -1 + t / 5),
        0.9,
    ),
    "atan2 below": (
        lambda t: jnp.arctan2(-1.0 - t**2, jnp.cos(t)),
        lambda t: mpmath.atan2(-1 - t**2, mpmath.cos(t)),
        2.0,
    ),
}


# the rules whose tangents nothing else checks against a reference (the older ones' are in
# the jet comparisons below and in tests/test_unroll.py)
TANGENT_CASES = {
    "expm1",
    "log1p",
    "logistic",
    "tan",
    "sinh",
    "cosh",
    "real power",
    "negative real power",
    "rsqrt",
    "float integer power",
    "power with a varying exponent",
    "atan2 left of the origin",
    "atan2 below",
}


@pytest.mark.parametrize("name", list(SERIES_CASES))
def test_each_series_rule_encloses_the_exact_taylor_coefficients(name):
    """State (t, y) with t' = 1, y' = g(t): y[i + 1] = g_i / (i + 1), where g_i are the
    Taylor coefficients of g at t0, from mpmath in 30 digits; and their tangents in t(0)."""
    g, g_mp, t0 = SERIES_CASES[name]
    order = 7
    c = taylor_coefficients(lambda x: jnp.stack([jnp.ones_like(x[0]), g(x[0])]), point(t0, 0.0), order)
    gi = mpmath.taylor(g_mp, mpmath.mpf(t0), order - 1)
    exact = np.zeros((order + 1, 2), dtype=object)
    exact[0] = [t0, 0]
    exact[1] = [1, gi[0]]
    for i in range(1, order):
        exact[i + 1] = [0, gi[i] / (i + 1)]
    contains_exact(c, exact)
    if name not in TANGENT_CASES:
        return
    # the tangents: ∂y[i+1]/∂t(0) = d/dt0 (g_i / (i + 1)) = g_{i+1}, the next coefficient
    _, J = taylor_coefficients(
        lambda x: jnp.stack([jnp.ones_like(x[0]), g(x[0])]), point(t0, 0.0), order, jacobians=True
    )
    dg = mpmath.taylor(g_mp, mpmath.mpf(t0), order)
    for i in range(order):
        lo, hi = float(J.lo[i + 1, 1, 0]), float(J.hi[i + 1, 1, 0])
        assert mpmath.mpf(lo) <= dg[i + 1] <= mpmath.mpf(hi), (i, lo, hi, dg[i + 1])
    width = np.asarray(c.hi - c.lo)[:, 1]
    scale = np.array([1.0] + [float(abs(v)) + 1e-300 for v in exact[1:, 1]])
    # tight: the recurrences' rounding grows with the order (the division rule's fastest,
    # about 3e-12 relative at order 7), far below the widths of an integration step. The
    # real power's recurrence gives t^3's exact zero coefficients as differences of two
    # sums of size 1: 2.4e-14 wide, where the integer power's chain of products is exact
    floor = 1e-2 if name == "float integer power" else 1e-3
    assert np.all(width <= 1e-11 * np.maximum(scale, floor)), (width, scale)


def smooth_rhs(x):
    return jnp.stack(
        [
            x[1] * jnp.exp(-0.2 * x[0]),
            -jnp.sin(x[0]) + jnp.log(2.0 + x[1] ** 2) / (1.0 + x[0] ** 2) + jnp.sqrt(3.0 + x[0]) - jnp.tanh(x[1]),
        ]
    )


def test_series_contain_jet_at_degenerate_boxes_and_cover_boxes():
    x0 = jnp.array([0.7, -0.3])
    samples = np.random.default_rng(0).uniform([0.6, -0.4], [0.8, -0.2], (5, 2))
    ref, *refs = jet_references(smooth_rhs, np.concatenate([np.asarray(x0)[None], samples]), 6)
    # one compiled program for the degenerate box and the box (same order and shapes)
    coefficients = jax.jit(
        lambda lo, hi: taylor_coefficients(smooth_rhs, Interval._raw(lo, hi), 6),
        compiler_options=iv.compiler_options(1),  # one box: the library's one-box options
    )
    c = coefficients(x0, x0)
    lo, hi = np.asarray(c.lo)[1:], np.asarray(c.hi)[1:]
    tol = 1e-14 * (1 + np.abs(ref))  # jet's float rounding, not ours
    assert np.all(lo <= ref + tol) and np.all(ref - tol <= hi)
    assert np.all(hi - lo < 1e-12 * (1 + np.abs(ref)))
    box = Interval(np.array([0.6, -0.4]), np.array([0.8, -0.2]))
    cb = coefficients(box.lo, box.hi)
    for r in refs:
        assert np.all(np.asarray(cb.lo)[1:] <= r + 1e-12) and np.all(r - 1e-12 <= np.asarray(cb.hi)[1:])


_helper = jax.jit(lambda u: jnp.sin(u) + jnp.exp(u) * jnp.tanh(u) - u**3)


def rhs_calling_one_helper_twice(x):
    # one jitted helper, inlined twice: the same equation objects with different operands;
    # each copy needs its own hidden series (cos beside sin, 1 - v^2, u^2)
    return jnp.stack([_helper(x[0]), _helper(0.5 * x[1]) + x[0]])


def test_a_helper_called_twice_gets_its_own_hidden_series_each_time():
    x0 = np.array([0.3, 0.7])
    ref = np.asarray(jet_coefficients(rhs_calling_one_helper_twice, jnp.asarray(x0), 5))
    c = taylor_coefficients(rhs_calling_one_helper_twice, Interval(x0, x0), 5)
    lo, hi = np.asarray(c.lo)[1:], np.asarray(c.hi)[1:]
    tol = 1e-14 * (1 + np.abs(ref))
    assert np.all(lo <= ref + tol) and np.all(ref - tol <= hi)  # they once shared one, and missed


@pytest.mark.slow  # the cross-check system; the tangent Jacobians are what the integrator uses
def test_jacobians_from_the_variational_equation():
    box = Interval(np.array([0.6, -0.4]), np.array([0.8, -0.2]))
    _, J = ode_taylor_kernel(smooth_rhs, box, 4)
    for q in np.random.default_rng(1).uniform([0.6, -0.4], [0.8, -0.2], (3, 2)):
        ref = jax.jacfwd(lambda z: jnp.asarray(jet_coefficients(smooth_rhs, z, 4)))(jnp.asarray(q))
        assert np.all(np.asarray(J.lo)[1:] <= ref + 1e-12) and np.all(ref - 1e-12 <= np.asarray(J.hi)[1:])


def test_non_smooth_primitive_is_named():
    with pytest.raises(TaylorError, match="'floor'"):
        taylor_coefficients(lambda x: jnp.floor(x) + x, point(1.0), 3)


def _jumps_where(x):
    return jnp.where(x > 0.3, -x, x)


def _jumps_floor(x):
    return jnp.floor(x) - x


def _jumps_sign(x):
    return jnp.sign(x) * x


def test_a_jump_without_a_series_rule_is_refused_by_name_under_jit_and_by_integrate():
    """No series rule for floor: one state, a traced box under ``jit`` (where concrete
    checks are skipped), and the integrator's first call, each a TaylorError that names
    the primitive (the series interpreter keeps only some series now; the check on the
    program still sees every equation)."""
    with pytest.raises(TaylorError, match="'floor'"):
        jax.jit(lambda lo, hi: taylor_coefficients(_jumps_floor, Interval._raw(lo, hi), 3))(
            jnp.array([0.2]), jnp.array([0.4])
        )
    with pytest.raises(TaylorError, match="'floor'"):
        iv.integrate(_jumps_floor, Interval(np.array([0.2]), np.array([0.4])), np.linspace(0.0, 1.0, 3))


@pytest.mark.parametrize("f", [_jumps_where, _jumps_sign], ids=["where", "sign"])
def test_a_switch_inside_the_box_gives_no_finite_coefficient_and_a_failed_step(f):
    """A jump inside the box (x > 0.3 on [0.2, 0.4]; sign at 0 on [-0.1, 0.1]) has no
    series there: every coefficient from order 1 is the whole line, under ``jit`` with a
    traced box, and the integrator reports a failure at the start; on one side of it the
    coefficients are the branch's."""
    box = (jnp.array([0.2]), jnp.array([0.4])) if f is _jumps_where else (jnp.array([-0.1]), jnp.array([0.1]))
    c = jax.jit(lambda lo, hi: taylor_coefficients(f, Interval._raw(lo, hi), 3))(*box)
    assert np.all(np.isinf(np.asarray(c.lo)[2:])) and np.all(np.isinf(np.asarray(c.hi)[2:]))
    res = iv.integrate(f, Interval(*box), np.linspace(0.0, 1.0, 3), method="box", order=3, raise_on_failure=False)
    assert res.status == iv.ENCLOSURE_FAILED and float(res.fail_time) == 0.0
    side = (jnp.array([0.35]), jnp.array([0.4])) if f is _jumps_where else (jnp.array([0.2]), jnp.array([0.4]))
    branch = (lambda x: -x) if f is _jumps_where else (lambda x: x)  # x > 0.3: -x; sign(x) x = x for x > 0
    c = taylor_coefficients(f, Interval(*side), 3)
    ref = taylor_coefficients(branch, Interval(*side), 3)
    # the branch's series (a product with sign's exact (1, 0, 0, ...) rounds outward)
    np.testing.assert_allclose(np.asarray(c.lo), np.asarray(ref.lo), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(c.hi), np.asarray(ref.hi), rtol=1e-14)
    assert np.all(np.asarray(c.lo) <= np.asarray(ref.lo)) and np.all(np.asarray(c.hi) >= np.asarray(ref.hi))


# --- containment of true trajectories -----------------------------------------------------------


SYSTEMS = {  # name: (f, f for mpmath, centre, width, t_end, method)
    "van_der_pol": (
        lambda x: jnp.stack([x[1], (1 - x[0] ** 2) * x[1] - x[0]]),
        lambda y: [y[1], (1 - y[0] ** 2) * y[1] - y[0]],
        [1.4, 2.4],
        1e-3,
        1.0,
        "hybrid",
    ),
    "lotka_volterra": (
        lambda x: jnp.stack([1.5 * x[0] - x[0] * x[1], -3 * x[1] + x[0] * x[1]]),
        lambda y: [mpmath.mpf("1.5") * y[0] - y[0] * y[1], -3 * y[1] + y[0] * y[1]],
        [5.0, 2.0],
        1e-3,
        0.5,
        "qr",
    ),
    "sin_exp": (
        lambda x: jnp.stack([jnp.sin(x[1]), -jnp.exp(0.3 * x[0]) * x[1] - x[0]]),
        lambda y: [mpmath.sin(y[1]), -mpmath.exp(mpmath.mpf("0.3") * y[0]) * y[1] - y[0]],
        [0.5, 0.5],
        1e-2,
        1.0,
        "parallelepiped",
    ),
}


# sin_exp is the slowest to compile (a minute): the other two systems keep the containment check in the
# default run
@pytest.mark.parametrize(
    "name", [pytest.param(k, marks=pytest.mark.slow) if k == "sin_exp" else k for k in sorted(SYSTEMS)]
)
def test_containment_against_mpmath(name):
    f, f_mp, c, w, t_end, method = SYSTEMS[name]
    c = np.array(c)
    x0 = Interval(c - w / 2, c + w / 2)
    t = np.linspace(0, t_end, 11)
    res = iv.integrate(f, x0, t, method=method)
    check_contains(res, [mp_solve(f_mp, q, t_end) for q in sample_corners(x0.lo, x0.hi, n_inner=1)])
    # the middle output too
    check_contains(res, [mp_solve(f_mp, q, t[5]) for q in sample_corners(x0.lo, x0.hi, 0)], k=5)


@pytest.mark.slow  # uncertain p, inputs and backward passes also run in test_estimation and test_ode_batch
def test_uncertain_parameter_and_backward_and_non_autonomous():
    decay = lambda x, p: -p * x  # noqa: E731
    x0 = Interval(np.array([1.0]), np.array([1.1]))
    p = Interval(np.array([0.5]), np.array([0.6]))
    res = iv.integrate(decay, x0, np.linspace(0, 1, 6), p=p, method="qr")
    for q in (1.0, 1.1):
        for k in (0.5, 0.6):
            v = q * math.exp(-k)
            assert float(res.boxes.lo[-1, 0]) <= v <= float(res.boxes.hi[-1, 0])
    # backward: from the box at t = 1 back to t = 0 of the rotation
    rot = lambda x: jnp.stack([x[1], -x[0]])  # noqa: E731
    x1 = Interval(np.array([0.4, 0.4]), np.array([0.5, 0.5]))
    back = iv.integrate(rot, x1, np.linspace(1.0, 0.0, 5), method="qr")
    for q in sample_corners(x1.lo, x1.hi):
        p0 = np.array([q[0] * np.cos(-1.0) + q[1] * np.sin(-1.0), -q[0] * np.sin(-1.0) + q[1] * np.cos(-1.0)])
        check_contains(back, [p0])
    # non-autonomous x' = -x + sin t through the extended state (x, t)
    g = extend_time(lambda t, x: jnp.stack([-x[0] + jnp.sin(t)]))
    z0 = Interval(np.array([1.0, 0.0]), np.array([1.0, 0.0]))
    res = iv.integrate(g, z0, np.linspace(0, 2, 9), method="qr")
    exact = 1.5 * math.exp(-2) + 0.5 * (math.sin(2) - math.cos(2))  # x(t) = 1.5e^-t + (sin t - cos t)/2
    assert float(res.boxes.lo[-1, 0]) <= exact <= float(res.boxes.hi[-1, 0])
    assert float(res.boxes.lo[-1, 1]) <= 2.0 <= float(res.boxes.hi[-1, 1])


def test_piecewise_constant_inputs():
    f = lambda x, u: jnp.stack([-x[0] + u[0]])  # noqa: E731
    t = np.linspace(0, 1, 3)
    u = np.array([[1.0], [0.0]])
    res = iv.integrate(f, point(0.0), t, u=u, method="qr")
    x_half = 1 - math.exp(-0.5)
    exact = x_half * math.exp(-0.5)
    assert float(res.boxes.lo[1, 0]) <= x_half <= float(res.boxes.hi[1, 0])
    assert float(res.boxes.lo[-1, 0]) <= exact <= float(res.boxes.hi[-1, 0])


# --- wrapping (report §III.3.2) ----------------------------------------------------------------


@pytest.mark.slow  # tightness, not rigour: containment is checked in the default run
def test_moore_wrapping_effect():
    rot = lambda x: jnp.stack([x[1], -x[0]])  # noqa: E731
    x0 = Interval(np.array([-0.1, 0.9]), np.array([0.1, 1.1]))
    n = 40
    h = 2 * np.pi / n
    t = np.linspace(0, 2 * np.pi, n + 1)
    results = {m: iv.integrate(rot, x0, t, method=m, order=8) for m in ("box", "mean_value", "parallelepiped", "qr")}
    widths = {m: np.asarray(iv.width(r.boxes)) for m, r in results.items()}
    # every method contains the closed-form flow of the corners and inner points at every output
    for m, r in results.items():
        lo, hi = np.asarray(r.boxes.lo), np.asarray(r.boxes.hi)
        for q in sample_corners(x0.lo, x0.hi):
            p = np.stack([q[0] * np.cos(t) + q[1] * np.sin(t), -q[0] * np.sin(t) + q[1] * np.cos(t)], 1)
            assert np.all(lo - 1e-15 <= p) and np.all(p <= hi + 1e-15), m
    # naive boxes: each step multiplies the width by Σ_{i<k} h^i/i! ≈ e^h, e^{2π} ≈ 535 over one turn
    assert 0.9 * np.exp(2 * np.pi) < widths["box"][-1, 0] / 0.2 < 1.1 * np.exp(2 * np.pi)
    # mean-value on boxes: (|cos h| + |sin h|)^n
    assert abs(widths["mean_value"][-1, 0] / 0.2 / (abs(np.cos(h)) + abs(np.sin(h))) ** n - 1) < 0.05
    # Lohner: within a few percent of the true hull 0.2 (|cos t| + |sin t|) all along
    true = 0.2 * (np.abs(np.cos(t)) + np.abs(np.sin(t)))
    for m in ("parallelepiped", "qr"):
        ratio = widths[m][:, 0] / true
        assert np.all(ratio >= 1.0 - 1e-12) and np.all(ratio < 1.03), (m, ratio.max())


def test_blow_up_gives_a_clear_error():
    square = lambda x: x**2  # noqa: E731  (one function: the compiled integrator is reused)
    with pytest.raises(iv.EnclosureError, match="t = 0.9"):
        iv.integrate(square, point(1.0), np.array([0.0, 0.5, 1.5]), order=6, method="qr")
    res = iv.integrate(square, point(1.0), np.array([0.0, 0.5, 1.5]), order=6, method="qr", raise_on_failure=False)
    # the steps shrink towards the pole until max_substeps is spent: the cause is reported as such
    assert int(res.status) == iv.ode.SUBSTEPS_EXHAUSTED and 0.9 < float(res.fail_time) < 1.0
    with pytest.raises(iv.EnclosureError, match="max_substeps sub-steps did not reach"):
        iv.integrate(square, point(1.0), np.array([0.0, 0.5, 1.5]), order=6, method="qr")
    # with sub-steps to spare, the step falls below min_step: the other cause, named
    res = iv.integrate(square, point(1.0), np.array([0.0, 0.5, 1.5]), order=6, method="qr", raise_on_failure=False,
                       max_substeps=100_000, min_step=1e-3)  # fmt: skip
    assert int(res.status) == iv.ode.ENCLOSURE_FAILED and 0.9 < float(res.fail_time) < 1.0
    lo, hi = np.asarray(res.boxes.lo), np.asarray(res.boxes.hi)
    assert np.all(np.isfinite(lo[:2])) and lo[1, 0] <= 2.0 <= hi[1, 0]  # x(0.5) = 1/(1-0.5) = 2
    # after the failure the box is the whole line, never a stale finite box
    assert np.isneginf(lo[2, 0]) and np.isposinf(hi[2, 0])


@pytest.mark.slow
def test_high_order_enclosure_allows_long_steps_and_contains_the_flow():
    rot = lambda x: jnp.stack([x[1], -x[0]])  # noqa: E731
    x0 = Interval(np.array([-0.1, 0.9]), np.array([0.1, 1.1]))
    t = np.linspace(0, 2 * np.pi, 9)  # h = π/4
    first = iv.integrate(rot, x0, t, order=10, method="qr")
    high = iv.integrate(rot, x0, t, order=10, method="qr", enclosure="taylor")
    assert int(high.steps) == 8
    # the high-order tube is much tighter than the first-order one (which is
    # [x_j] + [0,h] f([x~]): a box around the whole arc, inflated)
    w_first = np.asarray(iv.width(first.tube)).sum()
    w_high = np.asarray(iv.width(high.tube)).sum()
    assert w_high < 0.8 * w_first, (w_high, w_first)
    for q in sample_corners(x0.lo, x0.hi):
        for k, tk in enumerate(t):
            p = np.array([q[0] * np.cos(tk) + q[1] * np.sin(tk), -q[0] * np.sin(tk) + q[1] * np.cos(tk)])
            assert np.all(np.asarray(high.boxes.lo)[k] <= p) and np.all(p <= np.asarray(high.boxes.hi)[k])
            tube = high.tube[k - 1] if k > 0 else None
            if tube is not None:
                assert np.all(np.asarray(tube.lo) <= p) and np.all(p <= np.asarray(tube.hi))


def test_a_series_rule_reading_a_series_its_table_entry_does_not_declare_is_a_clear_error(monkeypatch):
    """Keys keep a whole series only where a rule's ``reads`` (the rule table) names them;
    a rule that reads another one fails at trace time with a TaylorError that says so."""
    from ivjax._src import rules

    monkeypatch.setattr(rules.entry("div"), "series_reads", lambda ins, outs, is_const: ())
    with pytest.raises(TaylorError, match="reads="):
        taylor_coefficients(lambda x: 1.0 / x, point(1.0), 3)
    monkeypatch.undo()
    c = taylor_coefficients(lambda x: 1.0 / x, point(1.0), 3)  # x = sqrt(1 + 2t)
    np.testing.assert_allclose(np.asarray(c.lo)[:, 0], [1.0, 1.0, -0.5, 0.5], rtol=1e-14)
