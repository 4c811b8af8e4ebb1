"""Bounded-error state and parameter estimation (DESIGN §7): causal and non-causal state
estimators, parameter estimation by SIVIA whose test integrates the model.
"""

from ._src.estimation import (
    INCONSISTENT,
    STATUS_MESSAGES,
    StateEstimate,
    estimate_parameters,
    estimate_state,
)

__all__ = ["estimate_state", "estimate_parameters", "StateEstimate", "INCONSISTENT", "STATUS_MESSAGES"]
