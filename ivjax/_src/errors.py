"""The exceptions of ivjax: one base class, so ``except ivjax.IvjaxError`` catches every
failure that ivjax itself diagnoses (argument errors stay ``ValueError`` / ``TypeError``)."""

from __future__ import annotations

__all__ = [
    "IvjaxError",
    "LiftError",
    "TaylorError",
    "EnclosureError",
    "SiviaLimitError",
    "CheckpointMismatchError",
    "ProcessLostError",
    "ProcessMismatchError",
]


class IvjaxError(Exception):
    """Base class of the errors ivjax raises about a computation it cannot do."""


class LiftError(IvjaxError, NotImplementedError):
    """A primitive without an interval rule, or used in a way that has none."""


class TaylorError(IvjaxError, NotImplementedError):
    """A primitive without a Taylor-series rule (validated integration needs one)."""


class EnclosureError(IvjaxError, RuntimeError):
    """No a priori enclosure could be found above the minimum step."""


class SiviaLimitError(IvjaxError, RuntimeError):
    """A SIVIA run (or a parameter estimation) would exceed ``max_boxes`` evaluations or its
    ``max_memory`` budget. ``.partial`` holds the result so far (a ``SiviaResult`` whose
    unclassified boxes are boundary, so it is still a valid outer approximation and its
    volumes add up); the message says how far the run got and what to change."""


class CheckpointMismatchError(IvjaxError, ValueError):
    """A checkpoint (or a saved sweep case) was made by another problem: its fingerprint
    (model program, data, error bounds, prior, eps, integrator configuration) differs from
    the one of the run asked for, so resuming from it would report another problem's
    boxes. Delete the file, or give another path, to start again."""


class ProcessLostError(IvjaxError, RuntimeError):
    """A process of a multi-process run (``jax.distributed``) stopped answering: it died or
    was preempted. Start every process again with the same checkpoint to resume."""


class ProcessMismatchError(IvjaxError, ValueError):
    """The processes of a multi-process run were not given the same problem (another model,
    data, error bounds, prior, eps or configuration): their shares of a search would not
    add up to the search of any one problem."""
