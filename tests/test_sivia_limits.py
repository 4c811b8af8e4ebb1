"""SIVIA's limits (a memory budget, max_boxes) with partial results, the FAILED code, and
checkpoints bound to their problem that carry running totals across a resume."""

import json
import time
import tracemalloc

import jax.numpy as jnp
import numpy as np
import pytest

import ivjax as iv
from ivjax import Interval
from ivjax._src.errors import CheckpointMismatchError
from ivjax._src.sivia import FAILED, INNER, REJECTED, UNDETERMINED, default_max_memory, frontier_sivia

X0 = Interval(np.array([-3.0, -3.0]), np.array([3.0, 3.0]))
RING = Interval(np.array([1.0]), np.array([2.0]))
VOL0 = 36.0
PAVING_KEYS = ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi", "rejected_lo", "rejected_hi")


def ring(x):
    return x[0] ** 2 + x[1] ** 2


def ring_classifier(calls=None):
    """Boxes against the ring 1 <= |x| <= 2 (1 <= x² + y² <= 4), exactly in numpy (corner distances bound |x|
    on a box), recording the boxes per call in ``calls``."""

    def classify(lo, hi):
        if calls is not None:
            calls.append(lo.shape[0])
        near = np.sqrt(np.sum(np.maximum(0.0, np.maximum(lo, -hi)) ** 2, axis=1))
        far = np.sqrt(np.sum(np.maximum(np.abs(lo), np.abs(hi)) ** 2, axis=1))
        out = (far < 1.0) | (near > 2.0)
        inside = (near > 1.0) & (far < 2.0)
        return np.where(out, REJECTED, np.where(inside, INNER, UNDETERMINED)).astype(np.int8)

    return classify


class Killed(Exception):
    """A run stopped from outside (a KeyboardInterrupt itself can land in JAX's gc callback
    and be reported as unraisable, or stop pytest)."""


def interrupted_after(classify, k):
    """``classify`` that raises :class:`Killed` at its call number k + 1 (a killed run)."""
    done = [0]

    def f(lo, hi):
        if done[0] >= k:
            raise Killed
        done[0] += 1
        return classify(lo, hi)

    return f


def assert_same_paving(a, b):
    for key in PAVING_KEYS:
        x, y = getattr(a, key), getattr(b, key)
        assert (x is None) == (y is None), key
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=key)


def strip_seconds(levels):
    return [{k: v for k, v in lv.items() if k != "seconds"} for lv in levels]


def assert_valid_ring_paving(pav, rng, r2_max=2.0):
    """Inner boxes lie in the ring 1 <= x² + y² <= r2_max; the outer approximation covers
    it; the volumes add up to the prior's."""
    k = rng.integers(0, pav.n_inner, 4000)
    pts = pav.inner_lo[k] + rng.uniform(size=(4000, 2)) * (pav.inner_hi[k] - pav.inner_lo[k])
    r2 = np.sum(pts**2, axis=1)
    assert np.all((r2 >= 1.0) & (r2 <= r2_max))
    pts = rng.uniform(-3, 3, (20000, 2))
    r2 = np.sum(pts**2, axis=1)
    in_ring = (r2 >= 1.0) & (r2 <= r2_max)
    assert in_ring.sum() > 1000
    assert np.all(pav.contains(pts[in_ring]) > 0)
    total = pav.inner_volume + pav.boundary_volume + pav.meta["rejected_volume"]
    assert abs(total - VOL0) <= 1e-12 * VOL0


# -- the memory budget ------------------------------------------------------------------


def test_memory_budget_stops_sivia_with_a_guaranteed_partial_paving():
    budget = 2**20  # a full run at eps = 1e-3 counts about 2.7 MB
    with pytest.raises(iv.SiviaLimitError, match="max_memory") as info:
        iv.sivia(ring, X0, RING, 1e-3, max_memory=budget)
    msg = str(info.value)
    for words in ("depth", "boxes evaluated", "bytes held", str(budget), "eps", "checkpoint", ".partial"):
        assert words in msg, (words, msg)
    part = info.value.partial
    assert isinstance(part, iv.SiviaResult)
    pav = part.paving
    assert pav.meta["partial"] is True and pav.meta["unresolved"] > 0
    # the unresolved boxes are boundary boxes still wider than eps
    assert np.sum(np.max(pav.boundary_hi - pav.boundary_lo, axis=1) > 1e-3) == pav.meta["unresolved"]
    assert part.volume_error < 1e-12
    assert pav.meta["memory_peak"] <= budget
    assert_valid_ring_paving(pav, np.random.default_rng(1))
    assert 0 < part.boxes_evaluated == sum(lv["frontier"] for lv in part.levels)


def test_a_budget_that_suffices_changes_nothing():
    full = iv.sivia(ring, X0, RING, 1e-2)
    peak = full.paving.meta["memory_peak"]
    assert 0 < peak <= full.paving.meta["max_memory"] == default_max_memory()
    exact = iv.sivia(ring, X0, RING, 1e-2, max_memory=peak)
    assert_same_paving(full.paving, exact.paving)
    with pytest.raises(iv.SiviaLimitError):
        iv.sivia(ring, X0, RING, 1e-2, max_memory=peak - 1)


def test_memory_budget_bounds_what_the_run_allocates():
    eps, budget = 1e-4, 4 * 2**20  # unbounded, this run allocates over 40 MB
    tracemalloc.start()
    try:
        with pytest.raises(iv.SiviaLimitError) as info:
            frontier_sivia(ring_classifier(), X0, eps, max_memory=budget, keep_rejected=True)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # the budget counts what the run keeps; the classifier's temporaries and the partial
    # paving (built one array at a time from what the run held) come on top, within a
    # fraction of it (about 1.4 times the budget in all here)
    assert peak < 2 * budget, peak
    pav = info.value.partial.paving
    assert pav.rejected_lo.shape[0] > 0
    rejected = float(np.sum(np.prod(pav.rejected_hi - pav.rejected_lo, axis=1)))
    assert rejected == pytest.approx(pav.meta["rejected_volume"], rel=1e-12)
    assert_valid_ring_paving(pav, np.random.default_rng(2), r2_max=4.0)


def test_max_boxes_limit_carries_the_partial_result_too():
    with pytest.raises(iv.SiviaLimitError, match="max_boxes=500") as info:
        iv.sivia(ring, X0, RING, 1e-2, max_boxes=500)
    part = info.value.partial
    assert part.paving.meta["partial"] is True
    assert part.boxes_evaluated > 500
    assert part.volume_error < 1e-12
    assert_valid_ring_paving(part.paving, np.random.default_rng(3))


def test_a_run_stopped_by_the_budget_resumes_from_its_checkpoint_to_the_same_paving(tmp_path):
    ck = str(tmp_path / "ck.npz")
    full = frontier_sivia(ring_classifier(), X0, 1e-3, keep_rejected=True)
    with pytest.raises(iv.SiviaLimitError, match="saved in checkpoint"):
        frontier_sivia(ring_classifier(), X0, 1e-3, keep_rejected=True, max_memory=2**20, checkpoint=ck)
    back = frontier_sivia(ring_classifier(), X0, 1e-3, keep_rejected=True, checkpoint=ck, checkpoint_every=1e9)
    assert back.paving.meta["resumed"] is True
    assert back.boxes_evaluated == full.boxes_evaluated
    assert strip_seconds(back.levels) == strip_seconds(full.levels)
    # the order of the found boxes is the order of the uninterrupted run
    assert_same_paving(full.paving, back.paving)


@pytest.mark.parametrize("bad", [0, -5, True, "1GB", float("nan")])
def test_max_memory_must_be_a_positive_number_of_bytes(bad):
    with pytest.raises(ValueError, match="max_memory"):
        iv.sivia(ring, X0, RING, 0.1, max_memory=bad)


# -- FAILED -----------------------------------------------------------------------------


def failed_right_classifier(calls=None):
    """Undetermined boxes with lo[0] > 0 answer FAILED."""
    plain = ring_classifier(calls)

    def classify(lo, hi):
        codes = plain(lo, hi)
        return np.where((codes == UNDETERMINED) & (lo[:, 0] > 0), FAILED, codes).astype(np.int8)

    return classify


@pytest.mark.parametrize("lookahead", [None, 64])
def test_failed_boxes_are_treated_as_undetermined_and_counted(lookahead):
    plain = frontier_sivia(ring_classifier(), X0, 0.05, keep_rejected=True)
    failed = frontier_sivia(failed_right_classifier(), X0, 0.05, keep_rejected=True, lookahead=lookahead)
    assert_same_paving(plain.paving, failed.paving)
    pav = failed.paving
    right = int(np.sum(pav.boundary_lo[:, 0] > 0))
    assert pav.meta["failed_boundary"] == right > 0
    assert plain.paving.meta["failed_boundary"] == 0
    # each level's "failed" counts its FAILED codes: the undetermined boxes on the right
    for a, b in zip(plain.levels, failed.levels):
        assert a["failed"] == 0
        assert b["failed"] <= b["bisected"] + b["boundary"]
    assert sum(lv["failed"] for lv in failed.levels) > right  # bisected FAILED boxes count too


def test_failed_count_survives_a_checkpoint(tmp_path):
    ck = str(tmp_path / "ck.npz")
    whole = frontier_sivia(failed_right_classifier(), X0, 0.05)
    with pytest.raises(Killed):
        frontier_sivia(interrupted_after(failed_right_classifier(), 9), X0, 0.05, checkpoint=ck, checkpoint_every=0)
    back = frontier_sivia(failed_right_classifier(), X0, 0.05, checkpoint=ck, checkpoint_every=0)
    assert back.paving.meta["failed_boundary"] == whole.paving.meta["failed_boundary"] > 0
    assert strip_seconds(back.levels) == strip_seconds(whole.levels)


def test_sivia_test_accepts_failed_and_refuses_other_codes():
    def test(boxes):
        return jnp.full(boxes.lo.shape[:1], FAILED, jnp.int8)

    res = iv.sivia_test(test, Interval(np.zeros(1), np.ones(1)), 0.25)
    assert res.paving.n_boundary == 4 == res.paving.meta["failed_boundary"]
    assert res.paving.n_inner == 0
    with pytest.raises(ValueError, match=r"outside \{0, 1, 2, 3\}"):
        frontier_sivia(lambda lo, hi: np.full(lo.shape[0], 4, np.int8), X0, 0.5)


# -- checkpoints: bound to their problem, carrying totals ------------------------------


def counting(classify, counters):
    def f(lo, hi):
        counters["calls"] += 1
        counters["boxes"] += lo.shape[0]
        return classify(lo, hi)

    return f


def test_interrupted_runs_resume_to_the_same_paving_with_their_totals(tmp_path):
    ck = str(tmp_path / "ck.npz")
    ref_calls = {"calls": 0, "boxes": 0}
    ref = frontier_sivia(counting(ring_classifier(), ref_calls), X0, 0.02, keep_rejected=True)
    assert ref.paving.meta["resumed"] is False and ref.paving.meta["resumed_totals"] == {}
    done = {"calls": 0, "boxes": 0}
    run = dict(keep_rejected=True, checkpoint=ck, checkpoint_every=0, fingerprint="ab12")
    for k in (5, 4):  # two interrupted runs, then one that finishes
        mine = {"calls": 0, "boxes": 0}
        with pytest.raises(Killed):
            classify = interrupted_after(counting(ring_classifier(), mine), k)
            frontier_sivia(classify, X0, 0.02, totals=lambda mine=mine: dict(mine), **run)
        assert mine["calls"] == k
        done = {key: done[key] + mine[key] for key in done}
    saved_seconds = float(np.load(ck)["seconds"])
    mine = {"calls": 0, "boxes": 0}
    t = time.perf_counter()
    back = frontier_sivia(counting(ring_classifier(), mine), X0, 0.02, totals=lambda: dict(mine), **run)
    wall = time.perf_counter() - t
    assert_same_paving(ref.paving, back.paving)
    assert back.boxes_evaluated == ref.boxes_evaluated
    assert strip_seconds(back.levels) == strip_seconds(ref.levels)
    meta = back.paving.meta
    assert meta["resumed"] is True
    # the totals of both interrupted runs, added up, and with this run's they make the whole
    assert meta["resumed_totals"] == done == {"calls": 9, "boxes": done["boxes"]}
    assert done["calls"] + mine["calls"] == ref_calls["calls"]
    assert done["boxes"] + mine["boxes"] == ref_calls["boxes"]
    # the seconds of the earlier runs (up to their last checkpoint) plus this run's
    assert saved_seconds > 0 and wall < back.seconds <= saved_seconds + wall


def test_lookahead_counts_are_totals_over_a_resume(tmp_path):
    ck = str(tmp_path / "ck.npz")
    first, second = [], []
    with pytest.raises(Killed):
        frontier_sivia(
            interrupted_after(ring_classifier(first), 6), X0, 0.02, checkpoint=ck, checkpoint_every=0, lookahead=64
        )
    saved = np.load(ck)
    saved_ahead = json.loads(str(saved["lookahead"]))
    assert saved_ahead["classified_ahead"] > 0
    back = frontier_sivia(ring_classifier(second), X0, 0.02, checkpoint=ck, checkpoint_every=0, lookahead=64)
    meta = back.paving.meta["lookahead"]
    assert meta["classified_ahead"] >= saved_ahead["classified_ahead"] and meta["reused"] >= saved_ahead["reused"]
    # every box any call classified is a level's box (not reused) or one classified ahead
    assert sum(first) + sum(second) == back.boxes_evaluated - meta["reused"] + meta["classified_ahead"]


def make_checkpoint(path, fingerprint="ab12", eps=0.05, box=X0):
    with pytest.raises(Killed):
        frontier_sivia(
            interrupted_after(ring_classifier(), 3),
            box,
            eps,
            checkpoint=path,
            checkpoint_every=0,
            fingerprint=fingerprint,
        )


@pytest.mark.parametrize(
    "change, words",
    [
        ({"fingerprint": "cd34"}, "problem fingerprint"),
        ({"fingerprint": None}, "problem fingerprint"),
        ({"eps": 0.04}, "eps"),
        ({"box": Interval(np.array([-3.0, -3.0]), np.array([3.0, 4.0]))}, "prior box"),
    ],
)
def test_a_checkpoint_of_another_problem_is_refused(tmp_path, change, words):
    ck = str(tmp_path / "ck.npz")
    make_checkpoint(ck)
    args = {"fingerprint": "ab12", "eps": 0.05, "box": X0, **change}
    calls = []
    with pytest.raises(CheckpointMismatchError, match=words) as info:
        frontier_sivia(ring_classifier(calls), args["box"], args["eps"], checkpoint=ck, fingerprint=args["fingerprint"])
    assert isinstance(info.value, ValueError)
    assert ck in str(info.value) and "delete it or choose another path to start again" in str(info.value)
    assert calls == []


def test_a_checkpoint_of_another_format_is_refused(tmp_path):
    ck = str(tmp_path / "old.npz")
    np.savez(ck, format=np.array("ivjax-frontier-1"))
    with pytest.raises(CheckpointMismatchError, match="format"):
        frontier_sivia(ring_classifier(), X0, 0.05, checkpoint=ck)
    (tmp_path / "junk.npz").write_text("not an archive")
    with pytest.raises(CheckpointMismatchError, match="not a checkpoint"):
        frontier_sivia(ring_classifier(), X0, 0.05, checkpoint=str(tmp_path / "junk.npz"))


def test_a_checkpoint_in_a_missing_folder_is_refused_before_any_work(tmp_path):
    calls = []
    missing = tmp_path / "no such folder"
    with pytest.raises(ValueError, match="checkpoint") as info:
        frontier_sivia(ring_classifier(calls), X0, 0.05, checkpoint=str(missing / "ck.npz"))
    assert str(missing) in str(info.value) and "does not exist" in str(info.value)
    assert calls == []


def test_totals_must_be_a_flat_dict_of_numbers(tmp_path):
    calls = {"calls": 0, "boxes": 0}
    with pytest.raises(ValueError, match="totals"):
        frontier_sivia(
            counting(ring_classifier(), calls), X0, 0.05, checkpoint=str(tmp_path / "ck.npz"), checkpoint_every=60,
            totals=lambda: [1],
        )  # fmt: skip
    assert calls["calls"] == 0  # refused before any work


def test_a_checkpoint_without_its_rejected_boxes_is_not_resumed_asking_for_them(tmp_path):
    ck = str(tmp_path / "ck.npz")
    with pytest.raises(Killed):
        frontier_sivia(interrupted_after(ring_classifier(), 3), X0, 0.05, checkpoint=ck, checkpoint_every=0)
    with pytest.raises(iv.CheckpointMismatchError, match="keep_rejected"):
        frontier_sivia(ring_classifier(), X0, 0.05, checkpoint=ck, keep_rejected=True)
    # the other way round is fine: the rejected boxes kept are simply not asked for
    done = frontier_sivia(ring_classifier(), X0, 0.05, checkpoint=ck)
    assert done.paving.meta["resumed"] is True


# -- image_sp ---------------------------------------------------------------------------


def test_image_sp_names_its_own_argument_for_an_unbounded_box():
    box = Interval(np.array([-np.inf, 0.0]), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="image_sp: X has infinite bounds") as info:
        iv.image_sp(lambda x: x, box, 0.1)
    msg = str(info.value)
    assert "X0" not in msg and "SIVIA" not in msg and "bounded box" in msg
