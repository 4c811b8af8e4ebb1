"""erf, erfc, cbrt, asinh, acosh, atanh (interval and series rules) and reduce_max /
reduce_min on the state (``jnp.max``, ``jax.nn.logsumexp``, ``jax.nn.softmax`` in an ODE).

Containment of the interval functions against mpmath at 50 digits (the fuzz of
``tests/fuzz.py``, end points at 0, tiny, subnormal, huge and infinite, empty sets), their
width in ulps over the true hull, the proofs inside them (cbrt's checked guess, erfc's
continued fraction at any depth), the series rules against mpmath's Taylor coefficients with
their tangents, the singular points refused, and ODEs through the integrator against mpmath's
solution: a decided maximum, and one that switches (refused, valid boxes before)."""

import functools
import os

import fuzz  # tests/ is on sys.path under pytest
import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest
from helpers import check_contains, mp_solution, sample_corners

import ivjax as iv
from ivjax import Interval
from ivjax._src import elementary as el
from ivjax.taylor import taylor_coefficients

N = int(os.environ.get("IVJAX_FUZZ_N", "20000")) // 2
NEW = ["erf", "erfc", "cbrt", "asinh", "acosh", "atanh"]
INF, TINY, MAX = np.inf, 2.0**-1022, np.finfo(np.float64).max


def _one_per_family(names, default):
    """``names`` as parameters, those outside ``default`` marked slow (each costs a compile)."""
    return [n if n in default else pytest.param(n, marks=pytest.mark.slow) for n in names]


# --- interval functions: containment ------------------------------------------------------


@pytest.mark.parametrize("fname", NEW)
def test_containment_against_mpmath(fname):
    rep = fuzz.check_unary(fname, N, seed=31)
    # acosh and atanh: most random intervals lie partly outside the domain
    assert rep.points > (N if fname not in ("acosh", "atanh") else N // 2), rep
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


# a user's jit compiles with XLA's default emitters (tests/test_fuzz.py): one function of each
# family in the default run (erf and erfc share their kernel, asinh, acosh and atanh log1p's)
@pytest.mark.parametrize("fname", _one_per_family(NEW, {"erf", "cbrt", "asinh"}))
def test_containment_under_a_users_jit(fname):
    fn = getattr(iv, fname)
    rep = fuzz.check_unary(fname, N // 5, seed=32, impl=jax.jit(lambda x: fn(x)))
    assert not rep.failures, f"{rep}; first: {rep.failures[:3]}"


@pytest.mark.parametrize("fname", _one_per_family(["erf", "erfc", "cbrt", "asinh"], {"erfc", "cbrt"}))
def test_the_oracle_reports_enclosures_one_ulp_too_tight(fname):
    # the oracles of the new functions (erfc's stand-in beyond 30, cbrt's real root, Arb's
    # balls) must catch an enclosure pulled in by one ulp at each end
    def too_tight(x):
        n = x.shape[0]  # evaluated in the containment test's batch of N: its compiled program
        r = getattr(iv, fname)(Interval(np.resize(np.asarray(x.lo), N), np.resize(np.asarray(x.hi), N)))
        lo, hi = np.asarray(r.lo)[:n], np.asarray(r.hi)[:n]
        with np.errstate(over="ignore"):
            lo2, hi2 = np.nextafter(lo, np.inf), np.nextafter(hi, -np.inf)
        keep = lo2 <= hi2
        return Interval(np.where(keep, lo2, lo), np.where(keep, hi2, hi))

    rep = fuzz.check_unary(fname, 2000, seed=33, impl=too_tight)
    assert len(rep.failures) >= 10, rep


def _mp(fname, x):
    return fuzz.MP[fname](mpmath.mpf(float(x)))


# (function, interval, expected enclosure or None: then the end points' mpmath values are
# checked inside, the result tight to a few ulps); bounds at 0, tiny, huge, infinite
SPECIAL = [
    ("erf", (0.0, 0.0), (0.0, 0.0)),
    ("erf", (-INF, INF), (-1.0, 1.0)),
    ("erf", (6.0, INF), (1.0 - 2.0**-53, 1.0)),
    ("erf", (-INF, -30.0), (-1.0, -(1.0 - 2.0**-53))),
    ("erf", (TINY, 1e-300), None),
    ("erf", (0.0, 0.5), None),
    ("erf", (-1.0, 1.0), None),
    ("erf", (0.999, 2.0), None),
    ("erf", (5.999, 6.0), None),
    ("erfc", (-INF, INF), (0.0, 2.0)),
    ("erfc", (0.0, 0.0), (1.0, 1.0)),
    ("erfc", (27.0, INF), (0.0, TINY)),
    ("erfc", (-30.0, -6.0), None),
    ("erfc", (1.0, 26.5), None),
    ("erfc", (0.25, 0.75), None),
    ("cbrt", (0.0, 0.0), (0.0, 0.0)),
    ("cbrt", (8.0, 27.0), (2.0, 3.0)),  # exact roots proved exact
    ("cbrt", (-0.125, 1e-300), None),
    ("cbrt", (-INF, INF), (-INF, INF)),
    ("cbrt", (TINY, MAX), None),
    ("cbrt", (-MAX, -1e300), None),
    ("asinh", (0.0, 0.0), (0.0, 0.0)),
    ("asinh", (-INF, INF), (-INF, INF)),
    ("asinh", (-MAX, -(2.0**28)), None),
    ("asinh", (TINY, 1e-200), None),
    ("asinh", (-0.5, 3.0), None),
    ("asinh", (2.0**28 - 1.0, 1e300), None),
    ("acosh", (1.0, 1.0), (0.0, 0.0)),
    ("acosh", (-2.0, 0.5), "empty"),
    ("acosh", (0.0, 2.0), None),  # restricted to [1, 2]
    ("acosh", (1.0 + 2.0**-52, 2.0**28 + 2.0), None),
    ("acosh", (1e300, INF), (None, INF)),
    ("atanh", (0.0, 0.0), (0.0, 0.0)),
    ("atanh", (-1.0, 1.0), (-INF, INF)),
    ("atanh", (1.0, 2.0), "empty"),
    ("atanh", (-3.0, -1.0), "empty"),
    ("atanh", (0.5, 1.0), (None, INF)),
    ("atanh", (TINY, 0.999999), None),
    ("atanh", (-0.75, -1e-300), None),
]


@pytest.mark.parametrize("fname", NEW)
def test_special_intervals_and_the_empty_set(fname):
    cases = [c for c in SPECIAL if c[0] == fname]
    lo = np.array([c[1][0] for c in cases] + [INF])  # and the empty set
    hi = np.array([c[1][1] for c in cases] + [-INF])
    n = lo.shape[0]  # in the containment test's batch of N: its compiled program
    r = getattr(iv, fname)(Interval(np.resize(lo, N), np.resize(hi, N)))
    rlo, rhi = np.asarray(r.lo)[:n], np.asarray(r.hi)[:n]
    assert rlo[-1] == INF and rhi[-1] == -INF  # empty stays empty
    for k, (_, (a, b), want) in enumerate(cases):
        if want == "empty":
            assert rlo[k] > rhi[k], (fname, a, b, rlo[k], rhi[k])
            continue
        if want is not None:
            wlo, whi = want
            assert (wlo is None or rlo[k] == wlo) and rhi[k] == whi, (fname, a, b, rlo[k], rhi[k])
            continue
        dom = fuzz.DOMAIN.get(fname, (-INF, INF))
        a, b = max(a, dom[0]), min(b, dom[1])
        ends = [_mp(fname, a), _mp(fname, b)]
        vlo, vhi = (ends[1], ends[0]) if fname == "erfc" else (ends[0], ends[1])
        assert mpmath.mpf(float(rlo[k])) <= vlo and vhi <= mpmath.mpf(float(rhi[k])), (fname, a, b, rlo[k], rhi[k])
        for v, got in ((vlo, rlo[k]), (vhi, rhi[k])):  # tight: a few ulps, or absolute near the underflow
            assert abs(float(v) - got) <= 40 * np.spacing(abs(float(v))) + 8 * TINY, (fname, a, b, v, got)


# Measured worst excess (ulps of the true bound; 400 random intervals per span here, the bounds
# from 2,000 of another seed), with a little headroom; the table in ivjax/_src/elementary.py
# states the same numbers. erfc below 1 is 1 - erf: its error is absolute there, so relative to
# erfc it grows towards x = 1. (The fuzz's measure leaves out values below 1e-12: erfc's tail
# is measured by the next test.)
TIGHTNESS_ULPS = {
    ("erf", (-6.5, 6.5)): 8,
    ("erf", (-1.0, 1.0)): 8,
    ("erf", (1.0, 6.5)): 4,
    ("erfc", (1.0, 26.0)): 15,
    ("erfc", (-3.0, 1.0)): 30,
    ("cbrt", (-1e6, 1e6)): 4,
    ("asinh", (-1e3, 1e3)): 9,
    ("asinh", (-1.0, 1.0)): 13,
    ("acosh", (1.0, 2.0)): 14,
    ("acosh", (1.0, 1e3)): 8,
    ("atanh", (-1.0, 1.0)): 13,
}


@pytest.mark.parametrize("fname, span", sorted(TIGHTNESS_ULPS))
def test_tightness(fname, span):
    worst = fuzz.tightness_ulps(fname, 400, seed=15, batch=N, span=span)
    assert worst <= TIGHTNESS_ULPS[(fname, span)], f"{fname} on {span}: {worst:.2f} ulps"


def test_erfc_keeps_its_relative_accuracy_in_the_tail():
    # the fuzz's tightness leaves out values below 1e-12; erfc's continued fraction and its
    # exact x² keep a relative accuracy there (x² rounded to doubles would cost hundreds of ulps)
    x = np.random.default_rng(35).uniform(5.0, 25.0, 300)
    r = iv.erfc(Interval(x, x))
    worst = 0.0
    for v, a, b in zip(x, np.asarray(r.lo), np.asarray(r.hi)):
        t = mpmath.erfc(mpmath.mpf(float(v)))
        assert mpmath.mpf(float(a)) <= t <= mpmath.mpf(float(b))
        worst = max(worst, float(max(t - mpmath.mpf(float(a)), mpmath.mpf(float(b)) - t)) / np.spacing(float(t)))
    assert worst <= 15, worst


# --- the proofs inside --------------------------------------------------------------------


@pytest.mark.parametrize(
    "guess",
    [
        lambda m: jnp.cbrt(m),
        lambda m: jnp.cbrt(m) * (1.0 + 3e-16),  # a guess off by about an ulp: the 2-ulp candidates
        lambda m: jnp.cbrt(m) * (1.0 - 1e-13),  # far off: the 2^-40 candidates
        lambda m: m,  # nonsense: the sure [1, 2]
        lambda m: jnp.full_like(m, jnp.nan),
    ],
)
def test_cbrt_proves_its_bounds_whatever_the_guess(guess):
    rng = np.random.default_rng(34)
    x = np.concatenate([rng.uniform(-10, 10, 200), 10.0 ** rng.uniform(-300, 300, 200), [8.0, -27.0, 1.0, 2.0]])
    lo, hi = jax.jit(lambda v: el._cbrt_point(v, guess))(x)
    lo, hi = np.asarray(lo), np.asarray(hi)
    for v, a, b in zip(x, lo, hi):
        t = fuzz.MP["cbrt"](mpmath.mpf(float(v)))
        assert mpmath.mpf(float(a)) <= t <= mpmath.mpf(float(b)), (v, a, b)
    scale = np.abs(np.cbrt(x))
    if guess(np.float64(1.5)) == np.cbrt(1.5):  # XLA's guess: proved within 4 ulps each side
        assert np.all(hi - lo <= 6 * np.spacing(scale))
    else:  # a bad guess costs tightness, never containment
        assert np.all(hi - lo <= 2 * scale)


def test_the_continued_fraction_of_erfc_encloses_at_any_depth(monkeypatch):
    # the enclosure of r_0 is a proof whatever the depth: a shallow fraction is wider, never wrong
    x = np.array([1.0, 1.3, 2.0, 3.5, 5.0, 8.0, 20.0])
    exact = [mpmath.erfc(mpmath.mpf(float(v))) for v in x]
    widths = []
    for depth in (1, 30, el._ERF_CF_N):
        monkeypatch.setattr(el, "_ERF_CF_N", depth)
        (_, _), (lo, hi) = jax.jit(lambda v: el._erf_parts(v))(x)  # a new trace: reads the depth
        lo, hi = np.asarray(lo), np.asarray(hi)
        for v, a, b, t in zip(x, lo, hi, exact):
            assert mpmath.mpf(float(a)) <= t <= mpmath.mpf(float(b)), (depth, v, a, b)
        widths.append((hi - lo) / hi)
    assert np.all(widths[0] > 0.5) and np.all(widths[-1] < 1e-14)  # the depth sets the width


# --- series rules ----------------------------------------------------------------------------


def _softmax_first(t):
    return jax.nn.softmax(jnp.stack([t, 2.0 * t, -t]))[0]


def _max_of_columns(t):
    return jnp.max(jnp.stack([jnp.stack([t, 2.0 * t]), jnp.stack([-t, 3.0 - t])]), axis=0)[1]


SERIES = {  # name: (g, g on mpmath, t0); each rule alone, y' = g(t), one model for them all
    "erf": (jax.scipy.special.erf, mpmath.erf, 0.6),
    "cbrt": (jnp.cbrt, mpmath.cbrt, 1.9),
    "asinh": (jnp.arcsinh, mpmath.asinh, -0.7),
    "max over an axis": (_max_of_columns, lambda t: 3 - t, 0.5),
}
# the same rules' other cases (erfc's sign, acosh's, atanh's, a negative cube root, reduce_min,
# logsumexp and softmax, which the ODEs below run too): a second model, compiled in the slow run
SERIES_MORE = {
    "erfc": (jax.scipy.special.erfc, mpmath.erfc, 1.7),
    "cbrt negative": (jnp.cbrt, lambda t: -mpmath.cbrt(-t), -0.8),
    "acosh": (jnp.arccosh, mpmath.acosh, 1.6),
    "atanh": (jnp.arctanh, mpmath.atanh, 0.4),
    "logsumexp": (
        lambda t: jax.nn.logsumexp(jnp.stack([t, 2.0 * t])),
        lambda t: mpmath.log(mpmath.exp(t) + mpmath.exp(2 * t)),
        0.9,
    ),
    "max": (lambda t: jnp.max(jnp.stack([jnp.sin(t), 0.5 * t, -1.0])), mpmath.sin, 0.4),
    "min": (lambda t: jnp.min(jnp.stack([jnp.cos(t), 2.0 + t])), mpmath.cos, 1.1),
    "softmax": (
        _softmax_first,
        lambda t: mpmath.exp(t) / (mpmath.exp(t) + mpmath.exp(2 * t) + mpmath.exp(-t)),
        0.3,
    ),
}
ORDER = 6


def _quadratures(cases):
    def f(x):
        t = x[0]
        return jnp.stack([jnp.ones_like(t)] + [g(t + t0) for g, _, t0 in cases.values()])

    return f


@pytest.mark.parametrize("cases", [SERIES, pytest.param(SERIES_MORE, marks=pytest.mark.slow)], ids=["", "more"])
def test_series_rules_enclose_mpmaths_taylor_coefficients_and_their_tangents(cases):
    """y_k' = g_k(t + t0_k) from t = 0: y_k[i + 1] = g_i / (i + 1), g_i the Taylor coefficients
    of g_k at t0_k (mpmath, 30 digits); and the tangents in t(0): the next coefficient. One
    run of every rule with its tangents, under a user's jit (one compile: they are costly)."""
    x0 = np.zeros(len(cases) + 1)
    f = _quadratures(cases)
    c, J = jax.jit(lambda lo, hi: taylor_coefficients(f, Interval._raw(lo, hi), ORDER, jacobians=True))(x0, x0)
    lo, hi = np.asarray(c.lo), np.asarray(c.hi)
    for k, (name, (_, g_mp, t0)) in enumerate(cases.items(), start=1):
        with mpmath.workdps(30):
            g = mpmath.taylor(g_mp, mpmath.mpf(t0), ORDER)
        for i in range(ORDER):
            v = g[i] / (i + 1)
            assert mpmath.mpf(float(lo[i + 1, k])) <= v <= mpmath.mpf(float(hi[i + 1, k])), (name, i, lo[i + 1, k])
            assert hi[i + 1, k] - lo[i + 1, k] <= 1e-11 * max(abs(float(v)), 1e-3), (name, i)
            dlo, dhi = float(J.lo[i + 1, k, 0]), float(J.hi[i + 1, k, 0])
            assert mpmath.mpf(dlo) <= g[i + 1] <= mpmath.mpf(dhi), (name, "tangent", i, dlo, dhi)


def _singular(x):
    return jnp.stack([jnp.cbrt(x[0]), jnp.arccosh(x[1]), jnp.max(jnp.stack([x[2], 0.5 - x[2]]))])


def test_singular_points_and_undecided_maxima_give_the_whole_line():
    # cbrt at 0 and acosh at 1 (infinite derivatives; atanh at ±1 divides by 1 - u² as acosh
    # by its root), a max whose two elements cross inside the box: every coefficient from
    # order 1 on is the whole line, so a step there is refused; the values (order 0) stay hulls
    x = Interval(np.array([-0.1, 1.0, 0.2]), np.array([0.1, 1.2, 0.3]))
    c = taylor_coefficients(_singular, x, 3)
    lo, hi = np.asarray(c.lo), np.asarray(c.hi)
    assert np.all(np.isfinite(lo[1, :2])) and np.all(np.isfinite(hi[1, :2]))
    assert np.all(lo[2:] == -INF) and np.all(hi[2:] == INF), (lo, hi)
    # away from the singular points the same model is smooth: finite coefficients
    c = taylor_coefficients(_singular, Interval(np.array([0.1, 1.1, 0.4]), np.array([0.2, 1.2, 0.45])), 3)
    assert np.all(np.isfinite(np.asarray(c.lo))) and np.all(np.isfinite(np.asarray(c.hi)))


# --- ODEs -----------------------------------------------------------------------------------


def _two(x):
    return jnp.stack([jax.scipy.special.erf(x[1]) - x[0], -jnp.cbrt(x[0]) + 0.3 * x[1]])


def _two_mp(y):
    return [mpmath.erf(y[1]) - y[0], -mpmath.cbrt(y[0]) + mpmath.mpf("0.3") * y[1]]


def _three(x):
    return jnp.stack([jax.scipy.special.erf(x[1]) - x[0], -jnp.cbrt(x[0]) + 0.3 * jnp.arcsinh(x[1] - x[0])])


def _three_mp(y):
    return [mpmath.erf(y[1]) - y[0], -mpmath.cbrt(y[0]) + mpmath.mpf("0.3") * mpmath.asinh(y[1] - y[0])]


X0 = Interval(np.array([0.8, 0.5]), np.array([0.81, 0.51]))  # x0 stays in (0.2, 0.9): cbrt is smooth
T = np.linspace(0.0, 0.5, 3)
MODELS = {"erf, cbrt": (_two, _two_mp), "erf, cbrt, asinh": (_three, _three_mp)}


@functools.cache
def _truth(model):
    return [mp_solution(MODELS[model][1], q, T) for q in sample_corners(X0.lo, X0.hi, n_inner=0)]


@pytest.mark.parametrize(
    "model, method",
    [
        ("erf, cbrt", "box"),  # the smallest program; the rules' tangents are checked against mpmath above
        pytest.param("erf, cbrt", None, marks=pytest.mark.slow),  # None: the default method
        pytest.param("erf, cbrt, asinh", None, marks=pytest.mark.slow),  # asinh: 6 s more to compile
        pytest.param("erf, cbrt, asinh", "box", marks=pytest.mark.slow),
    ],
)
def test_odes_with_erf_cbrt_and_asinh_contain_mpmaths_solution(model, method):
    res = iv.integrate(MODELS[model][0], X0, T, order=5, **({} if method is None else {"method": method}))
    assert np.all(np.asarray(res.status) == iv.OK)
    for k in range(len(T)):
        check_contains(res, [sol[k] for sol in _truth(model)], k=k)
    width = np.asarray(res.boxes.hi - res.boxes.lo)[-1]
    assert np.all(width < (0.1 if method == "box" else 0.03)), width


def _soft(x):
    # a maximum decided while y > 0: logsumexp's reduce_max, and jnp.max / jnp.min of the state
    y = x[0]
    pair = jnp.stack([y, 0.5 * y])
    return jnp.stack([-jax.nn.logsumexp(jnp.stack([y, 2.0 * y])) + 0.25 * (jnp.max(pair) - jnp.min(pair))])


def _soft_mp(y):
    return [-mpmath.log(mpmath.exp(y[0]) + mpmath.exp(2 * y[0])) + y[0] / 8]


Y0 = Interval(np.array([1.0]), np.array([1.01]))


def test_logsumexp_and_max_of_the_state_where_the_maximum_is_decided():
    t = np.linspace(0.0, 0.2, 11)  # the next test's grid length: the same compiled integrator
    res = iv.integrate(_soft, Y0, t, order=5)
    assert np.all(np.asarray(res.status) == iv.OK)
    truth = [mp_solution(_soft_mp, [y], t) for y in (1.0, 1.01)]  # a monotone flow: the ends bound it
    lo, hi = np.asarray(res.boxes.lo)[:, 0], np.asarray(res.boxes.hi)[:, 0]
    for k in range(len(t)):
        assert lo[k] <= truth[0][k, 0] and truth[1][k, 0] <= hi[k], (t[k], lo[k], hi[k])
    assert hi[-1] - lo[-1] < 0.02


def test_logsumexp_where_the_maximum_switches_stops_with_valid_boxes():
    # y falls through 0 at about t = 0.47, where y and 2y swap: the step there is refused
    t = np.linspace(0.0, 1.0, 11)
    res = iv.integrate(_soft, Y0, t, order=5, raise_on_failure=False)
    assert res.status == iv.ENCLOSURE_FAILED
    fail = float(res.fail_time)
    truth = [mp_solution(_soft_mp, [y], t) for y in (1.0, 1.01)]
    crossing = t[np.argmax(truth[0][:, 0] < 0)]  # the first output past y = 0 (the lower end first)
    assert 0.2 < fail <= crossing, fail
    lo, hi = np.asarray(res.boxes.lo)[:, 0], np.asarray(res.boxes.hi)[:, 0]
    for k, tk in enumerate(t):
        if tk < fail:
            assert lo[k] <= truth[0][k, 0] and truth[1][k, 0] <= hi[k], (tk, lo[k], hi[k])
            assert lo[k] > 0.0  # no box reaches the switch
        else:  # no claim: the whole line
            assert lo[k] == -INF and hi[k] == INF, (tk, lo[k], hi[k])
