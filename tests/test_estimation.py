"""State and parameter estimation (chapter IV) and the flight application (chapter V).

Right-hand sides are module-level functions so each compiled filter is reused by
several tests (the kernel is the same for every call with one model and configuration,
and ``contract_set`` and the data are runtime arguments).
"""

import jax
import jax.numpy as jnp
import mpmath as mp
import numpy as np
import pytest
from helpers import mp_solution

import ivjax as iv
from ivjax._src.estimation import (
    FilterSpec,
    _Filter,
    _filter_kernels,
    _ParameterTest,
    _problem,
)
from ivjax._src.ode import contract_set
from ivjax.models import compartment as cm
from ivjax.models import flight as fl
from ivjax.ode import ENCLOSURE_FAILED, INCONSISTENT, OK, SUBSTEPS_EXHAUSTED, IntegratorConfig
from ivjax.sivia import INNER, REJECTED


def rotation(x):
    return jnp.stack([x[1], -x[0]])


def square(x):
    return x * x


ROT_T = np.linspace(0.1, 3.0, 30)
ROT_X0 = iv.Interval(np.array([-0.2, 0.8]), np.array([0.2, 1.2]))
ROT_E = iv.Interval(np.full(2, -0.05), np.full(2, 0.05))


def rotation_data(seed=0):
    grid = np.concatenate([[0.0], ROT_T])
    truth = np.stack([np.sin(grid), np.cos(grid)], 1)  # from (0, 1), inside ROT_X0
    rng = np.random.default_rng(seed)
    return truth, truth[1:] + rng.uniform(-0.05, 0.05, truth[1:].shape)


def inside(boxes, points):
    lo, hi = np.asarray(boxes.lo), np.asarray(boxes.hi)
    return (lo <= points) & (points <= hi)


def widths(boxes):
    return np.asarray(boxes.hi) - np.asarray(boxes.lo)


# --- the flight model (chapter V) ---------------------------------------------------------


@pytest.fixture(scope="module")
def flight_estimate():
    data = fl.simulate(seed=1)
    est = iv.estimate_state(
        fl.rhs, fl.X0, data["t"], data["y"], fl.ERROR, p=fl.CZAD, u=data["u"], t0=0.0, causal=False, max_sweeps=4
    )
    return data, est


def test_flight_true_state_in_every_causal_and_non_causal_box(flight_estimate):
    data, est = flight_estimate
    x = data["x_true"]
    assert est.t.shape == (51,) and np.all(est.status == OK) and est.consistent
    assert inside(est.causal, x).all(), "a causal box misses the true state"
    assert inside(est.boxes, x).all(), "a non-causal box misses the true state"
    # the uncertain parameter is estimated jointly and keeps the true value
    assert inside(est.parameters, np.full((51, 1), fl.CONSTANTS["Czalphadot"])).all()
    assert np.all(np.asarray(est.parameters.lo) >= 1.7 - 1e-9) and np.all(np.asarray(est.parameters.hi) <= 1.9 + 1e-9)


def test_flight_non_causal_boxes_inside_causal_and_narrower_than_the_measurements(flight_estimate):
    data, est = flight_estimate
    assert est.sweeps >= 2
    c_lo, c_hi = np.asarray(est.causal.lo), np.asarray(est.causal.hi)
    n_lo, n_hi = np.asarray(est.boxes.lo), np.asarray(est.boxes.hi)
    assert np.all((c_lo <= n_lo) & (n_hi <= c_hi)), "a non-causal box is not inside the causal one"
    w0, wx0 = widths(est.boxes)[0], np.asarray(fl.X0.hi - fl.X0.lo)
    assert np.any(w0 < wx0 * (1 - 1e-3)), "the non-causal initial box is not smaller than X0"
    # after the first few steps, alpha, q, theta are known better than one measurement tells
    e_w = np.asarray(fl.ERROR.hi - fl.ERROR.lo)
    assert np.all(widths(est.causal)[5:, 1:] < e_w[1:])


# --- the correction, inconsistency and failures -------------------------------------------


def test_contracting_the_lohner_set_is_tighter_than_intersecting_the_box():
    truth, y = rotation_data()
    with_set = iv.estimate_state(rotation, ROT_X0, ROT_T, y, ROT_E, t0=0.0)
    box_only = iv.estimate_state(rotation, ROT_X0, ROT_T, y, ROT_E, t0=0.0, contract_set=False)
    assert inside(with_set.boxes, truth).all() and inside(box_only.boxes, truth).all()
    ws, wb = widths(with_set.boxes), widths(box_only.boxes)
    assert np.all(ws <= wb * (1 + 1e-12) + 1e-15), "contracting the set gave a wider box"
    assert np.any(ws < 0.8 * wb), "contracting the set never helped"


@pytest.mark.parametrize("method", ["doubleton", "qr", "parallelepiped", "hybrid"])
@pytest.mark.parametrize("n", [1, 3])
def test_set_contraction_keeps_every_preimage_of_the_box(method, n):
    # a set x̂ + C [r0] + B [r] (or x̂ + A [r]) and points of it with known coordinates:
    # contracting the set to a box around some of them keeps those coordinates in
    # [r0] and [r]; a box with an unbounded (unmeasured) component or an empty box
    # neither loses a point nor claims an empty set it has not proved
    rng = np.random.default_rng(n)
    xh = rng.uniform(-1, 1, n)
    C = np.eye(n) + 0.3 * rng.uniform(-1, 1, (n, n))
    Bm = np.linalg.qr(rng.normal(size=(n, n)))[0]
    r0, r = iv.Interval(-np.full(n, 0.1), np.full(n, 0.1)), iv.Interval(-np.full(n, 0.05), np.full(n, 0.05))
    if method == "doubleton":
        state = ((xh, C, r0, Bm, r), iv.Interval(xh - 1.0, xh + 1.0))
    else:
        kinds = {"qr": (Bm,), "parallelepiped": (C,), "hybrid": (Bm, Bm)}[method]  # points in both sets
        state = (
            tuple((xh, A, iv.Interval(-np.full(n, 0.1), np.full(n, 0.1))) for A in kinds),
            iv.Interval(xh - 1.0, xh + 1.0),
        )
    a = rng.uniform(-0.1, 0.1, (5, n))
    b = rng.uniform(-0.05, 0.05, (5, n))
    if method == "doubleton":
        pts = xh + a @ C.T + b @ Bm.T
    else:
        A = {"qr": Bm, "parallelepiped": C, "hybrid": Bm}[method]
        pts = xh + a @ A.T
    box = iv.Interval(pts[:3].min(0) - 1e-9, pts[:3].max(0) + 1e-9)  # the first three points
    run = jax.jit(lambda st, lo, hi: contract_set(method, st, iv.Interval._raw(lo, hi)))
    (reps, out), gone = run(state, box.lo, box.hi)
    assert not bool(gone)
    assert np.all(np.asarray(out.lo) <= pts[:3].min(0)) and np.all(pts[:3].max(0) <= np.asarray(out.hi))
    if method == "doubleton":
        new_r0, new_r = reps[2], reps[4]
        for c, piece in ((a[:3], new_r0), (b[:3], new_r)):
            assert np.all(np.asarray(piece.lo) <= c.min(0)) and np.all(c.max(0) <= np.asarray(piece.hi))
        assert np.all(np.asarray(new_r0.hi - new_r0.lo) <= 0.2 + 1e-12)
    else:
        new_r = reps[0][2]
        assert np.all(np.asarray(new_r.lo) <= a[:3].min(0)) and np.all(a[:3].max(0) <= np.asarray(new_r.hi))
    # an unmeasured component: the whole line there, nothing lost, nothing emptied
    open_lo, open_hi = np.asarray(box.lo).copy(), np.asarray(box.hi).copy()
    open_lo[0], open_hi[0] = -np.inf, np.inf
    (reps2, out2), gone2 = run(state, open_lo, open_hi)
    assert not bool(gone2)
    assert np.all(np.asarray(out2.lo) <= pts[:3].min(0)) and np.all(pts[:3].max(0) <= np.asarray(out2.hi))
    assert not np.any(np.isnan(np.asarray(out2.lo))) and not np.any(np.isnan(np.asarray(out2.hi)))
    # an empty box is gone, and says so
    (_, out3), gone3 = run(state, np.full(n, np.inf), np.full(n, -np.inf))
    assert bool(gone3) and np.all(np.asarray(out3.lo) > np.asarray(out3.hi))


def test_inconsistent_data_are_reported_at_the_right_time():
    truth, y = rotation_data()
    bad = y.copy()
    bad[12, 0] += 0.5  # no trajectory reaches this measurement
    est = iv.estimate_state(rotation, ROT_X0, ROT_T, bad, ROT_E, t0=0.0)
    k = 13  # grid index of the bad measurement (t0 first)
    assert est.inconsistent_time == pytest.approx(ROT_T[12]) and not est.consistent
    assert np.all(est.status[:k] == OK) and np.all(est.status[k:] == INCONSISTENT)
    assert inside(est.boxes, truth)[:k].all()
    assert np.all(np.asarray(est.boxes.lo)[k:] == np.inf)  # empty, and flagged as such
    assert est.failure_time is None and "inconsistent" in est.message()
    # the non-causal estimator reports it too, without crashing
    nc = iv.estimate_state(rotation, ROT_X0, ROT_T, bad, ROT_E, t0=0.0, causal=False)
    assert nc.inconsistent_time is not None and nc.sweeps == 1


def test_enclosure_failure_is_its_own_status():
    t = np.linspace(0.1, 1.5, 15)
    y = np.where(t < 0.98, 1.0 / (1.0 - np.minimum(t, 0.98)), 100.0)[:, None]  # x' = x², x(0) = 1
    e = iv.Interval(np.array([-0.5]), np.array([0.5]))
    est = iv.estimate_state(
        square, iv.Interval(np.array([0.99]), np.array([1.01])), t, y, e, t0=0.0, method="box", order=4
    )
    assert est.failure_time is not None and 0.8 <= est.failure_time <= 1.0
    assert est.inconsistent_time is None
    unproved = np.isin(est.status, [ENCLOSURE_FAILED, SUBSTEPS_EXHAUSTED])
    k = int(np.argmax(unproved))
    # from a measurement box near x = 100 the solution blows up within the next interval too:
    # every restart fails, and no time after the first failure is reported as proved
    assert np.all(est.status[:k] == OK) and np.all(unproved[k:])
    # after the failure the boxes are the measurement boxes: still valid, not stale
    assert np.all(np.asarray(est.boxes.lo)[k:, 0] <= y[k - 1 :, 0] + 0.5)
    assert "max_substeps sub-steps were not enough" in est.message()


def g_radius_and_first(x):
    return jnp.stack([x[0] * x[0] + x[1] * x[1], x[0]])


def test_nonlinear_observation_contracts_by_small_sivia():
    truth, _ = rotation_data()
    rng = np.random.default_rng(2)
    y = np.stack([truth[1:, 0] ** 2 + truth[1:, 1] ** 2, truth[1:, 0]], 1) + rng.uniform(-0.02, 0.02, (30, 2))
    e = iv.Interval(np.full(2, -0.02), np.full(2, 0.02))
    # the box method (smallest program): what is tested is the correction, not the wrapping
    est = iv.estimate_state(rotation, ROT_X0, ROT_T, y, e, t0=0.0, g=g_radius_and_first, method="box", order=4)
    assert est.consistent and inside(est.boxes, truth).all()
    # the same kernel with uninformative errors: the prediction alone
    loose = iv.estimate_state(
        rotation,
        ROT_X0,
        ROT_T,
        y,
        iv.Interval(np.full(2, -1e3), np.full(2, 1e3)),
        t0=0.0,
        g=g_radius_and_first,
        method="box",
        order=4,
    )
    assert inside(loose.boxes, truth).all()
    assert np.all(np.mean(widths(est.boxes)[1:], 0) < 0.5 * np.mean(widths(loose.boxes)[1:], 0))


# --- parameter estimation -------------------------------------------------------------


CM = cm.simulate(n=6, t_end=6.0, noise=0.05, seed=3)
CM_P0 = iv.Interval(np.array([0.3, 0.05]), np.array([1.0, 0.4]))
CM_X0 = iv.Interval(cm.X0_TRUE, cm.X0_TRUE)


@pytest.fixture(scope="module")
def compartment_estimate():
    return iv.estimate_parameters(cm.rhs, CM_X0, CM_P0, CM["t"], CM["y"], CM["e"], 0.01, t0=0.0, keep_rejected=True)


def _mp_solution(p, t):
    """Reference: the two-compartment model from ``(1, 0)`` by mpmath (``helpers.mp_solution``)."""
    p0, p1 = (mp.mpf(float(v)) for v in p)
    return mp_solution(lambda x: [-p0 * x[0], p0 * x[0] - p1 * x[1]], [1.0, 0.0], t)


def test_parameter_estimation_encloses_the_truth_and_inner_boxes_explain_the_data(compartment_estimate):
    res = compartment_estimate
    pav = res.paving
    assert pav.contains(cm.P_TRUE[None])[0] > 0, "the true parameters are outside the outer approximation"
    assert pav.n_inner > 0
    vol0 = float(np.prod(np.asarray(CM_P0.hi - CM_P0.lo)))
    rejected = float(np.sum(np.prod(pav.rejected_hi - pav.rejected_lo, axis=1)))
    assert abs(pav.inner_volume + pav.boundary_volume + rejected - vol0) <= 1e-12 * vol0
    assert res.volume_error <= 1e-12
    rng = np.random.default_rng(0)
    elo, ehi = np.asarray(CM["e"].lo), np.asarray(CM["e"].hi)
    for k in rng.choice(pav.n_inner, size=min(3, pav.n_inner), replace=False):
        p = pav.inner_lo[k] + rng.uniform(size=2) * (pav.inner_hi[k] - pav.inner_lo[k])
        err = CM["y"] - _mp_solution(p, CM["t"])
        assert np.all((elo <= err) & (err <= ehi)), f"a parameter from an inner box, {p}, misfits the data"


def test_lookahead_leaves_the_paving_box_for_box_and_saves_kernel_calls():
    """Without domain reduction, lookahead (the default) fills each 64-box kernel call with
    descendants of the level's boxes; without it the first levels (1, 2, 4, ... boxes) each
    cost a padded call. The filter classifies a box alike in any batch, so both searches
    file the same boxes."""
    args = (cm.rhs, CM_X0, CM_P0, CM["t"], CM["y"], CM["e"], 0.01)
    plain = iv.estimate_parameters(*args, t0=0.0, keep_rejected=True, lookahead=False, domain_reduction=False)
    ahead = iv.estimate_parameters(*args, t0=0.0, keep_rejected=True, domain_reduction=False)
    for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi", "rejected_lo", "rejected_hi"):
        np.testing.assert_array_equal(getattr(plain.paving, k), getattr(ahead.paving, k))
    assert plain.boxes_evaluated == ahead.boxes_evaluated
    meta = ahead.paving.meta["lookahead"]
    assert meta["reused"] > 0 and "lookahead" not in plain.paving.meta


def test_a_state_estimate_alone_equals_one_in_the_parameter_estimators_chunk(compartment_estimate):
    """``chunk_size=None`` (the default) filters the state estimate's one box in a kernel
    of its own; ``chunk_size=CHUNK_SIZE`` runs it in the 64-box kernel the parameter
    estimation compiled, beside 63 padding boxes. The boxes are the same, bit for bit."""
    args = (cm.rhs, CM_X0, CM["t"], CM["y"], CM["e"])
    alone = iv.estimate_state(*args, p=CM_P0, t0=0.0, causal=False)
    shared = iv.estimate_state(*args, p=CM_P0, t0=0.0, causal=False, chunk_size=iv.estimation.CHUNK_SIZE)
    assert alone.sweeps == shared.sweeps >= 2 and np.all(alone.status == OK)
    for a, b in ((alone.boxes, shared.boxes), (alone.causal, shared.causal), (alone.parameters, shared.parameters)):
        np.testing.assert_array_equal(np.asarray(a.lo), np.asarray(b.lo))
        np.testing.assert_array_equal(np.asarray(a.hi), np.asarray(b.hi))
    assert inside(alone.boxes, CM["x_true"]).all()
    assert inside(alone.parameters, np.broadcast_to(cm.P_TRUE, alone.parameters.shape)).all()


def test_batched_and_one_box_at_a_time_tests_classify_alike(compartment_estimate):
    prob = _problem(None, CM_X0, CM["t"], CM["y"], CM["e"], CM_P0, None, 0.0, "test")
    flt = _Filter(
        _filter_kernels(cm.rhs, IntegratorConfig(), FilterSpec(None, 2, "interval", False)),
        prob,
        (),
        64,
        10,
    )
    test = _ParameterTest(flt, prob.x0, 2, False)
    rng = np.random.default_rng(1)
    lo = np.asarray(CM_P0.lo) + rng.uniform(size=(40, 2)) * np.asarray(CM_P0.hi - CM_P0.lo) * 0.9
    hi = lo + rng.uniform(0.0, 0.05, size=(40, 2))
    lo[:4], hi[:4] = cm.P_TRUE - 1e-4, cm.P_TRUE + 1e-4  # a few near the truth
    batched = test(lo, hi)
    single = np.array([test(lo[i : i + 1], hi[i : i + 1])[0] for i in range(40)])
    np.testing.assert_array_equal(batched, single)
    assert np.any(batched == REJECTED) and np.all(batched[:4] != REJECTED)
    assert np.any(batched == INNER) or np.any(batched[:4] != REJECTED)


# --- bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "case, match",
    [
        ("y_rows", "y must have shape"),
        ("e_shape", "e must have shape"),
        ("t_order", "strictly increasing"),
        ("e_reversed", "e has lo > hi"),
        ("p0_reversed", "p0 has lo > hi"),
        ("y_nan", "y has NaN"),
        ("u_rows", "u needs one row per time interval"),
        ("y_columns", "full state"),
        ("devices_bool", "devices must be an integer"),
        ("devices_zero", "devices must be an integer"),
    ],
)
def test_bad_input_gives_a_clear_error_naming_the_argument(case, match):
    truth, y = rotation_data()
    kw = dict(t0=0.0)
    t, e, p0 = ROT_T, ROT_E, iv.Interval(np.array([0.5]), np.array([1.5]))
    call = "state"
    if case == "y_rows":
        y = y[:-1]
    elif case == "e_shape":
        e = iv.Interval(np.zeros(3), np.ones(3))
    elif case == "t_order":
        t = ROT_T[::-1].copy()
    elif case == "e_reversed":
        e = (np.array([0.05, 0.05]), np.array([-0.05, -0.05]))
    elif case == "p0_reversed":
        p0, call = (np.array([1.5]), np.array([0.5])), "params"
    elif case == "y_nan":
        y = y.copy()
        y[3, 1] = np.nan
    elif case == "u_rows":
        kw["u"] = np.zeros((5, 1))
    elif case == "y_columns":
        y = y[:, :1]
    elif case.startswith("devices"):  # the default chunk is one box per device: named as devices
        kw["devices"] = True if case == "devices_bool" else 0
    with pytest.raises(ValueError, match=match):
        if call == "state":
            iv.estimate_state(rotation, ROT_X0, t, y, e, **kw)
        else:
            iv.estimate_parameters(lambda x, p: rotation(x) * p[0], ROT_X0, p0, t, y, e, 0.1, **kw)


def test_bisecting_the_initial_state_projects_onto_the_parameters(compartment_estimate):
    x0 = iv.Interval(cm.X0_TRUE - np.array([0.02, 0.0]), cm.X0_TRUE + np.array([0.02, 0.02]))
    res = iv.estimate_parameters(cm.rhs, x0, CM_P0, CM["t"], CM["y"], CM["e"], 0.05, t0=0.0, bisect_x0=True)
    joint = res.paving.meta["joint"]
    assert joint.dim == 4 and res.paving.dim == 2
    assert joint.contains(np.r_[cm.X0_TRUE, cm.P_TRUE][None])[0] > 0
    assert res.paving.contains(cm.P_TRUE[None])[0] > 0
    # an uncertain start cannot make the parameter set smaller than with the exact start
    assert res.paving.outer_volume >= compartment_estimate.paving.inner_volume


_TWO_DEVICES = r"""
import os, sys
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
import numpy as np, ivjax as iv
sys.path.insert(0, sys.argv[1])
import decay
d = np.genfromtxt(os.path.join(sys.argv[1], "decay.csv"), delimiter=",", names=True)
pavings = [iv.estimate_parameters(decay.rhs, iv.Interval(np.array([1.0])),
                                  iv.Interval(np.array([0.2, 0.0]), np.array([0.8, 0.5])), d["t"], d["x"][:, None],
                                  iv.Interval(np.array([-0.04]), np.array([0.04])), 0.01, t0=0.0, method="box",
                                  order=4, devices=nd).paving for nd in (1, 2)]
same = all(np.array_equal(getattr(pavings[0], k), getattr(pavings[1], k))
           for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi"))
# a state estimate on two devices: its default chunk is one box per device
states = [iv.estimate_state(decay.rhs, iv.Interval(np.array([0.9]), np.array([1.1])), d["t"], d["x"][:, None],
                            iv.Interval(np.array([-0.04]), np.array([0.04])), p=iv.Interval(np.array([0.4, 0.1]),
                            np.array([0.6, 0.3])), t0=0.0, method="box", order=4, causal=False, devices=nd)
          for nd in (1, 2)]
same &= all(np.array_equal(np.asarray(getattr(states[0].boxes, k)), np.asarray(getattr(states[1].boxes, k)))
            for k in ("lo", "hi")) and bool(np.all(states[0].status == 0))
print("SAME" if same and pavings[0].n_boxes > 0 else "DIFFERENT")
"""


def test_the_filter_sharded_over_two_host_devices_gives_the_same_paving():
    import os
    import subprocess
    import sys

    problems = os.path.join(os.path.dirname(__file__), "..", "examples", "problems")
    out = subprocess.run([sys.executable, "-c", _TWO_DEVICES, problems], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "SAME"


def test_a_second_call_with_the_same_model_does_not_recompile():
    truth, y = rotation_data()
    iv.estimate_state(rotation, ROT_X0, ROT_T, y, ROT_E, t0=0.0)
    misses = _filter_kernels.cache_info().misses
    start, block = _filter_kernels(rotation, IntegratorConfig(), FilterSpec(None, 2, "none", False, boxes_per_device=1))
    sizes = (start._cache_size(), block._cache_size())
    again = iv.estimate_state(rotation, ROT_X0, ROT_T, y, ROT_E * 1.5, t0=0.0, causal=False)  # new errors, backward
    assert _filter_kernels.cache_info().misses == misses
    assert (start._cache_size(), block._cache_size()) == sizes
    assert inside(again.boxes, truth).all()


def abs_first(x):
    return jnp.abs(x[0])[None]


def test_non_smooth_observation_keeps_the_truth():
    truth, _ = rotation_data()
    y = np.abs(truth[1:, :1]) + np.random.default_rng(4).uniform(-0.03, 0.03, (30, 1))
    e = iv.Interval(np.array([-0.03]), np.array([0.03]))
    est = iv.estimate_state(rotation, ROT_X0, ROT_T, y, e, t0=0.0, g=abs_first, method="box", order=4)
    # |x0| cannot tell the sign of x0: the truth stays inside, the boxes are not empty
    assert est.consistent and inside(est.boxes, truth).all()


def test_estimators_refuse_traced_arguments_clearly():
    truth, y = rotation_data()
    with pytest.raises(TypeError, match="runs on the host"):
        jax.jit(lambda yy: iv.estimate_state(rotation, ROT_X0, ROT_T, yy, ROT_E, t0=0.0).sweeps)(y)


# --- corrections with a general g ------------------------------------------------------


def g_with_repeats(x):  # x0 three times: the contractor alone suffers from the dependency
    return jnp.atleast_1d(x[0] * x[1] - x[0] ** 3 + 0.5 * x[1] * x[0] ** 2)


def _repeats_data():
    truth, _ = rotation_data()
    x = truth[1:]
    rng = np.random.default_rng(2)
    y = x[:, 0] * x[:, 1] - x[:, 0] ** 3 + 0.5 * x[:, 1] * x[:, 0] ** 2 + rng.uniform(-0.01, 0.01, 30)
    return truth, y[:, None], iv.Interval(np.full(1, -0.01), np.full(1, 0.01))


@pytest.mark.parametrize("correction", ["contractor", "sivia"])
def test_each_correction_alone_keeps_the_truth(correction):
    """The default run's check of the corrections other than the default "both" (which the
    other tests of a general ``g`` run); the comparison of the three is slow-marked."""
    truth, y, e = _repeats_data()
    est = iv.estimate_state(
        rotation, ROT_X0, ROT_T, y, e, t0=0.0, g=g_with_repeats, method="box", order=4, correction=correction
    )
    assert est.consistent and inside(est.boxes, truth).all()


@pytest.mark.slow  # three kernels compiled (40-70 s): it measures the gain; containment of each is checked
@pytest.mark.parametrize(
    "g, data",
    [(g_radius_and_first, "radius"), (g_with_repeats, "repeats")],
    ids=["radius and first state", "a state three times"],
)  # the radius case measures the contractor's gain on a selection; containment is in both
def test_every_correction_keeps_the_truth_and_both_is_the_tightest(g, data):
    if data == "radius":
        truth, _ = rotation_data()
        rng = np.random.default_rng(2)
        y = np.stack([truth[1:, 0] ** 2 + truth[1:, 1] ** 2, truth[1:, 0]], 1) + rng.uniform(-0.02, 0.02, (30, 2))
        e = iv.Interval(np.full(2, -0.02), np.full(2, 0.02))
    else:
        truth, y, e = _repeats_data()
    mean = {}
    for correction in iv.estimation.CORRECTIONS:
        est = iv.estimate_state(
            rotation, ROT_X0, ROT_T, y, e, t0=0.0, g=g, method="box", order=4, correction=correction
        )
        assert est.consistent and inside(est.boxes, truth).all(), correction
        mean[correction] = np.mean(widths(est.boxes)[1:])
    # measured: radius 0.0315 (sivia), 0.0244 (contractor, both); repeats 0.392, 1.28, 0.357
    assert mean["both"] <= 1.001 * min(mean["sivia"], mean["contractor"]), mean
    if data == "radius":
        assert mean["contractor"] < 0.9 * mean["sivia"], mean  # HC4 is exact on a selection
    else:
        assert mean["both"] < 0.5 * mean["contractor"], mean  # the SIVIA beats the dependency


def test_an_unknown_correction_is_refused_by_name():
    truth, y, e = _repeats_data()
    with pytest.raises(ValueError, match="correction must be one of"):
        iv.estimate_state(rotation, ROT_X0, ROT_T, y, e, t0=0.0, g=g_with_repeats, correction="hc4")
    with pytest.raises(ValueError, match="correction must be one of"):
        iv.estimate_parameters(
            lambda x, p: p * x, ROT_X0, iv.Interval(0.5, 1.5), ROT_T, y, e, 0.1, g=g_with_repeats, correction=None
        )
