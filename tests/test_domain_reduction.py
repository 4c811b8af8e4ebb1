"""Domain reduction (issue 32): the doubleton's row-by-row contraction of its initial
offsets, contracting classifiers in the frontier engine, and parameter boxes shrunk to the
parameter part of their filtered extended state."""

from fractions import Fraction

import mpmath as mp
import numpy as np
import pytest
from helpers import mp_solution

import ivjax as iv
from ivjax._src.ode import gauss_seidel_rows
from ivjax._src.sivia import INNER, REJECTED, UNDETERMINED, Contracted, frontier_sivia, removed_slabs
from ivjax.models import compartment as cm

Interval = iv.Interval


def test_gauss_seidel_rows_exact_result():
    # a1 + a2 = 3 on [0, 2]^2: each offset is at least 1
    C = np.array([[1.0, 1.0]])
    out = gauss_seidel_rows(C, Interval(np.zeros(2), np.full(2, 2.0)), Interval(np.array([3.0]), np.array([3.0])))
    assert np.all(np.asarray(out.lo) <= 1.0) and np.all(np.asarray(out.lo) >= 1.0 - 1e-14)  # bulk: ulps wide
    assert np.all(np.asarray(out.hi) == 2.0)
    # an impossible row empties the box; a zero row contracts nothing
    gone = gauss_seidel_rows(C, Interval(np.zeros(2), np.ones(2)), Interval(np.array([5.0]), np.array([6.0])))
    assert bool(np.any(iv.is_empty(gone)))
    box = Interval(np.zeros(2), np.ones(2))
    same = gauss_seidel_rows(np.zeros((1, 2)), box, Interval(np.array([5.0]), np.array([6.0])))
    np.testing.assert_array_equal(np.asarray(same.lo), 0.0)
    np.testing.assert_array_equal(np.asarray(same.hi), 1.0)


def test_gauss_seidel_rows_keeps_every_solution():
    """Fuzz against exact rationals: every sampled ``a`` of the box with ``C a ∈ rhs``
    (decided exactly) stays in the contracted box, for rows mixing signs, zeros, huge and
    tiny coefficients, and unbounded rows."""
    rng = np.random.default_rng(7)
    for trial in range(40):
        n, m = rng.integers(1, 4), rng.integers(1, 5)
        C = rng.normal(size=(n, m)) * rng.choice([1.0, 1e-8, 1e8], size=(n, m))
        C[rng.uniform(size=(n, m)) < 0.2] = 0.0
        lo = rng.uniform(-2, 1, m)
        hi = lo + rng.uniform(0, 3, m)
        pts = lo + rng.uniform(size=(200, m)) * (hi - lo)
        vals = pts @ C.T
        # rhs: a random slab around part of the sampled values
        centre = vals[rng.integers(200)]
        half = np.abs(vals - centre).max(axis=0) * rng.uniform(0.05, 0.6, n)
        rlo, rhi = centre - half, centre + half
        if trial % 5 == 0:
            rlo[0], rhi[0] = -np.inf, np.inf  # an unbounded row contracts nothing, never anything false
        out = gauss_seidel_rows(C, Interval(lo, hi), Interval(rlo, rhi))
        olo, ohi = np.asarray(out.lo), np.asarray(out.hi)
        for a in pts:
            exact = [sum(Fraction(float(C[i, k])) * Fraction(float(a[k])) for k in range(m)) for i in range(n)]
            if all((rlo[i] == -np.inf or Fraction(float(rlo[i])) <= exact[i]) and
                   (rhi[i] == np.inf or exact[i] <= Fraction(float(rhi[i]))) for i in range(n)):  # fmt: skip
                assert np.all((olo <= a) & (a <= ohi)), (trial, a, olo, ohi)


def test_removed_slabs_tile_the_difference():
    rng = np.random.default_rng(1)
    lo = rng.uniform(-1, 0, (6, 3))
    hi = lo + rng.uniform(0.5, 1.0, (6, 3))
    clo = lo + rng.uniform(0, 0.2, (6, 3))
    chi = hi - rng.uniform(0, 0.2, (6, 3))
    clo[0], chi[0] = lo[0], hi[0]  # nothing removed: no slab
    slo, shi = removed_slabs(lo, hi, clo, chi)
    removed = np.prod(hi - lo, 1) - np.prod(chi - clo, 1)
    assert np.isclose(np.prod(shi - slo, 1).sum(), removed.sum(), rtol=1e-12)
    # the slabs are disjoint from the kept boxes and inside their box
    pts = rng.uniform(-1, 1, (4000, 3))
    for p in pts:
        in_slab = np.all((slo < p) & (p < shi), axis=1).sum()
        in_kept = np.all((clo < p) & (p < chi), axis=1).sum()
        in_box = np.all((lo < p) & (p < hi), axis=1).sum()
        assert in_slab + in_kept == in_box


def _disc(lo, hi):
    """The unit disc, contracted to its bounding square (exact), classified by corners."""
    clo, chi = np.maximum(lo, -1.0), np.minimum(hi, 1.0)
    empty = np.any(clo > chi, axis=1)
    far = np.maximum(np.abs(clo), np.abs(chi))
    near = np.where((clo <= 0) & (chi >= 0), 0.0, np.minimum(np.abs(clo), np.abs(chi)))
    codes = np.where(empty | ((near**2).sum(1) > 1), REJECTED, np.where((far**2).sum(1) <= 1, INNER, UNDETERMINED))
    return codes.astype(np.int8), np.where(empty[:, None], lo, clo), np.where(empty[:, None], hi, chi)


def test_a_contracting_classifier_files_what_it_removes_as_rejected():
    X0 = Interval(np.array([-3.0, -2.0]), np.array([3.0, 4.0]))
    plain = frontier_sivia(lambda lo, hi: _disc(lo, hi)[0], X0, 0.05, keep_rejected=True)
    shrunk = frontier_sivia(lambda lo, hi: Contracted(*_disc(lo, hi)), X0, 0.05, keep_rejected=True)
    for res in (plain, shrunk):
        pav = res.paving
        rejected = float(np.prod(pav.rejected_hi - pav.rejected_lo, axis=1).sum())
        assert abs(pav.inner_volume + pav.boundary_volume + rejected - 36.0) < 1e-12
        assert res.volume_error < 1e-12
        assert abs(pav.meta["rejected_volume"] - rejected) < 1e-12
    # what was kept lies in the contracted square and covers the disc
    pav = shrunk.paving
    for lo, hi in ((pav.inner_lo, pav.inner_hi), (pav.boundary_lo, pav.boundary_hi)):
        assert np.all(lo >= -1.0) and np.all(hi <= 1.0)
    r, th = np.sqrt(np.random.default_rng(0).uniform(0, 1, 500)), np.linspace(0, 2 * np.pi, 500)
    disc = np.stack([r * np.cos(th), r * np.sin(th)], 1)
    assert np.all(pav.contains(disc) > 0)


def test_again_reclassifies_a_box_instead_of_bisecting_it():
    calls = []

    def shrink_once(lo, hi):
        calls.append(lo.shape[0])
        wide = (hi - lo)[:, 0] > 1.5
        clo, chi = lo.copy(), hi.copy()
        chi[wide, 0] = lo[wide, 0] + 0.5 * (hi - lo)[wide, 0]  # halve the first side, once per box
        codes = np.full(lo.shape[0], UNDETERMINED, np.int8)
        return Contracted(codes, clo, chi, again=wide)

    res = frontier_sivia(shrink_once, Interval(np.zeros(2), np.array([4.0, 1.0])), 0.6)
    assert calls[:2] == [1, 1]  # [0, 4] -> [0, 2] (again) -> [0, 1]: then bisected
    assert res.levels[0]["again"] == 1 and res.levels[0]["bisected"] == 0
    assert abs(res.paving.meta["rejected_volume"] - 3.0) < 1e-12


def test_a_contracting_classifier_is_checked():
    X0 = Interval(np.zeros(2), np.ones(2))
    with pytest.raises(ValueError, match="not a non-empty sub-box of its box"):
        frontier_sivia(lambda lo, hi: Contracted(np.full(lo.shape[0], 2, np.int8), lo - 1, hi), X0, 0.1)
    with pytest.raises(ValueError, match="'again' must have one flag per box"):
        frontier_sivia(lambda lo, hi: Contracted(*_disc(lo, hi), again=np.zeros(1, bool)), X0, 0.1)


def test_lookahead_with_a_contracting_classifier_files_the_same_boxes():
    """Lookahead classifies descendants ahead by their boxes; a contracted box's children
    are other boxes, so those answers go unused, and the paving is the same, box for box."""
    X0 = Interval(np.array([-3.0, -2.0]), np.array([3.0, 4.0]))
    test = lambda lo, hi: Contracted(*_disc(lo, hi))  # noqa: E731
    plain = frontier_sivia(test, X0, 0.05, keep_rejected=True)
    ahead = frontier_sivia(test, X0, 0.05, keep_rejected=True, lookahead=16)
    for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi", "rejected_lo", "rejected_hi"):
        np.testing.assert_array_equal(getattr(plain.paving, k), getattr(ahead.paving, k))
    assert ahead.paving.meta["lookahead"]["classified_ahead"] > 0


# --- parameter estimation ---------------------------------------------------------------

D3 = cm.simulate(p=cm.P3_TRUE, n=8, t_end=8.0, noise=5e-3, seed=3)
Y3 = D3["y"][:, 1:2]
E3 = Interval(np.array([-5e-3]), np.array([5e-3]))
P3 = Interval(np.full(3, 0.01), np.full(3, 1.0))
X3 = Interval(cm.X0_TRUE, cm.X0_TRUE)


def _measures_x2(x, p):
    return x[1:2]


def _mp_x2(p, t):
    a, b, c = (mp.mpf(float(v)) for v in p)
    return mp_solution(lambda x: [-(a + c) * x[0] + b * x[1], a * x[0] - b * x[1]], [1.0, 0.0], t)[:, 1]


@pytest.fixture(scope="module")
def three_parameters():
    args = (cm.rhs3, X3, P3, D3["t"], Y3, E3, 0.02)
    kw = dict(g=_measures_x2, t0=0.0, keep_rejected=True)
    return iv.estimate_parameters(*args, **kw), iv.estimate_parameters(*args, domain_reduction=False, **kw)


def test_domain_reduction_keeps_the_truth_and_shrinks_the_search(three_parameters):
    reduced, plain = three_parameters
    for res in (reduced, plain):
        pav = res.paving
        assert pav.contains(cm.P3_TRUE[None])[0] > 0, "the true parameters are outside the outer approximation"
        assert res.volume_error < 1e-12
        rejected = float(np.prod(pav.rejected_hi - pav.rejected_lo, axis=1).sum())
        assert abs(pav.inner_volume + pav.boundary_volume + rejected - float(np.prod(P3.hi - P3.lo))) < 1e-12
    # the same guarantee from fewer boxes, with a smaller boundary
    assert reduced.boxes_evaluated < plain.boxes_evaluated
    assert reduced.paving.boundary_volume < plain.paving.boundary_volume


def test_what_domain_reduction_removes_is_inconsistent(three_parameters):
    """Points of the slabs domain reduction removed (rejected boxes that are not whole
    boxes of the plain search) misfit some measurement, by an mpmath solution."""
    reduced, _ = three_parameters
    pav = reduced.paving
    rng = np.random.default_rng(3)
    picks = rng.choice(pav.rejected_lo.shape[0], size=12, replace=False)
    elo, ehi = float(E3.lo[0]), float(E3.hi[0])
    for k in picks:
        p = pav.rejected_lo[k] + rng.uniform(0.05, 0.95, 3) * (pav.rejected_hi[k] - pav.rejected_lo[k])
        err = Y3[:, 0] - _mp_x2(p, D3["t"])
        assert np.any((err < elo) | (err > ehi)), f"a rejected parameter {p} fits the data"


def test_a_box_reduced_below_eps_is_tested_again_before_it_is_filed():
    """A reduction that takes a box below eps used to file it as boundary on the codes of
    the larger box: an infeasible [0.94, 1.10] stayed in the outer approximation of
    x' = -p x, and reduction kept more than plain bisection."""
    t = np.array([0.5, 1.0, 1.5, 2.0, 3.0])
    y = np.exp(-0.7 * t)[:, None]  # exact data: the feasible set is about [0.611, 0.803]
    args = (lambda x, p: -p[0] * x, Interval(np.ones(1), np.ones(1)), Interval(np.array([0.1]), np.array([2.0])))
    kw = dict(t0=0.0, order=4)
    reduced = iv.estimate_parameters(*args, t, y, (-0.05, 0.05), 0.2, **kw).paving
    plain = iv.estimate_parameters(*args, t, y, (-0.05, 0.05), 0.2, domain_reduction=False, **kw).paving
    assert reduced.outer_volume <= plain.outer_volume
    assert np.all(reduced.boundary_hi > 0.6) and np.all(reduced.boundary_lo < 0.81)  # each box meets the set
    assert reduced.contains(np.array([[0.7]]))[0] > 0
    with pytest.raises(TypeError, match="domain_reduction must be True or False"):
        iv.estimate_parameters(*args, t, y, (-0.05, 0.05), 0.2, domain_reduction="no", **kw)
