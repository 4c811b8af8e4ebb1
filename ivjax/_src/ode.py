r"""Validated integration of ``x' = f(x, *args)`` by interval Taylor series (chapter III).

One step from ``t_j`` to ``t_j + h`` with order ``k`` (DESIGN §5):

1. **A priori enclosure** ``[x~] ⊇ x([t_j, t_j + h])`` for every start in
   ``[x_j]``: the Picard–Lindelöf operator test
   ``[x_j] + [0, h] f([x~]) ⊆ [x~]`` (the report's ``h f([x~])`` is wrong:
   for ``x' = 1``, ``x_j = 0``, ``h = 1`` it accepts ``[1, 1]``), iterated a
   bounded number of times from ``[x_j] + [0,h] f([x_j])`` with relative and
   absolute inflation. On failure the step is halved (never past the next
   output time); below ``min_step`` integration of that box stops with a
   failure status and :func:`integrate` raises :class:`EnclosureError`
   saying when, for which box and why.
2. **Point part and remainder**:
   ``[v] = x̂ + Σ_{1<=i<k} h^i x[i](x̂) + h^k x[k]([x~])`` with ``x̂ = mid([x_j])``
   (coefficients at the degenerate box, so rounding is enclosed).
3. **Mean-value (direct) step** (Alg. III.2): ``[S] = I + Σ_{1<=i<k} h^i J(x[i], [x_j])``,
   ``[x_{j+1}] = [v] + [S]([x_j] - x̂)``; the Jacobians ``J = ∂x[i]/∂x(0)`` over
   ``[x_j]`` are forward-mode tangents through the series interpreter
   (:func:`ivjax.taylor.taylor_coefficients` with ``jacobians=True``).
4. **Lohner step** (Alg. III.3): the set is ``x̂_j + A_j [r_j]``;
   ``[x_{j+1}] = [v] + ([S] A_j)[r_j]``, ``x̂_{j+1} = mid([v])``,
   ``A_{j+1} = mid([S] A_j)`` (``"parallelepiped"``) or the Q factor of it
   with columns sorted by length (``"qr"``, Lohner's choice), and
   ``[r_{j+1}] = ([B][S]A_j)[r_j] + [B]([v] - x̂_{j+1})`` with ``[B]`` a
   verified enclosure of ``A_{j+1}^{-1}`` (:func:`ivjax.linalg.verified_inverse`).
5. **Doubleton** (``"doubleton"``, the C⁰ Lohner set of CAPD): the set is
   ``x̂_j + C_j [r_0] + B_j [r_j]`` where the initial box ``[r_0]`` is never
   re-wrapped: ``C_{j+1} = mid([S] C_j)`` carries it exactly (its hull is the
   hull of a parallelepiped, computed without loss) and ``([S] C_j - C_{j+1})[r_0]``
   joins the local errors, which live in a QR-controlled ``B_j [r_j]``. On small
   boxes this follows the true hull closely for long times.
6. **Naive box method** (``"box"``): ``Σ_{i<k} h^i x[i]([x_j]) + h^k x[k]([x~])``
   on boxes only: it shows the wrapping effect of §III.3.2.

Structure. :class:`IntegratorConfig` is a frozen, validated, hashable set of
options (also the compile-cache key). :func:`integrate_boxes` is the pure,
batched core: a leading batch axis of boxes, usable under ``jit``, ``vmap``
and sharding, with a status per box instead of exceptions (time grids are
checked there too, so a traced ``t`` that is not strictly monotone gives
``INVALID_TIME_GRID``, never a silent answer). :func:`integrate` is the host
wrapper: it normalises the arguments, caches one compiled kernel per
configuration and raises on failures.

Uncertain parameters (an :class:`Interval` ``p``) enter as extra states with
``p' = 0`` (Remark III.2); point parameters and per-interval inputs ``u`` as
exact constants. Decreasing ``t`` integrates ``s = -t`` with right-hand side
``-f``: the sign is a runtime value, so the same kernel runs both directions.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np

from . import elementary as el
from . import interval as ivm
from .arguments import check_flag, check_input_rows, check_integration, output_times
from .cache import SMALL_BATCH, at_top_level, compile_log, compiler_options, kernel_cache
from .interval import Interval, as_interval, entire, hull, mid, subset
from .lift import lift
from .linalg import householder_q, inverse_product, matmul_bulk, matvec_bulk, verified_inverse_parts
from .loops import batched_fori_loop, batched_scan, batched_while_loop, read_row
from .rounding import select
from .taylor import coefficients_with_jacobians_and_values, extend_parameters, taylor_coefficients

__all__ = [
    "integrate",
    "integrate_boxes",
    "IntegratorConfig",
    "ODEResult",
    "EnclosureError",
    # the report's algorithms as building blocks (Alg. III.1-III.3 and the doubleton);
    # the box step, the high-order test and the shared Taylor parts are internals
    "a_priori_enclosure",
    "mean_value_step",
    "lohner_step",
    "doubleton_step",
    "OK",
    "ENCLOSURE_FAILED",
    "INVALID_TIME_GRID",
    "INCONSISTENT",
    "SUBSTEPS_EXHAUSTED",
    "STATUS_MESSAGES",
    "METHODS",
]

# The one status vocabulary of the integrators and the estimators (``ivjax.STATUS_MESSAGES``).
# INCONSISTENT is the estimators' (an empty intersection of valid enclosures); it is
# defined here so that every code has one home and one message.
OK, ENCLOSURE_FAILED, INVALID_TIME_GRID, INCONSISTENT, SUBSTEPS_EXHAUSTED = 0, 1, 2, 3, 4
STATUS_MESSAGES = {
    OK: "ok",
    ENCLOSURE_FAILED: "no a priori enclosure could be proved above min_step (the step was halved below it)",
    INVALID_TIME_GRID: "the time grid is not finite and strictly monotone",
    INCONSISTENT: "the data are inconsistent with the model (empty intersection of valid enclosures): no "
    "trajectory from the initial box explains the measurements up to this time",
    SUBSTEPS_EXHAUSTED: "max_substeps sub-steps were not enough to cross the output interval (the steps shrink "
    "towards a blow-up or in a stiff transient; else raise max_substeps, or give more output times)",
}


def failed(status):
    """Whether an integrator status says the enclosure could not be proved (either cause)."""
    return (status == ENCLOSURE_FAILED) | (status == SUBSTEPS_EXHAUSTED)


METHODS = ("doubleton", "hybrid", "qr", "parallelepiped", "mean_value", "box")


from .errors import EnclosureError  # noqa: E402  (re-exported here, where it is raised)


@dataclass(frozen=True)
class IntegratorConfig:
    """Options of the validated integrator, checked once (hashable: the compile-cache key).

    Attributes:
        order: Taylor order ``k >= 1``.
        method: one of :data:`METHODS` (see the module doc).
        enclosure: ``"first_order"`` (``[x] + [0,h] f([x~]) ⊆ [x~]``) or
            ``"taylor"`` (high-order test: longer steps, more work per try).
        min_step: below this step without an a priori enclosure, fail.
        max_substeps: sub-steps (tries included) allowed inside one output interval.
        iterations: inflation iterations of the a priori enclosure test.
        remainder_tol: step-size control: a step whose Lagrange remainder is wider
            than ``remainder_tol`` times the new box is retried with half the step,
            at most ``accuracy_halvings`` times per output interval (``inf``: never).
        accuracy_halvings: the most halvings the step control may make (the
            shortest step it asks for is ``dt / 2**accuracy_halvings``).
        unroll: unroll the Taylor interpreter's orders (each order's Cauchy sums
            over the coefficients it reads: about half the arithmetic at order 8, a
            program about ``order`` times larger), with each bulk sum of the step as
            one reduction (:func:`ivjax._src.interval.interval_sum_bulk`). ``None``
            (default): unrolled for batches of more than 128 boxes per device (as for
            the XLA options of :func:`ivjax.compiler_options`), where the run time is
            worth a longer compile (it runs large batches about twice as fast and takes
            about twice as long to trace and compile; measurements in docs/HISTORY.md,
            "Measurements moved from docstrings"); the loop at and below it (single
            boxes, the estimators' 64-box chunks), where the compile is most of a call. The
            enclosures differ by the rounding of sums with fewer zero terms (the unrolled
            coefficients are no wider).
    """

    order: int = 8
    method: str = "doubleton"
    enclosure: str = "first_order"
    min_step: float = 1e-8
    max_substeps: int = 64
    iterations: int = 8
    remainder_tol: float = 1e-3
    accuracy_halvings: int = 3
    unroll: bool | None = None

    def __post_init__(self):
        def check(ok, msg):
            if not ok:
                raise ValueError(f"ivjax.IntegratorConfig: {msg}")

        check(
            isinstance(self.order, (int, np.integer)) and not isinstance(self.order, bool) and self.order >= 1,
            f"order must be an integer >= 1, got {self.order!r}",
        )
        check(self.method in METHODS, f"method must be one of {METHODS}, got {self.method!r}")
        check(
            self.enclosure in ("first_order", "taylor"),
            f"enclosure must be 'first_order' or 'taylor', got {self.enclosure!r}",
        )

        def number(v):  # a Python or NumPy real scalar (the configuration is static: no JAX arrays)
            return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))

        check(
            number(self.min_step) and np.isfinite(self.min_step) and self.min_step > 0,
            f"min_step must be a finite Python or NumPy number > 0, got {self.min_step!r}",
        )
        check(
            number(self.remainder_tol) and self.remainder_tol > 0,
            "remainder_tol must be a Python or NumPy number > 0 (inf disables the step control), "
            f"got {self.remainder_tol!r}",
        )
        for name in ("max_substeps", "iterations", "accuracy_halvings"):
            v = getattr(self, name)
            check(
                isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1,
                f"{name} must be an integer >= 1, got {v!r}",
            )
        check(
            self.unroll is None or isinstance(self.unroll, (bool, np.bool_)),
            f"unroll must be True, False or None (by batch size), got {self.unroll!r}",
        )
        object.__setattr__(self, "unroll", None if self.unroll is None else bool(self.unroll))
        object.__setattr__(self, "order", int(self.order))
        object.__setattr__(self, "min_step", float(self.min_step))
        object.__setattr__(self, "max_substeps", int(self.max_substeps))
        object.__setattr__(self, "iterations", int(self.iterations))
        object.__setattr__(self, "remainder_tol", float(self.remainder_tol))
        object.__setattr__(self, "accuracy_halvings", int(self.accuracy_halvings))


def _zero_to(h):
    """The interval ``[0, h]`` (``h >= 0``)."""
    return Interval._raw(jnp.zeros_like(h), h)


def a_priori_enclosure(
    F: Callable, x: Interval, h, *, iterations: int = 8, rel: float = 0.1, abs_: float = 1e-9, operator: bool = False
):
    """A box ``[x~]`` containing every solution from ``[x]`` over ``[0, h]``, and success flag.

    ``F`` is an inclusion function of ``f`` (box -> box); the test is
    ``[x] + [0, h] F([x~]) ⊆ [x~]``. With ``operator=True``, ``F`` is the
    whole operator (``[x~] -> enclosure``), as in :func:`high_order_enclosure`.
    Returns ``(enclosure, ok)``; ``ok`` false means no enclosure was proved.
    """
    t = _zero_to(h)
    apply = F if operator else (lambda b: ivm.add_fast(x, ivm.mul_fast(t, F(b))))

    def inflate(b):
        w = b.hi - b.lo
        d = rel * w + abs_ + rel * 1e-3 * jnp.maximum(jnp.abs(b.lo), jnp.abs(b.hi))
        return Interval._raw(b.lo - d, b.hi + d)

    def body(carry):
        k, cand, _, _ = carry
        # round 0 applies the operator to [x] itself (the first candidate, which contains
        # [x]: its hull with [x] is itself) and proves nothing: one copy of the operator
        # in the program instead of two, which is most of the test's compile time
        trial = ivm.where(k == 0, cand, inflate(cand))
        img = apply(trial)
        ok = (k > 0) & jnp.all(subset(img, trial)) & jnp.all(jnp.isfinite(img.lo) & jnp.isfinite(img.hi))
        return k + 1, hull(img, cand), ok, img

    # stop at the first proved enclosure (under vmap: once every box has one)
    init = (0, x, jnp.array(False), x)
    _, _, found, enc = batched_while_loop(lambda c: (c[0] <= iterations) & ~c[2], body, init, like=x.lo)
    return enc, found


def high_order_enclosure(
    f: Callable,
    x: Interval,
    h,
    order: int,
    args,
    *,
    iterations: int = 8,
    rel: float = 0.1,
    abs_: float = 1e-9,
    unroll: bool = False,
):
    """The high-order a priori test (DESIGN §5):
    ``[x_j] + Σ_{1<=i<k} [0,h]^i x[i]([x_j]) + [0,h]^k x[k]([x~]) ⊆ [x~]``.

    It proves an enclosure for much longer steps than the first-order test
    (the unknown enters only through the ``k``-th coefficient). Returns
    ``(enclosure, ok)`` like :func:`a_priori_enclosure`. ``unroll``: as for
    :func:`ivjax.taylor.taylor_coefficients`.
    """
    t = _zero_to(h)
    c = taylor_coefficients(f, x, order - 1, *args, unroll=unroll)
    poly = _poly_in_h(c, t, order - 1)  # Σ_{i<k} [0,h]^i x[i]([x_j]), includes [x_j]
    tk = el.pown(t, order)

    def op(b):
        return ivm.add_fast(poly, ivm.mul_fast(tk, taylor_coefficients(f, b, order, *args, unroll=unroll)[order]))

    return a_priori_enclosure(op, x, h, iterations=iterations, rel=rel, abs_=abs_, operator=True)


def _poly_in_h(coeffs: Interval, h, upto: int) -> Interval:
    """``Σ_{i<=upto} h^i c_i`` by Horner in interval arithmetic (rows of ``coeffs``), for a
    step ``h`` (a point: two products per term) or an interval of times ``[0, h]``.

    A loop, not unrolled: one copy of the multiply-add in the program instead of
    ``upto`` (the Jacobian's is an ``n × n`` interval product per order). The bulk
    kernels: a non-finite coefficient gives a non-finite result, which the step and the
    a priori test reject."""

    def times_h(acc):
        return ivm.mul_bulk(h, acc) if isinstance(h, Interval) else ivm.scale_bulk(acc, h)

    def body(j, acc):
        i = upto - 1 - j
        c = Interval._raw(read_row(coeffs.lo, i), read_row(coeffs.hi, i))
        return ivm.add_bulk(c, times_h(acc))

    acc0 = Interval._raw(coeffs.lo[upto], coeffs.hi[upto])
    return batched_fori_loop(0, upto, body, acc0, like=coeffs.lo)


def _coefficients_pair(f, a: Interval, b: Interval, order: int, args, unroll: bool = False):
    """Taylor coefficients ``0..order`` over two boxes in one (vmapped) interpreter run:
    one program instead of two, which matters for compile time."""
    both = Interval._raw(jnp.stack([a.lo, b.lo]), jnp.stack([a.hi, b.hi]))
    c = jax.vmap(lambda z: taylor_coefficients(f, z, order, *args, unroll=unroll))(both)
    return c[0], c[1]


def taylor_step_parts(f: Callable, x: Interval, enc: Interval, h, order: int, args, center=None, unroll: bool = False):
    """``([v], [S], x̂, [rem])`` of one step (see module doc; ``[rem] = h^k x[k]([x~])``
    is the Lagrange remainder); ``center`` (default ``mid([x])``) must lie in ``[x]``.
    ``unroll`` (every step function): the Taylor interpreter's orders unrolled
    (:func:`ivjax.taylor.taylor_coefficients`; :class:`IntegratorConfig` says when), with
    the point's and the enclosure's coefficients in a run apart from the box's Jacobian
    run; the loop computes all three in one run (one copy of the interpreter in the
    program: its compile is most of a small batch's call), its tangents one order further
    than the step reads."""
    xh = mid(x) if center is None else center
    if unroll:
        pt, re = _coefficients_pair(f, Interval._raw(xh, xh), enc, order, args, unroll)
        _, J = taylor_coefficients(f, x, order - 1, *args, jacobians=True, unroll=unroll)
    else:  # one run: the point and the enclosure in the value slots of the box's
        others = Interval._raw(jnp.stack([xh, enc.lo]), jnp.stack([xh, enc.hi]))
        _, J, both = coefficients_with_jacobians_and_values(f, x, others, order, *args)
        pt, re = both[0], both[1]
        J = Interval._raw(J.lo[:order], J.hi[:order])  # rows 0..k-1 (row k unused)
    rem = ivm.mul_fast(el.pown(as_interval(h), order), re[order])
    v = ivm.add_fast(_poly_in_h(pt, h, order - 1), rem)
    return v, _poly_in_h(J, h, order - 1), xh, rem


def box_step(f, x: Interval, enc: Interval, h, order: int, args, unroll: bool = False):
    """Naive step on boxes: Taylor polynomial over ``[x_j]`` plus remainder (wraps).
    Returns ``(box, remainder)``."""
    c, re = _coefficients_pair(f, x, enc, order, args, unroll)
    rem = ivm.mul_fast(el.pown(as_interval(h), order), re[order])
    return ivm.add_fast(_poly_in_h(c, h, order - 1), rem), rem


def mean_value_step(f, x: Interval, enc: Interval, h, order: int, args, unroll: bool = False):
    """Direct method (Alg. III.2): ``[v] + [S]([x_j] - x̂)``. Returns ``(box, remainder)``."""
    v, S, xh, rem = taylor_step_parts(f, x, enc, h, order, args, unroll=unroll)
    return ivm.add_fast(v, matvec_bulk(S, ivm.sub_fast(x, xh), unroll)), rem


def _sorted_qr(M: jnp.ndarray, r_width: jnp.ndarray) -> jnp.ndarray:
    """Q of ``M`` with columns taken longest first, the length of column ``i``
    being that of the parallelepiped's edge ``M[:, i] w([r_i])`` (Lohner's pivoting)."""
    order = jnp.argsort(-jnp.linalg.norm(M * r_width[None, :], axis=0))
    return householder_q(M[:, order])


WRAPPINGS = {"qr": ("qr",), "parallelepiped": ("parallelepiped",), "hybrid": ("qr", "parallelepiped")}


def set_inverse_parts(A: jnp.ndarray, kind: str, one_reduction: bool = False):
    """``(R, δ)``, ``|A^{-1} - R| <= δ``, for the matrix of a set wrapped by ``kind``: a QR
    wrapping's ``A`` is orthogonal, and its transpose is the approximation to verify."""
    return verified_inverse_parts(A, A.T if kind == "qr" else None, one_reduction)


def _rewrap(SA: Interval, r: Interval, vk: Interval, kind: str, one_reduction: bool = False):
    """New Lohner set ``(x̂, A, [r])`` enclosing ``[vk] + ([S]A)[r]`` (``one_reduction``:
    the products' sums as one reduction each, as the unrolled integrator's)."""
    xh_new = mid(vk)
    A_mid = mid(SA)
    A_new = A_mid if kind == "parallelepiped" else _sorted_qr(A_mid, r.hi - r.lo)
    # B = R ± δ ⊇ A_new^{-1}: its products as point products plus a radius
    R, delta = set_inverse_parts(A_new, kind, one_reduction)
    BSA = inverse_product(R, delta, SA, one_reduction)
    dr = inverse_product(R, delta, ivm.sub_fast(vk, xh_new), one_reduction)
    r_new = ivm.add_fast(matvec_bulk(BSA, r, one_reduction), dr)
    return xh_new, A_new, r_new


def lohner_step(f, state, enc: Interval, h, order: int, args, wrapping: str = "qr", unroll: bool = False):
    """Extended mean-value step (Alg. III.3).

    ``state = (reps, [x])`` where ``reps`` is a tuple of Lohner sets
    ``(x̂, A, [r])``, one per wrapping control in ``WRAPPINGS[wrapping]``
    (``"hybrid"`` carries a QR and a parallelepiped set side by side), and
    ``[x]`` the box enclosing their intersection. The Taylor parts are
    computed once, at ``c = mid([x])``: ``x(h; x̂ + A r) ∈ [v] + [S](x̂ - c) + ([S] A)[r]``
    by the mean-value theorem on ``[x]`` (which contains ``x̂ + A r``).
    Returns ``(new state, remainder)``.
    """
    reps, x = state
    v, S, c, rem = taylor_step_parts(f, x, enc, h, order, args, unroll=unroll)
    new_reps, box = [], None
    for (xh, A, r), kind in zip(reps, WRAPPINGS[wrapping]):
        vk = ivm.add_fast(v, matvec_bulk(S, ivm.sub_fast(xh, c), unroll))
        SA = matmul_bulk(S, A, unroll)
        # a set whose inverse was not proved has a non-finite [r]: it bounds nothing (the
        # bulk products would give NaN), and the other set of a hybrid still does
        bounded = jnp.all(jnp.isfinite(r.lo) & jnp.isfinite(r.hi))
        x_new = ivm.where(bounded, ivm.add_fast(vk, matvec_bulk(SA, r, unroll)), entire(r.shape))
        new_reps.append(_rewrap(SA, r, vk, kind, unroll))
        box = x_new if box is None else ivm.intersect(box, x_new)
    return (tuple(new_reps), box), rem


def doubleton_step(f, state, enc: Interval, h, order: int, args, unroll: bool = False):
    """One step of the doubleton set ``x̂ + C [r0] + B [r]`` (module doc, item 5).

    ``state = ((x̂, C, [r0], B, [r]), [x])``. With ``[v], [S]`` at ``c = mid([x])``:
    ``x(h) ∈ [q] + C' [r0] + ([S]B)[r]``, ``C' = mid([S]C)``,
    ``[q] = [v] + [S](x̂ - c) + ([S]C - C')[r0]``; then ``([S]B)[r] + [q]`` is
    re-wrapped by QR into ``x̂' + B'[r']``. The box is that direct sum.
    Returns ``(new state, remainder)``.
    """
    (xh, C, r0, Bm, r), x = state
    v, S, c, rem = taylor_step_parts(f, x, enc, h, order, args, unroll=unroll)
    SC = matmul_bulk(S, C, unroll)
    C_new = mid(SC)
    q = ivm.add_fast(
        ivm.add_fast(v, matvec_bulk(S, ivm.sub_fast(xh, c), unroll)),
        matvec_bulk(ivm.sub_bulk(SC, as_interval(C_new)), r0, unroll),
    )
    SB = matmul_bulk(S, Bm, unroll)
    box = ivm.add_fast(ivm.add_fast(q, matvec_bulk(C_new, r0, unroll)), matvec_bulk(SB, r, unroll))
    xh_new, B_new, r_new = _rewrap(SB, r, q, "qr", unroll)
    return ((xh_new, C_new, r0, B_new, r_new), box), rem


@jax.tree_util.register_pytree_node_class
@dataclass(frozen=True)
class ODEResult:
    """Result of :func:`integrate` / :func:`integrate_boxes` (a pytree).

    Attributes:
        t: output times ``(T,)``.
        boxes: enclosures of the states at ``t``, ``Interval (T, n)`` (or ``(B, T, n)``);
            the whole line ``[-inf, inf]`` from the first output a failed box did not reach.
        tube: a priori enclosures over each output interval, ``Interval (T-1, n)``
            (the whole line where not proved).
        status: ``OK`` (0), ``ENCLOSURE_FAILED`` (1: no a priori enclosure above
            ``min_step``), ``INVALID_TIME_GRID`` (2) or ``SUBSTEPS_EXHAUSTED`` (4:
            ``max_substeps`` proved steps did not reach an output time) per box
            (:data:`STATUS_MESSAGES`).
        fail_time: time at which integration of a failed box stopped (``nan`` if ok).
        steps: number of Taylor steps tried.
    """

    t: jnp.ndarray
    boxes: Interval
    tube: Interval
    status: jnp.ndarray
    fail_time: jnp.ndarray
    steps: jnp.ndarray

    def tree_flatten(self):
        return (self.t, self.boxes, self.tube, self.status, self.fail_time, self.steps), None

    def __repr__(self):
        if isinstance(self.status, jax.core.Tracer):
            return f"ODEResult(traced, boxes {self.boxes.shape})"
        st = np.atleast_1d(np.asarray(self.status))
        w = np.asarray(self.boxes.hi) - np.asarray(self.boxes.lo)
        ok = int(np.sum(st == OK))
        final = w[..., -1, :] if w.ndim >= 2 else w
        return (
            f"ODEResult({np.asarray(self.t).size} times, boxes {tuple(self.boxes.shape)}, "
            f"{ok}/{st.size} ok, max final width {np.max(final):.3g}, steps {int(np.sum(self.steps))})"
        )

    @classmethod
    def tree_unflatten(cls, aux, ch):
        return cls(*ch)


def gauss_seidel_rows(C: jnp.ndarray, a: Interval, rhs: Interval) -> Interval:
    r"""Contract ``a ∈ [a]`` by the rows of ``C a ∈ [rhs]`` (``C`` a point ``(n, m)``
    matrix): one Gauss–Seidel sweep, row ``i`` then offset ``k``,

    ``a_k ∩= ([rhs]_i - Σ_{l≠k} C_il [a]_l) / C_ik``   (where ``C_ik ≠ 0``),

    each row using the offsets the rows before it contracted. Outward rounded (the bulk
    kernels, finite operands); a NaN bound (an unbounded row) contracts nothing. Every
    ``a`` of ``[a]`` with ``C a ∈ [rhs]`` stays: the contracted box is empty only if there
    is none. This is HC4 on each linear row, accumulating along the trajectory the
    constraints the measurements put on the initial offsets (set-membership estimation)."""
    n, m = C.shape
    others = 1.0 - jnp.eye(m)

    # one row a loop iteration: the program holds one row's arithmetic, not n (compile time)
    def row_step(i, a):
        row, r = read_row(C, i), Interval._raw(read_row(rhs.lo, i), read_row(rhs.hi, i))
        rest = matvec_bulk(row[None, :] * others, a)  # Σ_{l≠k} C_il a_l, for each k
        quotient = ivm.div_bulk(ivm.sub_bulk(r, rest), Interval._raw(row, row))
        return ivm.where(row != 0.0, _meet(a, quotient), a)

    return batched_fori_loop(0, n, row_step, a, like=C)


def _meet(a: Interval, b: Interval) -> Interval:
    """``a ∩ b``, or ``a`` where ``b`` has a NaN bound (from arithmetic on an empty or
    unbounded set: then ``b`` carries no information)."""
    nan = jnp.isnan(b.lo) | jnp.isnan(b.hi)
    return ivm.intersect(a, Interval._raw(select(nan, -jnp.inf, b.lo), select(nan, jnp.inf, b.hi)))


def contract_set(method: str, state, box: Interval):
    """Contract the integrator's set ``state = (reps, [x])`` of ``method`` to a corrected
    box ``box`` of the same time: every point of the set that lies in ``box`` stays.
    Returns ``((reps', box'), gone)`` with ``box' ⊆ box`` the box met with the contracted
    set and ``gone`` whether it is proved empty (:meth:`IntegratorSet.contract` on parts).

    In the bulk kernels the verified inverses are ``R ± δ`` (:func:`inverse_product`): every
    bound they give is a bound, an infinite one on the right side, or NaN (an infinite or
    empty operand), and a NaN piece is taken as no information, so a set is never declared
    empty on arithmetic that was not done."""
    try:
        kind = SET_TYPES[method]
    except KeyError:
        raise ValueError(f"contract_set: no contraction for the set of method {method!r}") from None
    reps, box, pieces = kind.contraction(state[0], box)
    gone = jnp.any(ivm.is_empty(box))
    for piece in pieces:
        gone = gone | jnp.any(ivm.is_empty(piece))
    box = ivm.where(gone, ivm.empty(box.shape), box)
    return (reps, box), gone


class IntegratorSet:
    """The integrator's set: a frozen pytree of its representation's parts ``reps`` and the
    box ``box`` enclosing it (the interface DESIGN §5's representations share).

    One subclass per representation (:data:`SET_TYPES`, keyed by the method name), which
    defines:

    - :meth:`initial` (classmethod): the set enclosing a box;
    - :meth:`step`: one Taylor step from the set, given the step's a priori enclosure;
    - :meth:`contraction` (classmethod, on parts): ``(reps', box', pieces)``, the set met
      with a box of the same time; :meth:`contract` adds the emptiness test (the
      estimators' correction).

    :meth:`hull` and :meth:`with_box` are shared. The integrator and the estimators use
    only this interface; a new representation is one subclass."""

    method: str = ""

    def __init__(self, reps, box: Interval):
        object.__setattr__(self, "reps", reps)
        object.__setattr__(self, "box", box)

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} is frozen: use with_box or build a new set")

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        jax.tree_util.register_pytree_node(cls, lambda s: ((s.reps, s.box), None), lambda _, ch: cls(*ch))

    def __repr__(self):
        return f"{type(self).__name__}(box={self.box!r})"

    @classmethod
    def initial(cls, x0: Interval) -> IntegratorSet:
        raise NotImplementedError

    @classmethod
    def contraction(cls, reps, box: Interval):
        raise NotImplementedError

    def step(self, rhs, enc: Interval, h, order: int, args, unroll: bool) -> tuple[IntegratorSet, Interval]:
        """``(set after h, Lagrange remainder)``."""
        raise NotImplementedError

    def hull(self) -> Interval:
        return self.box

    def with_box(self, box: Interval) -> IntegratorSet:
        return type(self)(self.reps, box)

    def contract(self, box: Interval) -> tuple[IntegratorSet, jax.Array]:
        """``(set met with box, gone)``: :func:`contract_set` on this representation."""
        (reps, met), gone = contract_set(self.method, (self.reps, box), box)
        return type(self)(reps, met), gone


class BoxSet(IntegratorSet):
    """The box alone, stepped by the naive interval Taylor series (Alg. III.1; wraps)."""

    method = "box"
    _step = staticmethod(box_step)

    @classmethod
    def initial(cls, x0):
        return cls((), x0)

    @classmethod
    def contraction(cls, reps, box):
        return reps, box, ()  # no set beyond the box: nothing to contract

    def step(self, rhs, enc, h, order, args, unroll):
        box, rem = self._step(rhs, self.box, enc, h, order, args, unroll=unroll)
        return self.with_box(box), rem


class MeanValueSet(BoxSet):
    """The box alone, stepped by the mean-value form (Alg. III.2)."""

    method = "mean_value"
    _step = staticmethod(mean_value_step)


class LohnerSet(IntegratorSet):
    """Lohner sets ``x̂ + A[r]``, one per wrapping of :data:`WRAPPINGS` (Alg. III.3)."""

    @classmethod
    def initial(cls, x0):
        xh = mid(x0)
        rep = (xh, jnp.eye(x0.shape[-1]), ivm.sub_fast(x0, xh))
        return cls(tuple(rep for _ in WRAPPINGS[cls.method]), x0)

    @classmethod
    def contraction(cls, reps, box):
        """``[r] ∩= [A^{-1}]([x] - x̂)`` for each set, then the box meets the contracted set."""
        new, pieces = [], []
        for (xh, A, r), kind in zip(reps, WRAPPINGS[cls.method]):
            R, delta = set_inverse_parts(A, kind)
            centre = Interval._raw(xh, xh)
            r = _meet(r, inverse_product(R, delta, ivm.sub_bulk(box, centre)))
            box = _meet(box, ivm.add_bulk(centre, matvec_bulk(A, r)))
            new.append((xh, A, r))
            pieces.append(r)
        return tuple(new), box, tuple(pieces)

    def step(self, rhs, enc, h, order, args, unroll):
        new, rem = lohner_step(rhs, (self.reps, self.box), enc, h, order, args, wrapping=self.method, unroll=unroll)
        return type(self)(*new), rem


class QRSet(LohnerSet):
    method = "qr"


class ParallelepipedSet(LohnerSet):
    method = "parallelepiped"


class HybridSet(LohnerSet):
    method = "hybrid"


class DoubletonSet(IntegratorSet):
    """The doubleton ``x̂ + C[r0] + B[r]`` (CAPD's C⁰ doubleton)."""

    method = "doubleton"

    @classmethod
    def initial(cls, x0):
        n = x0.shape[-1]
        xh, eye = mid(x0), jnp.eye(n)
        return cls((xh, eye, ivm.sub_fast(x0, xh), eye, Interval._raw(jnp.zeros(n), jnp.zeros(n))), x0)

    @classmethod
    def contraction(cls, reps, box):
        """``x = x̂ + C a + B b`` (``a ∈ [r0]``, ``b ∈ [r]``):
        ``[r] ∩= [B^{-1}]([x] - x̂ - C[r0])``, ``[r0] ∩= [C^{-1}]([x] - x̂ - B[r])``, then
        ``[r0]`` row by row (:func:`gauss_seidel_rows`): the inverse mixes the wide rows of
        the unmeasured states into every offset, a row of a measured state alone bounds
        them (DESIGN §7: how a parameter box shrinks, ``a`` holding the initial offsets of
        the parameters)."""
        xh, C, r0, Bm, r = reps
        centre = Interval._raw(xh, xh)
        d = ivm.sub_bulk(box, centre)
        RB, dB = set_inverse_parts(Bm, "qr")  # B: QR-wrapped
        r = _meet(r, inverse_product(RB, dB, ivm.sub_bulk(d, matvec_bulk(C, r0))))
        RC, dC = verified_inverse_parts(C)
        offsets = ivm.sub_bulk(d, matvec_bulk(Bm, r))  # ∋ C a for every point of the set in box
        r0 = _meet(r0, inverse_product(RC, dC, offsets))
        r0 = gauss_seidel_rows(C, r0, offsets)
        hull_set = ivm.add_bulk(ivm.add_bulk(centre, matvec_bulk(C, r0)), matvec_bulk(Bm, r))
        return (xh, C, r0, Bm, r), _meet(box, hull_set), (r0, r)

    def step(self, rhs, enc, h, order, args, unroll):
        new, rem = doubleton_step(rhs, (self.reps, self.box), enc, h, order, args, unroll=unroll)
        return type(self)(*new), rem


#: The set representation of each integration method.
SET_TYPES = {c.method: c for c in (DoubletonSet, HybridSet, QRSet, ParallelepipedSet, MeanValueSet, BoxSet)}


def initial_set(x0: Interval, method: str) -> IntegratorSet:
    """The :class:`IntegratorSet` of ``method`` enclosing the box ``x0``."""
    return SET_TYPES[method].initial(x0)


def _advance(rhs, F, state, h, args, cfg: IntegratorConfig):
    """One Taylor step of length ``h`` from ``state``: ``(new state, [x~], proved, accurate)``.

    ``accurate`` is the step-size control: the Lagrange remainder ``h^k x[k]([x~])``
    is at most ``remainder_tol`` times the width of the new box (componentwise);
    where it is not, a shorter step gives a tighter enclosure (the remainder
    shrinks like ``h^k``, the rest like ``h``)."""
    x = state.box
    unroll = bool(cfg.unroll)  # None (not resolved for a batch: a direct caller) is the loop
    if cfg.enclosure == "taylor":
        enc, ok = high_order_enclosure(rhs, x, h, cfg.order, args, iterations=cfg.iterations, unroll=unroll)
    else:
        enc, ok = a_priori_enclosure(lambda b: F(b, *args), x, h, iterations=cfg.iterations)
    new, rem = state.step(rhs, enc, h, cfg.order, args, unroll)
    w_new = new.box.hi - new.box.lo
    accurate = jnp.all((rem.hi - rem.lo) <= cfg.remainder_tol * w_new)
    # the bulk kernels are rigorous for finite operands only: a non-finite bound anywhere
    # in the step reaches the new box (NaN and inf propagate), and such a step is not proved
    finite = jnp.all(jnp.isfinite(new.box.lo) & jnp.isfinite(new.box.hi))
    return new, enc, ok & finite, accurate


def output_interval(rhs, F, cfg: IntegratorConfig, carry, t0, dt, args):
    """Integrate one box across one output interval ``[t0, t0 + dt]`` with step halving."""
    state, status, fail_t, steps = carry
    n = state.box.shape[-1]

    def cond(c):
        st, remaining, h_try, stat, nsub, tube, _ = c
        return (remaining > 0) & (stat == OK) & (nsub < cfg.max_substeps)

    def body(c):
        st, remaining, h_try, stat, nsub, tube, ft = c
        h = jnp.minimum(h_try, remaining)
        new, enc, proved, accurate = _advance(rhs, F, st, h, args, cfg)
        # an inaccurate step is retried shorter, at most accuracy_halvings times per interval
        ok = proved & (accurate | (h <= dt * 0.5**cfg.accuracy_halvings))
        st2 = jax.tree_util.tree_map(lambda a, b: select(ok, a, b), new, st)
        tube2 = Interval._raw(
            select(ok, jnp.minimum(tube.lo, enc.lo), tube.lo), select(ok, jnp.maximum(tube.hi, enc.hi), tube.hi)
        )
        remaining2 = select(ok, select(h >= remaining, 0.0, remaining - h), remaining)
        h_next = select(ok, h_try, h * 0.5)
        failed = ~proved & (h * 0.5 < cfg.min_step)
        time_now = t0 + (dt - remaining)
        return (
            st2,
            remaining2,
            h_next,
            select(failed, ENCLOSURE_FAILED, stat),
            nsub + 1,
            tube2,
            select(failed, time_now, ft),
        )

    empty_tube = Interval._raw(jnp.full((n,), jnp.inf), jnp.full((n,), -jnp.inf))
    c0 = (state, dt, dt, status, jnp.array(0), empty_tube, fail_t)
    st, remaining, _, stat, nsub, tube, ft = batched_while_loop(cond, body, c0, like=state.box.lo)
    unfinished = (remaining > 0) & (stat == OK)
    ft = select(unfinished, t0 + (dt - remaining), ft)
    stat = select(unfinished, SUBSTEPS_EXHAUSTED, stat)
    bad = stat != OK
    whole = entire((n,))
    box = ivm.where(bad, whole, st.box)
    tube = ivm.where(bad, whole, tube)
    return (st, stat, ft, steps + nsub), (box, tube)


def _integrate_one(rhs, cfg: IntegratorConfig, x0: Interval, s, sgn, consts, u):
    """One box over the increasing grid ``s``; ``rhs(z, sgn, *consts, u_j)``."""
    F = lift(rhs, bulk=True)  # evaluated in every step's a priori test, which rejects a non-finite image
    dts = jnp.diff(s)
    valid = jnp.all(jnp.isfinite(s)) & jnp.all(dts > 0)
    status0 = select(valid, OK, INVALID_TIME_GRID)
    dts = select(valid, dts, 0.0)  # an invalid grid does no work

    def body(carry, j):
        args = (sgn,) + tuple(consts) + ((u[j],) if u is not None else ())
        return output_interval(rhs, F, cfg, carry, s[j], dts[j], args)

    carry0 = (initial_set(x0, cfg.method), status0, jnp.array(jnp.nan), jnp.array(0))
    (_, status, fail_t, steps), (boxes, tubes) = batched_scan(body, carry0, jnp.arange(dts.shape[0]), like=x0.lo)
    first = ivm.where(valid, x0, entire(x0.shape))
    boxes = Interval._raw(jnp.concatenate([first.lo[None], boxes.lo]), jnp.concatenate([first.hi[None], boxes.hi]))
    tubes = ivm.where(valid, tubes, entire(tubes.shape))
    return boxes, tubes, status, fail_t, steps


@dataclass(frozen=True)
class TimeAsState:
    """A time-dependent ``f(t, x, *args)`` as the autonomous right-hand side of
    ``z = (x, τ)`` with ``τ' = 1`` (report Remark III.1): ``TimeAsState(f)(z, *args) =
    (f(τ, x, *args), 1)``. Started at ``τ = t_0`` (a point), ``τ`` is the time along every
    solution, and inside a step it is the step's time interval, validated like the state
    (its a priori enclosure, series ``t_j, ±1, 0, ...``). Integrated backward
    (:func:`normalised_rhs`'s ``sgn = -1`` on ``s = -t``), ``dτ/ds = -1`` keeps ``τ = t``.
    Compared by ``f`` (a kernel cache key)."""

    f: Callable

    def __call__(self, z, *args):
        dx = jnp.atleast_1d(self.f(z[-1], z[:-1], *args))
        return jnp.concatenate([dx, jnp.ones((1,), dx.dtype)])


def with_time_column(x0: Interval, t0) -> Interval:
    """Boxes ``(..., n)`` with the point ``t0`` appended as a last component (the ``τ`` of
    :class:`TimeAsState`)."""
    t0 = jnp.broadcast_to(jnp.asarray(t0, jnp.float64), x0.shape[:-1] + (1,))
    return Interval._raw(jnp.concatenate([x0.lo, t0], -1), jnp.concatenate([x0.hi, t0], -1))


def normalised_rhs(f: Callable, n: int, uncertain_p: bool) -> Callable:
    """``rhs(z, sgn, *consts) = sgn · f(...)``: ``z = (x, p)`` with ``p' = 0`` for
    uncertain parameters (Remark III.2, a :class:`~ivjax.taylor.ConstantStates`);
    ``consts`` are the point parameters and the current input row, passed through to ``f``."""
    if uncertain_p:  # the structure lets the Taylor interpreter skip the parameters' series

        def signed(x, q, sgn, *rest):
            return sgn * f(x, q, *rest)

        return extend_parameters(signed, n)

    def rhs(z, sgn, *rest):
        return sgn * f(z, *rest)

    return rhs


def integrate_boxes(
    f: Callable,
    x0: Interval,
    t,
    *,
    p=None,
    u=None,
    time_dependent: bool = False,
    config: IntegratorConfig | None = None,
    **integrator_options,
) -> ODEResult:
    """The batched, jit-safe integration core: one compiled program for a whole batch.

    Args:
        f: right-hand side ``f(x)``, ``f(x, p)``, ``f(x, p, u)`` or (``p=None``)
            ``f(x, u)``, written with ``jax.numpy``.
        x0: initial boxes ``Interval (B, n)``.
        t: output times ``(T,)`` (``T >= 2``), strictly increasing or strictly
            decreasing (backward); checked at run time (``INVALID_TIME_GRID``).
        p: ``None``; point parameters ``(m,)`` shared by the batch; or an
            ``Interval`` ``(m,)`` / ``(B, m)`` of uncertain parameters (extra states).
        u: ``None`` or piecewise-constant inputs ``(T-1, q)``, row ``j`` on ``[t_j, t_{j+1}]``.
        time_dependent: ``f`` takes the time first, ``f(t, x[, p][, u])`` (static; see
            :func:`integrate`).
        config: :class:`IntegratorConfig` (static); or, instead, its fields as keywords
            (``order=4``), as for :func:`integrate`.

    Returns:
        :class:`ODEResult` with ``boxes (B, T, n)``, ``tube (B, T-1, n)`` and
        ``status``, ``fail_time``, ``steps`` of shape ``(B,)``. Nothing is
        raised for failures: check ``status``.

    Pure and traceable: call it inside ``jax.jit`` (``f`` and ``config`` static),
    ``vmap`` it, or shard ``x0`` over devices along the batch axis.
    ``jax.jit(..., compiler_options=ivjax.compiler_options(B))`` compiles a small batch
    about twice as fast (what :func:`integrate` and the estimators do).
    """
    config = configured("ivjax.integrate_boxes", config, integrator_options)
    if u is not None:  # static shapes: checked under jit too
        check_input_rows(np.shape(u), np.shape(t)[0], "ivjax.integrate_boxes")
    check_flag(time_dependent, "time_dependent", "ivjax.integrate_boxes")
    time_dependent = bool(time_dependent)
    if at_top_level():
        # Called eagerly, the core would run primitive by primitive (seconds per call for a
        # batch that takes milliseconds compiled): run the compiled core :func:`integrate`
        # uses, one program per batch size and argument kinds.
        x0 = as_interval(x0)
        return _run_compiled_core(
            "ivjax.integrate_boxes", f, config, x0, jnp.asarray(t, jnp.float64), p, u, x0.shape[0], time_dependent
        )
    return _integrate_batch(f, x0, t, p, u, config, time_dependent)


def _run_compiled_core(who, f, config, xb, t, p, u, boxes, time_dependent) -> ODEResult:
    """:func:`_compiled_core` for these argument kinds (``boxes``: the batch, or ``None``
    under a transformation), from its cache, run on ``(B, n)`` boxes ``xb``."""
    run = cached_build(
        _compiled_core, who, f, config, p is not None, isinstance(p, Interval), u is not None, boxes, time_dependent
    )
    pp = p if (p is None or isinstance(p, Interval)) else jnp.asarray(p, jnp.float64)
    uu = None if u is None else jnp.asarray(u, jnp.float64)
    return run(xb, t, pp if p is not None else 0.0, uu if u is not None else 0.0)


def _integrate_batch(f: Callable, x0, t, p, u, config: IntegratorConfig, time_dependent=False) -> ODEResult:
    """:func:`integrate_boxes` on checked arguments (:func:`integrate`'s compiled core)."""
    x0 = as_interval(x0)
    B, n = x0.shape
    if time_dependent:  # the time as a last state, started at t[0]; dropped from the results
        x0 = with_time_column(x0, jnp.asarray(t, jnp.float64)[0])
        res = _integrate_batch(TimeAsState(f), x0, t, p, u, config)
        return replace(res, boxes=res.boxes[..., :n], tube=res.tube[..., :n])
    config = resolved_for_batch(config, B)
    t = jnp.asarray(t, jnp.float64)
    uncertain_p = isinstance(p, Interval)
    consts = ()
    if uncertain_p:
        pe = ivm._broadcast(p, Interval._raw(jnp.zeros((B,) + p.shape[-1:]), jnp.zeros((B,) + p.shape[-1:])))[0]
        x0 = Interval._raw(jnp.concatenate([x0.lo, pe.lo], -1), jnp.concatenate([x0.hi, pe.hi], -1))
    elif p is not None:
        consts = (jnp.asarray(p, jnp.float64),)
    uu = None if u is None else jnp.asarray(u, jnp.float64)
    rhs = normalised_rhs(f, n, uncertain_p)
    sgn = select(t[-1] < t[0], -1.0, 1.0)
    s = sgn * t

    def one(b):
        return _integrate_one(rhs, config, b, s, sgn, consts, uu)

    boxes, tubes, status, fail_t, steps = jax.vmap(one)(x0)
    fail_t = sgn * fail_t
    if uncertain_p:  # report the states; the parameter components are constant
        boxes, tubes = boxes[..., :n], tubes[..., :n]
    return ODEResult(t, boxes, tubes, status, fail_t, steps)


def resolved_for_batch(config: IntegratorConfig, boxes_per_device: int) -> IntegratorConfig:
    """``config`` with ``unroll=None`` decided for a batch of ``boxes_per_device`` boxes
    (static: under ``shard_map`` the batch a device sees)."""
    if config.unroll is not None:
        return config
    return replace(config, unroll=boxes_per_device > SMALL_BATCH)


@kernel_cache(32)
def _compiled_core(
    f, config: IntegratorConfig, has_p: bool, uncertain_p: bool, has_u: bool, boxes: int | None, timed: bool = False
):
    """One jitted core per ``(f, config, argument kinds, boxes)``
    (:class:`ivjax._src.cache.KernelCache`: an unhashable ``f`` by identity); bounded, so
    it keeps at most 32 of them alive. ``boxes``: the batch size, called outside any JAX
    transformation (:func:`ivjax.compiler_options` for that batch), or ``None`` under a
    transformation, which refuses options (the outermost ``jit``'s apply). The arguments
    are :func:`integrate`'s, checked."""

    def run(x0, t, p, u):
        return _integrate_batch(f, x0, t, p if has_p else None, u if has_u else None, config, timed)

    options = None if boxes is None else compiler_options(boxes)
    return jax.jit(run, compiler_options=options)


def configured(who: str, config, options: dict, own: tuple = ()) -> IntegratorConfig:
    """The one configuration vocabulary of :func:`integrate` and the estimators: either an
    :class:`IntegratorConfig` as ``config=``, or its fields as keywords (``order=4,
    method="qr"``), not both. Unknown keywords are refused by name, with the closest of
    the integrator's options and the function's ``own`` keywords."""
    fields = tuple(IntegratorConfig.__dataclass_fields__)
    if jax.config.jax_disable_jit:
        raise RuntimeError(
            f"{who} does not run under jax.disable_jit(): its validated kernels are compiled ahead of time "
            "(and their loops need traced counters); call it outside the disable_jit context"
        )
    if config is not None:
        if not isinstance(config, IntegratorConfig):
            raise TypeError(f"{who}: config must be an ivjax.IntegratorConfig, got {type(config).__name__}")
        if options:
            raise TypeError(
                f"{who}: give the integrator's options either as config= or as keywords, not both "
                f"(got config and {sorted(options)}); e.g. config=dataclasses.replace(config, order=4)"
            )
        return config
    unknown = sorted(set(options) - set(fields))
    if unknown:
        close = {u: difflib.get_close_matches(u, fields + tuple(own), n=1) for u in unknown}
        hint = "".join(f" ({u!r}: did you mean {c[0]!r}?)" for u, c in close.items() if c)
        raise TypeError(
            f"{who}: unknown option(s) {unknown}{hint}; the integrator's options are {list(fields)}"
            + (f", and {who}'s own keywords {sorted(own)}" if own else "")
        )
    return IntegratorConfig(**options)


def integrate(
    f: Callable,
    x0,
    t,
    *,
    p=None,
    u=None,
    time_dependent: bool = False,
    config: IntegratorConfig | None = None,
    raise_on_failure: bool | None = None,
    **integrator_options,
) -> ODEResult:
    """Guaranteed enclosures of the solutions of ``x' = f(x[, p][, u])`` from a box.

    Args:
        f: right-hand side, ``f(x)``, ``f(x, p)`` or ``f(x, p, u)`` with
            ``jax.numpy`` (``p=None`` with inputs: ``f(x, u)``).
        x0: initial box ``Interval (n,)`` or a batch ``(B, n)``.
        t: output times ``(T,)``, increasing or decreasing (backward), any spacing.
        p: parameters: an array (exact) or an ``Interval`` (uncertain: extra
            states with ``p' = 0``).
        u: piecewise-constant inputs ``(T-1, m)``: ``u[j]`` holds on ``[t_j, t_{j+1}]``.
        time_dependent: ``f`` depends on the time explicitly and takes it first:
            ``f(t, x)``, ``f(t, x, p)``, ``f(t, x, p, u)`` (a forcing ``cos(ω t)``, a
            time-varying gain). The time is carried as an extra state ``τ' = 1`` from
            ``t[0]`` (:class:`TimeAsState`), so inside a step ``f`` sees the step's time
            interval, validated like the state; the results hold the ``n`` states only.
        config: an :class:`IntegratorConfig`; or, instead, its fields as keywords:
        **integrator_options: ``order`` (Taylor order ``k``, default 8), ``method``
            (``"doubleton"``, the default: the initial box carried by an exact point
            matrix, local errors by QR, tightest on small boxes; ``"hybrid"``: Lohner's QR
            set and the parallelepiped set side by side, their boxes intersected;
            ``"qr"``: Lohner with QR; ``"parallelepiped"``, ``"mean_value"`` or ``"box"``:
            naive, wraps), ``min_step``, ``max_substeps``, ``iterations``, ``enclosure``
            (``"first_order"``: ``[x] + [0,h] f([x~]) ⊆ [x~]``, or ``"taylor"``),
            ``remainder_tol``, ``accuracy_halvings``, ``unroll``: see
            :class:`IntegratorConfig`. The same options, by the same names, as the
            estimators'.
        raise_on_failure: ``None`` (default): raise :class:`EnclosureError` (or
            ``ValueError`` for an invalid time grid) when called eagerly, and under
            ``jax.jit`` return the status (it is not known while tracing); ``True``: raise,
            and refuse (``TypeError``) to run under ``jax.jit``, where it could not;
            ``False``: never raise, only flag failures in ``status`` (the boxes after a
            failure are the whole line).

    Returns:
        :class:`ODEResult`: ``boxes`` ``(T, n)`` (or ``(B, T, n)``) enclosing every solution
        from ``x0`` at each output time, ``tube`` the a priori enclosures over each output
        interval, and ``status``, ``fail_time``, ``steps``.

    Raises:
        ValueError: malformed arguments (naming the argument), before compiling.
        EnclosureError: no enclosure could be proved (says when, for which box and why).

    Example::

        rot = lambda x: jnp.stack([x[1], -x[0]])
        res = iv.integrate(rot, iv.Interval(jnp.array([-.1, .9]), jnp.array([.1, 1.1])),
                           jnp.linspace(0, 2 * jnp.pi, 41))
        res.boxes[-1]          # encloses the rotated box, width 0.2 (no wrapping)

    The first call for a new ``f`` compiles the integrator (5–60 s, announced by an INFO
    notice on the ``"ivjax.compile"`` logger, shown on stderr by default: see
    :func:`cached_build`); later calls with the same ``f`` and options reuse it. Under ``jax.jit``
    nothing can be raised: read ``status``.
    """
    config = configured(
        "ivjax.integrate", config, integrator_options, ("p", "u", "time_dependent", "config", "raise_on_failure")
    )
    check_flag(time_dependent, "time_dependent", "ivjax.integrate")
    time_dependent = bool(time_dependent)
    if not (raise_on_failure is None or isinstance(raise_on_failure, (bool, np.bool_))):
        raise ValueError(f"ivjax.integrate: raise_on_failure must be None, True or False, got {raise_on_failure!r}")
    raise_on_failure = None if raise_on_failure is None else bool(raise_on_failure)
    x0 = as_interval(x0)
    t = output_times(t, "ivjax.integrate")
    check_integration(f, x0, t, p, u, "ivjax.integrate", time_dependent)
    single = x0.ndim == 1
    xb = Interval._raw(x0.lo[None], x0.hi[None]) if single else x0
    boxes = xb.shape[0] if at_top_level() else None
    res = _run_compiled_core("ivjax.integrate", f, config, xb, t, p, u, boxes, time_dependent)
    if single:
        res = replace(jax.tree_util.tree_map(lambda a: a[0], res), t=t)
    traced = isinstance(res.status, jax.core.Tracer)
    if raise_on_failure and traced:
        raise TypeError(
            "ivjax.integrate: raise_on_failure=True cannot raise under jax.jit/vmap (the status is known only "
            "when the program runs): leave it None or False there and read res.status"
        )
    if raise_on_failure is not False and not traced:
        _raise_on_status(res, config.min_step)
    return res


def cached_build(builder, who: str, f, config: IntegratorConfig, *key):
    """``builder(f, config, *key)`` from its :class:`ivjax._src.cache.KernelCache` (an
    unhashable ``f`` keyed by identity, never shared with another object), with a notice
    when a new validated integrator will be compiled: that takes seconds to minutes and
    would otherwise look like a hang.

    The notice is one INFO record on the ``"ivjax.compile"`` logger (standard
    :mod:`logging`), ``"<who>: compiling the validated integrator for <f> (order <k>,
    <method>); first call only, this takes 5-60 s"``, logged once per new build (not when
    the cache already holds it). By default it is shown on stderr: importing ivjax gives
    the ``"ivjax"`` logger a stderr handler and the level INFO if it has no handler
    (:func:`ivjax._src.cache.install_notice_handler`). ``logging.getLogger("ivjax")
    .setLevel(logging.WARNING)`` (or ``"ivjax.compile"``) silences it; an application's
    own logging configuration receives it like any other record."""
    built, new = builder.lookup(f, config, *key)
    if new:
        name = getattr(f, "__qualname__", type(f).__name__)
        compile_log.info(
            "%s: compiling the validated integrator for %s (order %d, %s); first call only, this takes 5-60 s",
            who,
            name,
            config.order,
            config.method,
        )
    return built


def _raise_on_status(res: ODEResult, min_step: float):
    st = np.atleast_1d(np.asarray(res.status))
    if np.all(st == OK):
        return
    k = int(np.nonzero(st != OK)[0][0])
    if st[k] == INVALID_TIME_GRID:
        raise ValueError(f"ivjax.integrate: {STATUS_MESSAGES[INVALID_TIME_GRID]} (t = {np.asarray(res.t)!r})")
    ft = float(np.atleast_1d(np.asarray(res.fail_time))[k])
    if st[k] == SUBSTEPS_EXHAUSTED:
        cause = (
            "max_substeps sub-steps did not reach the next output time: every step taken was proved, but they "
            "got too short, which they do towards a blow-up or in a stiff transient (then no setting helps); "
            "otherwise raise max_substeps or give more output times"
        )
    else:
        cause = (
            f"no a priori enclosure was found with a step above min_step={min_step:g}; the solution may "
            "blow up, or the system is too stiff for this order/step (use more output times, a higher "
            "order, or smaller boxes)"
        )
    raise EnclosureError(
        f"ivjax.integrate: integration stopped at t = {ft:.6g} for box {k} "
        f"({int(np.sum(st != OK))} of {st.size} boxes failed): {cause}"
    )
