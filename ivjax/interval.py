"""Intervals and boxes: the :class:`Interval` pytree (two float64 arrays), outward-rounded
arithmetic and set operations (DESIGN §1, §2).

The module is callable: ``ivjax.interval(x)`` / ``ivjax.interval(lo, hi)`` is
:func:`interval`, the tightest enclosure of a number or decimal string.
"""

from ._src.interval import *  # noqa: F403  (the public names: ivjax._src.interval.__all__)
from ._src.interval import __all__  # noqa: F401
