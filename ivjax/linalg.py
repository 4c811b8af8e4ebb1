"""Interval linear algebra: outward-rounded matrix products and a verified enclosure of the
inverse of a point matrix.
"""

from ._src.linalg import *  # noqa: F403  (the public names: ivjax._src.linalg.__all__)
from ._src.linalg import __all__  # noqa: F401
