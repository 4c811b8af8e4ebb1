"""One search over several processes: JAX's multi-process runtime shares the frontier.

After ``jax.distributed.initialize()`` (one call per process, before any JAX computation:
see :func:`initialize`), :func:`ivjax.sivia.frontier_sivia` and so every SIVIA and
``estimate_parameters`` run split each frontier level between the processes: process ``i``
of ``P`` classifies rows ``i·⌈k/P⌉ ..`` of the level's ``k`` boxes on its own devices, and
the answers are gathered (``jax.experimental.multihost_utils.process_allgather``, XLA's
collectives: gloo between CPU processes) so that every process files the same answers and
holds the same next frontier. A box's answer does not depend on which process or chunk
classified it (the kernels are vmapped over boxes, and the chunk shapes follow the box
counts), so the paving is the one process's, box for box. Only process 0 writes
checkpoints (and the command line's results).

Nothing is sent but the answers: the boxes themselves are computed by every process (the
bisection is cheap and deterministic), so a level costs one gather of ``k`` codes (and,
for a contracting test, of ``k`` contracted boxes).

A process that dies makes the gather fail in the others (gloo: the connection closed by
the peer; otherwise JAX's heartbeat timeout): :class:`ProcessLostError` says so, and the
run, started again with the same checkpoint, resumes from the last checkpoint. (JAX's
runtime may then end the surviving process at exit, when it waits for the lost one at its
shutdown barrier: the command line exits at once with code 6 instead.)
"""

from __future__ import annotations

import dataclasses
import hashlib

import jax
import numpy as np

from .errors import ProcessLostError, ProcessMismatchError

__all__ = ["agreed", "barrier", "initialize", "is_leader", "process_count", "same_problem", "shared_classifier"]


def process_count() -> int:
    """The processes of this run (1 unless ``jax.distributed.initialize()`` was called)."""
    return jax.process_count()


def is_leader() -> bool:
    """Whether this process writes the run's files (checkpoints, results): process 0."""
    return jax.process_index() == 0


def initialize(coordinator: str | None, num_processes: int | None, process_id: int | None, heartbeat_s: int = 30):
    """``jax.distributed.initialize`` for CPU processes (gloo collectives), or from the
    scheduler's environment when all three are ``None`` (SLURM's variables, as JAX reads
    them). Must run before any JAX computation of the process."""
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    if coordinator is None and num_processes is None and process_id is None:
        jax.distributed.initialize(heartbeat_timeout_seconds=heartbeat_s)
    else:
        jax.distributed.initialize(
            coordinator_address=coordinator,
            num_processes=num_processes,
            process_id=process_id,
            heartbeat_timeout_seconds=heartbeat_s,
        )


def _gather(x: np.ndarray, label: str, what: str) -> np.ndarray:
    """``(P,) + x.shape``: every process's ``x`` (the same shape and dtype on each)."""
    from jax.experimental import multihost_utils

    try:
        return np.asarray(multihost_utils.process_allgather(np.ascontiguousarray(x), tiled=False))
    except Exception as exc:  # gloo's and the coordination service's errors are plain ones
        raise ProcessLostError(
            f"{label}: process {jax.process_index()} of {jax.process_count()} could not gather {what} from the "
            f"others ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}): a process stopped. "
            "Start every process again with the same checkpoint: the run resumes from its last checkpoint"
        ) from None


def agreed(value: float, label: str, what: str, reduce=min) -> float:
    """``reduce`` (``min`` by default) of a number over the processes: what a decision every
    process must take the same way is based on (a memory budget, the state resumed)."""
    got = _gather(np.array([float(value)]), label, what)[:, 0]
    return float(reduce(got))


def same_problem(description: str, label: str) -> None:
    """Raise :class:`ProcessMismatchError` in every process unless every process describes
    its problem by the same string (a fingerprint of the model, data, prior and settings):
    each one compares the SHA-256 digests of all."""
    if process_count() == 1:
        return
    digest = np.frombuffer(hashlib.sha256(description.encode()).digest(), np.uint8)
    got = _gather(digest, label, "the problem's fingerprint")
    differ = [i for i in range(got.shape[0]) if not np.array_equal(got[i], got[0])]
    if differ:
        raise ProcessMismatchError(
            f"{label}: the processes of this run were not given the same problem: process(es) {differ} differ from "
            "process 0 (model, data, error bounds, prior, eps or settings); give every process the same problem"
        )


def barrier(what: str) -> None:
    """Wait until every process of the run gets here (nothing with one process)."""
    if process_count() > 1:
        _gather(np.zeros(1), "ivjax", what)


def _rows_padded(a: np.ndarray, rows: int) -> np.ndarray:
    if a.shape[0] == rows:
        return a
    return np.concatenate([a, np.repeat(a[:1], rows - a.shape[0], axis=0)])


def _gather_rows(a, per: int, k: int, label: str):
    """Every process's ``per`` rows of ``a`` (``None`` stays ``None``), in process order,
    trimmed to ``k``. The gathered shape is rounded up to a power of two of rows, so that
    the levels of a search reuse a few compiled gathers."""
    if a is None:
        return None
    a = np.asarray(a)
    wire = a.astype(np.uint8) if a.dtype == bool else a
    size = 1 << max(int(per) - 1, 0).bit_length()
    got = _gather(_rows_padded(wire, size), label, "a frontier's answers")[:, :per]
    out = got.reshape((-1,) + a.shape[1:])[:k]
    return out.astype(bool) if a.dtype == bool else out


def shared_classifier(classify, label: str):
    """``classify`` with each call's boxes split between the processes and the answers
    gathered (module doc); ``classify`` itself when there is one process."""
    if process_count() == 1:
        return classify

    def shared(lo, hi):
        P, i, k = process_count(), jax.process_index(), lo.shape[0]
        per = -(-k // P)
        a, b = min(k, i * per), min(k, (i + 1) * per)
        # a process with no rows of its own classifies a copy of the first box (discarded):
        # every process makes the same collective calls
        mine_lo = _rows_padded(lo[a:b] if b > a else lo[:1], per)
        mine_hi = _rows_padded(hi[a:b] if b > a else hi[:1], per)
        raw = classify(mine_lo, mine_hi)
        if dataclasses.is_dataclass(raw):  # a contracting answer (ivjax.sivia.Contracted): row arrays or None
            names = [f.name for f in dataclasses.fields(raw)]
            return type(raw)(**{f: _gather_rows(getattr(raw, f), per, k, label) for f in names})
        return _gather_rows(np.asarray(raw), per, k, label)

    return shared
