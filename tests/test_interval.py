"""Interval core: construction, IEEE 1788 semantics, rounding, the report's examples."""

from fractions import Fraction

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest

import ivjax as iv
from ivjax import Interval
from ivjax.elementary import HALF_PI, LN2, PI

mpmath.mp.dps = 60


def ulp(x):
    return float(np.spacing(abs(float(x))))


def assert_encloses(res: Interval, exact_lo, exact_hi, max_ulps=4):
    """``res`` contains ``[exact_lo, exact_hi]`` (rationals/mpf) with at most ``max_ulps`` excess per side."""
    lo, hi = float(res.lo), float(res.hi)
    assert mpmath.mpf(lo) <= mpmath.mpf(exact_lo), (lo, exact_lo)
    assert mpmath.mpf(hi) >= mpmath.mpf(exact_hi), (hi, exact_hi)
    assert float(mpmath.mpf(exact_lo) - mpmath.mpf(lo)) <= max_ulps * max(ulp(float(exact_lo)), 5e-324)
    assert float(mpmath.mpf(hi) - mpmath.mpf(exact_hi)) <= max_ulps * max(ulp(float(exact_hi)), 5e-324)


# --- construction --------------------------------------------------------------------


def test_reversed_bounds_name_the_elements():
    with pytest.raises(ValueError, match=r"\(1,\)"):
        Interval(np.array([0.0, 2.0, 1.0]), np.array([1.0, 1.0, 2.0]))


def test_nan_bounds_raise():
    with pytest.raises(ValueError, match="NaN"):
        Interval(np.array([0.0, np.nan]), np.array([1.0, 1.0]))


def test_mismatched_shapes_raise():
    with pytest.raises(ValueError, match="shapes"):
        Interval(np.zeros(3), np.ones(2))


def test_inside_jit_bad_elements_become_the_whole_line():
    f = jax.jit(lambda lo, hi: Interval(lo, hi))
    x = f(jnp.array([2.0, jnp.nan, 0.0]), jnp.array([1.0, 1.0, 1.0]))
    np.testing.assert_array_equal(x.lo, [-np.inf, -np.inf, 0.0])
    np.testing.assert_array_equal(x.hi, [np.inf, np.inf, 1.0])


def test_decimal_string_is_enclosed_exactly():
    x = iv.interval("0.1")
    assert Fraction(float(x.lo)) < Fraction(1, 10) < Fraction(float(x.hi))
    assert float(x.hi) == np.nextafter(float(x.lo), 1)
    # a float is an exact point
    p = iv.interval(0.1)
    assert float(p.lo) == float(p.hi) == 0.1
    big = iv.interval(3**40)
    assert Fraction(float(big.lo)) <= 3**40 <= Fraction(float(big.hi))


def test_constants_enclose_mpmath():
    for enc, val in ((PI, mpmath.pi), (HALF_PI, mpmath.pi / 2), (LN2, mpmath.log(2))):
        assert mpmath.mpf(enc[0]) <= val <= mpmath.mpf(enc[1])
        assert enc[1] == np.nextafter(enc[0], 10)


def test_atan_table_encloses_mpmath():
    from ivjax._src.elementary import _ATAN_TABLE

    for j in range(17):
        v = mpmath.atan(mpmath.mpf(j) / 16)
        assert mpmath.mpf(_ATAN_TABLE[0][j]) <= v <= mpmath.mpf(_ATAN_TABLE[1][j])


# --- pytree / array behaviour ----------------------------------------------------------


def test_pytree_jit_vmap_scan_and_indexing():
    x = Interval(np.array([[0.0, 1.0], [2.0, 3.0]]), np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert x.shape == (2, 2)
    assert float(x[1, 0].lo) == 2.0
    y = jax.jit(lambda a: a * a + 1.0)(x)
    z = jax.vmap(lambda a: a * a + 1.0)(x)
    np.testing.assert_array_equal(y.lo, z.lo)
    np.testing.assert_array_equal(y.hi, z.hi)

    def step(c, _):
        return c * 0.5, c.hi

    c, hs = jax.lax.scan(step, x[0], None, length=3)
    np.testing.assert_array_equal(hs[:, 1], [2.0, 1.0, 0.5])
    boxes = iv.stack([x[0], x[1]])
    assert boxes.shape == (2, 2)
    assert (x + np.array([1.0, 2.0])).shape == (2, 2)  # broadcasting with points
    assert (2.0 * x).shape == (2, 2) and (np.ones(2) - x).shape == (2, 2)


# --- IEEE 1788 semantics ------------------------------------------------------------------


def test_division_ieee1788():
    d = Interval(1.0, 2.0) / Interval(0.0, 1.0)
    assert float(d.lo) == 1.0 and float(d.hi) == np.inf
    assert bool(iv.is_empty(Interval(1.0, 2.0) / Interval(0.0, 0.0)))
    e = Interval(-1.0, 1.0) / Interval(-1.0, 1.0)
    assert float(e.lo) == -np.inf and float(e.hi) == np.inf
    f = Interval(-2.0, -1.0) / Interval(-1.0, 0.0)
    assert float(f.lo) == 1.0 and float(f.hi) == np.inf
    g = Interval(1.0, 3.0) / Interval(-1.0, 2.0)  # report II.1: the whole line
    assert float(g.lo) == -np.inf and float(g.hi) == np.inf


def test_empty_propagates_everywhere():
    e = iv.empty()
    x = Interval(1.0, 2.0)
    for r in (
        e + x,
        x - e,
        e * x,
        x / e,
        -e,
        iv.sin(e),
        iv.exp(e),
        iv.log(e),
        iv.sqrt(e),
        iv.atan(e),
        iv.tanh(e),
        iv.pown(e, 3),
        iv.sqr(e),
        iv.abs(e),
        iv.minimum(e, x),
        iv.cos(e),
        iv.tan(e),
        iv.intersect(x, Interval(3.0, 4.0)),
    ):
        assert bool(iv.is_empty(r))
    assert float(iv.hull(e, x).lo) == 1.0
    assert bool(iv.subset(e, x)) and bool(iv.disjoint(e, x))


def test_zero_times_infinity_is_zero():
    r = Interval(0.0, 1.0) * Interval(1.0, np.inf)
    assert float(r.lo) == 0.0 and float(r.hi) == np.inf


def test_set_functions():
    x = Interval(-1.0, 3.0)
    assert float(iv.width(x)) == 4.0 and float(iv.mid(x)) == 1.0 and float(iv.rad(x)) == 2.0
    assert float(iv.mag(x)) == 3.0 and float(iv.mig(x)) == 0.0 and float(iv.mig(Interval(2.0, 3.0))) == 2.0
    assert bool(iv.interior_subset(Interval(0.0, 1.0), x)) and not bool(iv.interior_subset(x, x))
    assert bool(iv.subset(x, x)) and bool(iv.subset(x, iv.entire()))
    assert float(iv.mid(iv.entire())) == 0.0
    box = Interval(np.array([0.0, 0.0]), np.array([1.0, 4.0]))
    left, right = iv.bisect(box)
    np.testing.assert_array_equal(left.hi, [1.0, 2.0])
    np.testing.assert_array_equal(right.lo, [0.0, 2.0])
    assert float(iv.box_width(box)) == 4.0 and float(iv.volume(box)) == 4.0


# --- rounding and subnormals -----------------------------------------------------------------


@pytest.mark.parametrize("use_jit", [False, True])
def test_subnormal_products_are_enclosed(use_jit):
    def prod(a, b):
        return Interval(a, a) * Interval(b, b)

    f = jax.jit(prod) if use_jit else prod
    r = f(1e-300, 1e-10)  # exact 1e-310 is subnormal; XLA computes 0
    assert Fraction(float(r.lo)) <= Fraction(1e-300) * Fraction(1e-10) <= Fraction(float(r.hi))
    assert float(r.hi) >= 2.0**-1022 and float(r.lo) <= 0.0
    r2 = f(-1e-300, 1e-10)
    assert float(r2.lo) <= -1e-310 and float(r2.hi) >= -1e-310


@pytest.mark.parametrize("use_jit", [False, True])
def test_subnormal_inputs_are_rounded_outward(use_jit):
    make = jax.jit(lambda a: Interval(a, a)) if use_jit else (lambda a: Interval(a, a))
    x = make(jnp.float64(1e-310))
    assert float(x.lo) <= 1e-310 <= float(x.hi) and float(x.hi) == 2.0**-1022
    y = make(jnp.float64(-1e-310)) * 1e300
    assert float(y.lo) <= -1e-10 <= float(y.hi)


def test_sum_of_tiny_differences():
    r = jax.jit(lambda a, b: Interval(a, a) - Interval(b, b))(2.0**-1021 + 2.0**-1070, 2.0**-1021)
    exact = Fraction(2.0**-1021 + 2.0**-1070) - Fraction(2.0**-1021)
    assert Fraction(float(r.lo)) <= exact <= Fraction(float(r.hi))


def test_widening_is_one_ulp():
    # the nearest quotient q is widened to [pred(q), succ(q)]: two ulps, never more
    r = Interval(1.0, 1.0) / Interval(3.0, 3.0)
    assert float(r.hi) == np.nextafter(np.nextafter(float(r.lo), 2), 2)
    assert Fraction(float(r.lo)) < Fraction(1, 3) < Fraction(float(r.hi))


def test_overflow_is_enclosed():
    r = Interval(1e200, 1e200) * Interval(1e200, 1e200)
    assert float(r.lo) == np.finfo(float).max and float(r.hi) == np.inf


# --- the report's examples (chapter II) -----------------------------------------------------------


def test_example_II_1():
    x, y = Interval(1.0, 3.0), Interval(-1.0, 2.0)
    d, p = x - y, x * y
    assert (float(d.lo), float(d.hi)) == (-1.0, 4.0)  # exact: proved by the bit test
    assert (float(p.lo), float(p.hi)) == (-3.0, 6.0)


@pytest.mark.parametrize("bits", [1, 5, 26, 27, 53])
def test_product_equals_is_the_exact_product_test_on_bits_under_jit(bits):
    """``product_equals(x, y, z)`` (the exactness proofs of sqrt and division) against
    exact rational products, under ``jit``: operands with short and full significands,
    signs, zeros, products exact or one ulp off, and non-finite values."""
    from ivjax._src.rounding import product_equals

    rng = np.random.default_rng(bits)
    n = 3000

    def short():
        m = rng.integers(1, 2**bits, n) | 1
        return rng.choice([-1.0, 1.0], n) * m.astype(np.float64) * 2.0 ** rng.integers(-60, 60, n)

    x, y = short(), short()
    z = x * y
    k = rng.integers(0, 3, n)
    z = np.where(k == 1, np.nextafter(z, np.inf), np.where(k == 2, np.nextafter(z, -np.inf), z))
    z = np.where(rng.random(n) < 0.05, 0.0, z)
    x = np.where(rng.random(n) < 0.03, 0.0, x)
    x = np.concatenate([x, [np.inf, 2.0, np.nan, 3.0, -2.0, 0.0]])
    y = np.concatenate([y, [1.0, np.inf, 1.0, -1.0, -3.0, np.inf]])
    z = np.concatenate([z, [np.inf, np.inf, np.nan, -3.0, 6.0, 0.0]])
    finite = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
    truth = np.array(
        [f and Fraction(float(a)) * Fraction(float(b)) == Fraction(float(c)) for a, b, c, f in zip(x, y, z, finite)]
    )
    got = np.asarray(jax.jit(product_equals)(x, y, z))
    np.testing.assert_array_equal(got, truth)
    assert truth.sum() > 5  # exact cases were drawn (with full significands: zeros, the specials)


def _sqrt_under_jit_with_lift(x):
    return iv.lift(jnp.sqrt)(x)


@pytest.mark.parametrize("mode", ["eager", "jit", "lift under jit"])
def test_sqrt_is_exact_only_on_exact_squares_in_compiled_code_too(mode):
    """XLA rewrites ``sqrt(a) * sqrt(a)`` to ``a``: an exactness test by squaring passed for
    every root in compiled code, and ``sqrt([0.9999, 1 + 2**-52])`` had the upper bound 1,
    below the true root. Exact squares stay exact."""
    fn = {"eager": iv.sqrt, "jit": jax.jit(iv.sqrt), "lift under jit": jax.jit(_sqrt_under_jit_with_lift)}[mode]
    tricky = np.array([1 + 2.0**-52, 2.0, 3.0, 0.5, 1e-300, 1.7e308, (2.0**27 + 1) ** 2, 2.0**-1022 * 3])
    squares = np.array([0.0, 4.0, 9.0, 0.0625, 2.0**-1020, 2.0**1022, (2.0**26 + 1) ** 2, 2.25])
    lo = np.concatenate([tricky, squares])
    r = fn(Interval(lo, lo))
    mpmath.mp.prec = 200
    for a, rl, rh in zip(lo, np.asarray(r.lo), np.asarray(r.hi)):
        root = mpmath.sqrt(mpmath.mpf(float(a)))
        assert mpmath.mpf(float(rl)) <= root <= mpmath.mpf(float(rh)), (mode, a, rl, rh)
    exact = np.asarray(r.lo)[len(tricky) :], np.asarray(r.hi)[len(tricky) :]
    np.testing.assert_array_equal(exact[0], np.sqrt(squares))
    np.testing.assert_array_equal(exact[1], np.sqrt(squares))
    assert np.all(np.asarray(r.lo)[: len(tricky)] < np.asarray(r.hi)[: len(tricky)])
    # one element (n = 1), a 0-d interval, and the same bounds as in the batch
    for shape in ((1,), ()):
        one = fn(Interval(np.full(shape, 1 + 2.0**-52), np.full(shape, 1 + 2.0**-52)))
        assert float(np.ravel(one.lo)[0]) == float(r.lo[0]) and float(np.ravel(one.hi)[0]) == float(r.hi[0]), shape


def test_example_II_2():
    assert_encloses(iv.exp(Interval(0.0, 1.0)), 1, mpmath.e)
    assert bool(iv.is_empty(iv.log(Interval(-2.0, -1.0))))
    s = iv.sqr(Interval(-2.0, 2.0))
    assert (float(s.lo), float(s.hi)) == (0.0, 4.0)
    r = iv.sqrt(Interval(-2.0, 4.0))
    assert (float(r.lo), float(r.hi)) == (0.0, 2.0)
    a = iv.abs(Interval(-2.0, 1.0))
    assert (float(a.lo), float(a.hi)) == (0.0, 2.0)
    two_pi_3 = iv.interval(2.0) * iv.Interval(*PI) / 3.0  # an enclosure of 2π/3
    sn = iv.sin(Interval(0.0, float(two_pi_3.hi)))
    assert float(sn.lo) == 0.0 and float(sn.hi) == 1.0
    cs = iv.cos(Interval(0.0, float(two_pi_3.hi)))  # ⊇ [-1/2, 1], tight at the end point used
    assert float(cs.hi) == 1.0 and float(cs.lo) <= -0.5
    assert_encloses(cs, mpmath.cos(mpmath.mpf(float(two_pi_3.hi))), 1, max_ulps=6)


def test_example_II_3():
    x = Interval(-2.0, 1.0)
    r = x * x + 3.0 * x + 2.0
    assert (float(r.lo), float(r.hi)) == (-6.0, 9.0)
    lifted = iv.lift(lambda v: v * v + 3 * v + 2)(x)
    assert (float(lifted.lo), float(lifted.hi)) == (-6.0, 9.0)


def test_example_II_5_kieffer():
    x = Interval(-1.0, 1.0)
    forms = {
        "f1": (lambda v: v * (v + 1), (-2, 2)),
        "f2": (lambda v: v * v + v, (-2, 2)),
        "f3": (lambda v: v**2 + v, (-1, 2)),
        "f4": (lambda v: (v + 0.5) ** 2 - 0.25, (-0.25, 2)),
    }
    for f, (lo, hi) in forms.values():
        for r in (f(x), iv.lift(f)(x)):
            assert_encloses(r, lo, hi, max_ulps=2)


def test_sqr_is_not_x_times_x():
    x = Interval(-1.0, 1.0)
    assert float((x * x).lo) == -1.0 and float(iv.sqr(x).lo) == 0.0


def test_pown_cases():
    r = iv.pown(Interval(-1.0, 1.0), -2)
    assert float(r.lo) == 1.0 and float(r.hi) == np.inf
    r = iv.pown(Interval(-1.0, 1.0), -1)
    assert float(r.lo) == -np.inf and float(r.hi) == np.inf
    r = iv.pown(Interval(-2.0, 3.0), 3)
    assert (float(r.lo), float(r.hi)) == (-8.0, 27.0)
    r = iv.pown(Interval(-2.0, 3.0), 0)
    assert (float(r.lo), float(r.hi)) == (1.0, 1.0)


def test_trig_large_arguments_enclosed():
    for x in (1e6, 123456.789, 1e9, 1e15, 1e300):
        r = iv.sin(Interval(x, x))
        v = mpmath.sin(mpmath.mpf(x))
        assert mpmath.mpf(float(r.lo)) <= v <= mpmath.mpf(float(r.hi))
    r = iv.sin(Interval(1e6, 1e6))
    assert float(r.hi - r.lo) < 1e-15
    r = iv.cos(Interval(1e300, 1e300))
    assert (float(r.lo), float(r.hi)) == (-1.0, 1.0)


def test_tan_poles_give_the_whole_line():
    r = iv.tan(Interval(1.5, 1.6))
    assert float(r.lo) == -np.inf and float(r.hi) == np.inf
    r = iv.tan(Interval(-1.0, 1.0))
    assert_encloses(r, -mpmath.tan(1), mpmath.tan(1), max_ulps=16)


def test_domain_restrictions():
    r = iv.log(Interval(0.0, 1.0))
    assert float(r.lo) == -np.inf and float(r.hi) == 0.0
    r = iv.asin(Interval(0.5, 3.0))
    assert_encloses(r, mpmath.asin(0.5), mpmath.pi / 2, max_ulps=16)
    assert bool(iv.is_empty(iv.acos(Interval(2.0, 3.0))))
    assert bool(iv.is_empty(iv.sqrt(Interval(-3.0, -1.0))))
    r = iv.pow(Interval(4.0, 9.0), Interval(0.5, 0.5))
    assert_encloses(r, 2, 3, max_ulps=8)


def test_select_is_jnp_where_in_values_dtypes_and_shapes_eagerly_and_under_jit():
    from ivjax._src.rounding import select

    x = jnp.array([[1.0, -0.0, np.nan], [np.inf, -2.0, 3.0]])
    k = jnp.array([1, 2, 3], jnp.int32)
    c = jnp.array([True, False, True])
    cases = [
        (x > 0, x, 0.0),  # a Python scalar branch
        (c, x, -jnp.inf),  # a broadcast condition
        (x[0] == 0, -0.0, x),  # the sign of zero kept
        (c, k, 7),  # an integer array with a weak Python int: int32
        (c, k, np.int64(7)),  # a numpy integer promotes as in jnp.where
        (c, 1.5, k),  # int and float: float64
        (jnp.array(True), x, jnp.zeros(3)),  # a scalar condition
        (k, x, 1.0),  # a non-boolean condition means "nonzero"
        (c, True, c),  # booleans
    ]
    for cond, a, b in cases:
        want = jnp.where(cond, a, b)
        for got in (select(cond, a, b), jax.jit(select)(cond, a, b)):
            assert got.dtype == want.dtype and got.shape == want.shape
            np.testing.assert_array_equal(np.signbit(np.asarray(got)), np.signbit(np.asarray(want)))
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


@pytest.mark.parametrize(
    "name, lo, hi",
    [
        ("exp", [709.4598891085554, 709.7827, -745.2, -1e-300, 0.0], [709.78, 709.7827, -745.1, 0.0, 1e-300]),
        ("sin", [-1e-300, 1.5, 0.0, 7e5, -3.2], [1e-300, 1.6, 6.3, 7e5 + 1, 3.2]),  # extrema inside, large args
        ("cos", [0.0, 3.1, -1e-300, 1e22], [0.0, 3.2, 1e-300, 1e22]),
        ("log", [2.2250738585072014e-308, 0.999, 1.7e308], [2.5e-308, 1.001, 1.7976931348623157e308]),
        ("atan", [-1e308, -1e-300, 0.9], [1e308, 1e-300, 1.1]),
    ],
)
def test_eager_calls_equal_a_users_jit_and_enclose_the_truth(name, lo, hi):
    """An eager call runs its own compiled program (small-batch compiler options), a
    ``jit`` around it the user's: both enclose the truth at the overflow and underflow
    edges, around extrema and for huge arguments, on a batch and on a one-element box
    (n = 1), and they agree to an ulp (XLA's fusion may contract a bound's widening into
    an FMA: ``sin`` of ``-1e-300`` differs in its last bit between the two)."""
    fn, ref = getattr(iv, name), getattr(mpmath, name)  # at the module's 60 digits
    box = Interval(np.array(lo), np.array(hi))
    eager, traced = fn(box), jax.jit(lambda a, b: fn(Interval(a, b)))(box.lo, box.hi)
    for a, b in ((eager.lo, traced.lo), (eager.hi, traced.hi)):
        a, b = np.asarray(a), np.asarray(b)
        assert np.all((a == b) | (np.abs(a - b) <= np.spacing(np.abs(a)))), (a, b)
    one = fn(Interval(np.array(lo[:1]), np.array(hi[:1])))
    np.testing.assert_array_equal(np.asarray(one.lo), np.asarray(eager.lo)[:1])
    np.testing.assert_array_equal(np.asarray(one.hi), np.asarray(eager.hi)[:1])
    big = mpmath.mpf(float(np.finfo(np.float64).max))
    for res in (eager, traced):
        for x0, x1, r0, r1 in zip(lo, hi, np.asarray(res.lo), np.asarray(res.hi)):
            for x in (x0, x1):
                v = ref(mpmath.mpf(x))
                assert mpmath.mpf(float(r0)) <= v and (v <= mpmath.mpf(float(r1)) or (v > big and r1 == np.inf)), (
                    name,
                    x,
                    r0,
                    r1,
                )


# the two ways the elementary kernels join their operands before one evaluation: both end
# points (elementary._stacked: exp, log, atan, ...) and all four (end point, shift) cases
# of sin and cos (elementary._shifted_end_values: sincos, tan; sin and cos take two)
_JOINED = {"exp": iv.exp, "sincos": lambda x: iv.elementary.sincos(x, tight=False)}


def test_elementary_bounds_do_not_depend_on_the_layout_of_the_operand():
    """The kernels evaluate both end points (and, for ``sincos``/``tan``, both shifts) as
    one joined array split afterwards: each element's bounds must be those of the flat
    batch, whatever the operand's shape (0-d under ``vmap``, three axes, no element at all,
    which their loops' carries once failed on; one element is
    ``test_eager_calls_equal_a_users_jit_and_enclose_the_truth``'s) and
    with empty, entire, degenerate and huge intervals among its neighbours."""
    lo = np.array([-np.inf, 0.0, 1.5707963267948966, -3.0, 7e15, np.inf, -1e-300, 0.3, -0.7, 2.0, 1e300, -5.5])
    hi = np.array([np.inf, 0.0, 1.5707963267948966, 4.0, 7e15 + 8, -np.inf, 1e-300, 0.35, 0.9, 2.0, 1e300, -5.4])
    lo, hi = np.concatenate([lo, lo * 0.37]), np.concatenate([hi, hi * 0.37])  # 24: empties stay empty
    hi[12 + 5], lo[12 + 5] = -np.inf, np.inf

    def bounds(r):
        return [np.asarray(a) for q in (r if isinstance(r, tuple) else (r,)) for a in (q.lo, q.hi)]

    @jax.jit
    def layouts(a, b):
        out = {}
        for name, fn in _JOINED.items():
            flat = fn(Interval._raw(a, b))
            boxes = fn(Interval._raw(a.reshape(2, 3, 4), b.reshape(2, 3, 4)))
            scalars = jax.vmap(lambda p, q: fn(Interval._raw(p, q)))(a, b)
            none = fn(Interval._raw(a.reshape(2, 12)[:, :0], b.reshape(2, 12)[:, :0]))  # no element
            out[name] = (flat, boxes, scalars, none)
        return out

    for name, (flat, boxes, scalars, none) in layouts(lo, hi).items():
        for got in (boxes, scalars):
            for r, g in zip(bounds(flat), bounds(got)):
                np.testing.assert_array_equal(g.reshape(-1), r, err_msg=name)
        assert all(g.shape == (2, 0) for g in bounds(none)), name


def test_eager_operations_compile_once_per_signature_check_operands_and_inline_under_jit(caplog):
    """An eager interval operation is one compiled program per signature: a Python number
    operand is an input of it (new values compile nothing), a bad one is refused eagerly as
    by ``as_interval``, and under a trace the operation is inlined, not a nested call."""
    import logging

    box = Interval(np.array([0.1, -0.2, 0.3, 2.0]), np.array([0.3, 0.25, 0.4, 2.5]))
    first = iv.exp(box * 0.5 + 1.0)
    with caplog.at_level(logging.WARNING, logger="jax"), jax.log_compiles():
        again = [iv.exp(box * c + 1.0) for c in (0.25, 0.75, 3.0)]
        # a point operand of another kind (a numpy scalar) is an input too
        again.append(iv.exp(box * np.float64(0.5) + 1.0))
    compiles = [r.getMessage() for r in caplog.records if "Compiling" in r.getMessage()]
    assert not compiles, compiles[:3]
    np.testing.assert_array_equal(np.asarray(again[-1].lo), np.asarray(first.lo))
    for c, r in zip((0.25, 0.75, 3.0), again):
        assert np.all(np.asarray(r.lo) <= np.asarray(r.hi))
        lo_true = [mpmath.exp(mpmath.mpf(float(b)) * mpmath.mpf(c) + 1) for b in np.asarray(box.lo)]
        hi_true = [mpmath.exp(mpmath.mpf(float(b)) * mpmath.mpf(c) + 1) for b in np.asarray(box.hi)]
        assert all(mpmath.mpf(float(a)) <= t for a, t in zip(np.asarray(r.lo), lo_true)), c
        assert all(t <= mpmath.mpf(float(a)) for a, t in zip(np.asarray(r.hi), hi_true)), c
    with pytest.raises(ValueError, match="NaN"):
        box * np.nan
    with pytest.raises(ValueError, match="NaN"):
        box + np.array([0.0, np.nan, 0.0, 0.0])
    jaxpr = jax.make_jaxpr(lambda a, b: iv.exp(Interval(a, b) * 0.5).lo)(box.lo, box.hi)
    nested = {str(e.params.get("name")) for e in jaxpr.jaxpr.eqns if e.primitive.name in ("pjit", "jit")}
    assert not nested & {"flat", "exp", "mul", "call"}, nested  # jnp's own (_where, round) may remain


def test_eager_programs_tell_apart_static_values_python_thinks_equal():
    """``0.0 == -0.0`` and ``1 == True`` in Python, but as constants of a program they differ."""
    from ivjax._src.cache import compiled_when_eager

    f = compiled_when_eager(lambda x, c, k: x + jnp.copysign(1.0, c) + (10.0 if k is True else 0.0))
    x = jnp.zeros(2)
    assert float(f(x, 0.0, 1)[0]) == 1.0
    assert float(f(x, -0.0, 1)[0]) == -1.0
    assert float(f(x, 0.0, True)[0]) == 11.0
    # numpy integer scalars are structure, as Python ints are: a shape here, an order below
    g = compiled_when_eager(lambda x, n: jnp.zeros((n,)) + x[0])
    assert g(x, np.int64(3)).shape == (3,)
    series = iv.taylor.taylor_coefficients(lambda z: -z, Interval(np.ones(1), np.ones(1)), np.int64(4))
    assert series.shape == (5, 1) and float(series.lo[4, 0]) <= 1 / 24 <= float(series.hi[4, 0])


def test_eager_powers_take_numpy_integers_and_integral_floats_as_pown():
    """``pown``'s ``n`` and ``pow``'s integral ``y`` are read in Python: numpy scalars and
    concrete 0-d arrays work eagerly as Python numbers do (exact squares stay exact)."""
    x = Interval(np.array([0.5, 2.0, -3.0]), np.array([1.0, 3.0, -2.0]))
    want = iv.pown(x, 2)
    assert (np.asarray(want.lo).tolist(), np.asarray(want.hi).tolist()) == ([0.25, 4.0, 4.0], [1.0, 9.0, 9.0])
    for n in (np.int64(2), np.int32(2), jnp.asarray(2)):
        r = iv.pown(x, n)
        np.testing.assert_array_equal(np.asarray(r.lo), np.asarray(want.lo))
        np.testing.assert_array_equal(np.asarray(r.hi), np.asarray(want.hi))
    xp = Interval(np.array([0.5, 2.0]), np.array([1.0, 3.0]))
    for y in (2, 2.0, np.float64(2.0), np.int64(2), jnp.asarray(2.0)):
        r = iv.pow(xp, y)
        assert np.asarray(r.lo).tolist() == [0.25, 4.0] and np.asarray(r.hi).tolist() == [1.0, 9.0], y
    half = iv.pow(xp, 0.5)  # the general exp(y log x) path, rigorous around sqrt
    assert np.all(np.asarray(half.lo) <= np.sqrt([0.5, 2.0])) and np.all(np.asarray(half.hi) >= np.sqrt([1.0, 3.0]))
