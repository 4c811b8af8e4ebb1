"""Forward-backward contractors and separators (ivjax.contractor, DESIGN §3).

Exact results on small constraints, the annulus, shapes and transformations, errors, and a
soundness fuzz in two parts: every elementwise backward rule on its own (random operand
enclosures, points, unbounded sides and output enclosures, half-lines among them: every
sampled input whose image, computed by numpy, lies strictly inside the output enclosure by
a margin far above float64 rounding must stay in the contracted enclosure), and separators
of compositions (linear forms, indexing and structure; abs, max, min, where, clip, floor):
every sampled point of a box whose image is strictly inside ``Y`` must be in the contracted
box, every one strictly outside in the complementary contraction.

Each program is compiled once, with ``Y`` an input of it where several are tried, so the
file compiles one small program per rule and a few for the rest.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

import ivjax as iv
from ivjax._src.contractor import contractor, separator
from ivjax._src.rounding import TINY, sanitize_hi, sanitize_lo

I = iv.Interval
ULP = 2.0**-52


def box(lo, hi):
    return I(np.asarray(lo, float), np.asarray(hi, float))


def assert_bounds(result, lo, hi, rel=4 * ULP, abs_=0.0):
    """``result`` encloses ``[lo, hi]`` and is at most a few ulps wider."""
    rlo, rhi, lo, hi = (np.asarray(v, float) for v in (result.lo, result.hi, lo, hi))
    assert np.all(rlo <= lo) and np.all(rhi >= hi), (rlo, rhi, lo, hi)
    tol = rel * np.maximum(np.abs(lo), np.abs(hi)) + abs_
    assert np.all(lo - rlo <= tol) and np.all(rhi - hi <= tol), (rlo - lo, rhi - hi)


def assert_empty(result):
    assert np.all(np.asarray(iv.is_empty(result))), result


def annulus(x):
    return x[0] ** 2 + x[1] ** 2


# --- exact results --------------------------------------------------------------------


def test_a_sum_fixed_at_three_contracts_the_square_to_its_diagonal_part():
    C = contractor(lambda x: x[0] + x[1], I(3.0, 3.0))
    assert_bounds(C(box([0, 0], [2, 2])), [1, 1], [2, 2], rel=0.0)  # exact: the sums are proved exact


@pytest.fixture(scope="module")
def square_in():
    """``x² ∈ Y`` for a batch of boxes, each with its ``Y`` (an input of the one program)."""
    return jax.jit(jax.vmap(lambda b, ylo, yhi: contractor(lambda x: x[0] ** 2, I._raw(ylo, yhi))(b)))


def test_a_square_keeps_both_roots_and_one_on_the_positive_side(square_in):
    y = (np.array([4.0, 4.0]), np.array([9.0, 9.0]))
    r = square_in(box([[-10], [0]], [[10], [10]]), *y)
    assert_bounds(r[0], [-3], [3])
    assert_bounds(r[1], [2], [3])


def test_an_impossible_square_empties_the_box(square_in):
    assert_empty(square_in(box([[-10]], [[10]]), np.array([-2.0]), np.array([-1.0])))


def test_the_exponential_is_inverted_up_to_rounding():
    C = contractor(lambda x: jnp.exp(x[0]), I(1.0, np.e))
    assert_bounds(C(box([-10], [10])), [0], [1], rel=16 * ULP, abs_=16 * ULP)


# --- the annulus, shapes, transformations -----------------------------------------------------

SQRT2 = np.sqrt(2.0)
ANNULUS_BOXES = box(
    [[-2, -2], [0.1, 0.1], [-np.inf, 0.5], [1.0, 0.5], [0.1, 0.1]],
    [[2, 2], [0.2, 0.2], [np.inf, 0.6], [1.0, 0.5], [0.1, 0.1]],
)


@pytest.fixture(scope="module")
def annulus_separated():
    return separator(annulus, I(1.0, 2.0))(ANNULUS_BOXES)


def test_the_annulus_contracts_its_square_to_the_outer_circle(annulus_separated):
    inside, outside = annulus_separated
    assert_bounds(inside[0], [-SQRT2, -SQRT2], [SQRT2, SQRT2])
    assert np.array_equal(outside[0].lo, ANNULUS_BOXES[0].lo)  # corners and centre lie outside


def test_a_box_inside_the_unit_disc_is_emptied_by_the_annulus(annulus_separated):
    inside, outside = annulus_separated
    assert_empty(inside[1])
    assert np.array_equal(outside[1].lo, ANNULUS_BOXES[1].lo) and np.array_equal(outside[1].hi, ANNULUS_BOXES[1].hi)


def test_an_infinite_bound_is_contracted_to_a_finite_one(annulus_separated):
    # y in [0.5, 0.6]: x² in [2 - 0.36, 2 - 0.25] up to the corners, |x| <= sqrt(1.75)
    inside, _ = annulus_separated
    assert_bounds(inside[2], [-np.sqrt(1.75), 0.5], [np.sqrt(1.75), 0.6])


def test_degenerate_boxes_are_kept_or_emptied(annulus_separated):
    inside, outside = annulus_separated
    assert np.array_equal(inside[3].lo, [1.0, 0.5]) and np.array_equal(inside[3].hi, [1.0, 0.5])
    assert_empty(outside[3])  # 1.25 lies in [1, 2]: the point is proved inside
    assert_empty(inside[4])
    assert np.array_equal(outside[4].lo, [0.1, 0.1])


def test_jit_and_vmap_give_the_eager_batch_results(annulus_separated):
    S = separator(annulus, I(1.0, 2.0))
    batched = jax.jit(jax.vmap(S))(ANNULUS_BOXES)  # traced boxes, mapped one by one
    for mapped, eager in zip(batched, annulus_separated):
        assert np.array_equal(mapped.lo, eager.lo) and np.array_equal(mapped.hi, eager.hi)


def test_a_primitive_without_a_backward_rule_contracts_nothing_but_stays_sound():
    C = contractor(lambda x: jnp.floor(x[0]) + x[1], I(0.5, 0.7))
    r = C(box([0, 0], [3, 1]))
    assert np.array_equal(r.lo, [0, 0]) and r.hi[0] == 3 and 0.7 <= r.hi[1] <= 0.7 + 4 * ULP
    assert iv.contains(r, np.array([0.5, 0.6])).all()  # floor(0.5) + 0.6 = 0.6: a solution, kept


# --- soundness fuzz: each backward rule on its own ---------------------------------------------

# (name, the primitive's function, its numpy reference, the kinds of its operands: an
# interval "iv" or a point "pt"); every rule of contractor.py but the structural ones,
# which the contractor-level fuzz below goes through
RULE_CASES = [
    ("add", lambda x, y: x + y, np.add, ("iv", "iv")),
    ("sub", lambda x, y: x - y, np.subtract, ("iv", "iv")),
    ("mul", lambda x, y: x * y, np.multiply, ("iv", "iv")),
    ("mul by a point", lambda x, c: x * c, np.multiply, ("iv", "pt")),
    ("div", lambda x, y: x / y, np.divide, ("iv", "iv")),
    ("div of a point", lambda c, y: c / y, np.divide, ("pt", "iv")),
    ("neg", lambda x: -x, np.negative, ("iv",)),
    ("square by mul", lambda x: x * x, np.square, ("iv",)),
    ("integer_pow 2", lambda x: x**2, np.square, ("iv",)),
    ("integer_pow 3", lambda x: x**3, lambda x: x**3, ("iv",)),
    ("integer_pow -2", lambda x: x**-2, lambda x: x**-2.0, ("iv",)),
    ("integer_pow 4", lambda x: x**4, lambda x: x**4, ("iv",)),
    ("square", jnp.square, np.square, ("iv",)),
    ("sqrt", jnp.sqrt, np.sqrt, ("iv",)),
    ("rsqrt", lax.rsqrt, lambda x: 1 / np.sqrt(x), ("iv",)),
    ("pow 2.5", lambda x: x**2.5, lambda x: x**2.5, ("iv",)),
    ("pow of a point base", lambda x: 2.0**x, lambda x: 2.0**x, ("iv",)),
    ("exp", jnp.exp, np.exp, ("iv",)),
    ("expm1", jnp.expm1, np.expm1, ("iv",)),
    ("log", jnp.log, np.log, ("iv",)),
    ("log1p", jnp.log1p, np.log1p, ("iv",)),
    ("sin", jnp.sin, np.sin, ("iv",)),
    ("cos", jnp.cos, np.cos, ("iv",)),
    ("tan", jnp.tan, np.tan, ("iv",)),
    ("atan", jnp.arctan, np.arctan, ("iv",)),
    ("tanh", jnp.tanh, np.tanh, ("iv",)),
    ("logistic", jax.nn.sigmoid, lambda x: 1 / (1 + np.exp(-x)), ("iv",)),
    ("abs", jnp.abs, np.abs, ("iv",)),
    ("max", lax.max, np.maximum, ("iv", "iv")),
    ("max with a point", lax.max, np.maximum, ("iv", "pt")),
    ("min", lax.min, np.minimum, ("iv", "iv")),
    ("clamp", lambda x: lax.clamp(-0.5, x, 0.5), lambda x: np.clip(x, -0.5, 0.5), ("iv",)),
]


def _random_operands(kinds, rng, rows, points):
    """Per operand, random intervals (centres in [-3, 3], widths 1e-3 to 3, one in ten of
    them degenerate, one in ten unbounded on one side) or points (one in ten of them 0), and
    sample points of each (within 10 of the centre on an unbounded side)."""
    bounds, samples = [], []
    for kind in kinds:
        if kind == "iv":
            centre = rng.uniform(-3, 3, rows)
            width = np.where(rng.uniform(size=rows) < 0.1, 0.0, 10.0 ** rng.uniform(-3, 0.5, rows))
            lo, hi = centre - width / 2, centre + width / 2
            side = rng.uniform(size=rows)
            lo, hi = np.where(side < 0.05, -np.inf, lo), np.where(side > 0.95, np.inf, hi)
            s_lo, s_hi = np.maximum(lo, centre - 10), np.minimum(hi, centre + 10)
            at = s_lo[:, None] + rng.uniform(0, 1, (rows, points)) * (s_hi - s_lo)[:, None]
            at[:, 0], at[:, 1] = s_lo, s_hi
            bounds.append((lo, hi))
        else:
            value = np.where(rng.uniform(size=rows) < 0.1, 0.0, rng.uniform(-3, 3, rows))
            value = np.where(np.abs(value) < TINY, 0.0, value)  # XLA reads a subnormal as 0
            at = np.repeat(value[:, None], points, axis=1)
            bounds.append(value)
        samples.append(at)
    return bounds, samples


def _row(operand, r):
    """Row ``r`` of an operand: ``(lo, hi)`` of an interval, the value of a point."""
    return (operand[0][r], operand[1][r]) if isinstance(operand, tuple) else operand[r]


def _spread(images):
    """Per row, the range of the real (finite) images; 1 where there is none."""
    finite = np.isfinite(images)
    top = np.max(np.where(finite, images, -np.inf), axis=1)
    bottom = np.min(np.where(finite, images, np.inf), axis=1)
    return np.where(finite.any(axis=1), top - bottom, 1.0)


def _random_targets(images, rng):
    """Output enclosures around the image of a random sample point (one in five a
    half-line), or anywhere where no image is real."""
    rows, points = images.shape
    spread = _spread(images)
    anchor = images[np.arange(rows), rng.integers(0, points, rows)]
    anchor = np.where(np.isfinite(anchor), anchor, rng.uniform(-3, 3, rows))
    radius = rng.uniform(0, 0.5, rows) * spread
    kind = rng.uniform(size=rows)
    lo = np.where(kind < 0.1, -np.inf, anchor - radius)
    hi = np.where((kind >= 0.1) & (kind < 0.2), np.inf, anchor + radius)
    return sanitize_lo(lo), sanitize_hi(hi)


RULE_ROWS, RULE_POINTS, RULE_SEED = 64, 48, 0  # enclosures per rule, sample points of each, seed

# the rules whose arithmetic follows the mode run in both (the others use the same
# operations in every mode)
MODE_CASES = [(*case, "fast") for case in RULE_CASES] + [
    (*case, "tight") for case in RULE_CASES if case[0] in ("add", "sub", "mul", "div")
]


@pytest.mark.parametrize("name, fn, reference, kinds, mode", MODE_CASES, ids=[f"{c[0]} {c[4]}" for c in MODE_CASES])
def test_a_backward_rule_never_removes_an_input_whose_image_is_kept(name, fn, reference, kinds, mode):
    rng = np.random.default_rng(RULE_SEED + [c[0] for c in RULE_CASES].index(name))
    rows, points = RULE_ROWS, RULE_POINTS
    bounds, samples = _random_operands(kinds, rng, rows, points)
    with np.errstate(all="ignore"):
        images = reference(*samples)
    z_lo, z_hi = _random_targets(images, rng)
    closed = jax.make_jaxpr(fn)(*(jax.ShapeDtypeStruct((rows,), jnp.float64) for _ in kinds))
    (eqn,) = closed.jaxpr.eqns
    rule = iv.rules.entry(eqn.primitive).backward
    assert rule is not None, eqn.primitive

    @functools.partial(jax.jit, compiler_options=iv.compiler_options(rows))
    def contract(operands, z_lo, z_hi):
        values = dict(zip(closed.jaxpr.invars, (I._raw(*o) if k == "iv" else o for o, k in zip(operands, kinds))))
        invals = [v.val if isinstance(v, jax.extend.core.Literal) else values[v] for v in eqn.invars]
        out = rule(eqn, invals, [I._raw(z_lo, z_hi)], iv.rules.Arithmetic(mode))
        return [None if r is None else iv.intersect(r, v) for r, v in zip(out, invals)]

    # as an Interval holds them: subnormal bounds rounded out (XLA CPU reads them as 0)
    operands = [(sanitize_lo(b[0]), sanitize_hi(b[1])) if k == "iv" else b for b, k in zip(bounds, kinds)]
    contracted = contract(operands, z_lo, z_hi)
    margin = 1e-7 * (1 + np.abs(images))
    kept_image = np.isfinite(images) & (images > z_lo[:, None] + margin) & (images < z_hi[:, None] - margin)
    assert kept_image.any()
    shrunk = np.zeros(rows, bool)
    for var, result in zip(eqn.invars, contracted):
        if result is None or var not in closed.jaxpr.invars or kinds[closed.jaxpr.invars.index(var)] != "iv":
            continue
        at = samples[closed.jaxpr.invars.index(var)]
        rlo, rhi = np.asarray(result.lo), np.asarray(result.hi)
        lost = np.argwhere(kept_image & ~((rlo[:, None] <= at) & (at <= rhi[:, None])))
        where = [(name, [_row(b, r) for b in bounds], (z_lo[r], z_hi[r]), at[r, p]) for r, p in lost[:3]]
        assert not len(lost), where
        lo, hi = bounds[closed.jaxpr.invars.index(var)]
        shrunk |= (rlo > lo) | (rhi < hi)
    assert shrunk.mean() > 0.1, shrunk.mean()  # not vacuous


# --- soundness fuzz: compositions, through the contractor --------------------------------------

A = np.array([[1.0, -2.0, 0.5], [0.3, 0.0, -1.0]])


def _dynamic_pair(x, xp):
    if xp is jnp:
        return lax.dynamic_slice(x, (jnp.int32(1),), (2,))
    return x[..., 1:3]


def _linear_and_structural(x, xp):
    x0 = x[..., 0]
    column = xp.reshape(x, x.shape[:-1] + (3, 1))
    return [
        xp.einsum("ij,...j->...i", A, x)[..., 0],  # a point matrix times a box
        xp.einsum("...i,...i->...", x, x[..., ::-1]),  # a box times a box (and a reversal)
        xp.sum(x[..., np.array([2, 0])], axis=-1),  # gather
        xp.sum(_dynamic_pair(x, xp), axis=-1),
        xp.sum(xp.concatenate([x[..., :1], x[..., 2:]], axis=-1), axis=-1),
        xp.swapaxes(column, -1, -2)[..., 0, 1] - x0,  # reshape, transpose
    ]


def _nonsmooth(x, xp):
    x0, x1, x2 = x[..., 0], x[..., 1], x[..., 2]
    return [
        xp.abs(x0),
        xp.maximum(x0, x1),
        xp.minimum(x0, 0.5 * x1),
        xp.where(x0 > x1, x0, 2.0 * x1),
        xp.clip(x0, -0.5, 0.5) + x1,
        xp.abs(x0 - x1) + xp.maximum(x2, 0.0),
        xp.floor(x0) + x1,
        xp.max(x, axis=-1),
        xp.where(x0 > 0, x1, -x1) * x2,
    ]


def _sample_problem(groups, rng, boxes=96, points=48):
    """Random boxes in R^3, and for each a constraint on one component of ``f``: ``Y`` around
    the value at a random point of the box (a half-line for one box in five), the other
    components free. Returns the boxes, the ``Y`` rows, the points, their images and the
    constrained component of each box."""
    center = rng.uniform(-3, 3, (boxes, 3))
    width = 10.0 ** rng.uniform(-3, 0.5, (boxes, 3))
    lo, hi = center - width / 2, center + width / 2
    pts = lo[:, None] + rng.uniform(0, 1, (boxes, points, 3)) * (hi - lo)[:, None]
    pts[:, 0], pts[:, 1] = lo, hi  # two corners
    with np.errstate(all="ignore"):
        images = np.stack(groups(pts, np), axis=-1)  # (boxes, points, m)
    m = images.shape[-1]
    j = rng.integers(0, m, boxes)
    fj = images[np.arange(boxes), :, j]
    anchor = fj[np.arange(boxes), rng.integers(2, points, boxes)]
    radius = rng.uniform(0, 0.5, boxes) * _spread(fj)
    anchor = np.where(np.isfinite(anchor), anchor, 0.0)
    ylo, yhi = np.full((boxes, m), -np.inf), np.full((boxes, m), np.inf)
    ylo[np.arange(boxes), j] = anchor - radius
    yhi[np.arange(boxes), j] = np.where(rng.uniform(size=boxes) < 0.2, np.inf, anchor + radius)
    return lo, hi, ylo, yhi, pts, images, j


def _one_constraint(x, xp):
    x0, x1, x2 = x[..., 0], x[..., 1], x[..., 2]
    return [xp.abs(x0) * x1 + xp.exp(x2 / 4) - xp.maximum(x0, x2)]


def _check_separation(groups, tight, seed, sweeps=8):
    rng = np.random.default_rng(seed)
    lo, hi, ylo, yhi, pts, images, j = _sample_problem(groups, rng)

    def f(x):
        return jnp.stack(groups(x, jnp))

    def separate(blo, bhi, ylo, yhi):
        return separator(f, I._raw(ylo, yhi), tight=tight, sweeps=sweeps)(I._raw(blo, bhi))

    # XLA CPU's classic emitters, as ivjax's own kernels of small batches use: they compile
    # these programs in two thirds of the time
    kernel = jax.jit(jax.vmap(separate), compiler_options=iv.compiler_options(len(lo)))
    inside, outside = kernel(lo, hi, ylo, yhi)
    n_boxes = len(lo)
    rows = np.arange(n_boxes)
    fj = images[rows, :, j]
    defined = np.all(np.isfinite(images), axis=-1)  # f is considered where it is real
    margin = 1e-7 * (1 + np.abs(fj))
    y_lo, y_hi = ylo[rows, j][:, None], yhi[rows, j][:, None]
    strictly_in = defined & (fj > y_lo + margin) & (fj < y_hi - margin)
    strictly_out = defined & ((fj < y_lo - margin) | (fj > y_hi + margin))
    for result, wanted, what in ((inside, strictly_in, "f(x) in Y"), (outside, strictly_out, "f(x) not in Y")):
        rlo, rhi = np.asarray(result.lo), np.asarray(result.hi)
        empty = np.any(rlo > rhi, axis=1)
        assert np.all(empty == np.all(rlo > rhi, axis=1)), "an empty box must be empty in every component"
        assert np.all(empty[:, None] | ((rlo >= lo) & (rhi <= hi))), "the result must lie in the box"
        kept = np.all((pts >= rlo[:, None]) & (pts <= rhi[:, None]), axis=-1)
        lost = np.argwhere(wanted & ~kept)
        assert not len(lost), [
            (what, int(j[b]), lo[b], hi[b], (y_lo[b, 0], y_hi[b, 0]), pts[b, p], (rlo[b], rhi[b])) for b, p in lost[:3]
        ]
    # not vacuous: the constraints contract most components' boxes somewhere
    rlo, rhi = np.asarray(inside.lo), np.asarray(inside.hi)
    shrunk = np.any((rlo > lo) | (rhi < hi), axis=1)
    assert np.mean(shrunk) > 0.5, np.mean(shrunk)


@pytest.mark.parametrize(
    "groups, seed, sweeps",
    [(_linear_and_structural, 1, 8), (_nonsmooth, 2, 8), (_nonsmooth, 3, 1), (_one_constraint, 4, 1)],
    ids=["linear and structural", "non-smooth", "non-smooth, one sweep", "one constraint, one sweep"],
)
def test_no_solution_is_ever_removed_by_a_contractor_or_its_complement(groups, seed, sweeps):
    # FAST arithmetic, the smaller programs: TIGHT is the exact tests' and the rule fuzz's.
    # One sweep has its own program (the forward pass shared by the targets, unrolled for
    # one constraint's three, vmapped for more)
    _check_separation(groups, tight=False, seed=seed, sweeps=sweeps)


def test_errors_say_what_to_do():
    square = box([0.0], [1.0])
    with pytest.raises(ValueError, match="sweeps must be a positive integer"):
        contractor(lambda x: x, I(0.0, 1.0), sweeps=0)
    with pytest.raises(ValueError, match="tol must be a number in"):
        contractor(lambda x: x, I(0.0, 1.0), tol=1.5)
    with pytest.raises(TypeError, match="outside must be True or False"):
        contractor(lambda x: x, I(0.0, 1.0), outside="yes")
    with pytest.raises(TypeError, match="f must return one float array"):
        contractor(lambda x: (x, x), I(0.0, 1.0))(square)
    with pytest.raises(ValueError, match="does not broadcast to f's output shape"):
        contractor(lambda x: x[0], I(np.zeros(2), np.ones(2)))(square)
    no_rule = jax.extend.core.Primitive("ivjax_test_without_interval_rule")
    no_rule.def_impl(lambda x: x)
    no_rule.def_abstract_eval(lambda x: x)
    with pytest.raises(iv.LiftError, match="ivjax_test_without_interval_rule"):
        contractor(no_rule.bind, I(0.0, 1.0))(square)
