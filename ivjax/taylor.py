"""Interval Taylor-mode AD over a model's jaxpr (DESIGN §4): enclosures of the normalised
Taylor coefficients of an ODE solution and, as forward-mode tangents, their Jacobians.
"""

from ._src.taylor import *  # noqa: F403  (the public names: ivjax._src.taylor.__all__)
from ._src.taylor import __all__  # noqa: F401
