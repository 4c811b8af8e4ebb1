"""Rigorous elementary functions on intervals (``exp``, ``log``, ``sin``, ...): correctly
enclosed whatever XLA's own transcendental functions return (DESIGN §2).
"""

from ._src.elementary import *  # noqa: F403  (the public names: ivjax._src.elementary.__all__)
from ._src.elementary import __all__  # noqa: F401
