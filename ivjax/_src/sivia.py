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

Memory: a frontier larger than ``max_frontier`` boxes is split into
pieces processed depth-first (a stack of pieces), and no box is ever dropped.
What still grows is the stack and the boxes found (at a fine ``eps``, millions
of boundary boxes): ``max_memory`` bounds their bytes (by default half of the
machine's memory). A run that would exceed it, or ``max_boxes``, stops with
:class:`~ivjax.SiviaLimitError` carrying the paving so far (``.partial``),
in which the boxes not yet classified down to ``eps`` are boundary boxes: it
is still a guaranteed outer approximation. Every box of ``X0`` ends up inner,
boundary or rejected, so their volumes add up to ``vol(X0)``; the result
reports the relative discrepancy (rounding only) as ``volume_error``.

Codes: a test answers :data:`REJECTED`, :data:`INNER`, :data:`UNDETERMINED`,
or :data:`FAILED` (undetermined because the test could not be evaluated on
the box; handled as undetermined, counted apart).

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
import json
import os
import sys
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from .arguments import (
    HostBox,
    check_devices,
    check_eps,
    check_flag,
    check_map_shape,
    check_positive_integers,
    host_box,
    target_box,
)
from .cache import compiler_options, kernel_cache
from .contractor import contraction
from .errors import CheckpointMismatchError, ProcessMismatchError, SiviaLimitError
from .files import atomic_write
from .interval import Interval, disjoint, intersect, subset
from .lift import centered, lift
from .paving import Paving, box_volumes
from .processes import agreed, is_leader, process_count, same_problem, shared_classifier
from .rounding import select

__all__ = [
    "sivia",
    "sivia_test",
    "image_sp",
    "SiviaResult",
    "REJECTED",
    "INNER",
    "UNDETERMINED",
    "FAILED",
    "default_max_memory",
    "bisect_boxes",
    "inclusion_test",
]

REJECTED, INNER, UNDETERMINED = 0, 1, 2
# undetermined because the test could not be evaluated on the box (e.g. the validated
# integration failed for that parameter box): treated as UNDETERMINED, but counted apart
FAILED = 3


@dataclass(frozen=True)
class SiviaResult:
    """Result of :func:`sivia` / :func:`sivia_test`.

    Attributes:
        paving: the :class:`~ivjax.paving.Paving`.
        levels: per-depth statistics (frontier size, inner / boundary /
            rejected / bisected counts, seconds), depth 0 being ``X0``.
        boxes_evaluated: number of inclusion tests run (padding excluded).
        seconds: wall time (a run resumed from a checkpoint adds that of the runs before,
            up to their last checkpoint).
        volume_error: ``|vol(inner + boundary + rejected) - vol(X0)| / vol(X0)``.
    """

    paving: Paving
    levels: list = field(default_factory=list)
    boxes_evaluated: int = 0
    seconds: float = 0.0
    volume_error: float = 0.0

    def __repr__(self):
        return (
            f"SiviaResult({self.paving!r}, {self.boxes_evaluated} boxes evaluated in "
            f"{self.seconds:.3f} s, {len(self.levels)} levels, volume error {self.volume_error:.2e})"
        )


def bisect_boxes(lo: np.ndarray, hi: np.ndarray, ratio: float = 0.5):
    """Bisect ``(N, n)`` boxes along their widest side (first one on ties); returns the
    ``2N`` children, each pair adjacent. The split point is the rounded point ``ratio`` of
    the way along the side (the midpoint by default), clipped into the side, so the two
    halves cover the parent exactly."""
    w = hi - lo
    k = np.argmax(w, axis=1)
    rows = np.arange(lo.shape[0])
    m = (1.0 - ratio) * lo[rows, k] + ratio * hi[rows, k]
    m = np.clip(m, lo[rows, k], hi[rows, k])
    # each parent twice, then the split side cut: the children are the only copy made
    # (a fine-eps run bisects millions of boxes, and memory is what bounds it)
    out_lo = np.repeat(np.asarray(lo, dtype=float), 2, axis=0)
    out_hi = np.repeat(np.asarray(hi, dtype=float), 2, axis=0)
    out_hi[2 * rows, k] = m
    out_lo[2 * rows + 1, k] = m
    return out_lo, out_hi


def _checked_codes(out, size: int) -> np.ndarray:
    """The classifier's output as int8 codes, refusing what is not one integer per box
    (a float or wrong-shaped result would otherwise be silently cast)."""
    a = np.asarray(out)
    if a.shape != (size,):
        raise ValueError(f"sivia: the test must return one code per box, shape ({size},); got shape {a.shape}")
    if not (np.issubdtype(a.dtype, np.integer) or a.dtype == np.bool_):
        raise ValueError(
            f"sivia: the test must return integer codes (REJECTED=0, INNER=1, UNDETERMINED=2, FAILED=3); "
            f"got dtype {a.dtype}"
        )
    return a.astype(np.int8)


class _ChunkRunner:
    """Runs a batched test on arrays of boxes in fixed-size padded chunks: ``256 growth^k``
    boxes up to ``chunk_size``, each size compiled once (a kernel that is slow to compile, a
    separator's, takes a larger ``growth``: fewer shapes, more padding)."""

    def __init__(self, test: Callable, chunk_size: int, args: tuple = (), devices: int | None = None, growth: int = 4):
        self.chunk_size, self.growth = int(chunk_size), int(growth)
        self.args = tuple(args)
        available = jax.local_devices()  # ``devices`` checked by the public entry point
        devices = available if devices is None else available[:devices]
        self.n_dev = len(devices)
        if self.n_dev > 1:
            mesh = jax.sharding.Mesh(np.array(devices), ("b",))
            self.sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("b", None))
        else:
            self.sharding = None
        # the user's test compiled once per test (:func:`_test_kernel`): the same test run
        # again reuses its kernel (benchmarks, repeated estimation sweeps); an already
        # jitted test (``sivia``'s cached kernels) is used as it is.
        self.kernel = test if hasattr(test, "lower") else _test_kernel(test)

    def _size_for(self, n: int) -> int:
        # chunk sizes 256 * growth^k: few distinct shapes, so few compilations
        k = max(0, int(np.ceil(np.log(max(n, 1) / 256) / np.log(self.growth))))
        size = min(256 * self.growth**k, self.chunk_size)
        return max(size, self.n_dev) // self.n_dev * self.n_dev

    def __call__(self, lo: np.ndarray, hi: np.ndarray):
        """The codes of the boxes; for a separating kernel (which returns ``(codes,
        kept_lo, kept_hi, core_lo, core_hi)``), a :class:`Contracted`."""
        n = lo.shape[0]
        codes = np.empty(n, dtype=np.int8)
        boxes = None
        size = self._size_for(n)
        for s in range(0, n, size):
            clo, chi = lo[s : s + size], hi[s : s + size]
            m = clo.shape[0]
            if m < size:  # pad with copies of a real box: valid intervals, results ignored
                clo = np.concatenate([clo, np.repeat(clo[:1], size - m, axis=0)])
                chi = np.concatenate([chi, np.repeat(chi[:1], size - m, axis=0)])
            if self.sharding is not None:
                clo = jax.device_put(clo, self.sharding)
                chi = jax.device_put(chi, self.sharding)
            out = self.kernel(Interval._raw(clo, chi), *self.args)
            if isinstance(out, tuple):
                if boxes is None:
                    boxes = [np.empty_like(lo) for _ in range(4)]
                out, *parts = out
                for whole, part in zip(boxes, parts):
                    whole[s : s + m] = np.asarray(part)[:m]
            codes[s : s + m] = _checked_codes(out, size)[:m]
        if boxes is None:
            return codes
        kept_lo, kept_hi, core_lo, core_hi = boxes
        return Contracted(codes, kept_lo, kept_hi, core_lo=core_lo, core_hi=core_hi)


def sivia_test(
    test: Callable,
    X0: Interval,
    eps: float,
    *,
    chunk_size: int = 65536,
    max_frontier: int = 2_000_000,
    keep_rejected: bool = False,
    max_boxes: int | None = None,
    max_memory: int | None = None,
    progress: bool = False,
    test_args: tuple = (),
    devices: int | None = None,
) -> SiviaResult:
    """SIVIA with a user classifier.

    Args:
        test: ``test(boxes) -> codes`` for an :class:`Interval` of shape
            ``(batch, n)``, returning an int array ``(batch,)`` of
            :data:`REJECTED` (0), :data:`INNER` (1), :data:`UNDETERMINED`
            (2) or :data:`FAILED` (3: the test could not be evaluated; treated
            as undetermined, counted in ``paving.meta["failed_boundary"]``).
            Must be ``jit``-able (it is compiled once per chunk size). A separating
            test returns ``(codes, kept_lo, kept_hi, core_lo, core_hi)`` instead, each
            ``(batch, n)`` but the codes: the box's part proved outside removed
            (``kept``), then its part proved inside (``core``, to which the codes
            apply), as :func:`sivia`'s ``contract=True`` does; the removed parts are
            filed as rejected and inner boxes.
        X0: prior box, an :class:`Interval` of shape ``(n,)``, bounded.
        eps: boxes narrower than this (widest side) are not bisected.
        chunk_size: boxes per kernel call (a power of two is best).
        max_frontier: frontier size above which the frontier is processed
            in pieces, depth-first.
        keep_rejected: also return the rejected boxes (memory).
        max_boxes: stop with :class:`~ivjax.SiviaLimitError` beyond this many
            evaluations (its ``partial`` attribute: the result so far, still
            guaranteed, boxes not classified down to ``eps`` counted as boundary).
        max_memory: bytes the run may keep (the stack of boxes to classify and the
            boxes found); going on beyond it stops with :class:`~ivjax.SiviaLimitError`
            and its ``partial`` result, never by the system killing the process.
            ``None``: half of the machine's memory (:func:`default_max_memory`).
        progress: print one line per depth to stderr.
        test_args: extra runtime arguments, ``test(boxes, *test_args)``: data that
            changes between calls (a target box, measurements) without recompiling.
        devices: how many local devices each chunk is sharded over (default: all of them;
            with ``XLA_FLAGS=--xla_force_host_platform_device_count=2`` both CPU cores).
    """
    box = _checked_run("sivia", X0, eps, chunk_size, max_frontier, devices)
    return _run_test(
        test,
        box,
        eps,
        chunk_size=chunk_size,
        max_frontier=max_frontier,
        keep_rejected=keep_rejected,
        max_boxes=max_boxes,
        max_memory=max_memory,
        progress=progress,
        test_args=test_args,
        devices=devices,
    )


def _checked_run(label: str, X0, eps, chunk_size, max_frontier, devices) -> HostBox:
    """The arguments :func:`sivia` and :func:`sivia_test` share, checked once: ``X0`` as
    a :class:`~ivjax._src.arguments.HostBox`."""
    check_eps(eps, label)
    box = host_box(X0)
    check_positive_integers(label, chunk_size=chunk_size, max_frontier=max_frontier)
    check_devices(devices, label)
    return box


def _run_test(
    test,
    box: HostBox,
    eps,
    *,
    chunk_size,
    max_frontier,
    keep_rejected,
    max_boxes,
    max_memory,
    progress,
    test_args,
    devices,
    growth=4,
    split_ratio=0.5,
) -> SiviaResult:
    """:func:`sivia_test` on checked arguments (``growth``: :class:`_ChunkRunner`'s,
    ``split_ratio``: :func:`frontier_sivia`'s)."""
    run = _ChunkRunner(test, chunk_size, test_args, devices, growth)
    return frontier_sivia(
        run,
        box,
        eps,
        split_ratio=split_ratio,
        max_frontier=max_frontier,
        keep_rejected=keep_rejected,
        max_boxes=max_boxes,
        max_memory=max_memory,
        progress=progress,
    )


# format 2: the problem's fingerprint, the FAILED count and the running totals are saved;
# the stack is saved piece by piece (no concatenated copy of it while saving)
_CHECKPOINT_FORMAT = "ivjax-frontier-2"

# bytes counted for a numpy array besides its data (its header): the stack and the found
# lists hold many small arrays at fine eps, so the headers are part of the bill
_ARRAY_OVERHEAD = 128
_FOUND = ("inner_lo", "inner_hi", "bnd_lo", "bnd_hi", "rej_lo", "rej_hi")


def _nbytes(*arrays) -> int:
    return sum(int(a.nbytes) + _ARRAY_OVERHEAD for a in arrays)


def _stacked_rows(parts, n):
    return np.concatenate(parts) if parts else np.zeros((0, n))


@functools.lru_cache(maxsize=1)
def _machine_memory() -> int | None:
    """The memory this process may use, in bytes: the physical memory, or the control
    group's limit when one is set and smaller (a container); ``None`` when neither can
    be read."""
    limits = []
    try:
        limits.append(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):  # not a POSIX system, or no such names
        pass
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path) as fh:
                text = fh.read().strip()
        except OSError:
            continue
        if text.isdigit():  # "max" (cgroup v2) means no limit
            limits.append(int(text))
    limits = [m for m in limits if m > 0]
    return min(limits) if limits else None


def default_max_memory() -> int:
    """The default ``max_memory`` of :func:`frontier_sivia`: half of the memory this
    process may use (the physical memory, or a smaller control-group limit), leaving
    the other half to what the budget does not count (the classifier, JAX, transient
    copies); 4 GiB when the machine's memory cannot be read."""
    m = _machine_memory()
    return m // 2 if m is not None else 4 * 2**30


def _memory_budget(max_memory, label) -> int:
    if max_memory is None:
        return default_max_memory()
    if (
        isinstance(max_memory, bool)
        or not isinstance(max_memory, (int, float, np.integer, np.floating))
        or not np.isfinite(max_memory)
        or not max_memory > 0
    ):
        raise ValueError(
            f"{label}: max_memory must be a number of bytes > 0 (e.g. 8 * 2**30 for 8 GiB), or None for the "
            f"default (half of this machine's memory, {default_max_memory()} bytes); got {max_memory!r}"
        )
    return int(max_memory)


def _checkpoint_path(checkpoint, label) -> str | None:
    """``checkpoint`` as a string path whose folder exists, checked before any work (a
    missing folder would otherwise fail at the first save, after the work it was to keep)."""
    if checkpoint is None:
        return None
    if not isinstance(checkpoint, (str, os.PathLike)):
        raise TypeError(f"{label}: checkpoint must be a file path (str or os.PathLike) or None, got {checkpoint!r}")
    path = os.fspath(checkpoint)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(
            f"{label}: the folder of checkpoint={path!r}, {folder!r}, does not exist; create it or give a "
            "checkpoint path in an existing folder"
        )
    return path


def _flat_numbers(values, label) -> dict:
    """The caller's running totals (``totals()``) as a JSON-safe ``{name: int | float}``."""
    if not isinstance(values, dict) or not all(
        isinstance(k, str) and isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)
        for k, v in values.items()
    ):
        raise ValueError(
            f"{label}: totals() must return a flat dict of numbers, {{name: int or float}} "
            f"(e.g. {{'box_steps': 120, 'kernel_seconds': 3.5}}); got {values!r}"
        )
    return {k: int(v) if isinstance(v, (int, np.integer)) else float(v) for k, v in values.items()}


def _add_totals(a: dict, b: dict) -> dict:
    return {k: a.get(k, 0) + b.get(k, 0) for k in {**a, **b}}


class _FrontierState:
    """Everything a frontier run accumulates: the stack of frontiers still to classify,
    the boxes found so far (inner, boundary, rejected), the statistics per level, and
    ``held``, the bytes of the stack's and the found lists' arrays (the memory the run
    keeps, which ``max_memory`` bounds).

    Saved and loaded whole (:meth:`save`, :meth:`load`), so a run resumes box for box;
    with it the totals of the runs before (seconds, lookahead counts, the caller's
    counters), so a resumed run reports totals over all runs."""

    def __init__(self, lo0, hi0, eps, keep_rejected, fingerprint=None, ratio=0.5):
        self.lo0, self.hi0, self.eps, self.keep_rejected = lo0, hi0, float(eps), keep_rejected
        self.ratio = float(ratio)  # where boxes are split (:func:`bisect_boxes`)
        self.fingerprint = "" if fingerprint is None else str(fingerprint)
        self.stack: list = []
        self.held = 0
        self.push(0, lo0[None, :].copy(), hi0[None, :].copy())
        self.found = {k: [] for k in _FOUND}
        self.rejected_volume = 0.0
        self.levels: dict[int, dict] = {}
        self.evaluated = 0
        self.failed_boundary = 0  # boundary boxes whose last code was FAILED
        # totals of the runs before this one, from a checkpoint (zero for a fresh run)
        self.resumed = False
        self.seconds_before = 0.0
        self.ahead_before = {"classified_ahead": 0, "reused": 0}
        self.resumed_totals: dict = {}

    def push(self, depth, lo, hi):
        self.stack.append((depth, lo, hi))
        self.held += _nbytes(lo, hi)

    def pop(self):
        depth, lo, hi = self.stack.pop()
        self.held -= _nbytes(lo, hi)
        return depth, lo, hi

    def _file(self, key, rows):
        if rows.shape[0]:  # an empty array would cost its header and hold nothing
            self.found[key].append(rows)
            self.held += _nbytes(rows)

    def masks(self, flo, fhi, codes, again):
        """``(inner, boundary, rejected, bisected, again)`` masks of a classified frontier:
        UNDETERMINED and FAILED boxes are bisected while wider than ``eps``, else boundary;
        those of ``again`` (a contracting test's, :class:`Contracted`) go to the next
        level as they are instead (a box its contraction took below ``eps`` is tested
        once more before it is filed)."""
        und = (codes == UNDETERMINED) | (codes == FAILED)
        redo = und & again
        small = und & ~redo & (np.max(fhi - flo, axis=1) <= self.eps)
        return codes == INNER, small, codes == REJECTED, und & ~small & ~redo, redo

    def need(self, flo, masks) -> int:
        """Bytes that filing a classified frontier adds (before it is filed): its inner
        and boundary boxes (and rejected, if kept) and the children of the bisected ones."""
        ins, small, rej, split, redo = (int(m.sum()) for m in masks)
        rows = ins + small + (rej if self.keep_rejected else 0) + 2 * split + redo
        headers = 6 if self.keep_rejected else 4
        return 2 * rows * flo.shape[1] * flo.itemsize + (headers + 2) * _ARRAY_OVERHEAD

    def _level(self, levels, depth):
        return levels.setdefault(
            depth,
            {
                "depth": depth,
                "frontier": 0,
                "inner": 0,
                "boundary": 0,
                "rejected": 0,
                "bisected": 0,
                "again": 0,
                "failed": 0,
                "seconds": 0.0,
            },
        )

    def remove(self, flo, fhi, clo, chi):
        """File ``[x] \\ [x']`` of a contracted frontier (:class:`Contracted`) as rejected:
        its volume, and its slabs when rejected boxes are kept."""
        if clo is flo and chi is fhi:
            return
        self.rejected_volume += float(np.sum(box_volumes(flo, fhi) - box_volumes(clo, chi)))
        if self.keep_rejected:
            slo, shi = removed_slabs(flo, fhi, clo, chi)
            self._file("rej_lo", slo)
            self._file("rej_hi", shi)

    def peel(self, klo, khi, clo, chi):
        """File ``[x'] \\ [x'']`` of a separated frontier (:class:`Contracted`'s core) as
        inner boxes."""
        if clo is klo and chi is khi:
            return
        slo, shi = removed_slabs(klo, khi, clo, chi)
        self._file("inner_lo", slo)
        self._file("inner_hi", shi)

    def file_removed(self, box, filed: _Filed):
        """File what a contracting classifier removed from its boxes: the rejected parts,
        then the inner ones."""
        self.remove(*box, *filed.kept)
        self.peel(*filed.kept, *filed.core)

    def record(self, depth, flo, fhi, codes, masks):
        """File the boxes of one classified frontier; push the ones to bisect (their
        children) and to classify again (themselves) as the next level."""
        ins, small, rej, split, redo = masks
        failed = codes == FAILED
        self._file("inner_lo", flo[ins])
        self._file("inner_hi", fhi[ins])
        self._file("bnd_lo", flo[small])
        self._file("bnd_hi", fhi[small])
        self.failed_boundary += int((failed & small).sum())
        self.rejected_volume += float(np.sum(box_volumes(flo[rej], fhi[rej])))
        if self.keep_rejected:
            self._file("rej_lo", flo[rej])
            self._file("rej_hi", fhi[rej])
        st = self._level(self.levels, depth)
        for key, mask in (
            ("inner", ins),
            ("boundary", small),
            ("rejected", rej),
            ("bisected", split),
            ("again", redo),
            ("failed", failed),
        ):
            st[key] += int(mask.sum())
        st["frontier"] += int(flo.shape[0])
        self.evaluated += int(flo.shape[0])
        if split.any() or redo.any():
            clo, chi = bisect_boxes(flo[split], fhi[split], self.ratio)
            self.push(depth + 1, np.concatenate([flo[redo], clo]), np.concatenate([fhi[redo], chi]))

    def _compact(self):
        """Each found list as one array, list by list (the copy in flight is one list's,
        not all of them), so saving or paving the result needs no second copy of all."""
        n = self.lo0.shape[0]
        for key, parts in self.found.items():
            if len(parts) != 1:
                whole = _stacked_rows(parts, n)
                self.held += _nbytes(whole) - _nbytes(*parts)
                self.found[key] = [whole]

    def _meta(self, pav, rejected_volume, failed_boundary):
        pav.meta.update(eps=self.eps, rejected_volume=rejected_volume, failed_boundary=failed_boundary)
        return pav

    def paving(self) -> Paving:
        self._compact()
        f = {k: v[0] for k, v in self.found.items()}
        rej = (f["rej_lo"], f["rej_hi"]) if self.keep_rejected else (None, None)
        pav = Paving(f["inner_lo"], f["inner_hi"], f["bnd_lo"], f["bnd_hi"], self.lo0, self.hi0, *rej)
        return self._meta(pav, self.rejected_volume, self.failed_boundary)

    def stop(self, depth, flo, fhi, codes, masks) -> tuple[Paving, list, int]:
        """The paving of a run stopped with ``flo, fhi`` (depth ``depth``) classified but
        not filed: that frontier's boxes filed by their codes, except that the ones to
        bisect are boundary, and every box still on the stack is boundary too. Boxes not
        classified down to ``eps`` are undecided, so this is still an outer approximation
        (``meta["unresolved"]`` counts them) and the volumes still add up to ``vol(X0)``.
        Returns the paving, the levels and the number of boxes evaluated.

        The state is consumed (call it last): each list is freed as soon as the paving's
        array is built from it, so the copy in flight is one array's, not a second copy
        of everything held (a run stopped by ``max_memory`` has no room for that)."""
        ins, small, rej, split, redo = masks
        split = split | redo  # not classified down to eps either
        failed = codes == FAILED
        n = self.lo0.shape[0]
        stack = {"lo": [lo for _, lo, _ in self.stack], "hi": [hi for _, _, hi in self.stack]}
        unresolved = int(split.sum()) + sum(a.shape[0] for a in stack["lo"])
        self.stack = []

        def take(key, *more):
            parts, self.found[key] = self.found[key] + list(more), []
            return _stacked_rows(parts, n)

        out = {}
        for side, fr in (("lo", flo), ("hi", fhi)):
            out[f"inner_{side}"] = take(f"inner_{side}", fr[ins])
            out[f"bnd_{side}"] = take(f"bnd_{side}", fr[small], fr[split], *stack.pop(side))
            if self.keep_rejected:
                out[f"rej_{side}"] = take(f"rej_{side}", fr[rej])
        rej_box = (out["rej_lo"], out["rej_hi"]) if self.keep_rejected else (None, None)
        pav = Paving(out["inner_lo"], out["inner_hi"], out["bnd_lo"], out["bnd_hi"], self.lo0, self.hi0, *rej_box)
        self._meta(
            pav,
            self.rejected_volume + float(np.sum(box_volumes(flo[rej], fhi[rej]))),
            self.failed_boundary + int((failed & (small | split)).sum()),
        )
        pav.meta.update(partial=True, unresolved=unresolved)
        st = self._level(self.levels, depth)
        for key, mask in (("inner", ins), ("boundary", small), ("rejected", rej), ("failed", failed)):
            st[key] += int(mask.sum())
        st["unresolved"] = st.get("unresolved", 0) + int(split.sum())  # not bisected: the run stopped
        st["frontier"] += int(flo.shape[0])
        self.evaluated += int(flo.shape[0])
        return pav, [self.levels[d] for d in sorted(self.levels)], self.evaluated

    def save(self, path, seconds, lookahead, totals):
        """Write the state and the running totals (``seconds``, ``lookahead`` counts and
        the caller's ``totals``, all over every run so far) to ``path``, atomically."""
        self._compact()
        arrays = dict(
            format=np.array(_CHECKPOINT_FORMAT),
            fingerprint=np.array(self.fingerprint),
            lo0=self.lo0,
            hi0=self.hi0,
            eps=np.array(self.eps),
            keep_rejected=np.array(bool(self.keep_rejected)),
            stack_depth=np.array([d for d, _, _ in self.stack], np.int64),
            rejected_volume=np.array(self.rejected_volume),
            levels=np.array(json.dumps(self.levels)),
            evaluated=np.array(self.evaluated),
            failed_boundary=np.array(self.failed_boundary),
            seconds=np.array(float(seconds)),
            lookahead=np.array(json.dumps(lookahead)),
            totals=np.array(json.dumps(totals)),
            **{k: v[0] for k, v in self.found.items()},
        )
        for i, (_, lo, hi) in enumerate(self.stack):  # piece by piece: no concatenated copy
            arrays[f"stack_lo_{i}"], arrays[f"stack_hi_{i}"] = lo, hi
        with atomic_write(path, "wb") as fh:
            np.savez(fh, **arrays)

    def load(self, path, label):
        """Resume from ``path``; a checkpoint of another problem (fingerprint, prior box,
        eps) or of another format raises :class:`CheckpointMismatchError`."""
        again = "delete it or choose another path to start again"
        try:
            d = np.load(path, allow_pickle=False)
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise CheckpointMismatchError(
                f"{label}: checkpoint {path!r} is not a checkpoint file (not a readable .npz archive: "
                f"{type(exc).__name__}); {again}"
            ) from None
        with d:
            fmt = str(d["format"]) if "format" in d else None
            if fmt != _CHECKPOINT_FORMAT:
                raise CheckpointMismatchError(
                    f"{label}: checkpoint {path!r} has format {fmt!r}, not {_CHECKPOINT_FORMAT!r} (written by "
                    f"another version of ivjax, or not a checkpoint); {again}"
                )
            differ = []
            if str(d["fingerprint"]) != self.fingerprint:
                differ.append(
                    f"problem fingerprint ({str(d['fingerprint']) or None!r} != {self.fingerprint or None!r})"
                )
            if not (np.array_equal(d["lo0"], self.lo0) and np.array_equal(d["hi0"], self.hi0)):
                differ.append("prior box")
            if float(d["eps"]) != self.eps:
                differ.append(f"eps ({float(d['eps'])!r} != {self.eps!r})")
            if self.keep_rejected and not bool(d["keep_rejected"]):  # its rejected boxes were not kept
                differ.append("keep_rejected (False when saved)")
            if differ:
                raise CheckpointMismatchError(
                    f"{label}: checkpoint {path!r} was made by another problem: its {', '.join(differ)} differ "
                    f"from this run's; {again}"
                )
            self.stack, self.held = [], 0
            for i, depth in enumerate(d["stack_depth"]):
                self.push(int(depth), d[f"stack_lo_{i}"], d[f"stack_hi_{i}"])
            self.found = {k: [] for k in _FOUND}
            for k in _FOUND:
                self._file(k, d[k])
            self.levels = {int(k): v for k, v in json.loads(str(d["levels"])).items()}
            self.rejected_volume = float(d["rejected_volume"])
            self.evaluated = int(d["evaluated"])
            self.failed_boundary = int(d["failed_boundary"])
            self.seconds_before = float(d["seconds"])
            self.ahead_before = json.loads(str(d["lookahead"]))
            self.resumed_totals = json.loads(str(d["totals"]))
            self.resumed = True


@dataclass(frozen=True)
class Contracted:
    """A classifier's answer that also shrinks its boxes (domain reduction).

    ``codes`` ``(N,)`` as for a plain classifier; ``lo``, ``hi`` ``(N, n)``: for each box
    ``[x]`` not REJECTED, a box ``[x'] ⊆ [x]`` that keeps every point of ``[x]`` the test
    cannot rule out (the points of ``[x] \\ [x']`` are proved outside the solution set),
    to which ``codes`` apply. :func:`frontier_sivia` files ``[x] \\ [x']`` as rejected
    (as at most ``2 n`` boxes when rejected boxes are kept; its volume always), and goes on
    with ``[x']``: volumes still add up to ``vol(X0)``. ``again`` ``(N,)`` (optional): the
    undetermined boxes to classify again as they are, at the next level, instead of
    bisecting them (a contraction that paid: the next one may too); the classifier must
    ask only while each contraction shrinks the box by a fixed fraction, so that a box
    cannot come back forever.

    ``core_lo``, ``core_hi`` ``(N, n)`` (optional, both or neither; a separator's answer):
    a box ``[x''] ⊆ [x']`` such that every point of ``[x'] \\ [x'']`` is proved inside the
    solution set. ``[x'] \\ [x'']`` is then filed as inner boxes (at most ``2 n`` of
    them), and ``codes`` apply to ``[x'']`` (a REJECTED core leaves its inner part inner;
    an INNER one makes all of ``[x']`` one inner box)."""

    codes: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    again: np.ndarray | None = None
    core_lo: np.ndarray | None = None
    core_hi: np.ndarray | None = None


@dataclass(frozen=True)
class _Filed:
    """A classified frontier as the engine files it: ``box`` ``\\`` ``kept`` is rejected,
    ``kept`` ``\\`` ``core`` inner, and ``codes`` / ``again`` apply to ``core`` (each a pair
    ``(lo, hi)`` of ``(N, n)`` arrays; the same objects where nothing was removed)."""

    codes: np.ndarray
    kept: tuple
    core: tuple
    again: np.ndarray


def _contracted_frontier(raw, flo, fhi, label) -> _Filed:
    """A classifier's answer as a :class:`_Filed`: the frontier itself (and no box to
    classify again) for plain codes, the contracted boxes (checked: each inside the one
    before, not empty unless rejected) for a :class:`Contracted` one."""
    none = np.zeros(flo.shape[0], bool)
    if not isinstance(raw, Contracted):
        return _Filed(_valid_codes(raw, flo.shape[0], label), (flo, fhi), (flo, fhi), none)
    codes = _valid_codes(raw.codes, flo.shape[0], label)
    kept = codes != REJECTED
    clo, chi, valid = _sub_boxes(raw.lo, raw.hi, flo, fhi, kept, label)
    again = none if raw.again is None else np.asarray(raw.again, bool).reshape(-1)
    if again.shape != none.shape:
        raise ValueError(f"{label}: a contracting test's 'again' must have one flag per box, shape {none.shape}")
    again = again & ((codes == UNDETERMINED) | (codes == FAILED))
    if (raw.core_lo is None) != (raw.core_hi is None):
        raise ValueError(f"{label}: a contracting test gives both core_lo and core_hi, or neither")
    if raw.core_lo is None:
        # a rejected box is filed whole
        clo, chi = np.where(kept[:, None], clo, flo), np.where(kept[:, None], chi, fhi)
        return _Filed(codes, (clo, chi), (clo, chi), again)
    # a rejected box with a valid kept part and core: its inner part stays inner
    klo, khi, core_valid = _sub_boxes(raw.core_lo, raw.core_hi, clo, chi, kept, label)
    peeled = valid & core_valid & np.any((klo > clo) | (khi < chi), axis=1)
    rejected_whole = (codes == REJECTED) & ~peeled
    one_box = (codes == INNER) | rejected_whole  # no inner slabs to file

    def pick(mask, a, b):
        return np.where(mask[:, None], a, b)

    clo, chi = pick(rejected_whole, flo, clo), pick(rejected_whole, fhi, chi)
    klo, khi = pick(one_box, clo, klo), pick(one_box, chi, khi)
    return _Filed(codes, (clo, chi), (klo, khi), again)


def _sub_boxes(lo, hi, outer_lo, outer_hi, required, label):
    """``(lo, hi, valid)``: the boxes as float64 ``(N, n)`` arrays and which rows are
    non-empty sub-boxes of ``[outer_lo, outer_hi]``, which every row of ``required`` must be."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    if lo.shape != outer_lo.shape or hi.shape != outer_hi.shape:
        raise ValueError(f"{label}: a contracting test must return boxes of shape {outer_lo.shape}; got {lo.shape}")
    valid = np.all((lo >= outer_lo) & (hi <= outer_hi) & (lo <= hi), axis=1)
    if not np.all(valid[required]):
        raise ValueError(f"{label}: a contracting test returned a box that is not a non-empty sub-box of its box")
    return lo, hi, valid


def removed_slabs(lo, hi, clo, chi):
    """``[x] \\ [x']`` for boxes ``[x'] ⊆ [x]`` (rows of ``(N, n)`` arrays) as disjoint
    boxes: for each axis ``k``, the parts of ``[x]`` below and above ``[x']`` on axis
    ``k``, with the axes before ``k`` cut to ``[x']`` (at most ``2 n`` boxes per row; the
    empty ones dropped). Returns ``(lo, hi)`` of the slabs."""
    out_lo, out_hi = [], []
    n = lo.shape[1]
    for k in range(n):
        for below in (True, False):
            slo = np.concatenate([clo[:, :k], lo[:, k:]], axis=1)
            shi = np.concatenate([chi[:, :k], hi[:, k:]], axis=1)
            if below:
                shi[:, k] = clo[:, k]
            else:
                slo[:, k] = chi[:, k]
            keep = slo[:, k] < shi[:, k]
            out_lo.append(slo[keep])
            out_hi.append(shi[keep])
    return np.concatenate(out_lo), np.concatenate(out_hi)


def _valid_codes(codes, size, label):
    codes = _checked_codes(codes, size)
    bad = (codes != REJECTED) & (codes != INNER) & (codes != UNDETERMINED) & (codes != FAILED)
    if bad.any():
        raise ValueError(
            f"{label}: the test returned codes outside {{0, 1, 2, 3}} (REJECTED, INNER, UNDETERMINED, FAILED): "
            f"{np.unique(codes[bad]).tolist()}"
        )
    return codes


class _Lookahead:
    """Classifier calls that fill every batch: a kernel compiled for ``capacity`` boxes
    costs the same for one box as for ``capacity`` (the rest are padding), and the first
    levels of a search have 1, 2, 4, ... boxes. So each call is filled, up to the next
    multiple of ``capacity``, with descendants of the level's boxes (breadth first, by
    the same bisection the frontier will use if they are undetermined), and their codes
    are kept for the levels that reach them.

    The classifier is a function of the box (as the checkpoints already assume), and the
    children are bit-identical to those the frontier builds later, so the paving is the
    one found without lookahead, box for box; only fewer calls run. A descendant of a box
    that is not bisected after all is forgotten when the search is past its depth."""

    def __init__(self, classify: Callable, capacity: int, eps: float, ratio: float = 0.5):
        self.classify, self.capacity, self.eps, self.ratio = classify, int(capacity), float(eps), float(ratio)
        self.known: dict[int, dict] = {}  # depth -> {(lo bytes, hi bytes): code}
        self.speculated = 0  # descendants classified ahead
        self.reused = 0  # of which a level needed

    def __call__(self, depth: int, flo: np.ndarray, fhi: np.ndarray):
        # shallower depths can no longer be reached (a level may come in pieces: this
        # depth's codes are kept for its other pieces)
        for d in [d for d in self.known if d < depth]:
            del self.known[d]
        here = self.known.get(depth, {})
        found = [here.pop((a.tobytes(), b.tobytes()), None) for a, b in zip(flo, fhi)]
        miss = np.array([i for i, c in enumerate(found) if c is None], dtype=np.int64)
        self.reused += len(found) - miss.size
        # an answer per box: (code,) or, from a contracting test, (code, lo, hi, again,
        # core_lo, core_hi), the core None from a test without one; a contracted box's
        # children are not the speculated ones, which then go unused
        if miss.size:
            room = (-miss.size) % self.capacity if self._pays() else 0
            ahead = self._descendants(depth, flo[miss], fhi[miss], room)
            blo = np.concatenate([flo[miss]] + [lo for _, lo, _ in ahead])
            bhi = np.concatenate([fhi[miss]] + [hi for _, _, hi in ahead])
            raw = self.classify(blo, bhi)
            if isinstance(raw, Contracted):
                filed = _contracted_frontier(raw, blo, bhi, "sivia")
                core = filed.core if raw.core_lo is not None else ([None] * blo.shape[0],) * 2
                answers = list(zip(filed.codes, *filed.kept, filed.again, *core))
            else:
                answers = [(c,) for c in _checked_codes(raw, blo.shape[0])]
            for i, k in enumerate(miss):
                found[k] = answers[i]
            pos = miss.size
            for d, lo, hi in ahead:
                store = self.known.setdefault(d, {})
                for a, b, answer in zip(lo, hi, answers[pos : pos + lo.shape[0]]):
                    store[(a.tobytes(), b.tobytes())] = answer
                pos += lo.shape[0]
                self.speculated += lo.shape[0]
        codes = np.array([a[0] for a in found], np.int8)
        if all(len(a) == 1 for a in found):
            return codes
        full = [a if len(a) > 1 else (a[0], lo, hi, False, None, None) for a, lo, hi in zip(found, flo, fhi)]
        lo, hi, again = (np.stack([a[k] for a in full]) for k in range(1, 4))
        if all(a[4] is None for a in full):  # no core to file: the rejected parts only
            return Contracted(codes, lo, hi, again.astype(bool))
        core_lo, core_hi = (np.stack([a[k] if a[k] is not None else a[k - 3] for a in full]) for k in (4, 5))
        return Contracted(codes, lo, hi, again.astype(bool), core_lo, core_hi)

    def _pays(self) -> bool:
        """Whether to go on speculating: a filled call is not free when the boxes classified
        ahead stay in later batches (a filter keeps them for every interval), and the
        descendants of a box a contracting test shrinks are never reached. After
        ``4 capacity`` boxes classified ahead, go on only while a third of them were used."""
        return self.speculated < 4 * self.capacity or 3 * self.reused >= self.speculated

    def _descendants(self, depth, lo, hi, count):
        """Up to ``count`` descendants of the boxes, generation by generation:
        ``[(depth, lo, hi), ...]``. Only boxes wider than ``eps`` have children."""
        out = []
        while count > 0:
            wide = np.max(hi - lo, axis=1) > self.eps
            if not wide.any():
                break
            lo, hi = bisect_boxes(lo[wide], hi[wide], self.ratio)
            depth += 1
            out.append((depth, lo[:count], hi[:count]))
            count -= out[-1][1].shape[0]
        return out


def frontier_sivia(
    classify: Callable,
    X0: Interval,
    eps: float,
    *,
    max_frontier: int = 2_000_000,
    keep_rejected: bool = False,
    max_boxes: int | None = None,
    max_memory: int | None = None,
    progress: bool = False,
    label: str = "sivia",
    on_level: Callable | None = None,
    checkpoint: str | None = None,
    checkpoint_every: float = 30.0,
    lookahead: int | None = None,
    fingerprint: str | None = None,
    totals: Callable[[], dict] | None = None,
    split_ratio: float = 0.5,
) -> SiviaResult:
    """The breadth-first frontier engine behind :func:`sivia_test` and
    :func:`ivjax.estimate_parameters`.

    ``classify(lo, hi) -> codes`` (or a :class:`Contracted`: codes and the boxes shrunk,
    the removed parts filed as rejected) is a host function on numpy arrays ``(N, n)``
    returning one code per box (:data:`REJECTED`, :data:`INNER`, :data:`UNDETERMINED`, or
    :data:`FAILED` when the test could not be evaluated on the box, e.g. a validated
    integration that failed; a FAILED box is treated as an UNDETERMINED one: bisected
    while wider than ``eps``, else boundary); it sees a whole level (or a piece of at
    most ``max_frontier`` boxes) at once. ``X0``: an :class:`Interval`, checked here with
    ``eps``, or a :class:`~ivjax._src.arguments.HostBox`, the prior box a public entry
    point (:func:`sivia`, :func:`sivia_test`, :func:`ivjax.estimate_parameters`) checked
    with ``eps`` and hands on, not checked again. Other arguments as in
    :func:`sivia_test`, and:

    - ``max_memory``: a budget in bytes for what the run keeps: the stack of frontiers
      still to classify and the boxes found so far (at a fine ``eps``, millions of
      boundary boxes). Before a classified frontier is filed, the bytes it adds (its
      boxes and the children of the ones to bisect) are counted; when the total would
      exceed the budget, the run stops with :class:`~ivjax.SiviaLimitError` (as it does
      beyond ``max_boxes`` evaluations). ``None``: :func:`default_max_memory`, half of
      the machine's memory (or of a smaller control-group limit). The budget does not
      count the classifier's own memory nor transient copies (a frontier cut into
      pieces, the final paving's concatenation), hence the margin of the default;
    - ``on_level(depth, frontier, (inner, boundary, rejected))``: called after each level;
    - ``checkpoint``: a file (in an existing folder) where the whole state (the stack of
      frontiers, the boxes found so far, the statistics, the running totals) is saved at
      most every ``checkpoint_every`` seconds (and at the end of each level when it is
      0), and when a limit stops the run; when the file exists at the start, the run
      resumes from it. The stack is saved in order and the classifier is a function of
      the boxes, so a resumed run ends with the same paving, box for box;
    - ``fingerprint``: a digest of everything that defines the problem (the caller's),
      saved in the checkpoint: a checkpoint whose fingerprint, prior box, eps or format
      differ raises :class:`~ivjax.CheckpointMismatchError` instead of resuming;
    - ``totals``: ``totals() -> {name: number}``, the caller's running counters, saved
      (added to those of earlier runs) with each checkpoint; a resumed run exposes the
      saved ones as ``paving.meta["resumed_totals"]`` for the caller to add to its own;
    - ``lookahead``: the classifier's batch size, when a call costs the same for fewer
      boxes (a compiled kernel padding its input): each call is filled with descendants
      of the level's boxes whose codes later levels reuse (:class:`_Lookahead`; the
      same paving, in fewer calls). ``result.levels`` then count the boxes each level
      filed, as without it, and ``paving.meta["lookahead"]`` how many were classified
      ahead and how many of those a level used;
    - ``split_ratio``: where a box is split along its widest side (:func:`bisect_boxes`),
      0.5 the midpoint.

    A limit (``max_boxes``, ``max_memory``) raises :class:`~ivjax.SiviaLimitError` whose
    ``partial`` attribute is the :class:`SiviaResult` so far: the frontier in hand filed
    by its codes and every box not classified down to ``eps`` (the ones to bisect, the
    stack) counted as boundary, so it is still a guaranteed outer approximation and its
    volumes still add up to ``vol(X0)``; ``paving.meta["partial"]`` is True and
    ``meta["unresolved"]`` counts those boxes.

    ``paving.meta`` also holds: ``failed_boundary`` (boundary boxes whose last code was
    FAILED; each level's ``"failed"`` counts its FAILED codes), ``resumed`` (whether the
    run started from a checkpoint), ``resumed_totals`` (the caller's totals saved by the
    earlier runs, ``{}`` when not resumed), ``memory_peak`` (the most bytes the run
    counted) and ``max_memory`` (the budget). ``result.seconds`` and
    ``meta["lookahead"]`` are totals over the resumed runs (up to their last checkpoint:
    work after it was done again).
    """
    if not isinstance(X0, HostBox):  # not checked by a public entry point
        check_eps(eps, label)
        X0 = host_box(X0)
    lo0, hi0 = X0.lo, X0.hi
    budget = _memory_budget(max_memory, label)
    checkpoint = _checkpoint_path(checkpoint, label)
    if totals is not None and not callable(totals):
        raise TypeError(f"{label}: totals must be a function returning a dict of numbers, or None; got {totals!r}")
    if totals is not None:
        _flat_numbers(totals(), label)  # refused now, not at the first save after the work it keeps
    if fingerprint is not None and not isinstance(fingerprint, str):
        raise TypeError(f"{label}: fingerprint must be a string (a hex digest of the problem) or None")
    t0 = time.perf_counter()
    state = _FrontierState(lo0, hi0, eps, keep_rejected, fingerprint, split_ratio)
    if checkpoint is not None and os.path.exists(checkpoint):
        state.load(checkpoint, label)
    if process_count() > 1:  # one search over several processes (ivjax._src.processes)
        settings = (eps, max_frontier, max_boxes, keep_rejected, split_ratio, lookahead)
        same_problem("|".join([str(fingerprint), lo0.tobytes().hex(), hi0.tobytes().hex(), repr(settings)]), label)
        classify = shared_classifier(classify, label)
        budget = int(agreed(budget, label, "the memory budget"))  # every process stops at the same level
        evaluated = state.evaluated if state.resumed else -1
        if agreed(evaluated, label, "the checkpoint", min) != agreed(evaluated, label, "the checkpoint", max):
            raise ProcessMismatchError(
                f"{label}: the processes did not start from the same state (checkpoint {checkpoint!r} is not the "
                "same file for all of them): give every process the same checkpoint path on a shared file system"
            )
    ahead = _Lookahead(classify, lookahead, eps, split_ratio) if lookahead else None
    peak = state.held

    def lookahead_counts():
        now = {"classified_ahead": ahead.speculated, "reused": ahead.reused} if ahead is not None else {}
        return _add_totals(state.ahead_before, now)

    def save():
        if not is_leader():  # process 0 writes the checkpoint of a multi-process search
            return
        mine = _flat_numbers(totals(), label) if totals is not None else {}
        state.save(
            checkpoint,
            state.seconds_before + time.perf_counter() - t0,
            lookahead_counts(),
            _add_totals(state.resumed_totals, mine),
        )

    def result(pav, levels, evaluated):
        counts = lookahead_counts()
        if ahead is not None or any(counts.values()):
            pav.meta["lookahead"] = counts
        pav.meta.update(
            resumed=state.resumed, resumed_totals=dict(state.resumed_totals), memory_peak=peak, max_memory=budget
        )
        vol0 = float(np.prod(hi0 - lo0))
        total = pav.inner_volume + pav.boundary_volume + pav.meta["rejected_volume"]
        verr = abs(total - vol0) / vol0 if vol0 > 0 else 0.0
        return SiviaResult(pav, levels, evaluated, state.seconds_before + time.perf_counter() - t0, verr)

    saved = time.perf_counter()
    while state.stack:
        if checkpoint is not None and time.perf_counter() - saved >= checkpoint_every:
            save()
            saved = time.perf_counter()
        depth, flo, fhi = state.pop()
        if flo.shape[0] > max_frontier:  # frontier cap: split, process depth-first
            # copies, not views: a view would keep the whole frontier alive while the
            # byte count says only its pieces are held
            for s in reversed(range(0, flo.shape[0], max_frontier)):
                state.push(depth, flo[s : s + max_frontier].copy(), fhi[s : s + max_frontier].copy())
            continue
        tl = time.perf_counter()
        raw = ahead(depth, flo, fhi) if ahead is not None else classify(flo, fhi)
        box_lo, box_hi = flo, fhi
        filed = _contracted_frontier(raw, flo, fhi, label)
        codes, (flo, fhi), again = filed.codes, filed.core, filed.again
        masks = state.masks(flo, fhi, codes, again)
        # counted before filing: the state held, this frontier, and what filing it adds
        # (its found boxes and the children of the bisected ones, not yet created)
        held, need = state.held + _nbytes(flo, fhi), state.need(flo, masks)
        slabs = 2 * 2 * flo.shape[1] * flo.size * flo.itemsize  # removed parts, at most 2 n boxes a box
        if state.keep_rejected and filed.kept[0] is not box_lo:
            need += slabs
        if flo is not filed.kept[0]:
            need += slabs
        over_boxes = max_boxes is not None and state.evaluated + flo.shape[0] > max_boxes
        if over_boxes or held + need > budget:
            if checkpoint is not None:
                # the state as before this frontier: a resumed run classifies it again
                state.push(depth, box_lo, box_hi)
                save()
                state.pop()
            peak = max(peak, held)
            state.file_removed((box_lo, box_hi), filed)
            partial = result(*state.stop(depth, flo, fhi, codes, masks))
            where = f"depth {depth}, {partial.boxes_evaluated} boxes evaluated, {held} bytes held"
            kept = (
                f"; the state is saved in checkpoint {checkpoint!r}: run again with a larger limit to go on from there"
                if checkpoint is not None
                else ""
            )
            tail = (
                f"{kept}. The paving so far (boxes not classified down to eps counted as boundary, still an outer "
                "approximation) is this exception's .partial"
            )
            if over_boxes:
                err = SiviaLimitError(
                    f"{label}: more than max_boxes={max_boxes} boxes evaluated ({where}); increase eps or "
                    f"max_boxes{tail}"
                )
            else:
                which = (
                    "max_memory" if max_memory is not None else "the default max_memory (half of this machine's memory)"
                )
                err = SiviaLimitError(
                    f"{label}: going on needs more memory than {which} = {budget} bytes allows ({where} by the stack "
                    f"of boxes to classify and the boxes found; filing this frontier needs {need} more). Use a larger "
                    f"eps (fewer boundary boxes), a larger max_memory, or a checkpoint to resume from{tail}"
                )
            err.partial = partial
            raise err
        peak = max(peak, held + need)
        state.file_removed((box_lo, box_hi), filed)
        state.record(depth, flo, fhi, codes, masks)
        ins, small, rej, split, redo = masks
        dt = time.perf_counter() - tl
        state.levels[depth]["seconds"] += dt
        if on_level is not None:
            on_level(depth, int(flo.shape[0]), (int(ins.sum()), int(small.sum()), int(rej.sum())))
        if progress:
            print(
                f"{label} depth {depth:3d}: frontier {flo.shape[0]:9d}  inner {int(ins.sum()):8d}  "
                f"boundary {int(small.sum()):8d}  rejected {int(rej.sum()):8d}  bisected {int(split.sum()):8d}  "
                f"{flo.shape[0] / max(dt, 1e-9):9.0f} boxes/s  {state.held / 2**20:9.1f} MiB held",
                file=sys.stderr,
                flush=True,
            )
    pav = state.paving()
    return result(pav, [state.levels[d] for d in sorted(state.levels)], state.evaluated)


def inclusion_test(F: Callable, Y: Interval) -> Callable:
    """Classifier for ``F([x]) ⊆ Y`` from a batched inclusion function ``F``."""

    def test(boxes: Interval):
        img = F(boxes)
        if img.shape[-1:] != Y.shape[-1:]:
            raise ValueError(f"f's output has shape {img.shape[1:]} but Y has shape {Y.shape}")
        inside = jnp.all(subset(img, Y), axis=-1)
        out = jnp.any(disjoint(img, Y), axis=-1)
        return select(out, REJECTED, select(inside, INNER, UNDETERMINED))

    return test


def sivia(
    f: Callable,
    X0: Interval,
    Y: Interval,
    eps: float,
    *,
    form: str = "natural",
    chunk_size: int = 65536,
    max_frontier: int = 2_000_000,
    keep_rejected: bool = False,
    max_boxes: int | None = None,
    max_memory: int | None = None,
    progress: bool = False,
    devices: int | None = None,
    contract: bool = False,
    sweeps: int = 1,
) -> SiviaResult:
    """Set inversion ``f^{-1}(Y) ∩ X0`` (report Alg. II.1), breadth-first.

    Args:
        f: plain JAX function ``f(x) -> y`` for ``x`` of shape ``(n,)``,
            ``y`` of shape ``(m,)`` (or scalar for ``m = 1``), float-valued; lifted
            automatically.
        X0: prior box ``(n,)``, bounded.
        Y: target box ``(m,)``.
        eps: precision (widest side of boundary boxes), a number > 0.
        form: ``"natural"`` (``lift(f)``), ``"centered"`` (mean-value form)
            or ``"both"`` (their intersection: the tightest, costs both).
        chunk_size, max_frontier, keep_rejected, max_boxes, max_memory, progress, devices: as in
            :func:`sivia_test` (boxes per kernel call, the frontier size processed
            at once, keep the rejected boxes, a limit on evaluations, a limit on the bytes
            kept (default: half of the machine's memory), one line per level, local
            devices to shard each chunk over). A limit raises
            :class:`~ivjax.SiviaLimitError` carrying the paving so far as ``.partial``.
        contract: separate each box before classifying it (:func:`ivjax.separator`,
            codac's ``pave(X, SepInverse(f, Y), eps)``): its contraction for
            ``f(x) ∈ Y`` removes a part proved outside (filed as rejected), the one for
            ``f(x) ∉ Y`` a part proved inside (filed as inner boxes, at most ``2 n`` per
            box), and only what is left is classified and bisected; for ``f`` of more than
            two outputs only the first contraction runs (the second takes a backward pass
            per half-line of ``Y``'s complement, ``2 m`` of them). Fewer, costlier box
            evaluations, and a thinner boundary at the same ``eps``: on the annulus at eps
            1e-4, 1/3 of the boxes, the boundary 3.9x thinner, 1.8x the time; on IBEX's
            exponential model (``m = 10``, eps 1e-3) 3/4 of the boxes, 2.1x thinner, 19x
            the time (README "Contracting SIVIA"). Hence not the default.
        sweeps: forward-backward sweeps per contraction (with ``contract`` only; one is
            the cheapest program: more pay where a variable occurs several times in ``f``).

    Returns:
        :class:`SiviaResult` (its ``paving``: inner boxes proved in ``f^{-1}(Y)``).

    The driver runs on the host (it decides how many boxes the next level has), so
    ``sivia`` cannot be called under ``jit``; the inclusion test is what is compiled.
    Domain caveat: for an ``f`` only partly defined on ``X0`` (``sqrt``, ``log`` of
    possibly negative arguments) the interval functions ignore points outside the
    domain (IEEE 1788), so an inner box may contain points where ``f`` is undefined.
    """
    Yb = target_box(Y)
    box = _checked_run("sivia", X0, eps, chunk_size, max_frontier, devices)
    check_map_shape(f, box.n, Yb, "sivia")
    _check_form(form)
    _check_contract(contract, sweeps)
    kernel = _separator_kernel(f, form, int(sweeps)) if contract else _inclusion_kernel(f, form)
    return _run_test(
        kernel,
        box,
        eps,
        chunk_size=chunk_size,
        max_frontier=max_frontier,
        keep_rejected=keep_rejected,
        max_boxes=max_boxes,
        max_memory=max_memory,
        progress=progress,
        test_args=(Yb.lo, Yb.hi),
        devices=devices,
        growth=16 if contract else 4,  # a separator takes seconds to compile per shape
        # off-centre splits, as codac's pave: midpoints of a symmetric prior put box ends on
        # the symmetry axes at every level (the annulus's boundary is 4 % thicker at eps 1e-2)
        split_ratio=_SEPARATOR_SPLIT if contract else 0.5,
    )


def _check_form(form):
    if form not in ("natural", "centered", "both"):
        raise ValueError(
            f"form must be 'natural', 'centered' or 'both', got {form!r} (natural: lift(f); centered: the "
            "mean-value form; both: their intersection)"
        )


# the most outputs for which the complement f(x) ∉ Y is contracted for: it takes one
# backward pass of the whole program per half-line, 2 m of them (IBEX's exponential model,
# m = 10: 10 s instead of 0.96 s for a boundary 0.37e-3 instead of 0.76e-3 thick)
_SEPARATED_OUTPUTS = 2

# where a contracting sivia splits its boxes (codac's pave bisects at 0.49 too)
_SEPARATOR_SPLIT = 0.49


def _check_contract(contract, sweeps):
    check_flag(contract, "contract", "sivia")
    if isinstance(sweeps, bool) or not isinstance(sweeps, (int, np.integer)) or sweeps < 1:
        raise ValueError(f"sivia: sweeps must be a positive integer, not {sweeps!r}")
    if sweeps != 1 and not contract:
        raise ValueError("sivia: sweeps is the separator's, with contract=True only")


def _batched_inclusion(f: Callable, form: str) -> Callable:
    """``F(boxes (b, n)) -> Interval (b, m)`` for ``f`` in the given form."""

    def g(x):
        return jnp.atleast_1d(f(x))

    nat = jax.vmap(lift(g))
    if form == "natural":
        return nat
    cen = jax.vmap(centered(g))
    if form == "centered":
        return cen
    return lambda b: intersect(nat(b), cen(b))


@kernel_cache(32)
def _inclusion_kernel(f: Callable, form: str):
    """One compiled classifier per ``(f, form)``, the target box a runtime argument:
    repeated ``sivia`` calls with the same ``f`` do not recompile (bounded: 32 entries; an
    unhashable ``f`` keyed by identity, :class:`ivjax._src.cache.KernelCache`)."""
    F = _batched_inclusion(f, form)

    def kernel(boxes: Interval, ylo, yhi):
        return inclusion_test(F, Interval._raw(ylo, yhi))(boxes)

    return jax.jit(kernel, compiler_options=compiler_options())


@kernel_cache(32)
def _separator_kernel(f: Callable, form: str, sweeps: int):
    """One compiled separating classifier per ``(f, form, sweeps)`` (the target box a
    runtime argument): ``(codes, kept_lo, kept_hi, core_lo, core_hi)`` for a batch of boxes,
    as a :class:`Contracted` wants them. ``kept``: the box contracted for ``f(x) ∈ Y``;
    ``core``: ``kept`` met with the contraction for ``f(x) ∉ Y`` (for ``f`` of at most
    ``_SEPARATED_OUTPUTS`` outputs; ``kept`` itself beyond), classified by the form's
    inclusion test. REJECTED when ``kept`` is empty, INNER when ``core`` is."""
    F = _batched_inclusion(f, form)

    def g(x):
        return jnp.atleast_1d(f(x))

    def kernel(boxes: Interval, ylo, yhi):
        Y = Interval._raw(ylo, yhi)
        # FAST arithmetic: as rigorous, an ulp wider, two thirds of TIGHT's compile and run
        # time. Both contractions of the same box share its forward pass; contracting the
        # kept part for f(x) ∉ Y instead gave the same pavings on the annulus, 1.5x slower
        if ylo.shape[-1] <= _SEPARATED_OUTPUTS:
            kept, outside = contraction(g, Y, sweeps, 0.01, False, ("in", "out"))(boxes)
            core = intersect(kept, outside)
        else:
            (kept,) = contraction(g, Y, sweeps, 0.01, False, ("in",))(boxes)
            core = kept
        rejected = jnp.any(kept.lo > kept.hi, axis=-1)
        inner = ~rejected & jnp.any(core.lo > core.hi, axis=-1)
        codes = select(rejected, REJECTED, select(inner, INNER, UNDETERMINED))
        # the rows a Contracted does not read still hold sub-boxes: the box, or its kept part
        kept = Interval._raw(
            jnp.where(rejected[:, None], boxes.lo, kept.lo), jnp.where(rejected[:, None], boxes.hi, kept.hi)
        )
        done = (rejected | inner)[:, None]
        core = Interval._raw(jnp.where(done, kept.lo, core.lo), jnp.where(done, kept.hi, core.hi))
        # the inclusion test on what is left: the complement's half-lines are closed, so a
        # core where f sits on a bound of Y (a saturation) is never emptied by them
        more = inclusion_test(F, Y)(core)
        codes = select(codes == UNDETERMINED, more, codes)
        return codes, kept.lo, kept.hi, core.lo, core.hi

    return jax.jit(kernel, compiler_options=compiler_options())


@kernel_cache(32)
def _image_kernel(f: Callable, form: str):
    """One compiled enclosure of ``f`` per ``(f, form)`` for :func:`image_sp`: a second
    call with the same ``f`` does not recompile (bounded: 32 entries; an unhashable ``f``
    keyed by identity, :class:`ivjax._src.cache.KernelCache`)."""
    return jax.jit(_batched_inclusion(f, form), compiler_options=compiler_options())


@kernel_cache(32)
def _test_kernel(test: Callable):
    """:func:`sivia_test`'s classifier compiled, one per test (bounded: 32 entries; an
    unhashable test keyed by identity and jitted through a closure, since ``jax.jit``
    refuses an unhashable callable)."""
    try:
        hash(test)
    except TypeError:

        def fn(boxes, *args):
            return test(boxes, *args)

    else:
        fn = test
    return jax.jit(fn, compiler_options=compiler_options())


def _grid_counts(lo: np.ndarray, hi: np.ndarray, eps: float) -> np.ndarray:
    """Cells per side, ``2^k >= width / eps``: the finest level of the bisection paving."""
    w = hi - lo
    with np.errstate(divide="ignore"):
        k = np.where(w > eps, np.ceil(np.log2(np.where(w > 0, w, 1.0) / eps)), 0.0)
    return (2 ** k.astype(np.int64)).astype(np.int64)


def _edges(lo: float, hi: float, count: int) -> np.ndarray:
    """``count + 1`` monotone edges from ``lo`` to ``hi`` exactly (shared by adjacent cells,
    so the cells cover ``[lo, hi]`` without gaps)."""
    e = lo + (hi - lo) * (np.arange(count + 1) / count)
    e[0], e[-1] = lo, hi
    return np.maximum.accumulate(np.clip(e, lo, hi))


def _hashed(xlo: np.ndarray, xhi: np.ndarray, eps: float, chunk: int):
    """The boxes of ``X`` cut into a regular grid of sides ``<= eps``, in chunks (bounded memory)."""
    for lo, hi in zip(xlo, xhi):
        counts = _grid_counts(lo, hi, eps)
        edges = [_edges(lo[d], hi[d], int(counts[d])) for d in range(lo.size)]
        total = int(np.prod(counts))
        for s in range(0, total, chunk):
            idx = np.unravel_index(np.arange(s, min(total, s + chunk)), tuple(counts))
            yield (
                np.stack([edges[d][idx[d]] for d in range(lo.size)], 1),
                np.stack([edges[d][idx[d] + 1] for d in range(lo.size)], 1),
            )


def _mark(D: np.ndarray, first: np.ndarray, last: np.ndarray) -> None:
    """Add 1 to the cell ranges ``[first, last]`` (rows of ``(k, m)``) in the difference
    array ``D`` (a cumulative sum along every axis then counts the ranges per cell)."""
    ok = np.all(first <= last, axis=1)
    first, last = first[ok], last[ok]
    m = first.shape[1]
    for corner in range(2**m):
        bits = [(corner >> d) & 1 for d in range(m)]
        idx = tuple(np.where(bits[d], last[:, d] + 1, first[:, d]) for d in range(m))
        np.add.at(D, idx, -1 if sum(bits) % 2 else 1)


def image_sp(
    f: Callable,
    X,
    eps: float,
    *,
    form: str = "natural",
    chunk_size: int = 65536,
    max_cells: int = 2**25,
    progress: bool = False,
) -> SiviaResult:
    """Direct image ``f(X)`` enclosed in a regular paving (report Alg. II.2, ImageSP).

    1. *hashing*: pave ``X`` (a box, or a :class:`Paving` whose inner and
       boundary boxes are used) into a regular grid of boxes with sides ``<= eps``,
       generated chunk by chunk;
    2. *evaluation*: enclose ``f`` on each (one compiled kernel), giving image boxes ``U``;
    3. *regularisation*: on the regular grid of sides ``<= eps`` over ``[f](X)`` (the
       finest level of a SIVIA paving of it), a cell inside one image box is inner,
       a cell meeting one is boundary, the others are rejected. Each image box marks
       its ranges of cells in a difference array as soon as it is computed, so memory
       is one chunk of boxes plus one counter per cell (at most ``max_cells``), never
       ``boxes × image boxes``. ``f(X) ⊆`` inner ∪ boundary of the returned paving.

    With ``progress=True`` one line per chunk of hashed boxes goes to stderr.
    """
    check_eps(eps, "image_sp")
    _check_form(form)
    check_positive_integers("image_sp", chunk_size=chunk_size)
    t0 = time.perf_counter()
    if isinstance(X, Paving):
        xlo = np.concatenate([X.inner_lo, X.boundary_lo])
        xhi = np.concatenate([X.inner_hi, X.boundary_hi])
    else:
        box = host_box(
            X,
            "X",
            "image_sp",
            why=": image_sp cuts X into a regular grid of boxes with sides <= eps, so X must be bounded; "
            "give a bounded box (intersect it with the region of interest) or a Paving",
        )
        xlo, xhi = box.lo[None], box.hi[None]
    F = _image_kernel(f, form)
    whole = F(Interval._raw(jnp.asarray(xlo), jnp.asarray(xhi)))  # [f] on each box of X contains its images
    glo, ghi = np.min(np.asarray(whole.lo), 0), np.max(np.asarray(whole.hi), 0)
    with np.errstate(over="ignore"):  # an overflowing width is what the test looks for
        width_ok = np.all(np.isfinite(ghi - glo))
    if not (np.all(np.isfinite(glo)) and np.all(np.isfinite(ghi)) and width_ok):
        raise ValueError(
            "image_sp: f has unbounded enclosures on X (e.g. a division by an interval "
            "containing 0); the image cannot be paved: give an X that excludes where f is unbounded, "
            "or rewrite f so that its interval extension stays bounded there"
        )
    counts = _grid_counts(glo, ghi, eps)
    cells = int(np.prod(counts))
    if cells > max_cells:
        raise ValueError(
            f"image_sp: a regular paving of [f](X) = [{glo.tolist()}, {ghi.tolist()}] with sides <= "
            f"{eps:g} has {cells} cells, more than max_cells={max_cells}; increase eps or max_cells"
        )
    edges = [_edges(glo[d], ghi[d], int(counts[d])) for d in range(glo.size)]
    meet = np.zeros(tuple(counts + 1), np.int32)
    inside = np.zeros(tuple(counts + 1), np.int32)
    n_src = n_img = 0
    for hlo, hhi in _hashed(xlo, xhi, eps, chunk_size):
        img = F(Interval._raw(jnp.asarray(hlo), jnp.asarray(hhi)))
        ulo, uhi = np.asarray(img.lo), np.asarray(img.hi)
        keep = np.all(ulo <= uhi, axis=1)  # empty images (outside f's domain) mark nothing
        ulo, uhi = ulo[keep], uhi[keep]
        n_src += hlo.shape[0]
        n_img += ulo.shape[0]
        if progress:
            print(
                f"image_sp: {n_src} boxes of X evaluated, {n_img} image boxes marked on {cells} cells "
                f"({time.perf_counter() - t0:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
        m = glo.size
        # cell i = [e_i, e_{i+1}] meets [a, b] iff e_i <= b and e_{i+1} >= a; lies inside iff a <= e_i, e_{i+1} <= b
        f_meet = np.stack([np.searchsorted(edges[d][1:], ulo[:, d], "left") for d in range(m)], 1)
        l_meet = np.stack([np.searchsorted(edges[d][:-1], uhi[:, d], "right") - 1 for d in range(m)], 1)
        f_in = np.stack([np.searchsorted(edges[d][:-1], ulo[:, d], "left") for d in range(m)], 1)
        l_in = np.stack([np.searchsorted(edges[d][1:], uhi[:, d], "right") - 1 for d in range(m)], 1)
        _mark(meet, f_meet, np.minimum(l_meet, counts - 1))
        _mark(inside, f_in, np.minimum(l_in, counts - 1))
    for D in (meet, inside):
        for ax in range(D.ndim):
            np.cumsum(D, axis=ax, out=D)
    core = tuple(slice(0, int(c)) for c in counts)
    is_in = inside[core] > 0
    is_bnd = (meet[core] > 0) & ~is_in

    def boxes(mask):
        idx = np.nonzero(mask)
        return (
            np.stack([edges[d][idx[d]] for d in range(len(idx))], 1).reshape(-1, glo.size),
            np.stack([edges[d][idx[d] + 1] for d in range(len(idx))], 1).reshape(-1, glo.size),
        )

    ilo, ihi = boxes(is_in)
    blo, bhi = boxes(is_bnd)
    pav = Paving(ilo, ihi, blo, bhi, glo, ghi)
    vol0 = float(np.prod(ghi - glo))
    # the cells tile the hull exactly (shared edges): their float volume sum differs from
    # vol0 by rounding only, and it factorises over the axes
    cell_total = float(np.prod([np.sum(np.diff(e)) for e in edges]))
    rejected = cell_total - pav.inner_volume - pav.boundary_volume
    verr = abs(cell_total - vol0) / vol0 if vol0 > 0 else 0.0
    pav.meta.update(eps=eps, rejected_volume=rejected, n_source_boxes=n_src, n_image_boxes=n_img, cells=cells)
    return SiviaResult(pav, [], n_src, time.perf_counter() - t0, verr)
