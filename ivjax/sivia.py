r"""Set inversion (SIVIA) and direct image (ImageSP) by breadth-first frontiers.

SIVIA (report Alg. II.1) approximates ``X = f^{-1}(Y) ∩ X0`` by a paving.
The report pops one box at a time from a stack; here the whole *frontier*
of undecided boxes is an array ``(N, n)`` and a level is processed at once
(DESIGN §6):

1. the inclusion test runs on the frontier in fixed-size chunks under one
   compiled kernel (static shapes: the last chunk is padded with copies of
   a real box and the padding is ignored), so the kernel compiles once per
   chunk size, not once per level;
2. each box is classified *inner* (``[f]([x]) ⊆ Y``), *rejected*
   (``[f]([x]) ∩ Y = ∅``) or *undetermined*;
3. undetermined boxes wider than ``ε`` are bisected along their widest side
   into the next frontier, the others are kept as *boundary*.

Memory cap: a frontier larger than ``max_frontier`` boxes is split into
pieces processed depth-first (a stack of pieces), so memory stays bounded
and no box is ever dropped. Every box of ``X0`` ends up inner, boundary or
rejected, so their volumes add up to ``vol(X0)``; the result reports the
relative discrepancy (rounding only) as ``volume_error``.

Both host CPU devices are used when JAX exposes more than one (e.g. with
``XLA_FLAGS=--xla_force_host_platform_device_count=2``): each chunk is
sharded along the batch axis.

Domain caveat: ``sivia(f, ...)`` classifies with the interval extension of
``f``. For functions defined on all of ``X0`` the inner boxes are proved in
``f^{-1}(Y)``. If ``f`` is only partially defined on ``X0`` (``sqrt``/``log``
of possibly negative arguments), IEEE 1788 interval functions ignore the
points outside the domain, so an inner box may contain points where ``f`` is
undefined; boxes whose image is empty are rejected.
"""

from __future__ import annotations

import functools

import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np

from .interval import Interval, disjoint, intersect, subset
from .lift import centered, lift
from .paving import Paving, box_volumes

__all__ = ["sivia", "sivia_test", "image_sp", "SiviaResult", "REJECTED", "INNER", "UNDETERMINED",
           "bisect_boxes", "inclusion_test"]

REJECTED, INNER, UNDETERMINED = 0, 1, 2


@dataclass
class SiviaResult:
    """Result of :func:`sivia` / :func:`sivia_test`.

    Attributes:
        paving: the :class:`~ivjax.paving.Paving`.
        levels: per-depth statistics (frontier size, inner / boundary /
            rejected / bisected counts, seconds), depth 0 being ``X0``.
        boxes_evaluated: number of inclusion tests run (padding excluded).
        seconds: wall time.
        volume_error: ``|vol(inner + boundary + rejected) - vol(X0)| / vol(X0)``.
    """

    paving: Paving
    levels: list = field(default_factory=list)
    boxes_evaluated: int = 0
    seconds: float = 0.0
    volume_error: float = 0.0

    def __repr__(self):
        return (f"SiviaResult({self.paving!r}, {self.boxes_evaluated} boxes evaluated in "
                f"{self.seconds:.3f} s, {len(self.levels)} levels, volume error {self.volume_error:.2e})")


def bisect_boxes(lo: np.ndarray, hi: np.ndarray):
    """Bisect ``(N, n)`` boxes along their widest side (first one on ties); returns the
    ``2N`` children, each pair adjacent. The split point is the rounded midpoint,
    clipped into the side, so the two halves cover the parent exactly."""
    w = hi - lo
    k = np.argmax(w, axis=1)
    rows = np.arange(lo.shape[0])
    m = 0.5 * lo[rows, k] + 0.5 * hi[rows, k]
    m = np.clip(m, lo[rows, k], hi[rows, k])
    llo, lhi = lo.copy(), hi.copy()
    rlo, rhi = lo.copy(), hi.copy()
    lhi[rows, k] = m
    rlo[rows, k] = m
    out_lo = np.empty((2 * lo.shape[0], lo.shape[1]))
    out_hi = np.empty_like(out_lo)
    out_lo[0::2], out_lo[1::2] = llo, rlo
    out_hi[0::2], out_hi[1::2] = lhi, rhi
    return out_lo, out_hi


def _validate_prior(X0) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(X0, Interval):
        raise TypeError("X0 must be an ivjax.Interval box of shape (n,)")
    lo = np.asarray(X0.lo, dtype=float).reshape(-1)
    hi = np.asarray(X0.hi, dtype=float).reshape(-1)
    if np.any(lo > hi):
        raise ValueError(f"X0 has empty components at indices {np.nonzero(lo > hi)[0].tolist()}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        bad = np.nonzero(~(np.isfinite(lo) & np.isfinite(hi)))[0].tolist()
        raise ValueError(f"X0 has infinite bounds at indices {bad}: SIVIA bisects X0, give a bounded box")
    return lo, hi


def _checked_codes(out, size: int) -> np.ndarray:
    """The classifier's output as int8 codes, refusing what is not one integer per box
    (a float or wrong-shaped result would otherwise be silently cast)."""
    a = np.asarray(out)
    if a.shape != (size,):
        raise ValueError(f"sivia: the test must return one code per box, shape ({size},); got shape {a.shape}")
    if not (np.issubdtype(a.dtype, np.integer) or a.dtype == np.bool_):
        raise ValueError(f"sivia: the test must return integer codes (REJECTED=0, INNER=1, UNDETERMINED=2); "
                         f"got dtype {a.dtype}")
    return a.astype(np.int8)


class _ChunkRunner:
    """Runs a batched test on arrays of boxes in fixed-size padded chunks."""

    def __init__(self, test: Callable, chunk_size: int, args: tuple = ()):
        self.chunk_size = int(chunk_size)
        self.args = tuple(args)
        devices = jax.devices()
        self.n_dev = len(devices)
        if self.n_dev > 1:
            mesh = jax.sharding.Mesh(np.array(devices), ("b",))
            self.sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("b", None))
        else:
            self.sharding = None
        # jit of the user's own function object: JAX reuses the compiled kernel when the
        # same test is run again (benchmarks, repeated estimation sweeps); an already
        # jitted test (``sivia``'s cached kernels) is used as it is.
        self.kernel = test if hasattr(test, "lower") else jax.jit(test)

    def _size_for(self, n: int) -> int:
        # chunk sizes 256 * 4^k: few distinct shapes, so few compilations
        k = max(0, int(np.ceil(np.log(max(n, 1) / 256) / np.log(4))))
        size = min(256 * 4**k, self.chunk_size)
        return max(size, self.n_dev) // self.n_dev * self.n_dev

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        n = lo.shape[0]
        codes = np.empty(n, dtype=np.int8)
        size = self._size_for(n)
        for s in range(0, n, size):
            clo, chi = lo[s:s + size], hi[s:s + size]
            m = clo.shape[0]
            if m < size:  # pad with copies of a real box: valid intervals, results ignored
                clo = np.concatenate([clo, np.repeat(clo[:1], size - m, axis=0)])
                chi = np.concatenate([chi, np.repeat(chi[:1], size - m, axis=0)])
            if self.sharding is not None:
                clo = jax.device_put(clo, self.sharding)
                chi = jax.device_put(chi, self.sharding)
            out = self.kernel(Interval._raw(clo, chi), *self.args)
            codes[s:s + m] = _checked_codes(out, size)[:m]
        return codes


def sivia_test(
    test: Callable,
    X0: Interval,
    eps: float,
    *,
    chunk_size: int = 65536,
    max_frontier: int = 2_000_000,
    keep_rejected: bool = False,
    max_boxes: Optional[int] = None,
    progress: bool = False,
    test_args: tuple = (),
) -> SiviaResult:
    """SIVIA with a user classifier.

    Args:
        test: ``test(boxes) -> codes`` for an :class:`Interval` of shape
            ``(batch, n)``, returning an int array ``(batch,)`` of
            :data:`REJECTED` (0), :data:`INNER` (1) or :data:`UNDETERMINED`
            (2). Must be ``jit``-able (it is compiled once per chunk size).
        X0: prior box, an :class:`Interval` of shape ``(n,)``, bounded.
        eps: boxes narrower than this (widest side) are not bisected.
        chunk_size: boxes per kernel call (a power of two is best).
        max_frontier: frontier size above which the frontier is processed
            in pieces, depth-first.
        keep_rejected: also return the rejected boxes (memory).
        max_boxes: stop with an error beyond this many evaluations.
        progress: print one line per depth to stderr.
        test_args: extra runtime arguments, ``test(boxes, *test_args)``: data that
            changes between calls (a target box, measurements) without recompiling.
    """
    run = _ChunkRunner(test, chunk_size, test_args)
    return frontier_sivia(run, X0, eps, max_frontier=max_frontier, keep_rejected=keep_rejected,
                          max_boxes=max_boxes, progress=progress)


def frontier_sivia(classify: Callable, X0: Interval, eps: float, *, max_frontier: int = 2_000_000,
                   keep_rejected: bool = False, max_boxes: Optional[int] = None, progress: bool = False,
                   label: str = "sivia") -> SiviaResult:
    """The breadth-first frontier engine behind :func:`sivia_test` and
    :func:`ivjax.estimate_parameters`.

    ``classify(lo, hi) -> codes`` is a host function on numpy arrays ``(N, n)`` returning
    one code per box (:data:`REJECTED`, :data:`INNER`, :data:`UNDETERMINED`); it sees a
    whole level (or a piece of at most ``max_frontier`` boxes) at once. Other arguments
    as in :func:`sivia_test`.
    """
    if not (eps > 0):
        raise ValueError(f"{label}: eps must be > 0, got {eps!r}")
    lo0, hi0 = _validate_prior(X0)
    n = lo0.shape[0]
    t0 = time.perf_counter()
    inner_l, inner_h, bnd_l, bnd_h, rej_l, rej_h = [], [], [], [], [], []
    rejected_volume = 0.0
    levels: dict[int, dict] = {}
    evaluated = 0
    stack = [(0, lo0[None, :], hi0[None, :])]
    while stack:
        depth, flo, fhi = stack.pop()
        if flo.shape[0] > max_frontier:  # memory cap: split, process depth-first
            for s in reversed(range(0, flo.shape[0], max_frontier)):
                stack.append((depth, flo[s:s + max_frontier], fhi[s:s + max_frontier]))
            continue
        tl = time.perf_counter()
        codes = _checked_codes(classify(flo, fhi), flo.shape[0])
        evaluated += flo.shape[0]
        if max_boxes is not None and evaluated > max_boxes:
            raise RuntimeError(f"{label}: more than max_boxes={max_boxes} boxes evaluated (depth {depth}); "
                               "increase eps or max_boxes")
        bad = (codes != REJECTED) & (codes != INNER) & (codes != UNDETERMINED)
        if bad.any():
            raise ValueError(f"sivia: test returned codes outside {{0, 1, 2}}: {np.unique(codes[bad]).tolist()}")
        ins = codes == INNER
        rej = codes == REJECTED
        und = codes == UNDETERMINED
        small = und & (np.max(fhi - flo, axis=1) <= eps)
        split = und & ~small
        inner_l.append(flo[ins]); inner_h.append(fhi[ins])
        bnd_l.append(flo[small]); bnd_h.append(fhi[small])
        rejected_volume += float(np.sum(box_volumes(flo[rej], fhi[rej])))
        if keep_rejected:
            rej_l.append(flo[rej]); rej_h.append(fhi[rej])
        st = levels.setdefault(depth, {"depth": depth, "frontier": 0, "inner": 0, "boundary": 0,
                                       "rejected": 0, "bisected": 0, "seconds": 0.0})
        st["frontier"] += int(flo.shape[0]); st["inner"] += int(ins.sum()); st["boundary"] += int(small.sum())
        st["rejected"] += int(rej.sum()); st["bisected"] += int(split.sum())
        if split.any():
            clo, chi = bisect_boxes(flo[split], fhi[split])
            stack.append((depth + 1, clo, chi))
        st["seconds"] += time.perf_counter() - tl
        if progress:
            dt = time.perf_counter() - tl
            print(f"{label} depth {depth:3d}: frontier {flo.shape[0]:9d}  inner {int(ins.sum()):8d}  "
                  f"boundary {int(small.sum()):8d}  rejected {int(rej.sum()):8d}  bisected {int(split.sum()):8d}  "
                  f"{flo.shape[0] / max(dt, 1e-9):9.0f} boxes/s", file=sys.stderr, flush=True)

    def cat(parts):
        return np.concatenate(parts) if parts else np.zeros((0, n))

    pav = Paving(cat(inner_l), cat(inner_h), cat(bnd_l), cat(bnd_h), lo0, hi0,
                 cat(rej_l) if keep_rejected else None, cat(rej_h) if keep_rejected else None)
    vol0 = float(np.prod(hi0 - lo0))
    total = pav.inner_volume + pav.boundary_volume + rejected_volume
    verr = abs(total - vol0) / vol0 if vol0 > 0 else 0.0
    pav.meta.update(eps=eps, rejected_volume=rejected_volume)
    return SiviaResult(pav, [levels[d] for d in sorted(levels)], evaluated, time.perf_counter() - t0, verr)


def inclusion_test(F: Callable, Y: Interval) -> Callable:
    """Classifier for ``F([x]) ⊆ Y`` from a batched inclusion function ``F``."""

    def test(boxes: Interval):
        img = F(boxes)
        if img.shape[-1:] != Y.shape[-1:]:
            raise ValueError(f"f's output has shape {img.shape[1:]} but Y has shape {Y.shape}")
        inside = jnp.all(subset(img, Y), axis=-1)
        out = jnp.any(disjoint(img, Y), axis=-1)
        return jnp.where(out, REJECTED, jnp.where(inside, INNER, UNDETERMINED))

    return test


def sivia(f: Callable, X0: Interval, Y: Interval, eps: float, *, form: str = "natural", **kwargs) -> SiviaResult:
    """Set inversion ``f^{-1}(Y) ∩ X0`` (report Alg. II.1), breadth-first.

    Args:
        f: plain JAX function ``f(x) -> y`` for ``x`` of shape ``(n,)``,
            ``y`` of shape ``(m,)`` (or scalar for ``m = 1``); lifted
            automatically.
        X0: prior box ``(n,)``.
        Y: target box ``(m,)``.
        eps: precision (widest side of boundary boxes).
        form: ``"natural"`` (``lift(f)``), ``"centered"`` (mean-value form)
            or ``"both"`` (their intersection: the tightest, costs both).
        **kwargs: passed to :func:`sivia_test`.
    """
    Y = Y if isinstance(Y, Interval) else Interval(*Y)
    lo0, _ = _validate_prior(X0)
    n = lo0.shape[0]
    g = (lambda x: jnp.atleast_1d(f(x)))
    try:
        out_shape = jax.eval_shape(g, jax.ShapeDtypeStruct((n,), jnp.float64)).shape
    except Exception as e:  # noqa: BLE001 - report what the user function did
        raise ValueError(f"sivia: f cannot be evaluated on a vector of shape ({n},): {e}") from e
    Yb = Interval._raw(jnp.reshape(Y.lo, (-1,)), jnp.reshape(Y.hi, (-1,)))
    if out_shape != Yb.shape:
        raise ValueError(f"sivia: f returns shape {out_shape} but Y has shape {Yb.shape}")
    _check_form(form)
    try:
        kernel = _inclusion_kernel(f, form)
    except TypeError:  # unhashable f: compile for this call only
        kernel = _inclusion_kernel.__wrapped__(f, form)
    return sivia_test(kernel, X0, eps, test_args=(Yb.lo, Yb.hi), **kwargs)


def _check_form(form):
    if form not in ("natural", "centered", "both"):
        raise ValueError(f"form must be 'natural', 'centered' or 'both', got {form!r}")


def _batched_inclusion(f: Callable, form: str) -> Callable:
    """``F(boxes (b, n)) -> Interval (b, m)`` for ``f`` in the given form."""
    g = (lambda x: jnp.atleast_1d(f(x)))
    nat = jax.vmap(lift(g))
    if form == "natural":
        return nat
    cen = jax.vmap(centered(g))
    if form == "centered":
        return cen
    return lambda b: intersect(nat(b), cen(b))


@functools.lru_cache(maxsize=32)
def _inclusion_kernel(f: Callable, form: str):
    """One compiled classifier per ``(f, form)``, the target box a runtime argument:
    repeated ``sivia`` calls with the same ``f`` do not recompile (bounded: 32 entries)."""
    F = _batched_inclusion(f, form)

    @jax.jit
    def kernel(boxes: Interval, ylo, yhi):
        return inclusion_test(F, Interval._raw(ylo, yhi))(boxes)

    return kernel


def image_sp(f: Callable, X, eps: float, *, form: str = "natural", chunk_size: int = 1024) -> SiviaResult:
    """Direct image ``f(X)`` enclosed in a regular paving (report Alg. II.2, ImageSP).

    1. *hashing*: pave ``X`` (a box, or a :class:`Paving` whose inner and
       boundary boxes are used) into boxes narrower than ``eps``;
    2. *evaluation*: enclose ``f`` on each, giving image boxes ``U``;
    3. *regularisation*: SIVIA of ``Id^{-1}(∪U)`` over the hull of ``U``: a
       box inside one image box is inner, one disjoint from all is
       rejected. ``f(X) ⊆`` inner ∪ boundary of the returned paving.
    """
    if not (isinstance(eps, (int, float, np.floating, np.integer)) and np.isfinite(eps) and eps > 0):
        raise ValueError(f"image_sp: eps must be a finite number > 0, got {eps!r}")
    _check_form(form)
    if isinstance(X, Paving):
        xlo = np.concatenate([X.inner_lo, X.boundary_lo])
        xhi = np.concatenate([X.inner_hi, X.boundary_hi])
    else:
        l0, h0 = _validate_prior(X)
        xlo, xhi = l0[None], h0[None]
    while True:
        wide = np.max(xhi - xlo, axis=1) > eps
        if not wide.any():
            break
        clo, chi = bisect_boxes(xlo[wide], xhi[wide])
        xlo = np.concatenate([xlo[~wide], clo])
        xhi = np.concatenate([xhi[~wide], chi])
    F = jax.jit(_batched_inclusion(f, form))
    ulo, uhi = [], []
    for s in range(0, xlo.shape[0], 65536):
        img = F(Interval._raw(jnp.asarray(xlo[s:s + 65536]), jnp.asarray(xhi[s:s + 65536])))
        ulo.append(np.asarray(img.lo)); uhi.append(np.asarray(img.hi))
    ulo, uhi = np.concatenate(ulo), np.concatenate(uhi)
    keep = np.all(ulo <= uhi, axis=1)
    ulo, uhi = ulo[keep], uhi[keep]
    if not np.all(np.isfinite(ulo)) or not np.all(np.isfinite(uhi)):
        raise ValueError("image_sp: f has unbounded enclosures on X (e.g. a division by an interval "
                         "containing 0); the image cannot be paved")
    U_lo, U_hi = jnp.asarray(ulo), jnp.asarray(uhi)

    def test(boxes: Interval):
        # boxes (b, m) against images (u, m)
        lo, hi = boxes.lo[:, None, :], boxes.hi[:, None, :]
        inside = jnp.any(jnp.all((U_lo[None] <= lo) & (hi <= U_hi[None]), axis=-1), axis=1)
        meets = jnp.any(jnp.all((lo <= U_hi[None]) & (U_lo[None] <= hi), axis=-1), axis=1)
        return jnp.where(inside, INNER, jnp.where(meets, UNDETERMINED, REJECTED))

    hull = Interval(ulo.min(0), uhi.max(0))
    res = sivia_test(test, hull, eps, chunk_size=chunk_size)
    res.paving.meta.update(n_source_boxes=int(xlo.shape[0]), n_image_boxes=int(ulo.shape[0]))
    return res
