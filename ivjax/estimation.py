"""Bounded-error state and parameter estimation (DESIGN §7): causal and non-causal state
estimators, parameter estimation by SIVIA whose test integrates the model.
"""

from ._src.estimation import *  # noqa: F403  (the public names: ivjax._src.estimation.__all__)
from ._src.estimation import __all__  # noqa: F401
