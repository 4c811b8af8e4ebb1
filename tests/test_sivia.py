"""Breadth-first SIVIA, pavings and ImageSP."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ivjax as iv
from ivjax import Interval
from ivjax.sivia import INNER, UNDETERMINED, bisect_boxes, inclusion_test

X0 = Interval(np.array([-3.0, -3.0]), np.array([3.0, 3.0]))
RING = Interval(np.array([1.0]), np.array([2.0]))


def ring(x):
    return x[0] ** 2 + x[1] ** 2


@pytest.fixture(scope="module")
def annulus():
    return {eps: iv.sivia(ring, X0, RING, eps) for eps in (0.1, 0.03, 0.01)}


def test_annulus_brackets_pi_and_converges(annulus):
    # the true area of {1 <= r^2 <= 2} is π (2 - 1) = π
    gaps = []
    for eps, res in annulus.items():
        pav = res.paving
        assert pav.inner_volume < np.pi < pav.outer_volume, (eps, pav)
        assert res.volume_error < 1e-12
        gaps.append((np.pi - pav.inner_volume, pav.outer_volume - np.pi))
    gaps = np.array(gaps)
    assert np.all(np.diff(gaps[:, 0]) < 0) and np.all(np.diff(gaps[:, 1]) < 0), gaps


def test_annulus_points_are_classified_correctly(annulus):
    rng = np.random.default_rng(0)
    pav = annulus[0.03].paving
    # random points inside inner boxes satisfy the constraint
    k = rng.integers(0, pav.n_inner, 5000)
    pts = pav.inner_lo[k] + rng.uniform(size=(5000, 2)) * (pav.inner_hi[k] - pav.inner_lo[k])
    r2 = pts[:, 0] ** 2 + pts[:, 1] ** 2
    assert np.all((r2 >= 1.0) & (r2 <= 2.0))
    # random points of X0 outside the outer approximation violate it
    pts = rng.uniform(-3, 3, (20000, 2))
    cls = pav.contains(pts)
    r2 = pts[:, 0] ** 2 + pts[:, 1] ** 2
    outside = cls == 0
    assert outside.sum() > 10000
    assert np.all((r2[outside] < 1.0) | (r2[outside] > 2.0))
    assert np.all((r2[cls == 1] >= 1.0) & (r2[cls == 1] <= 2.0))


def stack_sivia(test, X0, eps):
    """The report's Algorithm II.1: one box at a time from a stack (reference)."""
    kernel = jax.jit(test)
    inner, boundary = [], []
    stack = [(np.asarray(X0.lo, float), np.asarray(X0.hi, float))]
    while stack:
        lo, hi = stack.pop()
        pad = 256  # same batch shape as the frontier engine's smallest chunk
        code = int(
            kernel(Interval._raw(jnp.asarray(np.repeat(lo[None], pad, 0)), jnp.asarray(np.repeat(hi[None], pad, 0))))[0]
        )
        if code == INNER:
            inner.append((lo, hi))
        elif code == UNDETERMINED:
            if np.max(hi - lo) <= eps:
                boundary.append((lo, hi))
            else:
                clo, chi = bisect_boxes(lo[None], hi[None])
                stack.append((clo[1], chi[1]))
                stack.append((clo[0], chi[0]))
    return inner, boundary


def _as_set(lo, hi):
    return {tuple(np.concatenate([a, b])) for a, b in zip(lo, hi)}


@pytest.mark.parametrize("problem", ["annulus", "two_constraints"])
def test_frontier_equals_stack_algorithm(problem):
    if problem == "annulus":
        f, Y, box, eps = ring, RING, X0, 0.2
    else:

        def f(x):
            return jnp.stack([x[0] * x[1] + jnp.sin(x[0]), x[0] - x[1] ** 2])

        Y = Interval(np.array([-0.5, -1.0]), np.array([0.5, 0.2]))
        box, eps = Interval(np.array([-2.0, -2.0]), np.array([2.0, 2.0])), 0.15
    test = inclusion_test(jax.vmap(iv.lift(lambda x: jnp.atleast_1d(f(x)))), Y)
    res = iv.sivia_test(test, box, eps)
    inner, boundary = stack_sivia(test, box, eps)
    pav = res.paving
    assert _as_set(pav.inner_lo, pav.inner_hi) == _as_set(*zip(*inner)) if inner else pav.n_inner == 0
    assert _as_set(pav.boundary_lo, pav.boundary_hi) == _as_set(*zip(*boundary))
    assert pav.n_inner == len(inner) and pav.n_boundary == len(boundary)


def test_exponential_model_ibex_lab():
    t = jnp.arange(1.0, 11.0)
    y_lo = np.array([4.5, 0.67, -1, -1.7, -1.9, -1.8, -1.6, -1.4, -1.2, -1])
    y_hi = np.array([7.5, 4.6, 2.8, 1.7, 0.93, 0.5, 0.24, 0.09, 0.0089, -0.031])

    def model(p):
        return 20.0 * jnp.exp(-p[0] * t) - 8.0 * jnp.exp(-p[1] * t)

    res = iv.sivia(model, Interval(np.zeros(2), np.ones(2)), Interval(y_lo, y_hi), 0.005)
    pav = res.paving
    assert pav.n_boxes > 0
    assert pav.contains(np.array([[0.5, 0.25]]))[0] in (1, 2)
    assert res.volume_error < 1e-12
    # a far point is proved inconsistent
    assert pav.contains(np.array([[0.9, 0.9]]))[0] == 0


def test_memory_cap_gives_the_same_paving():
    a = iv.sivia(ring, X0, RING, 0.05).paving
    b = iv.sivia(ring, X0, RING, 0.05, max_frontier=7, chunk_size=256).paving
    assert _as_set(a.inner_lo, a.inner_hi) == _as_set(b.inner_lo, b.inner_hi)
    assert _as_set(a.boundary_lo, a.boundary_hi) == _as_set(b.boundary_lo, b.boundary_hi)


def test_centered_and_both_forms_are_valid_and_not_worse():
    nat = iv.sivia(ring, X0, RING, 0.05).paving
    both = iv.sivia(ring, X0, RING, 0.05, form="both").paving
    cen = iv.sivia(ring, X0, RING, 0.05, form="centered").paving
    for p in (cen, both):
        assert p.inner_volume < np.pi < p.outer_volume
    assert both.inner_volume >= nat.inner_volume and both.outer_volume <= nat.outer_volume


def test_image_sp_encloses_sampled_images():
    rng = np.random.default_rng(3)
    box = Interval(np.array([0.5, -1.0]), np.array([1.5, 1.0]))
    for f in (
        lambda x: jnp.stack([x[0] ** 2, x[0] * x[1]]),
        lambda x: jnp.stack([jnp.cos(0.7) * x[0] - jnp.sin(0.7) * x[1], jnp.sin(0.7) * x[0] + jnp.cos(0.7) * x[1]]),
    ):
        res = iv.image_sp(f, box, 0.05)
        pts = rng.uniform(np.asarray(box.lo), np.asarray(box.hi), (3000, 2))
        pts = np.concatenate([pts, np.asarray([[0.5, -1.0], [1.5, 1.0], [0.5, 1.0], [1.5, -1.0]])])
        imgs = np.array(jax.vmap(f)(jnp.asarray(pts)))
        assert np.all(res.paving.contains(imgs) > 0)
        # it is a real approximation: much smaller than the hull of the image boxes
        hull = res.paving.hull()
        assert res.paving.outer_volume < 0.9 * float(iv.volume(hull))


def test_paving_save_load_union_project(tmp_path):
    pav = iv.sivia(ring, X0, RING, 0.1, keep_rejected=True).paving
    path = tmp_path / "p.npz"
    pav.save(str(path))
    back = iv.Paving.load(str(path))
    np.testing.assert_array_equal(back.inner_lo, pav.inner_lo)
    np.testing.assert_array_equal(back.rejected_hi, pav.rejected_hi)
    u = pav.union(back)
    assert u.n_boxes == 2 * pav.n_boxes
    pr = pav.project([1])
    assert pr.dim == 1 and pr.n_boxes == pav.n_boxes
    h = pav.hull()
    assert float(h.lo[0]) >= -3.0 and float(h.hi[0]) <= 3.0 and float(h.hi[0]) >= np.sqrt(2)


def test_bad_input_is_rejected_clearly():
    with pytest.raises(ValueError, match="eps"):
        iv.sivia(ring, X0, RING, 0.0)
    with pytest.raises(ValueError, match="infinite"):
        iv.sivia(ring, Interval(np.array([-np.inf, 0.0]), np.array([1.0, 1.0])), RING, 0.1)
    with pytest.raises(ValueError, match="empty"):
        iv.sivia(ring, iv.stack([iv.empty(), Interval(0.0, 1.0)]), RING, 0.1)
    with pytest.raises(ValueError, match="shape"):
        iv.sivia(ring, X0, Interval(np.zeros(2), np.ones(2)), 0.1)


def test_per_level_statistics_add_up():
    res = iv.sivia(ring, X0, RING, 0.1)
    pav = res.paving
    assert sum(l["inner"] for l in res.levels) == pav.n_inner
    assert sum(l["boundary"] for l in res.levels) == pav.n_boundary
    assert sum(l["frontier"] for l in res.levels) == res.boxes_evaluated
    for a, b in zip(res.levels, res.levels[1:]):
        assert b["frontier"] == 2 * a["bisected"]
    for lv in res.levels:  # every box of a level is classified once
        assert lv["inner"] + lv["boundary"] + lv["rejected"] + lv["bisected"] == lv["frontier"]


def test_paving_contains_equals_brute_force_on_overlapping_boxes_of_mixed_sizes():
    from ivjax._src.paving import _hits

    rng = np.random.default_rng(7)
    for _ in range(20):
        k, n = int(rng.integers(1, 200)), int(rng.integers(1, 4))
        lo = rng.uniform(-1, 1, (k, n))
        hi = lo + rng.uniform(0, 0.5, (k, n)) * (rng.uniform(size=(k, 1)) < 0.5) + rng.uniform(0, 0.05, (k, n))
        pts = rng.uniform(-1.2, 1.5, (400, n))
        pts[:20], pts[20:40] = lo[rng.integers(0, k, 20)], hi[rng.integers(0, k, 20)]  # corners: closed boxes
        brute = np.any(np.all((lo[None] <= pts[:, None]) & (pts[:, None] <= hi[None]), -1), 1)
        for budget in (10, 1000, 1 << 22):
            np.testing.assert_array_equal(_hits(lo, hi, pts, budget=budget), brute)


def _ring_classifier(calls):
    """A host classifier of boxes against the ring 1 <= |x| <= 2 (exact in numpy: corner
    distances bound |x| on a box), counting its calls and the boxes per call."""

    def classify(lo, hi):
        calls.append(lo.shape[0])
        near = np.sqrt(np.sum(np.maximum(0.0, np.maximum(lo, -hi)) ** 2, axis=1))
        far = np.sqrt(np.sum(np.maximum(np.abs(lo), np.abs(hi)) ** 2, axis=1))
        out = (far < 1.0) | (near > 2.0)
        inside = (near > 1.0) & (far < 2.0)
        return np.where(out, iv.sivia.REJECTED, np.where(inside, INNER, UNDETERMINED)).astype(np.int8)

    return classify


def test_lookahead_gives_the_same_paving_in_fewer_calls_that_fill_the_batch():
    X0 = Interval(np.array([-3.0, -3.0]), np.array([3.0, 3.0]))
    plain_calls, ahead_calls = [], []
    from ivjax._src.sivia import frontier_sivia

    plain = frontier_sivia(_ring_classifier(plain_calls), X0, 0.05, keep_rejected=True)
    ahead = frontier_sivia(_ring_classifier(ahead_calls), X0, 0.05, keep_rejected=True, lookahead=64)
    for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi", "rejected_lo", "rejected_hi"):
        np.testing.assert_array_equal(getattr(plain.paving, k), getattr(ahead.paving, k))
    assert ahead.boxes_evaluated == plain.boxes_evaluated
    strip = lambda levels: [{k: v for k, v in lv.items() if k != "seconds"} for lv in levels]  # noqa: E731
    assert strip(ahead.levels) == strip(plain.levels)
    # the first levels (1, 2, 4, ... boxes) come from one filled call
    assert plain_calls[:4] == [1, 2, 4, 8] and ahead_calls[0] == 64
    assert len(ahead_calls) < len(plain_calls)
    # a call is filled to whole batches while there are descendants wider than eps to add
    assert sum(c % 64 == 0 for c in ahead_calls) >= len(ahead_calls) - 2
    meta = ahead.paving.meta["lookahead"]
    assert 0 < meta["reused"] <= meta["classified_ahead"]
    assert sum(ahead_calls) == ahead.boxes_evaluated - meta["reused"] + meta["classified_ahead"]
