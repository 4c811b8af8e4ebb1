"""Bad input: a clear error naming the argument, raised before compiling, or a correct
result; never a silent wrong answer."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ivjax as iv
from ivjax import Interval
from ivjax.paving import Paving


def rot(x):
    return jnp.stack([x[1], -x[0]])


def rot_u(x, u):
    return rot(x) + u


def pair(x):
    return jnp.stack([x[0] + x[1], x[0] * x[1]])


BOX = Interval(np.array([-0.1, 0.9]), np.array([0.1, 1.1]))


# --- integrate ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda: iv.integrate(rot, BOX, [0.0]), ValueError, "t must be a 1-D array of at least 2"),
        (lambda: iv.integrate(rot, BOX, 1.0), ValueError, "t must be a 1-D array"),
        (lambda: iv.integrate(rot, BOX, []), ValueError, "t must be a 1-D array"),
        (lambda: iv.integrate(rot, BOX, [0.0, np.inf]), ValueError, "finite times"),
        (lambda: iv.integrate(rot, Interval(1.0, 2.0), [0.0, 1.0]), ValueError, "x0 must be a box"),
        (
            lambda: iv.integrate(rot, Interval(np.array([-np.inf, 0.0]), np.array([0.0, 1.0])), [0.0, 1.0]),
            ValueError,
            "x0 has infinite bounds",
        ),
        (lambda: iv.integrate(rot, iv.empty((2,)), [0.0, 1.0]), ValueError, "x0 is empty"),
        (
            lambda: iv.integrate(rot, Interval(np.zeros(3), np.ones(3)), [0.0, 1.0]),
            ValueError,
            r"f must return .* \(3,\)",
        ),
        (lambda: iv.integrate(lambda x: x[0], BOX, [0.0, 1.0]), ValueError, "f must return an array of shape"),
        (lambda: iv.integrate(rot, BOX, [0.0, 1.0], order=2.5), ValueError, "order must be an integer"),
        (
            lambda: iv.integrate(rot_u, BOX, np.linspace(0, 1, 11), u=np.zeros((3, 2))),
            ValueError,
            "u needs one row per time interval",
        ),
        (lambda: iv.integrate(lambda x: jnp.stack([x[1], x[2]]), BOX, [0.0, 1.0]), IndexError, "out of range"),
    ],
)
def test_integrate_rejects_bad_arguments_before_compiling(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


@pytest.mark.parametrize(
    "f, kind",
    [
        (lambda x: rot(x) * (1.0 + 0.5j), "complex dtype complex128: write the real and imaginary parts"),
        (lambda x: jnp.array([1, 2]), "integer dtype int64: an integer output"),
        (lambda x: rot(x).astype(jnp.int32), "integer dtype int32"),
        (lambda x: x > 0.0, "boolean dtype bool"),
        (lambda x: rot(x).astype(jnp.float32), "lower-precision float dtype float32"),
    ],
)
def test_integrate_refuses_a_right_hand_side_that_is_not_real_float64(f, kind):
    """An integer, boolean, complex or float32 dx/dt is refused before compiling, naming f
    and the dtype (integers too: cast or not, they have no Taylor series)."""
    with pytest.raises(ValueError, match=r"ivjax.integrate: f must return real float64 values .* " + kind):
        iv.integrate(f, BOX, [0.0, 1.0])


def test_integrate_of_a_primitive_without_a_series_names_it_and_what_to_write():
    """``floor`` of the state has no Taylor series: the integrator says so before compiling,
    naming the primitive and the smooth alternatives. (``jax.nn.logsumexp``, which once
    stopped here at its ``reduce_max``, now has its series where the maximum is decided:
    tests/test_more_primitives.py.)"""
    from ivjax.errors import TaylorError

    def f(x):
        return jnp.stack([-x[0] + 0.1 * jnp.floor(x[1]), -x[1]])

    with pytest.raises(TaylorError, match=r"no series rule for primitive 'floor'.*floor/ceil/round jump"):
        iv.integrate(f, BOX, [0.0, 1.0])


def test_integrate_boxes_checks_the_rows_of_u_under_jit():
    run = jax.jit(lambda lo, hi, u: iv.integrate_boxes(rot_u, Interval(lo, hi), jnp.linspace(0, 1, 11), u=u))
    with pytest.raises(ValueError, match="u needs one row per time interval"):
        run(BOX.lo[None], BOX.hi[None], jnp.zeros((3, 2)))


# --- lifting: static indices out of range -----------------------------------------------------


@pytest.mark.parametrize(
    "fn",
    [
        lambda x: x[2],
        lambda x: x[-3],
        lambda x: x[jnp.array([0, 2])],
        lambda x: x.at[2].set(1.0),
        lambda x: x[1:] * x[2],
    ],
    ids=["x[2]", "x[-3]", "gather", "scatter", "slice-then-index"],
)
def test_static_out_of_range_indices_raise_instead_of_being_clamped(fn):
    b = Interval(np.zeros(2), np.ones(2))
    with pytest.raises(IndexError, match="out of range"):
        iv.lift(fn)(b)
    with pytest.raises(IndexError, match="out of range"):  # also when the box is traced
        jax.jit(lambda lo, hi: iv.lift(fn)(Interval(lo, hi)).lo)(b.lo, b.hi)


def test_in_range_indices_still_lift_exactly():
    b = Interval(np.array([1.0, 2.0]), np.array([3.0, 5.0]))
    out = iv.lift(lambda x: jnp.stack([x[-1], x[0] + x[1], x[jnp.array([1, 0])][0]]))(b)
    np.testing.assert_array_equal(np.asarray(out.lo), [2.0, 3.0, 2.0])
    np.testing.assert_array_equal(np.asarray(out.hi), [5.0, 8.0, 5.0])


# --- intervals -------------------------------------------------------------------------------


def test_interval_refuses_strings_and_none_and_points_to_interval():
    with pytest.raises(TypeError, match=r"ivjax.interval\('0.1'\)"):
        Interval("0.1")
    with pytest.raises(TypeError, match="not strings"):
        Interval(np.array(["0.1", "0.2"]))
    with pytest.raises(TypeError, match="None"):
        Interval(None)
    with pytest.raises(ValueError, match="cannot start at \\+inf"):
        Interval(np.inf, np.inf)
    with pytest.raises(ValueError, match="lo <= hi"):
        Interval(3.0, 1.0)


def test_decimal_strings_enclose_or_say_why():
    tenth = iv.interval("0.1")
    assert float(tenth.lo) < float(tenth.hi)  # 1/10 is not a double: a one-ulp enclosure
    big = iv.interval("1e400")  # beyond the largest double: a ray that contains 10^400
    assert float(big.lo) == np.finfo(np.float64).max and float(big.hi) == np.inf
    neg = iv.interval("-1e400")
    assert float(neg.lo) == -np.inf and float(neg.hi) == -np.finfo(np.float64).max
    with pytest.raises(ValueError, match="not a decimal number"):
        iv.interval("abc")


def test_reprs_round_trip_so_outward_rounding_is_visible():
    x = iv.interval("0.1")
    r = repr(x)
    lo, hi = (float(v) for v in r[len("Interval(") : -1].split(","))
    assert lo == float(x.lo) and hi == float(x.hi) and lo != hi
    box = iv.interval(["0.1", "0.7"])
    assert repr(float(box.lo[0])) in repr(box) and repr(float(box.hi[1])) in repr(box)


# --- pavings ---------------------------------------------------------------------------------


def test_paving_round_trip_keeps_meta_and_accepts_the_name_without_suffix(tmp_path):
    pav = Paving(
        np.zeros((1, 2)),
        np.ones((1, 2)),
        np.ones((1, 2)),
        2 * np.ones((1, 2)),
        np.zeros(2),
        2 * np.ones(2),
        meta={"eps": 0.1, "note": "x", "not_json": object()},
    )
    pav.save(str(tmp_path / "b"))
    back = Paving.load(str(tmp_path / "b"))
    assert back.meta == {"eps": 0.1, "note": "x"}
    np.testing.assert_array_equal(back.boundary_hi, pav.boundary_hi)


def test_paving_load_of_a_bad_file_and_contains_of_wrong_points_are_clear(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip archive")
    with pytest.raises(ValueError, match="not a paving file"):
        Paving.load(str(bad))
    np.savez(str(tmp_path / "other.npz"), a=np.zeros(3))
    with pytest.raises(ValueError, match="not a paving file"):
        Paving.load(str(tmp_path / "other.npz"))
    pav = Paving(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(2), np.ones(2))
    with pytest.raises(ValueError, match=r"shape \(p, 2\)"):
        pav.contains(np.zeros((4, 3)))


# --- sivia and image_sp ----------------------------------------------------------------------


X0 = Interval(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
Y1 = Interval(np.array([1.0]), np.array([2.0]))


def test_sivia_rejects_bad_calls_clearly():
    with pytest.raises(ValueError, match="must return floats"):
        iv.sivia(lambda x: jnp.sum(x > 0), X0, Y1, 0.1)
    with pytest.raises(ValueError, match="eps must be a finite number > 0"):
        iv.sivia(lambda x: x[0] ** 2 + x[1] ** 2, X0, Y1, "0.1")
    with pytest.raises(TypeError, match="unexpected keyword argument 'chunksize'"):
        iv.sivia(lambda x: x[0] ** 2 + x[1] ** 2, X0, Y1, 0.1, chunksize=10)
    with pytest.raises(TypeError, match="runs on the host"):
        jax.jit(lambda lo, hi: iv.sivia(lambda x: x[0] ** 2, Interval(lo, hi), Y1, 0.1).seconds)(X0.lo, X0.hi)


def test_image_sp_at_fine_eps_runs_in_bounded_memory_and_encloses_the_image():
    X = Interval(np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    res = iv.image_sp(pair, X, 1e-3)  # ran out of memory (8.7 GB) when every box met every image box
    pav = res.paving
    pts = np.concatenate([np.random.default_rng(3).uniform(0, 1, (20000, 2)), [[0, 0], [1, 1], [0, 1], [1, 0]]])
    img = np.stack([pts[:, 0] + pts[:, 1], pts[:, 0] * pts[:, 1]], 1)
    assert np.all(pav.contains(img) > 0)
    # the image {(x+y, xy)} of the unit square has area 1/6 (the map is two-to-one)
    assert pav.inner_volume <= 1 / 6 <= pav.outer_volume < 0.2
    with pytest.raises(ValueError, match="max_cells"):
        iv.image_sp(pair, X, 1e-3, max_cells=1000)


def test_sivia_devices_must_be_local_devices():
    with pytest.raises(ValueError, match="devices must be an integer in 1..1"):
        iv.sivia(lambda x: x[0] ** 2 + x[1] ** 2, X0, Y1, 0.1, devices=5)
    with pytest.raises(ValueError, match="devices must be an integer in 1..1"):  # a flag, not a count
        iv.sivia(lambda x: x[0] ** 2 + x[1] ** 2, X0, Y1, 0.1, devices=True)
    res = iv.sivia(lambda x: x[0] ** 2 + x[1] ** 2, X0, Y1, 0.1, devices=1)
    assert res.paving.n_inner > 0


def test_lift_trace_cache_stays_bounded_with_many_static_scalars():
    from ivjax._src.lift import _TRACE_CACHE_SIZE

    lifted = iv.lift(lambda x, c: x * c)
    b = Interval(np.array([1.0]), np.array([2.0]))
    for c in range(_TRACE_CACHE_SIZE + 20):  # a Python scalar is static: one trace per value
        out = lifted(b, float(c))
    assert float(out.hi[0]) == 2.0 * (_TRACE_CACHE_SIZE + 19)
    cache = next(cell.cell_contents for cell in lifted.__closure__ if isinstance(cell.cell_contents, dict))
    assert len(cache) == _TRACE_CACHE_SIZE


def test_image_sp_refuses_an_image_whose_width_overflows():
    X = Interval(np.array([-1.0]), np.array([1.0]))
    with pytest.raises(ValueError, match="unbounded enclosures"):
        iv.image_sp(lambda x: x * 1.5e308, X, 0.1)  # [-1.5e308, 1.5e308]: finite bounds, infinite width


def test_measurement_boxes_are_rounded_outward_past_subnormals():
    from ivjax._src.estimation import _problem

    # y - e is -1e-310, a subnormal that XLA would read as 0 (above the true value)
    prob = _problem(None, BOX, [1.0], [[-1e-310, 0.0]], Interval(np.zeros(2)), None, None, 0.0, "test")
    ylo, yhi = prob.ylo, prob.yhi
    assert ylo[1, 0] == -(2.0**-1022) and yhi[1, 0] == 0.0
    assert ylo[1, 0] <= -1e-310 <= yhi[1, 0]


def test_integrate_refuses_a_nan_or_infinite_point_parameter_by_name():
    # it used to run and fail with "the solution may blow up", which points elsewhere
    x0 = iv.Interval(np.ones(1), np.ones(1))
    for bad in (np.nan, np.inf):
        with pytest.raises(ValueError, match=r"parameters p must be finite numbers .* at \[0\]"):
            iv.integrate(lambda x, p: -p[0] * x, x0, jnp.array([0.0, 1.0]), p=jnp.array([bad]))
