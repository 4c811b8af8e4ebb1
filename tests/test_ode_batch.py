"""The batched integration core, runtime time-grid checks, tightness, and rigour regressions.

Right-hand sides are module-level functions so that every test using one reuses the
compiled kernel (the integrator's cache is keyed on the function object).
"""

import math

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest
from helpers import jet_coefficients

import ivjax as iv
from ivjax import Interval
from ivjax._src.cache import SMALL_BATCH
from ivjax.ode import INVALID_TIME_GRID, OK
from ivjax.taylor import taylor_coefficients, variational_system

mpmath.mp.dps = 30


def rotation(x):
    return jnp.stack([x[1], -x[0]])


def van_der_pol(x):
    return jnp.stack([x[1], (1 - x[0] ** 2) * x[1] - x[0]])


def decay(x, p):
    return -p * x


def rotation_flow(q, t):
    """Closed-form flow of ``rotation`` from ``q`` over time ``t`` (any sign)."""
    return np.array([q[0] * np.cos(t) + q[1] * np.sin(t), -q[0] * np.sin(t) + q[1] * np.cos(t)])


def corners_and_inner(lo, hi, n_inner=4, seed=0):
    lo, hi = np.asarray(lo), np.asarray(hi)
    d = lo.shape[0]
    pts = [lo + (hi - lo) * np.array([(k >> i) & 1 for i in range(d)]) for k in range(2**d)]
    return pts + list(np.random.default_rng(seed).uniform(lo, hi, (n_inner, d)))


ROT_X0 = Interval(np.array([-0.1, 0.9]), np.array([0.1, 1.1]))
ROT_T = np.linspace(0.0, 2.0, 9)


# --- the batched core ------------------------------------------------------------------------


def test_batched_core_equals_looped_single_box_calls():
    # the batch is large enough for XLA's default emitters, the single boxes get the
    # classic ones (ivjax.compiler_options): the boxes must agree bit for bit all the same
    assert iv.compiler_options(1) == {**iv.compiler_options(SMALL_BATCH + 1), "xla_cpu_use_fusion_emitters": False}
    rng = np.random.default_rng(3)
    c = np.concatenate([rng.uniform(-1, 1, (3, 2)), np.zeros((SMALL_BATCH, 2))])
    batch = Interval(c - 0.01, c + 0.01)
    together = iv.integrate(rotation, batch, ROT_T)
    for k in range(3):
        alone = iv.integrate(rotation, batch[k], ROT_T)
        np.testing.assert_array_equal(np.asarray(together.boxes.lo[k]), np.asarray(alone.boxes.lo))
        np.testing.assert_array_equal(np.asarray(together.boxes.hi[k]), np.asarray(alone.boxes.hi))
        assert int(together.status[k]) == int(alone.status) == OK


def test_batched_like_batches_every_carry_leaf_and_keeps_values():
    from ivjax._src.loops import batched_like

    def f(x):
        return batched_like((0, jnp.zeros(3), jnp.array(True)), x)

    ref = jnp.array([[1.0, 2.0], [jnp.nan, 0.0], [jnp.inf, -1.0]])
    k, z, b = jax.vmap(f)(ref)
    assert k.shape == (3,) and z.shape == (3, 3) and b.shape == (3,)
    assert np.all(np.asarray(k) == 0) and np.all(np.asarray(z) == 0) and np.all(np.asarray(b))
    assert f(ref[0])[0] == 0 and f(ref[0])[1].shape == (3,)  # outside vmap: the identity


def test_row_reads_and_writes_equal_lax_slices_under_nested_vmap_and_batched_indices():
    from jax import lax

    from ivjax._src.loops import read_row, update_row

    S = jnp.arange(2 * 3 * 5 * 4, dtype=jnp.float64).reshape(2, 3, 5, 4)  # (outer, inner, rows, cols)
    v = -jnp.arange(2 * 3 * 4, dtype=jnp.float64).reshape(2, 3, 4)

    def mine(S, v, i):
        return update_row(S, v, i), read_row(S, i)

    def ref(S, v, i):
        return lax.dynamic_update_index_in_dim(S, v, i, 0), lax.dynamic_index_in_dim(S, i, 0, keepdims=False)

    for i in (0, 3, 4):  # an unbatched index: slices
        got = jax.vmap(jax.vmap(lambda a, b: mine(a, b, i)))(S, v)
        want = jax.vmap(jax.vmap(lambda a, b: ref(a, b, i)))(S, v)
        for g, w in zip(got, want):
            np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    idx = jnp.array([[0, 1, 4], [2, 3, 0]])  # a batched index: JAX's own rule
    got = jax.vmap(jax.vmap(mine))(S, v, idx)
    want = jax.vmap(jax.vmap(ref))(S, v, idx)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    # unbatched operand, batched update (the zero series of a traced loop)
    got = jax.vmap(lambda b: update_row(S[0, 0], b, 2))(v[0])
    want = jax.vmap(lambda b: lax.dynamic_update_index_in_dim(S[0, 0], b, 2, 0))(v[0])
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    hlo = jax.jit(jax.vmap(lambda a, b: mine(a, b, 2))).lower(S[0], v[0]).as_text()
    assert "scatter" not in hlo and "gather" not in hlo


def test_row_reads_and_writes_differentiate_like_lax_slices_forward_and_reverse():
    from jax import lax

    from ivjax._src.loops import read_row, read_window, update_row

    S = jnp.arange(2 * 5 * 3, dtype=jnp.float64).reshape(2, 5, 3)
    v = -jnp.arange(2 * 3, dtype=jnp.float64).reshape(2, 3)

    def mine(S, v):
        T = update_row(S, jnp.sin(v), 1)
        return jnp.sum(read_row(T, 1) * read_row(T, 3) ** 2) + jnp.sum(jnp.cos(read_window(T, 2, 3)))

    def ref(S, v):
        T = lax.dynamic_update_index_in_dim(S, jnp.sin(v), 1, 0)
        return jnp.sum(T[1] * T[3] ** 2) + jnp.sum(jnp.cos(T[2:5]))

    tS, tv = jnp.cos(S), jnp.sin(v)
    for op in (
        lambda g: jax.vmap(lambda a, b, c, d: jax.jvp(g, (a, b), (c, d))[1])(S, v, tS, tv),
        lambda g: jax.vmap(jax.grad(g, argnums=(0, 1)))(S, v),
        lambda g: jax.jit(jax.vmap(jax.grad(g, argnums=(0, 1))))(S, v),
    ):
        for a, b in zip(jax.tree_util.tree_leaves(op(mine)), jax.tree_util.tree_leaves(op(ref))):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-15, atol=0)


def test_config_is_validated_once_and_hashable():
    assert hash(iv.IntegratorConfig()) == hash(iv.IntegratorConfig())
    for bad in (
        dict(order=0),
        dict(order=2.5),
        dict(method="rk4"),
        dict(enclosure="x"),
        dict(min_step=-1.0),
        dict(max_substeps=0),
        dict(remainder_tol=0.0),
    ):
        with pytest.raises(ValueError, match="IntegratorConfig"):
            iv.IntegratorConfig(**bad)


# one compiled function, a traced 4-point grid, for the backward and the invalid-grid cases
_traced_rotation = jax.jit(lambda tt: iv.integrate(rotation, ROT_X0, tt))


def reciprocal_fall(x):
    """``x' = -1/x``: ``x(t) = sqrt(x0² - 2t)`` reaches the pole of the right-hand side at
    ``t = x0²/2`` (one state, a series quotient whose denominator then contains 0)."""
    return -1.0 / x


@jax.jit
def _traced_reciprocal(lo, hi):
    t = jnp.linspace(0.0, 0.2, 21)
    return iv.integrate_boxes(reciprocal_fall, Interval._raw(lo, hi), t)


def test_a_quotient_reaching_its_pole_fails_at_the_pole_and_encloses_the_flow_before_it():
    """The series quotient (bulk division) over a box whose denominator nears 0: every box
    up to the failure must hold the exact flow, the failure must come no later than the
    first pole (x0 = 0.5: t = 0.125), and the boxes after it are the whole line."""
    lo, hi = jnp.array([[0.5], [0.9]]), jnp.array([[0.51], [0.91]])
    res = _traced_reciprocal(lo, hi)
    status, fail = np.asarray(res.status), np.asarray(res.fail_time)
    assert status[0] == iv.ode.ENCLOSURE_FAILED and 0.05 < fail[0] <= 0.125
    assert status[1] == OK  # x0 >= 0.9: the pole is at t >= 0.405, beyond the grid
    t = np.linspace(0.0, 0.2, 21)
    blo, bhi = np.asarray(res.boxes.lo), np.asarray(res.boxes.hi)
    for b in range(2):
        for x0 in (float(lo[b, 0]), float(hi[b, 0])):
            for k, tk in enumerate(t):
                if np.isfinite(blo[b, k, 0]):
                    exact = mpmath.sqrt(mpmath.mpf(x0) ** 2 - 2 * mpmath.mpf(tk))
                    assert blo[b, k, 0] <= exact <= bhi[b, k, 0], (b, tk, blo[b, k], bhi[b, k])
    after = t > fail[0]
    assert np.all(np.isneginf(blo[0, after])) and np.all(np.isposinf(bhi[0, after]))


def test_backward_under_jit_contains_the_flow():
    back_t = np.linspace(2.0, 0.0, 4)
    res = _traced_rotation(jnp.asarray(back_t))
    assert int(res.status) == OK
    lo, hi = np.asarray(res.boxes.lo), np.asarray(res.boxes.hi)
    for q in corners_and_inner(ROT_X0.lo, ROT_X0.hi):
        for k, tk in enumerate(back_t):
            p = rotation_flow(q, tk - back_t[0])
            assert np.all(lo[k] <= p) and np.all(p <= hi[k]), (k, lo[k], hi[k], p)
    # the box at the last time is not the initial box (the direction was really used)
    assert not np.allclose(lo[-1], np.asarray(ROT_X0.lo))


@pytest.mark.parametrize(
    "t", [[0.0, 0.5, 0.2, 1.0], [0.0, np.nan, 0.5, 1.0], [0.0, 0.0, 0.5, 1.0], [0.0, 0.5, np.inf, 2.0]]
)
def test_invalid_time_grid_under_jit_is_a_status_and_the_whole_line(t):
    res = _traced_rotation(jnp.asarray(t))
    assert int(res.status) == INVALID_TIME_GRID
    assert np.all(np.isneginf(np.asarray(res.boxes.lo))) and np.all(np.isposinf(np.asarray(res.boxes.hi)))
    with pytest.raises(ValueError, match="strictly"):
        iv.integrate(rotation, ROT_X0, np.asarray(t))


def test_uncertain_parameter_batch():
    x0 = Interval(np.array([[1.0], [2.0]]), np.array([[1.1], [2.1]]))
    p = Interval(np.array([[0.5], [1.0]]), np.array([[0.6], [1.1]]))
    res = iv.integrate(decay, x0, np.linspace(0, 1, 5), p=p)
    for b in range(2):
        for q in (float(x0.lo[b, 0]), float(x0.hi[b, 0])):
            for k in (float(p.lo[b, 0]), float(p.hi[b, 0])):
                v = q * math.exp(-k)
                assert float(res.boxes.lo[b, -1, 0]) <= v <= float(res.boxes.hi[b, -1, 0])


# --- Jacobians as tangents -------------------------------------------------------------------


def smooth(x):
    return jnp.stack(
        [
            x[1] * jnp.exp(-0.2 * x[0]) + (2.0 + x[0] * x[1]) ** -2,
            -jnp.sin(x[0]) + jnp.sqrt(3.0 + x[0]) / (1.0 + x[1] ** 2) - jnp.tanh(x[1]) + jnp.log(2.0 + x[0]),
        ]
    )


@pytest.mark.slow  # the Jacobians' containment is also exercised by every containment test
def test_tangent_jacobians_contain_the_true_ones_and_match_the_variational_system():
    box = Interval(np.array([0.6, -0.4]), np.array([0.8, -0.2]))
    c, J = taylor_coefficients(smooth, box, 5, jacobians=True)
    eye = jnp.eye(2).reshape(-1)
    z = Interval(jnp.concatenate([box.lo, eye]), jnp.concatenate([box.hi, eye]))
    s = taylor_coefficients(variational_system(smooth, 2), z, 5)
    Jv = Interval(s.lo[:, 2:].reshape(6, 2, 2), s.hi[:, 2:].reshape(6, 2, 2))
    # both enclose the same quantity: they intersect, and contain sampled exact Jacobians
    assert not np.any(np.asarray(iv.is_empty(iv.intersect(J, Jv))))
    jac = jax.jit(jax.jacfwd(lambda z0: jet_coefficients(smooth, z0, 5)))
    for q in np.random.default_rng(1).uniform([0.6, -0.4], [0.8, -0.2], (3, 2)):
        ref = np.asarray(jac(jnp.asarray(q)))
        tol = 1e-12 * (1 + np.abs(ref))
        assert np.all(np.asarray(J.lo)[1:] <= ref + tol) and np.all(ref - tol <= np.asarray(J.hi)[1:])
    # the plain coefficients are the same with or without tangents
    np.testing.assert_array_equal(np.asarray(c.lo), np.asarray(taylor_coefficients(smooth, box, 5).lo))


# --- tightness -------------------------------------------------------------------------------


def rk4_flow(f, pts, t_end, dt=1e-3):
    """High-accuracy float reference (RK4, 5000 steps): the sampled hull is a lower bound
    of the true hull up to its own tiny error."""
    x = np.array(pts, dtype=float)
    n = int(round(t_end / dt))
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)  # noqa: E702
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_van_der_pol_final_widths_within_ten_percent_of_the_true_hull():
    lo, hi = np.array([1.4, 2.4]) - 5e-4, np.array([1.4, 2.4]) + 5e-4
    res = iv.integrate(van_der_pol, Interval(lo, hi), np.linspace(0, 5, 51))
    # boundary samples of the initial box: the image of the boundary bounds the image
    s = np.linspace(0, 1, 41)
    edges = np.concatenate(
        [np.stack([lo[0] + (hi[0] - lo[0]) * s, np.full_like(s, v)], 1) for v in (lo[1], hi[1])]
        + [np.stack([np.full_like(s, v), lo[1] + (hi[1] - lo[1]) * s], 1) for v in (lo[0], hi[0])]
    )
    vdp_np = lambda x: np.stack([x[:, 1], (1 - x[:, 0] ** 2) * x[:, 1] - x[:, 0]], 1)  # noqa: E731
    end = rk4_flow(vdp_np, edges, 5.0)
    blo, bhi = np.asarray(res.boxes.lo[-1]), np.asarray(res.boxes.hi[-1])
    assert np.all(blo <= end.min(0)) and np.all(end.max(0) <= bhi)
    ratio = (bhi - blo) / (end.max(0) - end.min(0))
    assert np.all(ratio <= 1.10), ratio


# --- rigour regressions ----------------------------------------------------------------------


def test_the_a_priori_test_traces_its_operator_once_and_proves_what_it_did():
    """The operator (the model's inclusion function, or the whole Taylor series for the
    high-order test) is a large part of an integrator's program: it must appear once.
    The enclosure must still be the first inflated candidate that proves itself."""
    from ivjax._src.ode import a_priori_enclosure
    from ivjax.lift import lift

    calls = []
    F = lift(van_der_pol, tight=False)

    def counted(b):
        calls.append(1)
        return F(b)

    x = Interval(np.array([1.4, 2.4]) - 5e-4, np.array([1.4, 2.4]) + 5e-4)
    enc, ok = jax.jit(lambda lo, hi: a_priori_enclosure(counted, Interval._raw(lo, hi), 0.05))(x.lo, x.hi)
    assert len(calls) == 1 and bool(ok)
    # the proof: [x] + [0, h] F([x~]) ⊆ [x~], checked here in plain interval arithmetic
    img = x + Interval(np.zeros(2), np.full(2, 0.05)) * F(enc)
    assert np.all(np.asarray(enc.lo) <= np.asarray(img.lo)) and np.all(np.asarray(img.hi) <= np.asarray(enc.hi))
    assert np.all(np.asarray(enc.lo) <= np.asarray(x.lo)) and np.all(np.asarray(x.hi) <= np.asarray(enc.hi))


def test_hybrid_keeps_its_qr_set_when_the_parallelepiped_set_bounds_nothing():
    """A parallelepiped set whose inverse was not proved carries a non-finite ``[r]`` (NaN
    from the bulk products): the hybrid step must bound the box by its QR set alone, not
    give NaN."""
    from ivjax._src.ode import a_priori_enclosure, initial_set, lohner_step
    from ivjax.lift import lift

    x = Interval(np.array([1.4, 2.4]) - 5e-4, np.array([1.4, 2.4]) + 5e-4)
    F = lift(van_der_pol, tight=False)
    enc, ok = jax.jit(lambda b: a_priori_enclosure(F, b, 0.05))(x)
    assert bool(ok)
    (qr_rep,) = initial_set(x, "qr").reps
    nan = jnp.full(2, jnp.nan)
    broken = (qr_rep[0], jnp.zeros((2, 2)), Interval._raw(nan, nan))
    # compiled, not run op by op: one program per wrapping instead of thousands of dispatches
    step = jax.jit(
        lambda st, e, wrapping: lohner_step(van_der_pol, st, e, 0.05, 8, (), wrapping),
        static_argnums=2,
        compiler_options=iv.compiler_options(1),  # one box: the library's one-box options
    )
    (_, box_qr), _ = step(((qr_rep,), x), enc, "qr")
    (reps, box), _ = step(((qr_rep, broken), x), enc, "hybrid")
    np.testing.assert_array_equal(np.asarray(box.lo), np.asarray(box_qr.lo))
    np.testing.assert_array_equal(np.asarray(box.hi), np.asarray(box_qr.hi))
    assert np.all(np.isfinite(np.asarray(box.lo))) and np.all(np.isfinite(np.asarray(box.hi)))


def test_exp_near_overflow_encloses_the_true_value():
    mpmath.mp.dps = 40
    xs = np.concatenate([[709.4598891085554, 709.0897, 709.7827], np.linspace(709.0, 709.78, 400)])
    r = iv.exp(Interval(xs, xs))
    for x, lo_, hi_ in zip(xs, np.asarray(r.lo), np.asarray(r.hi)):
        assert mpmath.mpf(float(lo_)) <= mpmath.exp(mpmath.mpf(float(x))) <= mpmath.mpf(float(hi_)), x
    assert float(r.lo[0]) < 1.31e308  # not the largest float
    mpmath.mp.dps = 30


def step(x):
    return jnp.where(x[0] > 0.3, 1.0, 0.0) + x[1]


def floors(x):
    return jnp.floor(4 * x[0]) + x[1]


def signs(x):
    return jnp.sign(x[0] - 0.3) * (1 + x[1] ** 2)


@pytest.mark.parametrize("f", [step, floors, signs], ids=["where", "floor", "sign"])
def test_centered_and_both_forms_never_exclude_points_of_discontinuous_functions(f):
    box = Interval(np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    pts = np.random.default_rng(0).uniform(0, 1, (20000, 2))
    vals = np.asarray(jax.vmap(f)(jnp.asarray(pts)))
    # one enclosure over many small boxes straddling the jumps
    c = np.random.default_rng(1).uniform(0.05, 0.95, (200, 2))
    boxes = Interval(c - 0.05, c + 0.05)
    enc = jax.vmap(iv.centered(f))(boxes)
    inside = np.all(
        (pts[:, None, :] >= np.asarray(boxes.lo)[None]) & (pts[:, None, :] <= np.asarray(boxes.hi)[None]), -1
    )
    for k in range(200):
        v = vals[inside[:, k]]
        assert np.all(np.asarray(enc.lo)[k] <= v) and np.all(v <= np.asarray(enc.hi)[k])
    # SIVIA with form='both': every true solution lies in the outer approximation
    Y = Interval(np.array([0.9]), np.array([1.2]))
    res = iv.sivia(f, box, Y, 0.02, form="both")
    sols = pts[(vals >= 0.9) & (vals <= 1.2)]
    pav = res.paving
    lo_all = np.concatenate([pav.inner_lo, pav.boundary_lo])
    hi_all = np.concatenate([pav.inner_hi, pav.boundary_hi])
    covered = np.any(np.all((sols[:, None, :] >= lo_all[None]) & (sols[:, None, :] <= hi_all[None]), -1), 1)
    assert covered.all(), int((~covered).sum())


def ring(x):
    return x[0] ** 2 + x[1] ** 2


def test_sivia_reuses_its_compiled_test_across_calls():
    from ivjax._src.sivia import _inclusion_kernel

    X0 = Interval(np.array([-2.0, -2.0]), np.array([2.0, 2.0]))
    a = iv.sivia(ring, X0, Interval(np.array([1.0]), np.array([2.0])), 0.1)
    kernel = _inclusion_kernel(ring, "natural")
    compiled = kernel._cache_size()
    b = iv.sivia(ring, X0, Interval(np.array([0.5]), np.array([3.0])), 0.1)
    assert _inclusion_kernel(ring, "natural") is kernel
    assert kernel._cache_size() == compiled  # the new target box is a runtime argument
    assert b.paving.inner_volume > a.paving.inner_volume


def pair(x):
    return jnp.stack([x[0] + x[1], x[0] * x[1]])


def test_image_sp_checks_eps_and_form_and_intersects_for_both():
    X = Interval(np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    for eps in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="eps"):
            iv.image_sp(pair, X, eps)
    with pytest.raises(ValueError, match="form"):
        iv.image_sp(pair, X, 0.1, form="foo")
    from ivjax._src.sivia import _batched_inclusion

    c = np.random.default_rng(2).uniform(0.1, 0.9, (50, 2))
    boxes = Interval(c - 0.1, c + 0.1)
    run = lambda form: jax.jit(_batched_inclusion(pair, form))(boxes)  # noqa: E731  (compiled: no op-by-op dispatch)
    both = run("both")
    expect = iv.intersect(run("natural"), run("centered"))
    np.testing.assert_array_equal(np.asarray(both.lo), np.asarray(expect.lo))
    np.testing.assert_array_equal(np.asarray(both.hi), np.asarray(expect.hi))
    pav = iv.image_sp(pair, X, 0.1, form="both").paving
    # a second call with the same f reuses the compiled enclosure
    from ivjax._src.sivia import _image_kernel

    compiled = _image_kernel(pair, "both")._cache_size()
    again = iv.image_sp(pair, X, 0.1, form="both").paving
    assert _image_kernel(pair, "both")._cache_size() == compiled
    np.testing.assert_array_equal(again.boundary_lo, pav.boundary_lo)
    pts = np.random.default_rng(3).uniform(0, 1, (2000, 2))
    img = np.stack([pts[:, 0] + pts[:, 1], pts[:, 0] * pts[:, 1]], 1)
    lo_all = np.concatenate([pav.inner_lo, pav.boundary_lo])
    hi_all = np.concatenate([pav.inner_hi, pav.boundary_hi])
    assert np.all(np.any(np.all((img[:, None] >= lo_all[None]) & (img[:, None] <= hi_all[None]), -1), 1))


# --- n = 1, traced arguments, overflow edges ---------------------------------------------------


def scalar_decay(x):
    return -x


@pytest.mark.parametrize("method", ["doubleton", "hybrid", "mean_value", "box"])  # hybrid runs qr and parallelepiped
def test_one_state_systems_for_every_method(method):
    x0 = Interval(np.array([1.0]), np.array([1.1]))
    t = np.linspace(0.0, 1.0, 5)
    res = iv.integrate(scalar_decay, x0, t, method=method)
    assert int(res.status) == OK
    for q in (1.0, 1.05, 1.1):
        for k, tk in enumerate(t):
            v = mpmath.mpf(q) * mpmath.exp(-mpmath.mpf(float(tk)))
            assert mpmath.mpf(float(res.boxes.lo[k, 0])) <= v <= mpmath.mpf(float(res.boxes.hi[k, 0])), (method, k)
    # Lohner-type sets follow the linear flow: width ≈ 0.1 e^{-t}, not wrapped
    if method != "box":
        assert float(iv.width(res.boxes[-1])[0]) < 1.01 * 0.1 * math.exp(-1.0) + 1e-12


def test_traced_uncertain_parameters_under_jit():
    x0 = Interval(np.array([[1.0]]), np.array([[1.1]]))
    t = np.linspace(0.0, 1.0, 5)
    run = jax.jit(lambda plo, phi: iv.integrate(decay, x0, t, p=Interval(plo, phi)))
    res = run(jnp.array([[0.5]]), jnp.array([[0.6]]))
    assert int(res.status[0]) == OK
    for q in (1.0, 1.1):
        for k in (0.5, 0.6):
            v = q * math.exp(-k)
            assert float(res.boxes.lo[0, -1, 0]) <= v <= float(res.boxes.hi[0, -1, 0])


def riccati(x):
    return -x * x


def test_overflowing_taylor_coefficients_never_give_a_false_ok():
    # x' = -x², x(0) = 1e155: x(t) = x0 / (1 + x0 t) is finite, but f and the coefficients
    # (x0^{i+1}) overflow: the bulk kernels produce inf/NaN, and the step must not be proved.
    x0 = Interval(np.array([1e155]), np.array([1e155]))
    res = iv.integrate(riccati, x0, np.array([0.0, 1e-170]), order=4, raise_on_failure=False)
    if int(res.status) == OK:
        exact = mpmath.mpf(1e155) / (1 + mpmath.mpf(1e155) * mpmath.mpf(1e-170))
        assert mpmath.mpf(float(res.boxes.lo[-1, 0])) <= exact <= mpmath.mpf(float(res.boxes.hi[-1, 0]))
    else:
        assert np.isneginf(float(res.boxes.lo[-1, 0])) and np.isposinf(float(res.boxes.hi[-1, 0]))


_TWO_DEVICES_LARGE = """
import os, sys
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
import jax, jax.numpy as jnp, numpy as np
import ivjax as iv

def f(x, p):
    return jnp.stack([x[1], -jnp.sin(x[0]) - p[0] * x[1], x[3], -x[2] + 0.1 * x[0]])

mesh = jax.sharding.Mesh(np.array(jax.devices()), ("b",))
spec = jax.sharding.PartitionSpec("b")
c = np.random.default_rng(0).uniform(-0.5, 0.5, (4096, 4))
p = iv.Interval(np.array([0.09]), np.array([0.11]))
cfg = iv.IntegratorConfig(method="hybrid", order=4)

def local(lo, hi):
    return iv.integrate_boxes(f, iv.Interval._raw(lo, hi), jnp.linspace(0, 0.1, 3), p=p, config=cfg).status

run = jax.jit(jax.shard_map(local, mesh=mesh, in_specs=(spec, spec), out_specs=spec, check_vma=False))
status = np.asarray(run(jnp.asarray(c - 1e-3), jnp.asarray(c + 1e-3)))
print("OK" if np.all(status == 0) else "FAILED")
"""


@pytest.mark.slow  # a minute: the regression run of the hang (the default run checks for no custom_call instead)
def test_two_host_devices_with_2048_boxes_each_finish():
    # jaxlib's batched LAPACK QR waited for its parts inside XLA's 2-thread pool, one call
    # per device: the run hung here until the Lohner algebra moved to jax.numpy
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _TWO_DEVICES_LARGE], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "OK"
