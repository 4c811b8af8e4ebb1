r"""Bounded-error state and parameter estimation (report chapter IV, DESIGN §7).

The model is ``x' = f(x, p, u)`` with measurements ``y_j = g(x(t_j), p) + e_j``
and errors known only by bounds, ``e_j ∈ E_j`` (a box). So the admissible
outputs at ``t_j`` are ``Y_j = y_j - E_j`` and an estimate is a set that
contains every state (or parameter) consistent with all of them.

**Causal estimator** (Alg. IV.1). From the box at ``t_j`` the validated
integrator (:mod:`ivjax.ode`, any method) *predicts* an enclosure at
``t_{j+1}``; the *correction* keeps its part consistent with the measurement,
``[x_{j+1}] = [x_{j+1}]^+ ∩ g^{-1}(Y_{j+1})``. With ``g`` the identity this is a
plain intersection. The correction also contracts the Lohner representation
(DESIGN §7), or the next prediction starts again from a box and the wrapping
benefit is lost. For the doubleton set ``x = x̂ + C a + B b`` (``a ∈ [r0]``,
``b ∈ [r]``, the same ``a`` at every time: it is the initial offset) and a
corrected box ``[x]``:

.. math::

   [r] \cap= [B^{-1}]([x] - x̂ - C[r_0]),\qquad
   [r_0] \cap= [C^{-1}]([x] - x̂ - B[r]),

with verified inverses (:func:`ivjax.linalg.verified_inverse`); for the
QR / parallelepiped sets ``x̂ + A[r]``: ``[r] ∩= [A^{-1}]([x] - x̂)``. The box is
then intersected with the contracted set again.

For a general ``g(x, p)`` (a selection of components, or nonlinear) the
correction (``correction="both"``, the default) first contracts the extended state
``z = (x, p)`` by the forward-backward contractor of ``g(z) ∈ Y_j``
(:func:`ivjax.contractor`, HC4-revise over ``g``'s jaxpr: exact for a selection, and it
shrinks the parameters too), then runs a *small SIVIA on what it kept*: the box is
bisected ``contractor_depth`` times along its widest side (``2^depth`` sub-boxes, fixed
shapes, one vectorised evaluation of the natural inclusion of ``g``), the sub-boxes
whose image misses ``Y_j`` are dropped, and the hull of the others is the corrected
box. Both are rigorous for any ``g`` the lifter accepts. The contractor suffers where a
variable occurs several times in ``g`` (the dependency effect), the SIVIA where the box
has many sides (its resolution is ``width / 2^(depth / n)`` per component);
``correction="contractor"`` or ``"sivia"`` runs one alone.

**Non-causal estimator** (Alg. IV.2): after the causal (forward) pass, a
backward pass integrates from the last corrected box with ``-h`` and
intersects with the forward boxes and the measurements; then forward again
from the new initial box, and so on **until no box shrinks by more than
``tol``** (relative width), at most ``max_sweeps`` passes. The report stops
after one backward pass; every pass keeps every consistent trajectory, so
the fixed point is as valid and tighter.

**Parameter estimation** (Alg. IV.3, corrected as DESIGN §7 says): SIVIA over
the parameter box (:func:`ivjax.sivia.frontier_sivia`). A parameter box
``[p]`` is integrated with the extended state ``(x, p)``, ``p' = 0``, across all
measurement times, and classified *inner* if every ``g([x_j], [p]) ⊆ Y_j``,
*rejected* if some ``g([x_j], [p]) ∩ Y_j = ∅``, else undetermined. A box whose
integration fails is undetermined, never rejected. A whole frontier level is
integrated at once: the boxes go through one compiled, vmapped kernel in
chunks of 64 boxes, and of 512 once the search has done the work that pays for
compiling that shape (``max_chunk_size``), in blocks of ``block`` measurement
intervals; between blocks the rejected boxes are dropped and the batch is
compacted, so they stop costing work. With several processes
(``jax.distributed``), each level's boxes are shared between them
(:mod:`ivjax._src.processes`).

Status per time (:data:`ivjax.STATUS_MESSAGES`): ``OK``; ``ENCLOSURE_FAILED`` or
``SUBSTEPS_EXHAUSTED`` (the prediction could not be proved: the box at that time is the
correction of the whole line, still valid, e.g. the measurement box when ``g`` is the
identity, and the filter restarts from it when it is bounded); ``INCONSISTENT`` (an
empty intersection: no trajectory of the model from the initial box is consistent with
the data up to that time; the boxes are empty from there on). Neither raises: read
``status``, ``inconsistent_time`` and ``failure_time`` of the result.

**Could not prove is never proved impossible.** A box (a state box at one time, or a
parameter box) is declared empty only by an empty intersection of valid enclosures.
A failed prediction is the whole line (the parameters' own box kept), so its
correction is never empty unless the data contradict each other; the integrator's
set is not contracted then, since after a failure it describes the state at the last
proved sub-step, not at the measurement time (meeting the two was the cause of a false
``INCONSISTENT`` once).
"""

from __future__ import annotations

import dataclasses
import inspect
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from .arguments import (
    CORRECTIONS,
    HostBox,
    check_correction,
    check_eps,
    check_flag,
    check_model_shapes,
    check_positive_integers,
    check_tolerance,
    devices_for_chunk,
    estimator_devices,
    inputs,
    measurement_boxes,
    measurement_times,
    parameters,
    refuse_traced,
    vector_box,
)
from .cache import compiler_options, kernel_cache
from .contractor import contraction
from .fingerprint import Fingerprint
from .interval import (
    Interval,
    bisect,
    disjoint,
    empty,
    intersect,
    is_empty,
    subset,
)
from .interval import where as iv_where
from .lift import lift
from .loops import batched_scan
from .ode import (
    INCONSISTENT,
    OK,
    STATUS_MESSAGES,
    IntegratorConfig,
    TimeAsState,
    cached_build,
    configured,
    failed,
    initial_set,
    normalised_rhs,
    output_interval,
    resolved_for_batch,
)
from .processes import process_count
from .rounding import select
from .sivia import FAILED, INNER, REJECTED, UNDETERMINED, Contracted, SiviaResult, frontier_sivia

#: Boxes filtered per kernel call by :func:`estimate_parameters` by default (and so per
#: device by default). :func:`estimate_state` shares that compiled kernel when given
#: ``chunk_size=CHUNK_SIZE``.
CHUNK_SIZE = 64

#: The ratio of one batch shape of :func:`estimate_parameters`' filter to the next
#: (:func:`chunk_ladder`): ``64, 512`` by default.
CHUNK_GROWTH = 8

#: :func:`estimate_parameters`' largest batch shape by default.
MAX_CHUNK_SIZE = 512

#: Box-intervals per box of a batch shape that a filter integrates before it compiles that
#: shape (:meth:`_Filter.chunks`). Measured (2-core CPU, benchmarks/estimation.py): the
#: 512-box flight filter took 87 s to compile while 64-box calls ran 4.2e3 box-intervals/s
#: (3.7e5 box-intervals), the compartment one 13 s at 2.7e4/s (3.5e5): about 512 · 512.
LADDER_WORK = 512

__all__ = [
    "estimate_state",
    "estimate_parameters",
    "StateEstimate",
    "ParameterEstimate",
    "ParameterStatus",
    "INCONSISTENT",
    "STATUS_MESSAGES",
    "CHUNK_SIZE",
    "CORRECTIONS",
]


# --- the correction ---------------------------------------------------------------


def _all_or_nothing(x: Interval) -> Interval:
    """A box with one empty component is empty."""
    return iv_where(jnp.any(is_empty(x)), empty(x.shape), x)


def _sivia_contract(G: Callable, box: Interval, Y: Interval, depth: int) -> Interval:
    """Hull of the ``2^depth`` sub-boxes of ``box`` (widest-side bisection) whose image by
    the inclusion function ``G`` meets ``Y``; empty if there is none."""
    lo, hi = box.lo[None], box.hi[None]
    for _ in range(depth):
        left, right = bisect(Interval._raw(lo, hi))
        lo = jnp.concatenate([left.lo, right.lo])
        hi = jnp.concatenate([left.hi, right.hi])
    img = jax.vmap(G)(Interval._raw(lo, hi))
    alive = ~jnp.any(disjoint(img, Interval._raw(Y.lo[None], Y.hi[None])), axis=-1)
    out = Interval._raw(
        jnp.min(select(alive[:, None], lo, jnp.inf), axis=0),
        jnp.max(select(alive[:, None], hi, -jnp.inf), axis=0),
    )
    return _all_or_nothing(intersect(box, out))


# forward-backward sweeps of a correction's contractor (it stops earlier when a sweep
# takes less than 1 % off every side)
_CORRECTION_SWEEPS = 4


def _correct(G, g_on_z, spec, nz: int, box: Interval, prior: Interval, ylo, yhi, has_y, gconsts):
    """``box ∩ prior ∩ g^{-1}(Y)`` (module doc) for one time; ``Y`` ignored if not ``has_y``.
    ``G``: the inclusion of ``g`` on the extended state; ``g_on_z``: ``g`` itself on it
    (for the contractor), ``spec.correction`` and ``spec.depth`` choose the correction."""
    b = _all_or_nothing(intersect(box, prior))
    Y = Interval._raw(ylo, yhi)
    if G is None:  # identity on the state part
        m = ylo.shape[-1]
        Yz = Interval._raw(
            jnp.concatenate([ylo, jnp.full((nz - m,), -jnp.inf)]), jnp.concatenate([yhi, jnp.full((nz - m,), jnp.inf)])
        )
        c = _all_or_nothing(intersect(b, Yz))
    else:
        c = b
        if spec.correction in ("contractor", "both"):
            # FAST arithmetic, as G's: run at every correction of every box
            (c,) = contraction(lambda z: g_on_z(z, *gconsts), Y, _CORRECTION_SWEEPS, 0.01, False, ("in",))(c)
            c = _all_or_nothing(c)
        if spec.correction in ("sivia", "both"):
            c = _sivia_contract(lambda z: G(z, *gconsts), c, Y, spec.depth)
    return iv_where(has_y, c, b)


def _measurement_inclusion(g: Callable | None, n: int, uncertain_p: bool, point_p: bool):
    """``(G, g_on_z)``: ``g`` on the (extended) state ``z`` as a function ``g_on_z(z,
    *consts)`` of points (a 1-d output), and ``G``, its natural inclusion; ``(None, None)``
    for the identity."""
    if g is None:
        return None, None
    if uncertain_p:

        def g_on_z(z):
            return jnp.atleast_1d(g(z[:n], z[n:]))

    elif point_p:

        def g_on_z(z, p):
            return jnp.atleast_1d(g(z, p))

    else:

        def g_on_z(z):
            return jnp.atleast_1d(g(z))

    # proof-free arithmetic (tight=False): evaluated on every sub-box of every correction
    return lift(g_on_z, tight=False), g_on_z


def _parameters_kept(box: Interval, n: int) -> Interval:
    """The whole line on the ``n`` states, ``box`` on the parameters that follow them."""
    inf = jnp.full((n,), jnp.inf)
    return Interval._raw(jnp.concatenate([-inf, box.lo[n:]]), jnp.concatenate([inf, box.hi[n:]]))


# --- the batched filter kernel ------------------------------------------------------


@dataclass(frozen=True)
class FilterSpec:
    """What a compiled filter depends on besides ``f`` and the integrator configuration
    (with them, the compile-cache key).

    Attributes:
        g: the observation function, or ``None`` (the first ``m`` states are measured).
        n: number of states.
        p_kind: ``"none"``, ``"point"`` (parameters passed to ``f`` and ``g``) or
            ``"interval"`` (uncertain parameters, carried as extra states).
        has_u: whether there are piecewise-constant inputs.
        depth: bisection depth of the small SIVIA correction for a general ``g``.
        correction: the correction for a general ``g``, one of :data:`CORRECTIONS`.
        n_devices: local devices sharing each chunk (``shard_map`` when ``> 1``).
        boxes_per_device: the chunk each device filters: it decides the XLA options
            (:func:`ivjax.compiler_options`) and the integrator's ``unroll=None``
            (:func:`ivjax.ode.resolved_for_batch`), as for :func:`ivjax.integrate_boxes`.
    """

    g: Callable | None
    n: int
    p_kind: str
    has_u: bool
    depth: int = 8
    n_devices: int = 1
    boxes_per_device: int = CHUNK_SIZE
    correction: str = "both"


@kernel_cache(16)
def _filter_kernels(f, config: IntegratorConfig, spec: FilterSpec):
    """``(start, block)``: the compiled batched filter for one model and configuration
    (cached: :class:`ivjax._src.cache.KernelCache`, an unhashable ``f`` or ``g`` keyed by
    identity).

    Both estimators run in it (so a state estimation and a parameter estimation of the
    same model compile once): ``start`` corrects a chunk of initial boxes and builds
    the integrator's sets; ``block`` predicts and corrects over ``L`` measurement
    intervals. The direction is a runtime sign (forward and backward passes share the
    kernel), and so is ``contract`` (contract the Lohner set, or only the box).
    Per box the carry is ``(set, integrator status, fail time, steps, consistent)``;
    the outputs are predicted and corrected boxes, status codes, and the parameter
    test's flags ``rejected`` (an empty correction) and ``not_inner`` (some
    ``G(prediction) ⊄ Y_j``, or a failed prediction).

    With ``spec.n_devices > 1`` both run under ``shard_map`` over the first local
    devices: each device filters its slice of the chunk, with no communication (boxes
    are independent), so the results are those of one device.
    """
    g, n, p_kind, has_u = spec.g, spec.n, spec.p_kind, spec.has_u
    n_devices = spec.n_devices
    uncertain_p, point_p = p_kind == "interval", p_kind == "point"
    config = resolved_for_batch(config, spec.boxes_per_device)
    rhs = normalised_rhs(f, n, uncertain_p)
    F = lift(rhs, bulk=True)
    G, g_on_z = _measurement_inclusion(g, n, uncertain_p, point_p)

    def output(z: Interval, gconsts) -> Interval:
        return Interval._raw(z.lo[:n], z.hi[:n]) if G is None else G(z, *gconsts)

    def start(z0, prior, ylo, yhi, has_y, consts):
        gconsts = tuple(consts) if point_p else ()

        def one(z, pr):
            nz = z.shape[-1]
            first = _correct(G, g_on_z, spec, nz, z, pr, ylo, yhi, has_y, gconsts)
            ok = ~jnp.any(is_empty(first))
            not_inner = has_y & ~jnp.all(subset(output(z, gconsts), Interval._raw(ylo, yhi)))
            state = initial_set(iv_where(ok, first, z), config.method)
            carry = (state, jnp.array(OK), jnp.array(jnp.nan), jnp.array(0), ok)
            return carry, iv_where(ok, first, empty(first.shape)), select(ok, OK, INCONSISTENT), ~ok, not_inner

        return jax.vmap(one)(z0, prior)

    def block(carry, s, sgn, consts, u, prior, ylo, yhi, has_y, contract):
        gconsts = tuple(consts) if point_p else ()

        def one(c, pr):
            nz = pr.shape[-1]

            def body(c, j):
                state, stat, ft, steps, consistent = c
                dt = select(consistent, s[j + 1] - s[j], 0.0)
                args = (sgn,) + tuple(consts) + ((u[j],) if has_u else ())
                (st, stat2, ft2, steps2), (pbox, _) = output_interval(
                    rhs, F, config, (state, stat, ft, steps), s[j], dt, args
                )
                Y = Interval._raw(ylo[j], yhi[j])
                proved = stat2 == OK
                # An unproved prediction knows nothing of the states; the parameters (extended
                # states with p' = 0) keep their box, which holds at every time.
                pbox = iv_where(proved, pbox, _parameters_kept(state.box, n))
                not_inner = has_y[j] & ~(proved & jnp.all(subset(output(pbox, gconsts), Y)))
                cbox = _correct(G, g_on_z, spec, nz, pbox, pr[j], ylo[j], yhi[j], has_y[j], gconsts)
                # The set is contracted only after a proved prediction: after a failed one, ``st``
                # describes the state at the last proved sub-step, not at this time, and meeting it
                # with this time's box could come out empty for a consistent trajectory ("could not
                # prove" must never become "proved impossible").
                st_c, gone = st.contract(cbox)
                st_c = jax.tree_util.tree_map(lambda a, b: select(contract, a, b), st_c, st.with_box(cbox))
                gone = (proved & select(contract, gone, False)) | jnp.any(is_empty(cbox))
                cbox = iv_where(proved, st_c.box, cbox)
                # After a failed prediction the filter restarts from the corrected box when it is
                # bounded (a valid enclosure of the state at this time); otherwise it stays failed.
                restart = ~proved & jnp.all(jnp.isfinite(cbox.lo) & jnp.isfinite(cbox.hi)) & ~gone
                fresh = initial_set(iv_where(restart, cbox, state.box), config.method)
                new_state = jax.tree_util.tree_map(lambda a, b: select(restart, a, b), fresh, st)
                new_state = jax.tree_util.tree_map(lambda a, b: select(proved, a, b), st_c, new_state)
                consistent2 = consistent & ~gone
                code = select(~consistent2, INCONSISTENT, stat2)
                pbox = iv_where(consistent, pbox, empty(pbox.shape))
                cbox = iv_where(consistent2, cbox, empty(cbox.shape))
                carry = (new_state, select(restart, OK, stat2), ft2, steps2, consistent2)
                unproved = has_y[j] & ~proved & consistent
                return carry, (pbox, cbox, code, not_inner & consistent, unproved)

            c, (pred, corr, codes, not_inner, unproved) = batched_scan(
                body, c, jnp.arange(s.shape[0] - 1), like=c[0].box.lo
            )
            return c, pred, corr, codes, ~c[4], jnp.any(not_inner), jnp.any(unproved)

        return jax.vmap(one)(carry, prior)

    if n_devices > 1:
        from jax.sharding import Mesh, PartitionSpec

        mesh = Mesh(np.array(jax.local_devices()[:n_devices]), ("b",))
        B, R = PartitionSpec("b"), PartitionSpec()
        start = jax.shard_map(start, mesh=mesh, in_specs=(B, B, R, R, R, R), out_specs=B, check_vma=False)
        block = jax.shard_map(block, mesh=mesh, in_specs=(B, R, R, R, R, B, R, R, R, R), out_specs=B, check_vma=False)
    options = compiler_options(spec.boxes_per_device)
    return jax.jit(start, compiler_options=options), jax.jit(block, compiler_options=options)


def chunk_ladder(chunk_size: int, max_chunk_size: int) -> tuple[int, ...]:
    """The batch shapes of the filter: ``chunk_size · CHUNK_GROWTH^k`` up to
    ``max_chunk_size`` (``chunk_size`` itself when it is larger)."""
    sizes = [int(chunk_size)]
    while sizes[-1] * CHUNK_GROWTH <= max_chunk_size:
        sizes.append(sizes[-1] * CHUNK_GROWTH)
    return tuple(sizes)


def _build_filter(
    who, f, g, config, prob, consts, contractor_depth, nd, chunk_size, block, correction, max_chunk_size=None
) -> _Filter:
    """The filter of one estimation: its compiled kernels (cached on ``f``, ``config``
    and :class:`FilterSpec`, one pair per batch shape of :func:`chunk_ladder`, compiled
    when a call first needs it) over the problem's data, each chunk split over ``nd``
    devices (checked: :func:`ivjax._src.arguments.devices_for_chunk`)."""
    spec = FilterSpec(
        g, prob.n, prob.p_kind, prob.u is not None, int(contractor_depth), nd, chunk_size // nd, correction
    )

    def kernels(size: int):
        return cached_build(_filter_kernels, who, f, config, dataclasses.replace(spec, boxes_per_device=size // nd))

    sizes = chunk_ladder(chunk_size, chunk_size if max_chunk_size is None else max_chunk_size)
    return _Filter(kernels, prob, consts, sizes, block)


class _Filter:
    """Runs the filter kernel over many boxes and all times on the host: chunks of one of
    the batch shapes ``sizes`` (padded with copies; :meth:`chunks`), blocks of at most
    ``block`` intervals, as even as they can be (``L`` each, the last one padded with
    zero-length intervals without measurements, which change nothing).

    ``kernels(size)`` gives the compiled ``(start, block)`` pair of a batch shape (or
    ``kernels`` is that pair, for one shape ``sizes[0]``).
    """

    def __init__(self, kernels, prob: _Problem, consts, sizes, block: int):
        grid, ylo, yhi, has_y, u = prob.grid, prob.ylo, prob.yhi, prob.has_y, prob.u
        self.sizes = (int(sizes),) if np.ndim(sizes) == 0 else tuple(int(c) for c in sizes)
        self._kernels = kernels if callable(kernels) else (lambda size, pair=kernels: pair)
        self._compiled = {}
        self.chunk, self.L = self.sizes[0], int(block)
        T = grid.size
        self.T = T
        self.blocks = -(-(T - 1) // self.L)
        # the blocks as even as they can be: a padded interval (zero length, no measurement) is
        # not free in the compiled scan (six intervals in blocks of 10 ran 14 % slower than in
        # one block of 6, benchmarks/estimation.py's compartment case)
        self.L = -(-(T - 1) // self.blocks)
        pad = self.blocks * self.L + 1 - T
        self.pad = pad
        q = 0 if u is None else u.shape[1]
        # (s, u, ylo, yhi, has_y) per direction, padded with zero-length intervals without
        # measurements; the backward pass runs on s = -t reversed with the data reversed, the
        # padding staying at the end, at the last real value of s
        forward = (
            np.concatenate([grid, np.full(pad, grid[-1])]),
            np.concatenate([np.zeros((T - 1, q)) if u is None else u, np.zeros((pad, q))]),
            np.concatenate([ylo, np.full((pad, ylo.shape[1]), -np.inf)]),
            np.concatenate([yhi, np.full((pad, yhi.shape[1]), np.inf)]),
            np.concatenate([has_y, np.zeros(pad, bool)]),
        )
        _, fu, flo, fhi, fhas = forward
        backward = (np.concatenate([-grid[::-1], np.full(pad, -grid[0])]), _flip(fu, T - 1), _flip(flo, T),
                    _flip(fhi, T), _flip(fhas, T))  # fmt: skip
        self.data = {False: forward, True: backward}
        self.consts = consts
        self.n = prob.n
        self.box_steps = 0
        self.seconds = 0.0

    def kernels(self, size: int):
        """The compiled ``(start, block)`` for chunks of ``size`` boxes."""
        if size not in self._compiled:
            self._compiled[size] = self._kernels(size)
        return self._compiled[size]

    def chunks(self, k: int):
        """``(a, b, size)``: rows ``a:b`` of ``k`` boxes run as a chunk of ``size``.

        A larger shape runs only where it is full (a frontier of thousands of boxes runs
        in a few large calls, at a higher rate per box, and nothing pads more than with
        the smallest shape); the rest runs in chunks of the smaller shapes in turn, the
        last one padded with copies. And a larger shape ``s`` is used only once this
        filter has integrated ``LADDER_WORK · s`` box-intervals: compiling it costs about
        as much as that much work in the smaller shape, so the compile at most doubles
        what the search had spent (a small search never compiles it). The plan depends
        on the boxes and the work done only, so a search is repeatable box for box.
        """
        sizes = [c for c in self.sizes if c == self.sizes[0] or self.box_steps >= LADDER_WORK * c]
        a = 0
        while a < k:
            left = k - a
            full = [c for c in sizes if c <= left]
            size = full[-1] if full else self.sizes[0]
            b = min(k, a + size)
            yield a, b, size
            a = b

    def run(self, zlo, zhi, prior_lo=None, prior_hi=None, *, backward=False, contract=True, keep_boxes=False):
        """Filter ``k`` boxes ``(k, nz)`` over the grid (reversed if ``backward``). Returns a
        :class:`FilterOutcome`. Without ``keep_boxes`` the boxes rejected by a block are
        dropped from the next ones."""
        tic = time.perf_counter()
        k, nz = zlo.shape
        data = self.data[backward]
        sgn = np.float64(-1.0 if backward else 1.0)
        plo, phi = self._priors(k, nz, prior_lo, prior_hi, backward)
        record = _BoxRecord(k, self.T + self.pad, nz) if keep_boxes else None
        # the parameters (extended states with p' = 0) are the same at every time: every
        # corrected box's parameter part encloses them, and so does the intersection of all
        params = [zlo[:, self.n :].copy(), zhi[:, self.n :].copy()]
        carry, rejected, not_inner = self._start_all(zlo, zhi, plo, phi, data, record, params)
        unproved = np.zeros(k, bool)
        alive = np.arange(k) if keep_boxes else np.nonzero(~rejected)[0]
        carry = carry if keep_boxes else _take(carry, alive)
        for j in range(self.blocks):
            if alive.size == 0:
                break
            carry, rej, noti, unp = self._block_all(j, alive, carry, plo, phi, data, sgn, contract, record, params)
            rejected[alive] |= rej
            not_inner[alive] |= noti
            unproved[alive] |= unp
            if not keep_boxes:  # compact: rejected boxes stop costing work
                alive, carry = alive[~rej], _take(carry, ~rej)
        self.seconds += time.perf_counter() - tic
        out = record.result(self.T, backward) if keep_boxes else None
        # an empty intersection of valid enclosures proves the box inconsistent
        rejected |= np.any(params[0] > params[1], axis=1)
        return FilterOutcome(rejected, not_inner, unproved & ~rejected, out, (params[0], params[1]))

    def _meet_parameters(self, params, idx, corr_lo, corr_hi):
        """Intersect the running parameter boxes of the boxes ``idx`` with the parameter
        parts of their corrected boxes ``(k, [L,] nz)``."""
        n = self.n
        lo, hi = corr_lo[..., n:], corr_hi[..., n:]
        if lo.ndim == 3:  # fmax / fmin: a NaN bound is no information, never a contraction
            lo, hi = np.fmax.reduce(lo, axis=1), np.fmin.reduce(hi, axis=1)
        params[0][idx] = np.fmax(params[0][idx], lo)
        params[1][idx] = np.fmin(params[1][idx], hi)

    def _priors(self, k, nz, prior_lo, prior_hi, backward):
        """Prior boxes ``(k, T + pad, nz)`` in the pass's time order (unbounded if none)."""
        full = self.T + self.pad
        if prior_lo is None:
            return np.full((k, full, nz), -np.inf), np.full((k, full, nz), np.inf)
        if backward:
            prior_lo, prior_hi = prior_lo[:, ::-1], prior_hi[:, ::-1]
        pad_lo, pad_hi = np.full((k, self.pad, nz), -np.inf), np.full((k, self.pad, nz), np.inf)
        return np.concatenate([prior_lo, pad_lo], 1), np.concatenate([prior_hi, pad_hi], 1)

    def _start_all(self, zlo, zhi, plo, phi, data, record, params):
        """The kernel's ``start`` on every chunk: the corrected first boxes and the
        integrator's sets. Returns ``(carry, rejected, not_inner)``."""
        k = zlo.shape[0]
        _, _, ylo, yhi, has_y = data
        rejected, not_inner = np.zeros(k, bool), np.zeros(k, bool)
        carries = []
        for a, b, size in self.chunks(k):
            z = Interval._raw(_pad_rows(zlo[a:b], size), _pad_rows(zhi[a:b], size))
            pr = Interval._raw(_pad_rows(plo[a:b, 0], size), _pad_rows(phi[a:b, 0], size))
            start, _ = self.kernels(size)
            c, first, code, rej, noti = start(z, pr, ylo[0], yhi[0], has_y[0], self.consts)
            carries.append(_take(c, slice(0, b - a)))
            rejected[a:b] = np.asarray(rej)[: b - a]
            not_inner[a:b] = np.asarray(noti)[: b - a]
            first = _take(first, slice(0, b - a))
            self._meet_parameters(params, np.arange(a, b), np.asarray(first.lo), np.asarray(first.hi))
            if record is not None:
                record.put(np.arange(a, b), 0, (zlo[a:b], zhi[a:b]), (first.lo, first.hi), np.asarray(code)[: b - a])
        return _concat(carries), rejected, not_inner

    def _block_all(self, j, alive, carry, plo, phi, data, sgn, contract, record, params):
        """Block ``j`` (intervals ``jL .. (j+1)L``) for the boxes ``alive``, chunk by chunk.
        Returns ``(carry, rejected, not_inner)`` of those boxes."""
        s, u, ylo, yhi, has_y = data
        L = self.L
        sl, ts = slice(j * L, (j + 1) * L + 1), slice(j * L + 1, (j + 1) * L + 1)
        outs = []
        for a, b, size in self.chunks(alive.size):
            idx = alive[a:b]
            pr = Interval._raw(_pad_rows(plo[idx, ts], size), _pad_rows(phi[idx, ts], size))
            _, block = self.kernels(size)
            res = block(
                _pad_rows(_take(carry, slice(a, b)), size),
                s[sl],
                sgn,
                self.consts,
                u[j * L : (j + 1) * L],
                pr,
                ylo[ts],
                yhi[ts],
                has_y[ts],
                np.bool_(contract),
            )
            o = _take(res, slice(0, b - a))
            outs.append(o)
            self._meet_parameters(params, idx, np.asarray(o[2].lo), np.asarray(o[2].hi))
            self.box_steps += (b - a) * min(L, self.T - 1 - j * L)
            if record is not None:
                record.put(idx, ts, (o[1].lo, o[1].hi), (o[2].lo, o[2].hi), o[3])
        return (_concat([o[0] for o in outs]),) + tuple(np.concatenate([o[i] for o in outs]) for i in (4, 5, 6))


@dataclass
class FilterOutcome:
    """What :meth:`_Filter.run` found for ``k`` boxes.

    Attributes:
        rejected: ``(k,)`` an empty intersection of valid enclosures: proved inconsistent.
        not_inner: ``(k,)`` some measured output not proved inside its ``Y_j``.
        unproved: ``(k,)`` not rejected, and some prediction at a measured time could not be
            proved (integration failed): undetermined for want of an enclosure.
        boxes: with ``keep_boxes``, predicted and corrected boxes ``(k, T, nz)`` (lo and hi
            each) and codes ``(k, T)`` in the grid's order; else ``None``.
        parameters: ``(lo, hi)`` ``(k, nz - n)``: the intersection over the pass of the
            corrected boxes' parameter parts (``p' = 0``: each one encloses the box's
            parameters consistent with the data so far), inside the box's own; empty
            (``lo > hi``) only where ``rejected``.
    """

    rejected: np.ndarray
    not_inner: np.ndarray
    unproved: np.ndarray
    boxes: tuple | None = None
    parameters: tuple | None = None


class _BoxRecord:
    """Predicted and corrected boxes ``(k, T, nz)`` and codes ``(k, T)`` of a pass, filled
    block by block in the pass's time order."""

    def __init__(self, k, full, nz):
        self.pred = [np.empty((k, full, nz)), np.empty((k, full, nz))]
        self.corr = [np.empty((k, full, nz)), np.empty((k, full, nz))]
        self.codes = np.full((k, full), OK, np.int8)

    def put(self, idx, ts, pred, corr, codes):
        self.pred[0][idx, ts], self.pred[1][idx, ts] = pred
        self.corr[0][idx, ts], self.corr[1][idx, ts] = corr
        self.codes[idx, ts] = codes

    def result(self, T, backward):
        order = slice(None, None, -1) if backward else slice(None)
        arrays = (self.pred[0], self.pred[1], self.corr[0], self.corr[1], self.codes)
        return tuple(x[:, :T][:, order] for x in arrays)


def _flip(a: np.ndarray, n: int) -> np.ndarray:
    """The first ``n`` rows reversed, the rest (padding) kept in place."""
    return np.concatenate([a[:n][::-1], a[n:]])


def _take(tree, idx):
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[idx], tree)


def _concat(trees):
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *trees)


def _pad_rows(tree, size):
    def pad(a):
        a = np.asarray(a)
        if a.shape[0] == size:
            return a
        return np.concatenate([a, np.repeat(a[:1], size - a.shape[0], axis=0)])

    return jax.tree_util.tree_map(pad, tree)


@dataclass(frozen=True)
class StateEstimate:
    """Result of :func:`estimate_state` (host arrays).

    Attributes:
        t: times ``(T,)``: ``t0`` (when given) then the measurement times.
        boxes: the estimate, ``Interval (T, n)``: causal boxes for ``causal=True``, the
            fixed point of the forward–backward sweeps otherwise.
        predicted: the predictions of the last forward pass before correction, ``(T, n)``.
        causal: the causal (first forward pass) boxes, ``(T, n)``.
        parameters: for an uncertain ``p``, its contracted boxes per time ``(T, m)``
            (the joint state–parameter estimate); else ``None``.
        status: ``(T,)`` codes of :data:`ivjax.STATUS_MESSAGES`, per time, of the causal
            (first) pass: ``OK``; ``ENCLOSURE_FAILED`` or ``SUBSTEPS_EXHAUSTED`` where the
            prediction to that time could not be proved (the box there is the correction of
            the whole line, e.g. the measurement box for ``g = None``, still valid; the
            filter restarts from it when it is bounded, so later times can be ``OK`` again);
            ``INCONSISTENT`` from the first empty intersection of valid enclosures (found by
            any pass) on. Only ``INCONSISTENT`` says anything about the data.
        sweeps: number of passes run (1 for the causal estimator).
        shrink: largest relative width reduction of any box made by each pass after
            the first.
        inconsistent_time: first time with an empty intersection, or ``None``.
        failure_time: first time whose prediction could not be proved in the causal pass,
            or ``None``.
        pass_failures: for the non-causal estimator, the later passes that could not
            prove some prediction: ``{"pass": k, "direction": "backward" | "forward",
            "time": first time (in the pass's direction) where it failed}``. Their boxes
            there are the earlier passes' boxes met with the data: valid, only not tightened.
        seconds: wall time; ``first_pass_seconds``: of which the first pass (with the
            compilation, on the first call for a model).
    """

    t: np.ndarray
    boxes: Interval
    predicted: Interval
    causal: Interval
    parameters: Interval | None
    status: np.ndarray
    sweeps: int
    shrink: list = field(default_factory=list)
    inconsistent_time: float | None = None
    failure_time: float | None = None
    pass_failures: list = field(default_factory=list)
    seconds: float = 0.0
    first_pass_seconds: float = 0.0

    @property
    def consistent(self) -> bool:
        return self.inconsistent_time is None

    def message(self) -> str:
        """One clause per kind of status met (and per later pass that failed)."""
        parts = []
        for c in np.unique(self.status):
            if c == OK:
                continue
            at = np.nonzero(self.status == c)[0]
            first = f"t = {self.t[at[0]]:.6g}"
            when = f"from {first}" if c == INCONSISTENT else f"at {at.size} time(s), first {first}"
            parts.append(f"{STATUS_MESSAGES[int(c)]} ({when})")
        for pf in self.pass_failures:
            parts.append(
                f"pass {pf['pass']} ({pf['direction']}) could not prove a prediction at t = {pf['time']:.6g}: "
                "its boxes there are the earlier passes' boxes met with the data"
            )
        return "; ".join(parts) or "ok"

    def __repr__(self):
        w = np.asarray(self.boxes.hi - self.boxes.lo)
        return (
            f"StateEstimate(T={self.t.size}, n={w.shape[-1]}, sweeps={self.sweeps}, "
            f"max width at the end {np.max(w[-1]) if w.size else float('nan'):.3g}, status: {self.message()})"
        )


# --- the problem (its arguments checked by ivjax._src.arguments) -------------------------------


@dataclass
class _Problem:
    """The checked arrays of an estimation problem.

    ``grid`` ``(T,)``: the integration times (``t0`` first when given); ``ylo, yhi``
    ``(T, m)``: the boxes ``y_j - E_j`` that ``g(x(t_j))`` must meet (unbounded rows where
    ``has_y`` is false); ``p_kind``: ``"none"``, ``"point"`` (exact array) or
    ``"interval"``; ``u`` ``(T - 1, q)`` or ``None``."""

    x0: Interval
    grid: np.ndarray
    ylo: np.ndarray
    yhi: np.ndarray
    has_y: np.ndarray
    p: object
    p_kind: str
    u: np.ndarray | None

    @property
    def n(self) -> int:
        return self.x0.shape[0]

    @property
    def m(self) -> int:
        return self.ylo.shape[1]


def _problem(g, x0, t, y, e, p, u, t0, who) -> _Problem:
    """The checked arrays of a problem (every malformed argument raises, naming it)."""
    refuse_traced(who, x0, t, y, e, p, u, t0)
    return _concrete_problem(g, x0, t, y, e, p, u, t0, who)


def _concrete_problem(g, x0, t, y, e, p, u, t0, who, p_kind=None) -> _Problem:
    """:func:`_problem` of untraced arguments; with ``p_kind``, ``p`` is already checked
    (:func:`estimate_parameters`' prior ``p0``) and is not checked again."""
    x0 = vector_box("x0", x0, who)
    t, grid = measurement_times(t, t0, who)
    ylo, yhi, has_y = measurement_boxes(y, e, t, t0 is not None, x0.shape[0], g is None, who)
    if p_kind is None:
        p, p_kind = parameters(p, who)
    return _Problem(x0, grid, ylo, yhi, has_y, p, p_kind, inputs(u, grid.size - 1, who))


@dataclass(frozen=True)
class _WithoutTime:
    """``g(x, *args)`` on the state with the time appended (:class:`~ivjax._src.ode.
    TimeAsState`): ``g`` sees ``x`` only. Compared by ``g`` (a kernel cache key)."""

    g: Callable

    def __call__(self, z, *args):
        return self.g(z[:-1], *args)


def _with_time(f, g, prob: _Problem):
    """A time-dependent problem as an autonomous one: ``f(t, x, ...)`` as
    :class:`~ivjax._src.ode.TimeAsState`, ``g`` on ``x`` alone, and ``x0`` with the time of
    ``x0`` (the grid's first, ``t0`` or ``t[0]``) as a last, exact component; the data are
    unchanged (``g = None`` measures the first ``m`` components, the states)."""
    t0 = prob.grid[0]
    x0 = Interval._raw(np.append(np.asarray(prob.x0.lo), t0), np.append(np.asarray(prob.x0.hi), t0))
    return TimeAsState(f), (None if g is None else _WithoutTime(g)), dataclasses.replace(prob, x0=x0)


# --- the state estimator -----------------------------------------------------------------


def _rel_shrink(old_lo, old_hi, new_lo, new_hi) -> float:
    with np.errstate(invalid="ignore", over="ignore"):  # empty or unbounded boxes, filtered by ok
        wo, wn = old_hi - old_lo, new_hi - new_lo
        ok = np.isfinite(wo) & np.isfinite(wn) & (wo > 0)
        return float(np.max(np.where(ok, (wo - wn) / np.where(ok, wo, 1.0), 0.0), initial=0.0))


def _own_keywords(fn) -> tuple:
    """The keyword arguments of an estimator (for suggestions on a misspelled one)."""
    return tuple(k for k, v in inspect.signature(fn).parameters.items() if v.kind is inspect.Parameter.KEYWORD_ONLY)


def estimate_state(
    f: Callable,
    x0,
    t,
    y,
    e,
    *,
    p=None,
    g: Callable | None = None,
    u=None,
    t0=None,
    causal: bool = True,
    max_sweeps: int = 8,
    tol: float = 1e-3,
    contract_set: bool = True,
    contractor_depth: int = 8,
    correction: str = "both",
    time_dependent: bool = False,
    chunk_size: int | None = None,
    block: int = 10,
    devices: int | None = None,
    config: IntegratorConfig | None = None,
    **integrator_options,
) -> StateEstimate:
    r"""Guaranteed state estimation from bounded-error measurements (module doc).

    Args:
        f: right-hand side ``f(x)``, ``f(x, p)``, ``f(x, p, u)`` or ``f(x, u)`` (``jax.numpy``).
        x0: initial box ``Interval (n,)`` at ``t0`` (or at ``t[0]`` when ``t0`` is None).
        t: measurement times ``(N,)``, strictly increasing.
        y: measurements ``(N, m)``.
        e: error box ``Interval (m,)`` (all times) or ``(N, m)``, or a ``(lo, hi)`` pair
            (scalars: the same bounds on every output): ``y_j - g(x_j) ∈ e_j``. A plain
            array is refused (it would be a zero-width box): write ``e=(-b, b)``.
        p: parameters: ``None``, a point array, or an ``Interval`` (uncertain, estimated
            jointly with the state: see ``parameters`` in the result).
        g: observation ``g(x)`` / ``g(x, p)``; ``None`` is the full state (``m = n``).
        u: piecewise-constant inputs, one row per time interval (``(N-1, q)``, or ``(N, q)``
            with ``t0``).
        t0: time of ``x0`` before the first measurement; ``None``: ``x0`` is at ``t[0]``
            and corrected by ``y[0]``.
        causal: ``True``: Alg. IV.1; ``False``: forward–backward sweeps to the fixed point.
        max_sweeps: the most passes of the non-causal estimator.
        tol: the sweeps stop when no box shrinks by more than ``tol`` (relative width).
        contract_set: contract the Lohner set by each correction (``False``: the box
            only, as a plain implementation of Alg. IV.1 would; for comparisons).
        contractor_depth: bisections of the small SIVIA correction for a general ``g``.
        correction: how a general ``g`` corrects a box (:data:`CORRECTIONS`): ``"sivia"``
            the small SIVIA on the state box (``2^contractor_depth`` sub-boxes, the hull
            of those whose image meets ``Y_j``), ``"contractor"`` the forward-backward
            contractor of ``g(z) ∈ Y_j`` (:func:`ivjax.contractor`, on the extended state:
            it contracts uncertain parameters too), ``"both"`` (default) the contractor then
            the small SIVIA on what it kept: the tightest of the three on every case
            measured, the contractor alone failing where a state occurs several times in
            ``g`` and the SIVIA alone where the box has many sides (README "Corrections
            with a general g").
        time_dependent: ``f`` takes the time first, ``f(t, x)``, ``f(t, x, p)``,
            ``f(t, x, p, u)`` (:func:`ivjax.integrate`'s option: the time is carried as an
            extra state from the time of ``x0``; ``g`` still takes ``x`` and ``p``).
        chunk_size, block: the batch shape of the compiled filter. The state estimate is
            one box; ``chunk_size=None`` compiles the filter for that box alone (one per
            device), which is fastest when the state is all that is estimated, for the
            first call (a smaller kernel to compile) and much more for later ones (a
            chunk of 64 computes 63 boxes of padding too); the boxes are the same.
            ``chunk_size=CHUNK_SIZE`` (64, :func:`estimate_parameters`' default) shares
            that estimator's compiled kernel instead: one compile when both estimators
            run on one model. Measurements: docs/HISTORY.md, "Measurements moved from
            docstrings".
        devices: how many local devices share each chunk (``shard_map``; ``None``: one).
            Worth it for large chunks only: XLA already uses every core for one device,
            so a chunk of 64 runs slower split over two host devices, and one of 256
            faster (docs/HISTORY.md, "Measurements moved from docstrings").
        config, **integrator_options: the integrator's :class:`ivjax.IntegratorConfig`, or
            its fields as keywords (``order=4, method="qr"``; defaults order 8, doubleton),
            with the same names as :func:`ivjax.integrate`'s.

    Returns:
        :class:`StateEstimate`. Inconsistent data and enclosure failures are statuses,
        not exceptions.

    Raises:
        ValueError: malformed arguments (naming the argument).
    """
    who = "ivjax.estimate_state"
    config = configured(who, config, integrator_options, _own_keywords(estimate_state))
    count = estimator_devices(devices, who)
    if chunk_size is None:  # the one box, on each device
        chunk_size = count
    check_positive_integers(
        who, max_sweeps=max_sweeps, contractor_depth=contractor_depth, chunk_size=chunk_size, block=block
    )
    nd = devices_for_chunk(devices, count, chunk_size, who)
    check_tolerance(tol, who)
    check_flag(time_dependent, "time_dependent", who)
    prob = _problem(g, x0, t, y, e, p, u, t0, who)
    x0, grid, p, p_kind, n = prob.x0, prob.grid, prob.p, prob.p_kind, prob.n
    check_model_shapes(f, g, n, p, p_kind, prob.u, prob.m, who, time_dependent)
    if time_dependent:  # the time as a last state (kept out of the results)
        f, g, prob = _with_time(f, g, prob)
        x0 = prob.x0
    zlo, zhi = np.asarray(x0.lo), np.asarray(x0.hi)
    if p_kind == "interval":
        zlo, zhi = np.concatenate([zlo, np.asarray(p.lo)]), np.concatenate([zhi, np.asarray(p.hi)])
    consts = (np.asarray(p),) if p_kind == "point" else ()
    check_correction(correction, who)
    flt = _build_filter(who, f, g, config, prob, consts, contractor_depth, nd, chunk_size, block, correction)
    tic = time.perf_counter()
    plo, phi, clo, chi, codes = flt.run(zlo[None], zhi[None], contract=contract_set, keep_boxes=True).boxes
    first_pass = time.perf_counter() - tic
    causal_lo, causal_hi = clo, chi
    sweeps, shrink, pass_failures = 1, [], []
    codes = codes[0]
    if not causal:
        backward = True
        while sweeps < max_sweeps and not np.any(codes == INCONSISTENT):
            start = -1 if backward else 0
            out = flt.run(
                clo[:, start], chi[:, start], clo, chi, backward=backward, contract=contract_set, keep_boxes=True
            ).boxes
            sweeps += 1
            shrink.append(_rel_shrink(clo, chi, out[2], out[3]))
            if not backward:
                plo, phi = out[0], out[1]
            # every pass keeps what is valid: where it could not prove a prediction its boxes
            # are the earlier passes' boxes met with the data; only an empty intersection of
            # valid enclosures (INCONSISTENT) changes the status
            clo, chi, cd = out[2], out[3], out[4][0]
            unproved = np.nonzero(failed(cd))[0]
            if unproved.size:
                at = unproved[-1] if backward else unproved[0]
                pass_failures.append(
                    {"pass": sweeps, "direction": "backward" if backward else "forward", "time": float(grid[at])}
                )
            codes = np.where(cd == INCONSISTENT, INCONSISTENT, codes).astype(codes.dtype)
            backward = not backward
            if shrink[-1] <= tol:
                break
    seconds = time.perf_counter() - tic
    inconsistent = np.nonzero(codes == INCONSISTENT)[0]
    unproved = np.nonzero(failed(codes))[0]

    def box(lo, hi, sl):
        return Interval._raw(jnp.asarray(lo[0][:, sl]), jnp.asarray(hi[0][:, sl]))

    xs = slice(0, n)  # the states: the time (time_dependent) and the parameters follow
    return StateEstimate(
        t=grid,
        boxes=box(clo, chi, xs),
        predicted=box(plo, phi, xs),
        causal=box(causal_lo, causal_hi, xs),
        parameters=box(clo, chi, slice(prob.n, None)) if p_kind == "interval" else None,
        status=codes,
        sweeps=sweeps,
        shrink=shrink,
        inconsistent_time=float(grid[inconsistent[0]]) if inconsistent.size else None,
        failure_time=float(grid[unproved[0]]) if unproved.size else None,
        pass_failures=pass_failures,
        seconds=seconds,
        first_pass_seconds=first_pass,
    )


# --- parameter estimation ----------------------------------------------------------------


@dataclass(frozen=True)
class ParameterStatus:
    """What a parameter estimate proved, in one word and counts.

    Attributes:
        code: ``"consistent"``: some box is inner, so some parameters (the inner boxes)
            are proved to explain every measurement; ``"inconsistent"``: every box of the
            prior was rejected by an empty intersection of valid enclosures, so no
            parameter in ``p0`` explains the data (from ``x0``): the data, the model, the
            error bounds or the prior is wrong; ``"undetermined"``: no box proved
            consistent and some not rejected (the boundary): a finer ``eps`` may decide,
            or, for the boxes counted in ``failed_boundary``, an integration that succeeds
            (``max_substeps``, ``min_step``, ``order``, more measurement times).
        inner, boundary: the paving's box counts.
        rejected: boxes rejected whole (each level's count added up); the parts that domain
            reduction removes are in ``paving.meta["rejected_volume"]`` (and, with
            ``keep_rejected``, in the rejected boxes), not counted here.
        failed_boundary: boundary boxes undetermined because a prediction of their filter
            could not be proved (integration failed), not because of their width.
    """

    code: str
    inner: int
    boundary: int
    rejected: int
    failed_boundary: int = 0

    @property
    def proved_inconsistent(self) -> bool:
        return self.code == "inconsistent"

    def message(self) -> str:
        counts = f"{self.inner} inner, {self.boundary} boundary, {self.rejected} rejected boxes"
        if self.code == "inconsistent":
            text = (
                "the data are proved inconsistent with the model, x0 and the prior p0: every parameter box was "
                "rejected by an empty intersection (check the data, the error bounds, x0 and p0)"
            )
        elif self.code == "consistent":
            text = "consistent: the inner boxes are proved to explain every measurement"
        else:
            text = "undetermined: no box is proved consistent and not all are rejected (try a smaller eps)"
        if self.failed_boundary:
            text += (
                f"; {self.failed_boundary} boundary box(es) are undetermined because their integration failed "
                "(raise max_substeps, lower min_step, or give more measurement times)"
            )
        return f"{text} ({counts})"


@dataclass(frozen=True, repr=False)
class ParameterEstimate(SiviaResult):
    """Result of :func:`estimate_parameters`: a :class:`ivjax.SiviaResult` (the paving over
    the parameters, its levels and counters) and its :class:`ParameterStatus`."""

    status: ParameterStatus | None = None

    def __repr__(self):
        base = super().__repr__().removeprefix("SiviaResult(")[:-1]
        return f"ParameterEstimate({base}, status: {self.status.code if self.status else None})"


def _parameter_status(res: SiviaResult) -> ParameterStatus:
    pav = res.paving
    rejected = sum(int(level.get("rejected", 0)) for level in res.levels)
    failed_boundary = int(pav.meta.get("failed_boundary", 0))
    if pav.n_inner:
        code = "consistent"
    elif pav.n_boundary:
        code = "undetermined"
    else:
        code = "inconsistent"
    return ParameterStatus(code, int(pav.n_inner), int(pav.n_boundary), rejected, failed_boundary)


def _problem_fingerprint(f, g, config, prob: _Problem, p0: Interval, eps, **settings) -> str:
    """The fingerprint (:mod:`ivjax._src.fingerprint`) of a parameter estimation: the model's
    and the observation's programs, the data, error boxes, ``x0``, the prior, ``eps``, the
    integrator configuration and the estimator's settings."""
    n, m = prob.n, p0.shape[0]
    x = jax.ShapeDtypeStruct((n,), jnp.float64)
    p = jax.ShapeDtypeStruct((m,), jnp.float64)
    u = () if prob.u is None else (jax.ShapeDtypeStruct(prob.u.shape[1:], jnp.float64),)
    fp = Fingerprint().add_program("f", f, x, p, *u).add_program("g", g, x, p)
    fp.add("config", config).add("eps", float(eps)).add("settings", settings)
    fp.add("x0", (prob.x0.lo, prob.x0.hi)).add("p0", (p0.lo, p0.hi))
    fp.add("data", (prob.grid, prob.ylo, prob.yhi, prob.has_y, prob.u))
    return fp.hexdigest()


class _ParameterTest:
    """The frontier classifier of :func:`estimate_parameters` (host side).

    With ``reduce``, a contracting test (:class:`ivjax._src.sivia.Contracted`): each
    undetermined box is replaced by the parameter part of its filtered extended state
    (:attr:`FilterOutcome.parameters`, the intersection of the corrected boxes' parameter
    parts, which encloses every parameter of the box consistent with the data) before it
    is bisected; the parts removed are proved inconsistent. Inner and rejected boxes are
    returned whole."""

    def __init__(self, flt: _Filter, x0: Interval, n: int, bisect_x0: bool, reduce: bool = False, eps: float = 0.0):
        self.flt, self.eps = flt, float(eps)
        self.x0lo, self.x0hi = np.asarray(x0.lo), np.asarray(x0.hi)
        self.bisect_x0 = bisect_x0
        self.n = n
        self.reduce = reduce

    def __call__(self, lo, hi):
        if not self.bisect_x0:
            k = lo.shape[0]
            zlo = np.concatenate([np.repeat(self.x0lo[None], k, 0), lo], 1)
            zhi = np.concatenate([np.repeat(self.x0hi[None], k, 0), hi], 1)
        else:
            zlo, zhi = lo, hi
        out = self.flt.run(zlo, zhi)
        undetermined = np.where(out.unproved, FAILED, UNDETERMINED)
        codes = np.where(out.rejected, REJECTED, np.where(out.not_inner, undetermined, INNER)).astype(np.int8)
        if not self.reduce:
            return codes
        open_ = (~out.rejected & out.not_inner)[:, None]
        p = slice(self.n, None) if self.bisect_x0 else slice(None)
        new_lo, new_hi = lo.copy(), hi.copy()
        new_lo[:, p] = np.where(open_, np.maximum(lo[:, p], out.parameters[0]), lo[:, p])
        new_hi[:, p] = np.where(open_, np.minimum(hi[:, p], out.parameters[1]), hi[:, p])
        # a box the reduction takes below eps would be filed as boundary on the codes of
        # the larger box: it is tested once more, as it is (then its width stops it)
        below = (np.max(new_hi - new_lo, axis=1) <= self.eps) & (np.max(hi - lo, axis=1) > self.eps)
        again = open_[:, 0] & below & np.any((new_lo != lo) | (new_hi != hi), axis=1)
        return Contracted(codes, new_lo, new_hi, again)


def estimate_parameters(
    f: Callable,
    x0,
    p0: Interval,
    t,
    y,
    e,
    eps: float,
    *,
    g: Callable | None = None,
    u=None,
    t0=None,
    bisect_x0: bool = False,
    domain_reduction: bool = True,
    contractor_depth: int = 8,
    correction: str = "both",
    time_dependent: bool = False,
    chunk_size: int = CHUNK_SIZE,
    max_chunk_size: int = MAX_CHUNK_SIZE,
    block: int = 10,
    max_boxes: int | None = None,
    max_memory: int | None = None,
    progress: bool = False,
    keep_rejected: bool = False,
    on_level: Callable | None = None,
    checkpoint: str | None = None,
    checkpoint_every: float = 30.0,
    devices: int | None = None,
    lookahead: bool = True,
    config: IntegratorConfig | None = None,
    **integrator_options,
) -> ParameterEstimate:
    r"""Guaranteed parameter estimation by SIVIA over ``p0`` (module doc, Alg. IV.3 corrected).

    Args:
        f: right-hand side ``f(x, p)`` or ``f(x, p, u)``.
        x0: initial box ``Interval (n,)`` (uncertain: every start in it is considered).
        p0: prior parameter box: an ``Interval (m,)`` or a ``(lo, hi)`` pair (a plain array
            or list is refused: it would be a point); a zero-width side is a known
            parameter (never bisected).
        t, y, e, u, t0, g: as in :func:`estimate_state` (``g(x, p)``).
        eps: boxes narrower than this (widest side) are not bisected.
        bisect_x0: bisect the initial state too: the search runs over ``(x0, p)`` and the
            result's paving is its projection onto ``p`` (boxes may overlap; the joint
            paving is ``result.paving.meta["joint"]``; the volumes in ``meta``, such as
            ``rejected_volume``, are the joint paving's). This changes what an inner box
            means (see Returns).
        domain_reduction: (default) before an undetermined box is bisected it is replaced
            by the parameter part of its filtered extended state (the intersection over
            time of the corrected boxes' parameter parts: ``p' = 0``, so each encloses the
            box's parameters consistent with the data; DESIGN §7); the parts removed are
            proved inconsistent and filed as rejected (volumes still add up). ``False``:
            plain bisection.
        contractor_depth, correction: as in :func:`estimate_state` (general ``g`` only).
        time_dependent: as in :func:`estimate_state` (``f(t, x, p)``); not with
            ``bisect_x0``.
        chunk_size, max_chunk_size: boxes per kernel call: the filter is compiled for
            ``chunk_size · 8^k`` boxes up to ``max_chunk_size`` (64 and 512 by default),
            a larger shape once the search has done the work its compile costs and where a
            level fills it (:meth:`_Filter.chunks`): a frontier of thousands of boxes runs in
            512-box calls, at 2x (compartment) to 3.6x (flight) the rate per box of 64-box
            calls, and a small search compiles one shape only (``benchmarks/estimation.py
            --throughput``; 4096-box calls ran faster again on the compartment model and
            slower on the flight one). ``max_chunk_size=chunk_size`` (or any value below
            ``8 · chunk_size``) keeps one shape; a value between two shapes keeps those below it.
            block: measurement intervals integrated between two compactions of the batch.
        devices: local devices sharing each chunk (default one; see :func:`estimate_state`).
        lookahead: fill each kernel call's chunk with descendants of the level's boxes
            (their codes are reused by the levels that reach them): the same paving in
            fewer calls while the frontier is smaller than a chunk
            (:func:`ivjax.sivia.frontier_sivia`).
        max_boxes, max_memory, progress, keep_rejected: as in :func:`ivjax.sivia_test`
            (a :class:`ivjax.SiviaLimitError` carries the paving found so far).
        on_level, checkpoint, checkpoint_every: a callback per level and a resumable
            checkpoint file (:func:`ivjax.sivia.frontier_sivia`). The checkpoint holds
            the fingerprint of the problem (the traced programs of ``f`` and ``g`` with
            the constants they capture, the data, ``e``, ``x0``, ``p0``, ``eps``, ``u``,
            ``t0``, the integrator configuration, ``bisect_x0``, ``contractor_depth``,
            ``correction``, ``domain_reduction``): a
            checkpoint of another problem raises :class:`ivjax.CheckpointMismatchError`
            instead of resuming.
        config, **integrator_options: as in :func:`estimate_state`.

    Returns:
        :class:`ParameterEstimate` (a :class:`ivjax.SiviaResult` with a
        :class:`ParameterStatus` in ``status``). Rejected boxes are proved inconsistent:
        no parameter in them explains the data from any start in ``x0``. Inner boxes are
        proved consistent: with ``bisect_x0=False``, every parameter in them explains every
        measurement *from every start in* ``x0``; with ``bisect_x0=True`` (the projection
        of inner ``(x0, p)`` boxes), every parameter in them explains every measurement
        *from some start in* ``x0`` (the feasible parameter set of the report), which is
        weaker. The rest is the boundary. A box whose integration failed is never
        rejected for it: it is boundary (counted in ``status.failed_boundary``) or
        bisected. ``paving.meta`` holds ``box_steps`` (boxes times intervals the kernel
        integrated, boxes classified ahead included), ``kernel_seconds`` and, with
        ``lookahead``, ``lookahead`` (``classified_ahead``, and how many of those the
        search ``reused``): all totals over the runs of a resumed checkpoint.

    Each box is predicted *and corrected* at every measurement time (the filter of
    :func:`estimate_state`): a correction never changes a box that passes the inner
    test, and an empty correction proves the box inconsistent, so this rejects at
    least as much as comparing predictions with ``Y_j``.
    """
    who = "ivjax.estimate_parameters"
    config = configured(who, config, integrator_options, _own_keywords(estimate_parameters))
    check_positive_integers(
        who, contractor_depth=contractor_depth, chunk_size=chunk_size, max_chunk_size=max_chunk_size, block=block
    )
    nd = devices_for_chunk(devices, estimator_devices(devices, who), chunk_size, who)
    check_eps(eps, "estimate_parameters")
    check_flag(domain_reduction, "domain_reduction", who)
    domain_reduction = bool(domain_reduction)
    check_correction(correction, who)
    refuse_traced(who, x0, p0, t, y, e, u, t0)
    # the prior, checked once: the filter's uncertain parameters and SIVIA's search box
    p0 = vector_box("p0", p0, who, point=False)
    prob = _concrete_problem(g, x0, t, y, e, p0, u, t0, who, p_kind="interval")
    x0, n = prob.x0, prob.n
    check_flag(time_dependent, "time_dependent", who)
    check_model_shapes(f, g, n, p0, "interval", prob.u, prob.m, who, time_dependent)
    if time_dependent:
        if bisect_x0:
            raise ValueError(
                f"{who}: bisect_x0=True with time_dependent=True is not supported (the search would run over the "
                "time too); estimate with bisect_x0=False, or write the time as a state of f yourself"
            )
        f, g, prob = _with_time(f, g, prob)
        x0, n = prob.x0, prob.n
    fingerprint = None
    # a checkpoint is bound to its problem, and so is each process's share of a search
    if checkpoint is not None or process_count() > 1:
        fingerprint = _problem_fingerprint(
            f,
            g,
            config,
            prob,
            p0,
            eps,
            bisect_x0=bisect_x0,
            contractor_depth=int(contractor_depth),
            domain_reduction=bool(domain_reduction),
            correction=correction,
            time_dependent=bool(time_dependent),
        )
    flt = _build_filter(
        who, f, g, config, prob, (), contractor_depth, nd, chunk_size, block, correction, max_chunk_size
    )
    test = _ParameterTest(flt, x0, n, bisect_x0, domain_reduction, eps)
    # checked boxes (bounded, non-empty): SIVIA does not check them again
    parts = (p0,) if not bisect_x0 else (x0, p0)
    search = HostBox(
        np.concatenate([np.asarray(b.lo, float).reshape(-1) for b in parts]),
        np.concatenate([np.asarray(b.hi, float).reshape(-1) for b in parts]),
    )
    res = frontier_sivia(
        test,
        search,
        eps,
        max_boxes=max_boxes,
        max_memory=max_memory,
        progress=progress,
        keep_rejected=keep_rejected,
        label="estimate_parameters",
        on_level=on_level,
        checkpoint=checkpoint,
        checkpoint_every=checkpoint_every,
        lookahead=flt.chunk if lookahead else None,
        fingerprint=fingerprint,
        totals=lambda: {"box_steps": flt.box_steps, "kernel_seconds": flt.seconds},
    )
    before = res.paving.meta.get("resumed_totals") or {}
    res.paving.meta.update(
        box_steps=flt.box_steps + int(before.get("box_steps", 0)),
        kernel_seconds=flt.seconds + float(before.get("kernel_seconds", 0.0)),
    )
    paving = res.paving
    if bisect_x0:
        paving = res.paving.project(range(n, n + p0.shape[0]))  # keeps the joint paving's meta
        paving.meta["joint"] = res.paving
    out = ParameterEstimate(paving, res.levels, res.boxes_evaluated, res.seconds, res.volume_error)
    return dataclasses.replace(out, status=_parameter_status(out))
