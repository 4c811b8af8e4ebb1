"""The parameter filter's batch shapes (``estimate_parameters(chunk_size, max_chunk_size)``,
``ivjax._src.estimation.chunk_ladder``): a frontier runs in chunks of ``chunk_size · 8^k``
boxes once the search has done the work that pays for each compile, and a search gives the
paving of one shape, box for box, with the truth kept."""

import numpy as np
import pytest

import ivjax as iv
from ivjax._src import estimation
from ivjax._src.estimation import chunk_ladder
from ivjax.models import compartment as cm

DATA = cm.simulate(n=6, t_end=6.0, noise=0.05, seed=3)
X0 = iv.Interval(cm.X0_TRUE, cm.X0_TRUE)
P0 = iv.Interval(np.array([0.3, 0.05]), np.array([1.0, 0.4]))


def test_the_ladder_of_shapes():
    assert chunk_ladder(64, 4096) == (64, 512, 4096)
    assert chunk_ladder(64, 4095) == (64, 512)
    assert chunk_ladder(64, 64) == (64,) and chunk_ladder(64, 1) == (64,)
    assert chunk_ladder(3, 200) == (3, 24, 192)


def _search(**kw):
    return iv.estimate_parameters(
        cm.rhs, X0, P0, DATA["t"], DATA["y"], DATA["e"], 0.003, t0=0.0, domain_reduction=False, **kw
    )


@pytest.fixture(scope="module")
def one_shape():
    return _search(chunk_size=8, max_chunk_size=8)


def _shapes_used(monkeypatch):
    """The batch shapes the filters of the calls that follow run (``_Filter.kernels``)."""
    used = set()
    kernels = estimation._Filter.kernels

    def recording(self, size):
        used.add(size)
        return kernels(self, size)

    monkeypatch.setattr(estimation._Filter, "kernels", recording)
    return used


def test_larger_shapes_run_once_paid_for_and_give_the_same_paving(one_shape, monkeypatch):
    used = _shapes_used(monkeypatch)
    # no work required before a larger shape: a frontier of 64 boxes or more runs in 64-box chunks
    monkeypatch.setattr(estimation, "LADDER_WORK", 0)
    ladder = _search(chunk_size=8, max_chunk_size=64)
    assert used == {8, 64}
    assert max(lv["frontier"] for lv in ladder.levels) >= 64
    pav, ref = ladder.paving, one_shape.paving
    for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi"):
        assert np.array_equal(getattr(pav, k), getattr(ref, k)), k
    assert pav.contains(np.asarray(cm.P_TRUE)[None])[0] > 0
    assert abs(pav.inner_volume + pav.boundary_volume + pav.meta["rejected_volume"] - np.prod(P0.hi - P0.lo)) < 1e-12
    # with the default work per shape this small search never compiles a larger one
    monkeypatch.undo()
    used = _shapes_used(monkeypatch)
    _search(chunk_size=8, max_chunk_size=4096)
    assert used == {8}


def test_max_chunk_size_is_checked():
    with pytest.raises(ValueError, match="max_chunk_size must be an integer >= 1"):
        _search(chunk_size=8, max_chunk_size=0)
