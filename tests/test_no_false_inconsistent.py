"""Could not prove is never proved impossible: where the integrator fails (long gaps between
measurements, stiffness), the estimators report a failure, keep valid boxes, never report
``INCONSISTENT`` for exact data, and never reject the true parameter.

The truths are exact solutions, compared with the boxes in mpmath (no float rounding of
the reference can move it across a bound).
"""

import jax.numpy as jnp
import mpmath as mp
import numpy as np
import pytest

import ivjax as iv
from ivjax.ode import ENCLOSURE_FAILED, INCONSISTENT, OK, SUBSTEPS_EXHAUSTED

W = 10.0  # x'' = -W² x
UNPROVED = (ENCLOSURE_FAILED, SUBSTEPS_EXHAUSTED)


def oscillator(x, p):
    return jnp.stack([x[1], -p[0] * x[0]])


def oscillator_truth(t):
    with mp.workdps(30):
        return [(+mp.cos(W * mp.mpf(s)), -W * mp.sin(W * mp.mpf(s))) for s in t]


def stiff(x, p):  # eigenvalues -1 and -p
    return jnp.stack([-x[0] + x[1], -p[0] * x[1]])


K = 1000.0


def stiff_truth(t):
    with mp.workdps(30):
        return _stiff_truth(t)


def _stiff_truth(t):
    out, k = [], mp.mpf(K)  # every operation in mpmath (1 / (K - 1) in floats is off by 1e-17)
    for s in t:
        s = mp.mpf(s)
        x1 = mp.exp(-k * s)
        out.append(((1 + 1 / (k - 1)) * mp.exp(-s) - x1 / (k - 1), x1))
    return out


def contains_truth(boxes: iv.Interval, truth) -> bool:
    lo, hi = np.asarray(boxes.lo), np.asarray(boxes.hi)
    cells = ((j, i, v) for j, row in enumerate(truth) for i, v in enumerate(row))
    return all(mp.mpf(float(lo[j, i])) <= v <= mp.mpf(float(hi[j, i])) for j, i, v in cells)


def data(truth, t):
    return np.array([[float(v) for v in row] for row in truth(t)])


OSC_X0 = iv.Interval(np.array([1.0, 0.0]), np.array([1.0, 0.0]))
OSC_E = iv.Interval(np.array([-0.05, -0.5]), np.array([0.05, 0.5]))
LONG_GAPS = 5.0 * np.arange(1, 5)  # 50 periods apart: max_substeps cannot cross
ONE_GAP = np.array([0.1, 0.2, 5.2, 5.3, 5.4])  # one long gap, then short ones


@pytest.mark.parametrize("method", iv.ode.METHODS)
def test_long_gaps_fail_honestly_for_every_method(method):
    y = data(oscillator_truth, LONG_GAPS)
    for causal in (True, False):
        est = iv.estimate_state(
            oscillator, OSC_X0, LONG_GAPS, y, OSC_E, p=np.array([W * W]), t0=0.0, method=method, order=4, causal=causal
        )
        assert est.inconsistent_time is None and not np.any(est.status == INCONSISTENT), (method, causal)
        assert np.all(np.isin(est.status[1:], UNPROVED)) and est.failure_time == 5.0
        assert contains_truth(est.boxes, oscillator_truth(est.t))
        assert "max_substeps" in est.message() and "inconsistent" not in est.message()


@pytest.mark.parametrize("method", ["doubleton", "qr", "box"])
def test_the_filter_restarts_after_a_failed_prediction(method):
    y = data(oscillator_truth, ONE_GAP)
    for contract_set in (True, False):
        est = iv.estimate_state(
            oscillator, OSC_X0, ONE_GAP, y, OSC_E, p=np.array([W * W]), t0=0.0, method=method, order=4,
            contract_set=contract_set,
        )  # fmt: skip
        # t0, 0.1, 0.2 proved; 5.2 not (the gap); from the bounded measurement box at 5.2
        # the filter starts again and proves 5.3 and 5.4
        assert est.status.tolist() == [OK, OK, OK, SUBSTEPS_EXHAUSTED, OK, OK], (method, contract_set)
        assert contains_truth(est.boxes, oscillator_truth(est.t))
        # the predictions after the restart are proved enclosures (bounded), and hold the truth
        pred = est.predicted
        assert np.all(np.isfinite(np.asarray(pred.lo)[-2:])) and np.all(np.isfinite(np.asarray(pred.hi)[-2:]))
        assert np.all(np.isinf(np.asarray(pred.lo)[3]))  # the failed one knows nothing
        assert contains_truth(iv.Interval(pred.lo[-2:], pred.hi[-2:]), oscillator_truth(est.t[-2:]))


def test_stiff_system_with_a_partial_observation():
    t = 0.1 * np.arange(1, 8)
    x0 = iv.Interval(np.array([1.0, 1.0]), np.array([1.0, 1.0]))
    y = data(stiff_truth, t)[:, :1]
    e = iv.Interval(np.array([-0.01]), np.array([0.01]))
    for method in ("doubleton", "mean_value"):
        for causal in (True, False):
            est = iv.estimate_state(
                stiff, x0, t, y, e, p=np.array([K]), g=lambda x, p: x[:1], t0=0.0, method=method, order=4,
                causal=causal,
            )  # fmt: skip
            assert est.inconsistent_time is None, (method, causal, est.message())
            assert np.any(np.isin(est.status, UNPROVED))
            assert contains_truth(est.boxes, stiff_truth(est.t))
            if not causal:  # the later passes fail too: said, and their boxes kept valid
                assert est.sweeps > 1 and est.pass_failures
                assert f"pass 2 ({est.pass_failures[0]['direction']}) could not prove" in est.message()


def test_the_true_parameter_is_never_rejected_where_integration_fails():
    p0 = iv.Interval(np.array([W * W - 1.0]), np.array([W * W + 1.0]))
    y = data(oscillator_truth, LONG_GAPS)
    res = iv.estimate_parameters(oscillator, OSC_X0, p0, LONG_GAPS, y, OSC_E, 0.5, t0=0.0, order=4)
    pav = res.paving
    covered = any(lo[0] <= W * W <= hi[0] for lo, hi in zip(pav.boundary_lo, pav.boundary_hi))
    assert covered and pav.n_inner == 0
    assert res.status.code == "undetermined" and not res.status.proved_inconsistent
    assert res.status.failed_boundary == pav.n_boundary > 0
    assert "integration failed" in res.status.message()
    # the exact parameter alone (a point prior) is kept too
    point = iv.estimate_parameters(oscillator, OSC_X0, iv.Interval(p0.lo * 0 + W * W, p0.hi * 0 + W * W),
                                   LONG_GAPS, y, OSC_E, 1.0, t0=0.0, order=4)  # fmt: skip
    assert point.paving.n_boundary == 1 and point.status.code == "undetermined"


def test_a_parameter_estimate_says_what_it_proved():
    t = np.linspace(0.05, 0.5, 10)
    y = data(oscillator_truth, t)
    far = iv.Interval(np.array([150.0]), np.array([160.0]))
    res = iv.estimate_parameters(oscillator, OSC_X0, far, t, y, OSC_E, 0.5, t0=0.0, order=4)
    assert res.status.code == "inconsistent" and res.status.proved_inconsistent
    assert res.status.inner == res.status.boundary == 0 and res.status.rejected >= 1
    assert "proved inconsistent" in res.status.message()
    near = iv.Interval(np.array([90.0]), np.array([110.0]))
    res = iv.estimate_parameters(oscillator, OSC_X0, near, t, y, OSC_E, 0.25, t0=0.0, order=4)
    assert res.status.code == "consistent" and res.status.failed_boundary == 0
    inner = [(lo[0], hi[0]) for lo, hi in zip(res.paving.inner_lo, res.paving.inner_hi)]
    assert any(a <= W * W <= b for a, b in inner) or any(
        lo[0] <= W * W <= hi[0] for lo, hi in zip(res.paving.boundary_lo, res.paving.boundary_hi)
    )


def decay(x, p):
    return -p[0] * x


def abs_of_state(x, p):
    return jnp.abs(x)


def test_n_equals_one_with_a_non_smooth_observation_where_integration_fails():
    # x' = -p x, x(0) = 1, observed through |x|; the 29 s gap cannot be crossed in 4 sub-steps
    t = np.array([0.5, 1.0, 30.0, 30.5])
    with mp.workdps(30):
        truth = [(mp.exp(-mp.mpf(0.5) * mp.mpf(s)),) for s in np.concatenate([[0.0], t])]
    y = np.array([[float(v[0])] for v in truth[1:]])
    e, x0 = (-0.01, 0.01), iv.Interval(np.array([1.0]), np.array([1.0]))
    kw = dict(g=abs_of_state, t0=0.0, order=4, max_substeps=4)
    for method in ("doubleton", "box"):
        for causal in (True, False):
            est = iv.estimate_state(decay, x0, t, y, e, p=np.array([0.5]), method=method, causal=causal, **kw)
            assert est.inconsistent_time is None and np.any(np.isin(est.status, UNPROVED)), (method, causal)
            assert contains_truth(est.boxes, truth)
    res = iv.estimate_parameters(decay, x0, (np.array([0.4]), np.array([0.6])), t, y, e, 0.05, **kw)
    assert res.status.code != "inconsistent" and res.status.failed_boundary > 0
    assert res.paving.contains(np.array([[0.5]]))[0] > 0  # the truth: inner or boundary, never rejected
