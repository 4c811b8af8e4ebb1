"""Validated integration of ``x' = f(x, p)`` (DESIGN §5): a priori enclosure, mean-value
and Lohner steps, the host-side :func:`integrate` and the jit-safe batched core
:func:`integrate_boxes`.
"""

from ._src.ode import *  # noqa: F403  (the public names: ivjax._src.ode.__all__)
from ._src.ode import __all__  # noqa: F401
