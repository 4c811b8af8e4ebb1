"""Validated integration of ``x' = f(x, p)`` (DESIGN §5): a priori enclosure, mean-value
and Lohner steps, the host-side :func:`integrate` and the jit-safe batched core
:func:`integrate_boxes`.
"""

from ._src.ode import (
    ENCLOSURE_FAILED,
    INVALID_TIME_GRID,
    METHODS,
    OK,
    STATUS_MESSAGES,
    EnclosureError,
    IntegratorConfig,
    ODEResult,
    a_priori_enclosure,
    box_step,
    doubleton_step,
    high_order_enclosure,
    integrate,
    integrate_boxes,
    lohner_step,
    mean_value_step,
    taylor_step_parts,
)

__all__ = [
    "integrate",
    "integrate_boxes",
    "IntegratorConfig",
    "ODEResult",
    "EnclosureError",
    "a_priori_enclosure",
    "taylor_step_parts",
    "mean_value_step",
    "lohner_step",
    "doubleton_step",
    "box_step",
    "high_order_enclosure",
    "OK",
    "ENCLOSURE_FAILED",
    "INVALID_TIME_GRID",
    "STATUS_MESSAGES",
    "METHODS",
]
