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
   ``[x_{j+1}] = [v] + [S]([x_j] - x̂)``, Jacobians from the variational
   equation (:func:`ivjax.taylor.ode_taylor_kernel`).
4. **Lohner step** (Alg. III.3): the set is ``x̂_j + A_j [r_j]``;
   ``[x_{j+1}] = [v] + ([S] A_j)[r_j]``, ``x̂_{j+1} = mid([v])``,
   ``A_{j+1} = mid([S] A_j)`` (``"parallelepiped"``) or the Q factor of it
   with columns sorted by length (``"qr"``, Lohner's choice), and
   ``[r_{j+1}] = ([B][S]A_j)[r_j] + [B]([v] - x̂_{j+1})`` with ``[B]`` a
   verified enclosure of ``A_{j+1}^{-1}`` (:func:`ivjax.linalg.verified_inverse`).
5. **Naive box method** (``method="box"``): ``Σ_{i<k} h^i x[i]([x_j]) + h^k x[k]([x~])``
   on boxes only: it shows the wrapping effect of §III.3.2.

Uncertain parameters (an :class:`Interval` ``p``) enter as extra states with
``p' = 0`` (Remark III.2); point parameters and per-interval inputs ``u`` as
exact constants. Backward integration (decreasing ``t``) integrates
``-f`` forward in reversed time.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from . import elementary as el
from .interval import Interval, as_interval, hull, mid, subset
from .lift import lift
from .linalg import matmul, matvec, verified_inverse
from .taylor import extend_parameters, ode_taylor_kernel, taylor_coefficients
import sys as _sys

ivm = _sys.modules["ivjax.interval"]

__all__ = ["integrate", "ODEResult", "EnclosureError", "a_priori_enclosure", "taylor_step_parts",
           "mean_value_step", "lohner_step", "box_step", "high_order_enclosure", "OK", "ENCLOSURE_FAILED"]

OK, ENCLOSURE_FAILED = 0, 1


class EnclosureError(RuntimeError):
    """No a priori enclosure could be found above the minimum step."""


def _zero_to(h):
    """The interval ``[0, h]`` (``h >= 0``)."""
    return Interval._raw(jnp.zeros_like(h), h)


def a_priori_enclosure(F: Callable, x: Interval, h, *, iterations: int = 8, rel: float = 0.1,
                       abs_: float = 1e-9, operator: bool = False):
    """A box ``[x~]`` containing every solution from ``[x]`` over ``[0, h]``, and success flag.

    ``F`` is an inclusion function of ``f`` (box -> box); the test is
    ``[x] + [0, h] F([x~]) ⊆ [x~]``. With ``operator=True``, ``F`` is the
    whole operator (``[x~] -> enclosure``), as in :func:`high_order_enclosure`.
    Returns ``(enclosure, ok)``; ``ok`` false means no enclosure was proved.
    """
    t = _zero_to(h)
    apply = F if operator else (lambda b: ivm.add(x, ivm.mul(t, F(b))))
    first = apply(x)

    def inflate(b):
        w = b.hi - b.lo
        d = rel * w + abs_ + rel * 1e-3 * jnp.maximum(jnp.abs(b.lo), jnp.abs(b.hi))
        return Interval._raw(b.lo - d, b.hi + d)

    def body(carry):
        k, cand, _, _ = carry
        trial = inflate(cand)
        img = apply(trial)
        ok = jnp.all(subset(img, trial)) & jnp.all(jnp.isfinite(img.lo) & jnp.isfinite(img.hi))
        return k + 1, hull(img, cand), ok, img

    # stop at the first proved enclosure (under vmap: once every box has one)
    _, _, found, enc = lax.while_loop(lambda c: (c[0] < iterations) & ~c[2], body,
                                      (0, first, jnp.array(False), first))
    return enc, found


def high_order_enclosure(f: Callable, x: Interval, h, order: int, args, *, iterations: int = 8,
                         rel: float = 0.1, abs_: float = 1e-9):
    """The high-order a priori test (DESIGN §5):
    ``[x_j] + Σ_{1<=i<k} [0,h]^i x[i]([x_j]) + [0,h]^k x[k]([x~]) ⊆ [x~]``.

    It proves an enclosure for much longer steps than the first-order test
    (the unknown enters only through the ``k``-th coefficient). Returns
    ``(enclosure, ok)`` like :func:`a_priori_enclosure`.
    """
    t = _zero_to(h)
    c = taylor_coefficients(f, x, order - 1, *args)
    poly = _poly_in_h(c, t, order - 1)  # Σ_{i<k} [0,h]^i x[i]([x_j]), includes [x_j]
    tk = el.pown(t, order)

    def op(b):
        return ivm.add(poly, ivm.mul(tk, taylor_coefficients(f, b, order, *args)[order]))

    return a_priori_enclosure(op, x, h, iterations=iterations, rel=rel, abs_=abs_, operator=True)


def _poly_in_h(coeffs: Interval, h, upto: int) -> Interval:
    """``Σ_{i<=upto} h^i c_i`` by Horner in interval arithmetic (rows of ``coeffs``)."""
    acc = coeffs[upto]
    for i in range(upto - 1, -1, -1):
        acc = ivm.add(coeffs[i], ivm.mul(h, acc))
    return acc


def _coefficients_pair(f, a: Interval, b: Interval, order: int, args):
    """Taylor coefficients ``0..order`` over two boxes in one (vmapped) interpreter run:
    one program instead of two, which matters for compile time."""
    both = Interval._raw(jnp.stack([a.lo, b.lo]), jnp.stack([a.hi, b.hi]))
    c = jax.vmap(lambda z: taylor_coefficients(f, z, order, *args))(both)
    return c[0], c[1]


def taylor_step_parts(f: Callable, x: Interval, enc: Interval, h, order: int, args, center=None):
    """``([v], [S], x̂)`` of one step (see module doc); ``center`` (default ``mid([x])``) must lie in ``[x]``."""
    xh = mid(x) if center is None else center
    pt, re = _coefficients_pair(f, Interval._raw(xh, xh), enc, order, args)
    hk = el.pown(as_interval(h), order)
    v = ivm.add(_poly_in_h(pt, h, order - 1), ivm.mul(hk, re[order]))
    _, J = ode_taylor_kernel(f, x, order - 1, *args)
    acc = J[order - 1]
    for i in range(order - 2, -1, -1):
        acc = ivm.add(J[i], ivm.mul(h, acc))
    return v, acc, xh


def box_step(f, x: Interval, enc: Interval, h, order: int, args) -> Interval:
    """Naive step on boxes: Taylor polynomial over ``[x_j]`` plus remainder (wraps)."""
    c, re = _coefficients_pair(f, x, enc, order, args)
    return ivm.add(_poly_in_h(c, h, order - 1), ivm.mul(el.pown(as_interval(h), order), re[order]))


def mean_value_step(f, x: Interval, enc: Interval, h, order: int, args) -> Interval:
    """Direct method (Alg. III.2): ``[v] + [S]([x_j] - x̂)``."""
    v, S, xh = taylor_step_parts(f, x, enc, h, order, args)
    return ivm.add(v, matvec(S, ivm.sub(x, xh)))


def _sorted_qr(M: jnp.ndarray, r_width: jnp.ndarray) -> jnp.ndarray:
    """Q of ``M`` with columns taken longest first, the length of column ``i``
    being that of the parallelepiped's edge ``M[:, i] w([r_i])`` (Lohner's pivoting)."""
    order = jnp.argsort(-jnp.linalg.norm(M * r_width[None, :], axis=0))
    Q, _ = jnp.linalg.qr(M[:, order])
    return Q


WRAPPINGS = {"qr": ("qr",), "parallelepiped": ("parallelepiped",), "hybrid": ("qr", "parallelepiped")}


def lohner_step(f, state, enc: Interval, h, order: int, args, wrapping: str = "qr"):
    """Extended mean-value step (Alg. III.3).

    ``state = (reps, [x])`` where ``reps`` is a tuple of Lohner sets
    ``(x̂, A, [r])``, one per wrapping control in ``WRAPPINGS[wrapping]``
    (``"hybrid"`` carries a QR and a parallelepiped set side by side), and
    ``[x]`` the box enclosing their intersection. The Taylor parts are
    computed once, at ``c = mid([x])``: ``x(h; x̂ + A r) ∈ [v] + [S](x̂ - c) + ([S] A)[r]``
    by the mean-value theorem on ``[x]`` (which contains ``x̂ + A r``).
    """
    reps, x = state
    v, S, c = taylor_step_parts(f, x, enc, h, order, args)
    new_reps, box = [], None
    for (xh, A, r), kind in zip(reps, WRAPPINGS[wrapping]):
        vk = ivm.add(v, matvec(S, ivm.sub(xh, c)))
        SA = matmul(S, A)
        x_new = ivm.add(vk, matvec(SA, r))
        xh_new = mid(vk)
        A_mid = mid(SA)
        A_new = A_mid if kind == "parallelepiped" else _sorted_qr(A_mid, r.hi - r.lo)
        B = verified_inverse(A_new)
        r_new = ivm.add(matvec(matmul(B, SA), r), matvec(B, ivm.sub(vk, xh_new)))
        new_reps.append((xh_new, A_new, r_new))
        box = x_new if box is None else ivm.intersect(box, x_new)
    return (tuple(new_reps), box)


@jax.tree_util.register_pytree_node_class
@dataclass
class ODEResult:
    """Result of :func:`integrate` (a pytree).

    Attributes:
        t: output times ``(T,)``.
        boxes: enclosures of the states at ``t``, ``Interval (T, n)`` (or ``(B, T, n)``).
        tube: a priori enclosures over each output interval, ``Interval (T-1, n)``.
        status: ``OK`` (0) or ``ENCLOSURE_FAILED`` (1) per box.
        fail_time: time at which integration of a failed box stopped (``nan`` if ok).
        steps: number of Taylor steps taken.
    """

    t: jnp.ndarray
    boxes: Interval
    tube: Interval
    status: jnp.ndarray
    fail_time: jnp.ndarray
    steps: jnp.ndarray

    def tree_flatten(self):
        return (self.t, self.boxes, self.tube, self.status, self.fail_time, self.steps), None

    @classmethod
    def tree_unflatten(cls, aux, ch):
        return cls(*ch)


def _integrate_one(f, x0: Interval, t, args_const, u, order, method, min_step, max_substeps, iterations,
                   enclosure):
    n = x0.shape[-1]
    F = lift(f)
    dts = jnp.diff(t)

    def interval_args(j):
        return tuple(args_const) + ((u[j],) if u is not None else ())

    def init_state():
        xh = mid(x0)
        rep = (xh, jnp.eye(n), ivm.sub(x0, xh))
        kinds = WRAPPINGS.get(method, ("qr",))
        return (tuple(rep for _ in kinds), x0)

    def advance(state, h, args):
        x = state[1]
        if enclosure == "taylor":
            enc, ok = high_order_enclosure(f, x, h, order, args, iterations=iterations)
        else:
            enc, ok = a_priori_enclosure(lambda b: F(b, *args), x, h, iterations=iterations)
        if method == "box":
            new = (state[0], box_step(f, x, enc, h, order, args))
        elif method == "mean_value":
            new = (state[0], mean_value_step(f, x, enc, h, order, args))
        else:
            new = lohner_step(f, state, enc, h, order, args, wrapping=method)
        return new, enc, ok

    def interval_body(carry, j):
        state, status, fail_t, steps = carry
        args = interval_args(j)
        dt = dts[j]

        def cond(c):
            st, remaining, h_try, stat, nsub, tube, _ = c
            return (remaining > 0) & (stat == OK) & (nsub < max_substeps)

        def body(c):
            st, remaining, h_try, stat, nsub, tube, ft = c
            h = jnp.minimum(h_try, remaining)
            new, enc, ok = advance(st, h, args)
            st2 = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, st)
            tube2 = Interval._raw(jnp.where(ok, jnp.minimum(tube.lo, enc.lo), tube.lo),
                                  jnp.where(ok, jnp.maximum(tube.hi, enc.hi), tube.hi))
            remaining2 = jnp.where(ok, jnp.where(h >= remaining, 0.0, remaining - h), remaining)
            h_next = jnp.where(ok, h_try, h * 0.5)
            failed = ~ok & (h * 0.5 < min_step)
            time_now = t[j] + (dt - remaining)
            return (st2, remaining2, h_next, jnp.where(failed, ENCLOSURE_FAILED, stat), nsub + 1, tube2,
                    jnp.where(failed, time_now, ft))

        empty_tube = Interval._raw(jnp.full((n,), jnp.inf), jnp.full((n,), -jnp.inf))
        c0 = (state, dt, dt, status, jnp.array(0), empty_tube, fail_t)
        st, remaining, _, stat, nsub, tube, ft = lax.while_loop(cond, body, c0)
        stat = jnp.where((remaining > 0) & (stat == OK), ENCLOSURE_FAILED, stat)
        ft = jnp.where((remaining > 0) & jnp.isnan(ft), t[j] + (dt - remaining), ft)
        return (st, stat, ft, steps + nsub), (st[1], tube)

    carry0 = (init_state(), jnp.array(OK), jnp.array(jnp.nan), jnp.array(0))
    (st, status, fail_t, steps), (boxes, tubes) = lax.scan(interval_body, carry0, jnp.arange(dts.shape[0]))
    boxes = Interval._raw(jnp.concatenate([x0.lo[None], boxes.lo]), jnp.concatenate([x0.hi[None], boxes.hi]))
    return boxes, tubes, status, fail_t, steps


@functools.lru_cache(maxsize=32)
def _compiled_integrator(f, uncertain_p, n, has_u, backward, order, method, min_step, max_substeps, iterations,
                         enclosure, batched):
    """A jitted integrator for one configuration. Cached on ``f`` and the options, so
    repeated calls (sweeps, estimators) compile once; the cache is bounded."""
    fx = f
    if uncertain_p:
        fx = extend_parameters((lambda x, q: f(x, q)) if not has_u else (lambda x, q, w: f(x, q, w)), n)
    if backward:
        base = fx
        fx = lambda x, *a: -base(x, *a)  # noqa: E731

    def run(x0, ts, args, uu):
        def one(b):
            return _integrate_one(fx, b, ts, args, uu, order, method, min_step, max_substeps, iterations, enclosure)

        return jax.vmap(one)(x0) if batched else one(x0)

    return jax.jit(run)


def integrate(f: Callable, x0, t, *, p=None, u=None, order: int = 8, method: str = "hybrid",
              min_step: float = 1e-8, max_substeps: int = 64, iterations: int = 8,
              enclosure: str = "first_order", raise_on_failure: bool = True) -> ODEResult:
    """Guaranteed enclosures of the solutions of ``x' = f(x[, p][, u])`` from a box.

    Args:
        f: right-hand side, ``f(x)``, ``f(x, p)`` or ``f(x, p, u)`` with
            ``jax.numpy`` (``p=None`` with inputs: ``f(x, u)``).
        x0: initial box ``Interval (n,)`` or a batch ``(B, n)``.
        t: output times ``(T,)``, increasing or decreasing (backward), any spacing.
        p: parameters: an array (exact) or an ``Interval`` (uncertain: extra
            states with ``p' = 0``).
        u: piecewise-constant inputs ``(T-1, m)``: ``u[j]`` holds on ``[t_j, t_{j+1}]``.
        order: Taylor order ``k``.
        method: ``"hybrid"`` (default: Lohner's QR set and the parallelepiped
            set carried side by side from one Taylor evaluation, their boxes
            intersected; the QR set keeps it stable, the parallelepiped is
            tighter on contracting flows), ``"qr"`` (Lohner with QR),
            ``"parallelepiped"``, ``"mean_value"`` or ``"box"`` (naive, wraps).
        min_step: below this step without an a priori enclosure, fail.
        enclosure: ``"first_order"`` (``[x] + [0,h] f([x~]) ⊆ [x~]``) or
            ``"taylor"`` (the high-order test: longer steps, more work per try).
        max_substeps: sub-steps allowed inside one output interval.
        raise_on_failure: raise :class:`EnclosureError` on failure (when the
            result is concrete); else only flag it in ``status``.
    """
    if method not in ("qr", "parallelepiped", "hybrid", "mean_value", "box"):
        raise ValueError(f"method must be 'qr', 'parallelepiped', 'hybrid', 'mean_value' or 'box', got {method!r}")
    if order < 1:
        raise ValueError("order must be >= 1")
    if enclosure not in ("first_order", "taylor"):
        raise ValueError(f"enclosure must be 'first_order' or 'taylor', got {enclosure!r}")
    x0 = as_interval(x0)
    t = jnp.asarray(t, dtype=jnp.float64)
    tn = np.asarray(t) if not isinstance(t, jax.core.Tracer) else None
    if tn is not None:
        d = np.diff(tn)
        if not (np.all(d > 0) or np.all(d < 0)):
            raise ValueError("t must be strictly increasing or strictly decreasing")
    backward = bool(tn is not None and tn[-1] < tn[0])
    uncertain_p = isinstance(p, Interval)
    n = x0.shape[-1]
    if uncertain_p:
        pe = ivm._broadcast(p, Interval._raw(jnp.zeros(x0.shape[:-1] + p.shape), jnp.zeros(x0.shape[:-1] + p.shape)))[0]
        x0 = Interval._raw(jnp.concatenate([x0.lo, pe.lo], -1), jnp.concatenate([x0.hi, pe.hi], -1))
        args = ()
    else:
        args = () if p is None else (jnp.asarray(p, jnp.float64),)
    ts = -t if backward else t
    uu = None if u is None else jnp.asarray(u, jnp.float64)
    try:
        run = _compiled_integrator(f, uncertain_p, n, u is not None, backward, order, method, float(min_step),
                                   int(max_substeps), int(iterations), enclosure, x0.ndim == 2)
    except TypeError:  # an unhashable f: build (and compile) for this call only
        run = _compiled_integrator.__wrapped__(f, uncertain_p, n, u is not None, backward, order, method,
                                               float(min_step), int(max_substeps), int(iterations), enclosure,
                                               x0.ndim == 2)
    boxes, tubes, status, fail_t, steps = run(x0, ts, args, uu)
    if backward:
        fail_t = -fail_t
    if uncertain_p:  # report the states; the parameter components are constant
        boxes, tubes = boxes[..., :n], tubes[..., :n]
    res = ODEResult(t, boxes, tubes, status, fail_t, steps)
    if raise_on_failure and not isinstance(status, jax.core.Tracer):
        st = np.atleast_1d(np.asarray(status))
        if np.any(st != OK):
            k = int(np.nonzero(st != OK)[0][0])
            ft = float(np.atleast_1d(np.asarray(fail_t))[k])
            raise EnclosureError(
                f"ivjax.integrate: no a priori enclosure at t = {ft:.6g} for box {k} "
                f"({int(np.sum(st != OK))} of {st.size} boxes failed): the step fell below min_step={min_step:g} "
                "or max_substeps was reached; the solution may blow up, or the system is too stiff for "
                "this order/step (use more output times, a higher order, or smaller boxes)"
            )
    return res
