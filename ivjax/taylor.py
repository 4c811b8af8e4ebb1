"""Interval Taylor-mode AD over a model's jaxpr (DESIGN §4): enclosures of the normalised
Taylor coefficients of an ODE solution and, as forward-mode tangents, their Jacobians.
"""

from ._src.taylor import (
    TaylorError,
    extend_parameters,
    extend_time,
    ode_taylor_kernel,
    taylor_coefficients,
    variational_system,
)

__all__ = [
    "taylor_coefficients",
    "variational_system",
    "extend_parameters",
    "extend_time",
    "TaylorError",
    "ode_taylor_kernel",
]
