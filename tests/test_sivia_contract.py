"""Contracting SIVIA (``sivia(..., contract=True)``): a separator shrinks each box before it
is classified; the parts it removes are filed as rejected and inner boxes."""

import functools

import jax.numpy as jnp
import numpy as np
import pytest

import ivjax as iv
from ivjax import Interval
from ivjax._src.sivia import INNER, REJECTED, UNDETERMINED, Contracted, frontier_sivia

X0 = Interval(np.array([-3.0, -3.0]), np.array([3.0, 3.0]))
RING = Interval(np.array([1.0]), np.array([2.0]))


def ring(x):
    return x[0] ** 2 + x[1] ** 2


def kinked(x):  # non-smooth: abs, max, where
    return jnp.abs(x[0]) + jnp.maximum(x[1], x[0] ** 2) + jnp.where(x[1] > 0.5, 0.25, 0.0)


def pair(x):  # two constraints (the separator's five targets, vmapped)
    return jnp.stack([x[0] * x[1], jnp.sin(x[0]) + x[1]])


def triple(x):  # three: only the contraction for f(x) in Y, then the inclusion test
    return jnp.stack([x[0] * x[1], jnp.sin(x[0]) + x[1], x[0] - x[1] ** 2])


def ring_np(p):
    return (p[:, 0] ** 2 + p[:, 1] ** 2)[:, None]


def kinked_np(p):
    x, y = p[:, 0], p[:, 1]
    return (np.abs(x) + np.maximum(y, x**2) + np.where(y > 0.5, 0.25, 0.0))[:, None]


def pair_np(p):
    return np.stack([p[:, 0] * p[:, 1], np.sin(p[:, 0]) + p[:, 1]], axis=1)


def triple_np(p):
    return np.concatenate([pair_np(p), (p[:, 0] - p[:, 1] ** 2)[:, None]], axis=1)


PROBLEMS = {
    "annulus": (ring, ring_np, RING, 0.02),
    "non-smooth": (kinked, kinked_np, Interval(np.array([0.5]), np.array([1.5])), 0.02),
    "two constraints": (pair, pair_np, Interval(np.array([-0.5, -0.5]), np.array([0.5, 1.0])), 0.05),
    "three constraints": (triple, triple_np, Interval(np.array([-0.5, -0.5, -2.0]), np.array([0.5, 1.0, 1.0])), 0.05),
}


@functools.cache
def separated_paving(name):
    f, _, Y, eps = PROBLEMS[name]
    return iv.sivia(f, X0, Y, eps, contract=True, keep_rejected=True)


@pytest.fixture(
    scope="module",
    # two constraints take the path of one (the complement contracted up to two outputs): slow-marked
    params=[n if n != "two constraints" else pytest.param(n, marks=pytest.mark.slow) for n in PROBLEMS],
)
def separated(request):
    _, f_np, Y, eps = PROBLEMS[request.param]
    return request.param, f_np, Y, eps, separated_paving(request.param)


def _points_in(lo, hi, rng, count):
    k = rng.integers(0, lo.shape[0], count)
    return lo[k] + rng.uniform(size=(count, lo.shape[1])) * (hi[k] - lo[k])


def test_the_paving_conserves_volume_and_classifies_sampled_points_correctly(separated):
    name, f_np, Y, eps, res = separated
    pav = res.paving
    volume = pav.inner_volume + pav.boundary_volume + pav.meta["rejected_volume"]
    assert volume == pytest.approx(36.0, rel=1e-12), name
    rejected_boxes = np.prod(pav.rejected_hi - pav.rejected_lo, axis=1).sum()
    assert rejected_boxes == pytest.approx(pav.meta["rejected_volume"], rel=1e-12), name
    assert np.max(pav.boundary_hi - pav.boundary_lo) <= eps
    rng = np.random.default_rng(1)
    ylo, yhi = np.asarray(Y.lo), np.asarray(Y.hi)
    # every solution point of a fine sample lies in the outer approximation
    pts = rng.uniform(-3, 3, (200_000, 2))
    img = f_np(pts)
    solution = np.all((img >= ylo) & (img <= yhi), axis=1)
    assert solution.sum() > 1000, name
    assert np.all(pav.contains(pts[solution]) > 0), name
    # points of inner boxes are solutions, points of rejected boxes are not
    margin = 1e-12
    inner = f_np(_points_in(pav.inner_lo, pav.inner_hi, rng, 50_000))
    assert np.all((inner >= ylo - margin) & (inner <= yhi + margin)), name
    rejected = f_np(_points_in(pav.rejected_lo, pav.rejected_hi, rng, 50_000))
    assert np.all(np.any((rejected < ylo + margin) | (rejected > yhi - margin), axis=1)), name


@pytest.mark.parametrize(
    "name", [n if n == "annulus" else pytest.param(n, marks=pytest.mark.slow) for n in PROBLEMS]
)  # a measure of the gain, not of rigour: the annulus in the default run
def test_contraction_thins_the_boundary_with_fewer_evaluations(name):
    f, _, Y, eps = PROBLEMS[name]
    res = separated_paving(name)
    plain = iv.sivia(f, X0, Y, eps)
    assert res.boxes_evaluated < plain.boxes_evaluated, name
    assert res.paving.boundary_volume < plain.paving.boundary_volume, name
    assert res.paving.outer_volume < plain.paving.outer_volume, name


def test_the_annulus_matches_codacs_separator_paving():
    # codac 2's pave(X0, SepInverse(f, [1, 2]), 0.01), which also splits boxes at 0.49 of
    # their widest side, gives inner area 3.12217336286 and outer 3.16101055320 (measured
    # with codac 2.0 on this machine, benchmarks/_codac_sivia.py); the same contractions
    # and splits give the same paving up to rounding
    pav = iv.sivia(ring, X0, RING, 0.01, contract=True).paving
    assert pav.inner_volume == pytest.approx(3.12217336286, rel=1e-9)
    assert pav.outer_volume == pytest.approx(3.16101055320, rel=1e-9)
    assert pav.inner_volume < np.pi < pav.outer_volume


@pytest.mark.slow  # options of the same kernel: the default path is checked above
def test_the_centred_form_classifies_what_is_left_and_more_sweeps_run():
    plain = iv.sivia(ring, X0, RING, 0.05, contract=True)
    for kwargs in ({"form": "both"}, {"sweeps": 3}):
        res = iv.sivia(ring, X0, RING, 0.05, contract=True, **kwargs)
        assert res.volume_error < 1e-12
        assert res.paving.boundary_volume <= plain.paving.boundary_volume * (1 + 1e-12), kwargs


def test_bad_contract_settings_are_refused():
    with pytest.raises(TypeError, match="contract must be True or False"):
        iv.sivia(ring, X0, RING, 0.1, contract="yes")
    with pytest.raises(ValueError, match="sweeps must be a positive integer"):
        iv.sivia(ring, X0, RING, 0.1, contract=True, sweeps=0)
    with pytest.raises(ValueError, match="with contract=True only"):
        iv.sivia(ring, X0, RING, 0.1, sweeps=2)


# --- the frontier's filing of a separator's answer, with an exact one-dimensional one ------


def exact_separator(lo, hi):
    """The solution set [1, 3] of X0 = [0, 4], separated exactly: kept = box ∩ [1, 3], core =
    kept ∩ hull of the complement's parts; codes REJECTED, INNER or UNDETERMINED."""
    klo, khi = np.maximum(lo, 1.0), np.minimum(hi, 3.0)
    rejected = (klo > khi)[:, 0]
    below = klo <= 1.0  # the kept box touches the complement at 1
    above = khi >= 3.0
    core_lo = np.where(below, klo, np.where(above, 3.0, np.inf))
    core_hi = np.where(above, khi, np.where(below, 1.0, -np.inf))
    inner = ~rejected & (core_lo > core_hi)[:, 0]
    codes = np.where(rejected, REJECTED, np.where(inner, INNER, UNDETERMINED)).astype(np.int8)
    klo, khi = np.where(rejected[:, None], lo, klo), np.where(rejected[:, None], hi, khi)
    core_lo = np.where((rejected | inner)[:, None], klo, core_lo)
    core_hi = np.where((rejected | inner)[:, None], khi, core_hi)
    return Contracted(codes, klo, khi, core_lo=core_lo, core_hi=core_hi)


@pytest.mark.parametrize("lookahead", [None, 8])
def test_removed_parts_are_filed_as_rejected_and_inner_boxes(lookahead):
    box = Interval(np.array([0.0]), np.array([4.0]))
    res = frontier_sivia(exact_separator, box, 0.01, keep_rejected=True, lookahead=lookahead)
    pav = res.paving
    # [1, 3] is inner but for degenerate boundary boxes at 1 and 3; the rest rejected
    assert pav.inner_volume == 2.0
    assert pav.boundary_volume == 0.0
    assert pav.meta["rejected_volume"] == 2.0
    assert np.all(pav.inner_lo >= 1.0) and np.all(pav.inner_hi <= 3.0)
    assert np.all((pav.rejected_hi <= 1.0) | (pav.rejected_lo >= 3.0))
    assert res.boxes_evaluated <= 3  # the prior, then its halves [1, 2] and [2, 3] (split at 2)


def test_a_rejected_core_keeps_its_inner_part():
    def separate(lo, hi):  # [0, 1]: kept [0, 1], core [0.5, 1] rejected, [0, 0.5) inner
        n = lo.shape[0]
        return Contracted(np.full(n, REJECTED, np.int8), lo, hi, core_lo=np.maximum(lo, 0.5), core_hi=hi)

    pav = frontier_sivia(separate, Interval(np.array([0.0]), np.array([1.0])), 0.1, keep_rejected=True).paving
    assert pav.inner_volume == 0.5 and pav.meta["rejected_volume"] == 0.5
    np.testing.assert_array_equal(pav.inner_hi, [[0.5]])


def test_a_core_outside_its_box_is_refused():
    def bad(lo, hi):
        return Contracted(np.full(lo.shape[0], UNDETERMINED, np.int8), lo, hi, core_lo=lo - 1.0, core_hi=hi)

    with pytest.raises(ValueError, match="not a non-empty sub-box"):
        frontier_sivia(bad, Interval(np.array([0.0]), np.array([1.0])), 0.1)
    with pytest.raises(ValueError, match="both core_lo and core_hi"):
        frontier_sivia(
            lambda lo, hi: Contracted(np.full(lo.shape[0], UNDETERMINED, np.int8), lo, hi, core_lo=lo),
            Interval(np.array([0.0]), np.array([1.0])),
            0.1,
        )


@pytest.mark.slow  # the runner's separating path is sivia(contract=True)'s, checked above
def test_a_user_separating_test_runs_in_sivia_test():
    separate = iv.separator(ring, iv.Interval(1.0, 2.0), sweeps=1)

    def test(boxes):
        kept, outside = separate(boxes)
        core = iv.intersect(kept, outside)
        rejected = jnp.any(kept.lo > kept.hi, axis=-1)
        inner = ~rejected & jnp.any(core.lo > core.hi, axis=-1)
        codes = jnp.where(rejected, REJECTED, jnp.where(inner, INNER, UNDETERMINED))
        kept_lo = jnp.where(rejected[:, None], boxes.lo, kept.lo)
        kept_hi = jnp.where(rejected[:, None], boxes.hi, kept.hi)
        done = (rejected | inner)[:, None]
        return codes, kept_lo, kept_hi, jnp.where(done, kept_lo, core.lo), jnp.where(done, kept_hi, core.hi)

    res = iv.sivia_test(test, X0, 0.05)
    pav = res.paving
    assert res.volume_error < 1e-12
    assert pav.inner_volume < np.pi < pav.outer_volume
    plain = iv.sivia(ring, X0, RING, 0.05).paving
    assert pav.boundary_volume < 0.5 * plain.boundary_volume


def test_a_saturated_function_on_a_bound_of_y_is_inner_as_without_contraction():
    # clip(x0 + x1, -0.2, 0.4) is in Y = [-0.2, 0.4] everywhere; the complement's closed
    # half-lines keep the points where it sits on 0.4, so the inclusion test must decide
    f = lambda x: jnp.clip(x[0] + x[1], -0.2, 0.4)  # noqa: E731
    box = Interval(np.array([-1.0, -1.0]), np.array([1.0, 2.0]))
    res = iv.sivia(f, box, Interval(np.array([-0.2]), np.array([0.4])), 0.1, contract=True)
    assert res.boxes_evaluated == 1 and res.paving.inner_volume == 6.0
