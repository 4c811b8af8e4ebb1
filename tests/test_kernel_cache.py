"""One cache of compiled kernels per user function (``ivjax._src.cache.KernelCache``), with
unhashable models (``__eq__`` without ``__hash__``, as an ``equinox.Module`` with array
fields) keyed by identity: every entry point runs them, and a kernel is never used for a
model other than the one it was built from. And: the arguments of a public entry point are
checked once (``ivjax._src.arguments``)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ivjax as iv
from ivjax._src import arguments
from ivjax._src.cache import KernelCache, kernel_cache
from ivjax._src.estimation import FilterSpec, _filter_kernels
from ivjax._src.ode import _compiled_core
from ivjax._src.sivia import _image_kernel, _inclusion_kernel, _test_kernel


class Unhashable:
    """A model object compared by value and not hashable (Python sets ``__hash__`` to
    ``None`` for a class that defines ``__eq__`` only)."""

    def __init__(self, k):
        self.k = k

    def __eq__(self, other):
        return type(other) is type(self) and other.k == self.k

    __hash__ = None


class Rotation(Unhashable):
    def __call__(self, x):
        return self.k * jnp.stack([x[1], -x[0]])


class Ring(Unhashable):
    def __call__(self, x):
        return self.k * (x[0] ** 2 + x[1] ** 2)


class Pair(Unhashable):
    def __call__(self, x):
        return jnp.stack([x[0] + x[1], self.k * x[0] * x[1]])


class Below(Unhashable):
    """A SIVIA classifier: inner below ``k``, rejected above it."""

    def __call__(self, boxes):
        lo, hi = boxes.lo[:, 0], boxes.hi[:, 0]
        return jnp.where(hi <= self.k, iv.sivia.INNER, jnp.where(lo > self.k, iv.sivia.REJECTED, iv.sivia.UNDETERMINED))


def test_the_models_are_unhashable():
    with pytest.raises(TypeError):
        hash(Rotation(1.0))
    assert Rotation(1.0) == Rotation(1.0) and Rotation(1.0) is not Rotation(1.0)


def _same(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b))


def test_sivia_and_image_sp_run_unhashable_models_and_never_share_their_kernels():
    X = iv.Interval(np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    Y = iv.Interval(np.array([0.2]), np.array([0.8]))
    one, two = Ring(1.0), Ring(2.0)
    misses = _inclusion_kernel.cache_info().misses
    a = iv.sivia(one, X, Y, 0.1).paving
    b = iv.sivia(two, X, Y, 0.1).paving
    assert _inclusion_kernel.cache_info().misses == misses + 2  # a kernel each
    assert a.inner_volume != b.inner_volume  # each its own model
    again = iv.sivia(one, X, Y, 0.1).paving  # the same object: its kernel again, not rebuilt
    assert _inclusion_kernel.cache_info().misses == misses + 2
    assert _same((again.inner_lo, again.boundary_hi), (a.inner_lo, a.boundary_hi))
    iv.sivia(Ring(1.0), X, Y, 0.1)  # an equal but other object: its own kernel
    assert _inclusion_kernel.cache_info().misses == misses + 3

    misses = _image_kernel.cache_info().misses
    p = iv.image_sp(Pair(1.0), X, 0.25).paving
    q = iv.image_sp(Pair(3.0), X, 0.25).paving
    assert _image_kernel.cache_info().misses == misses + 2
    assert not np.array_equal(p.hull().hi, q.hull().hi)
    # the images enclose their own model's values
    pts = np.random.default_rng(0).uniform(-1, 1, (500, 2))
    for pav, k in ((p, 1.0), (q, 3.0)):
        img = np.stack([pts[:, 0] + pts[:, 1], k * pts[:, 0] * pts[:, 1]], 1)
        assert np.all(pav.contains(img) > 0)


def test_sivia_test_runs_an_unhashable_classifier():
    X0 = iv.Interval(np.array([0.0]), np.array([1.0]))
    low, high = Below(0.3), Below(0.6)
    a = iv.sivia_test(low, X0, 0.01).paving
    b = iv.sivia_test(high, X0, 0.01).paving
    assert 0.28 < a.inner_volume <= 0.3 < a.outer_volume and 0.58 < b.inner_volume <= 0.6 < b.outer_volume
    misses = _test_kernel.cache_info().misses
    iv.sivia_test(low, X0, 0.01)
    assert _test_kernel.cache_info().misses == misses


def test_integrate_and_estimate_state_run_unhashable_models_and_never_share_their_kernels():
    x0 = iv.Interval(np.array([0.9, -0.1]), np.array([1.1, 0.1]))
    t = np.linspace(0.0, 1.0, 3)
    slow, fast = Rotation(1.0), Rotation(2.0)
    misses = _compiled_core.cache_info().misses
    a = iv.integrate(slow, x0, t, order=4)
    b = iv.integrate(fast, x0, t, order=4)
    assert _compiled_core.cache_info().misses == misses + 2
    # x(1) = rotation by k radians of x0's centre (1, 0): (cos k, -sin k)
    for res, k in ((a, 1.0), (b, 2.0)):
        lo, hi = np.asarray(res.boxes.lo[-1]), np.asarray(res.boxes.hi[-1])
        truth = np.array([np.cos(k), -np.sin(k)])
        assert np.all(lo <= truth) and np.all(truth <= hi)
    assert not np.array_equal(np.asarray(a.boxes.hi), np.asarray(b.boxes.hi))
    again = iv.integrate(slow, x0, t, order=4)
    assert _compiled_core.cache_info().misses == misses + 2  # the same object: the same kernel
    assert _same((again.boxes.lo, again.boxes.hi), (a.boxes.lo, a.boxes.hi))

    tm = np.linspace(0.25, 1.0, 4)
    e = (np.full(2, -0.05), np.full(2, 0.05))
    misses = _filter_kernels.cache_info().misses
    estimates = {}
    for model in (slow, fast):
        k = model.k
        y = np.stack([np.cos(k * tm), -np.sin(k * tm)], 1)
        estimates[k] = iv.estimate_state(model, x0, tm, y, e, t0=0.0, order=4)
        assert estimates[k].consistent
        box = estimates[k].boxes
        assert np.all(np.asarray(box.lo[1:]) <= y) and np.all(y <= np.asarray(box.hi[1:]))
    assert _filter_kernels.cache_info().misses == misses + 2
    assert not np.array_equal(np.asarray(estimates[1.0].boxes.hi), np.asarray(estimates[2.0].boxes.hi))


# --- the helper's contract -----------------------------------------------------------------


def test_kernel_cache_keys_unhashable_parts_by_identity_and_keeps_them_alive():
    built = []

    @kernel_cache(2)
    def build(f, tag):
        built.append((f, tag))
        return object()

    assert isinstance(build, KernelCache) and build.__wrapped__.__name__ == "build"
    a, b = Ring(1.0), Ring(1.0)  # equal, unhashable
    ka, new = build.lookup(a, "x")
    assert new and build(a, "x") is ka and not build.lookup(a, "x")[1]
    assert build(b, "x") is not ka  # an equal object is another model: its own kernel
    assert build.cache_info().currsize == 2 and build.cache_info().hits == 2
    # the entries hold the objects: an id cannot pass to another object while they live
    assert any(f is a for f, _ in built)
    build(Ring(5.0), "x")  # evicts the least recently used entry (a's)
    assert build.cache_info().currsize == 2
    assert build(a, "x") is not ka  # rebuilt: an evicted kernel is never found again
    build.cache_clear()
    assert build.cache_info() == (0, 0, 2, 0)


def test_an_ivjax_key_holding_an_unhashable_function_is_taken_apart_a_users_object_is_not():
    calls = []

    @kernel_cache(8)
    def build(f, spec):
        calls.append(spec)
        return len(calls)

    g = Pair(1.0)
    spec = FilterSpec(g, 2, "none", False)
    first = build(abs, spec)
    assert build(abs, FilterSpec(g, 2, "none", False)) == first  # the same g, an equal spec
    assert build(abs, FilterSpec(Pair(1.0), 2, "none", False)) != first  # another g
    assert build(abs, FilterSpec(g, 3, "none", False)) != first  # another field

    @dataclasses.dataclass  # a user's mutable dataclass (unhashable): by identity, not by fields
    class Model:
        k: float

        def __call__(self, x):
            return self.k * x

    m = Model(1.0)
    assert build(m, None) == build(m, None) != build(Model(1.0), None)


# --- checked once --------------------------------------------------------------------------


class _Stop(Exception):
    pass


def test_estimate_parameters_checks_its_prior_once_and_hands_sivia_a_checked_box(monkeypatch):
    from ivjax._src import estimation

    checked = []
    original = arguments.check_box_bounds

    def counting(name, lo, hi, **kw):
        checked.append(name)
        return original(name, lo, hi, **kw)

    def frontier(classify, X0, eps, **kw):
        assert isinstance(X0, arguments.HostBox)
        np.testing.assert_array_equal(X0.lo, [0.5]) and np.testing.assert_array_equal(X0.hi, [1.5])
        raise _Stop

    monkeypatch.setattr(arguments, "check_box_bounds", counting)
    monkeypatch.setattr(estimation, "frontier_sivia", frontier)
    monkeypatch.setattr(estimation, "_build_filter", lambda *a: type("F", (), {"chunk": 64})())
    t = np.linspace(0.1, 0.5, 5)
    with pytest.raises(_Stop):
        iv.estimate_parameters(
            lambda x, p: -p[0] * x, (np.array([1.0]), np.array([1.0])), (np.array([0.5]), np.array([1.5])),
            t, np.exp(-t)[:, None], (-0.01, 0.01), 0.1, t0=0.0,
        )  # fmt: skip
    assert sorted(checked) == ["e", "p0", "x0"]  # not again as the filter's p, nor as SIVIA's X0


def test_sivia_checks_its_box_once(monkeypatch):
    checked = []
    original = arguments.check_box_bounds

    def counting(name, lo, hi, **kw):
        checked.append(name)
        return original(name, lo, hi, **kw)

    monkeypatch.setattr(arguments, "check_box_bounds", counting)
    X0 = iv.Interval(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
    res = iv.sivia(lambda x: x[0] ** 2 + x[1] ** 2, X0, iv.Interval(1.0, 2.0), 0.2)
    assert res.paving.n_inner > 0 and checked == ["X0"]


UNIT = iv.Interval(0.0, 1.0)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda X: iv.sivia(lambda x: x[0], X, UNIT, 0.1, chunk_size=0), "chunk_size must be an integer"),
        (lambda X: iv.sivia_test(lambda b: b.lo[:, 0] < 0, X, 0.1, max_frontier=-1), "max_frontier must be an integer"),
        (lambda X: iv.image_sp(lambda x: x, X, 0.1, chunk_size=-5), "chunk_size must be an integer"),
        (lambda X: iv.sivia_test(lambda b: b.lo[:, 0] < 0, X, 0.0), r"eps must be a finite number > 0.*e\.g\. eps="),
    ],
)
def test_batch_sizes_and_eps_are_checked_before_any_work(call, match):
    # a negative chunk or frontier size had dropped every box without a word
    X = iv.Interval(np.array([0.0]), np.array([1.0]))
    with pytest.raises(ValueError, match=match):
        call(X)


def test_box_messages_say_what_to_give():
    with pytest.raises(ValueError, match=r"x0 has lo > hi: x0 is empty in components \[\[1\]\]; give lo <= hi"):
        arguments.check_box_bounds("x0", [0.0, 2.0], [1.0, 1.0])
    with pytest.raises(ValueError, match=r"e has NaN bounds in components \[\[0\]\]: give numbers"):
        arguments.check_box_bounds("e", [np.nan], [1.0])
    with pytest.raises(ValueError, match=r"p has infinite bounds in components \[\[0\]\]: give a bounded box"):
        arguments.check_box_bounds("p", [-np.inf], [1.0])


def test_integrate_boxes_called_eagerly_runs_one_compiled_core_per_model_and_batch():
    """Eager ``integrate_boxes`` runs the compiled core (not primitive by primitive): one
    kernel per model, batch size and argument kinds, reused by a second call, and the
    boxes of a jitted call bit for bit, the rotation's flow inside them."""
    t = np.linspace(0.0, 1.0, 3)
    c = np.array([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]])
    boxes = iv.Interval(c - 0.01, c + 0.01)
    model = Rotation(1.0)
    misses = _compiled_core.cache_info().misses
    eager = iv.integrate_boxes(model, boxes, t, order=4, method="box")
    assert _compiled_core.cache_info().misses == misses + 1
    again = iv.integrate_boxes(model, boxes, t, order=4, method="box")
    assert _compiled_core.cache_info().misses == misses + 1
    iv.integrate_boxes(model, iv.Interval(boxes.lo[:2], boxes.hi[:2]), t, order=4, method="box")
    assert _compiled_core.cache_info().misses == misses + 2  # another batch size: its own program
    jitted = jax.jit(lambda lo, hi: iv.integrate_boxes(model, iv.Interval(lo, hi), t, order=4, method="box"))(
        boxes.lo, boxes.hi
    )
    for res in (again, jitted):
        assert _same((res.boxes.lo, res.boxes.hi), (eager.boxes.lo, eager.boxes.hi))
    assert np.all(np.asarray(eager.status) == iv.OK)
    # x(1) = x0 rotated clockwise by 1 radian
    truth = np.stack([c[:, 0] * np.cos(1.0) + c[:, 1] * np.sin(1.0), -c[:, 0] * np.sin(1.0) + c[:, 1] * np.cos(1.0)], 1)
    assert np.all(np.asarray(eager.boxes.lo[:, -1]) <= truth) and np.all(truth <= np.asarray(eager.boxes.hi[:, -1]))
