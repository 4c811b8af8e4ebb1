"""Set inversion by breadth-first SIVIA over a frontier of boxes, and ImageSP (DESIGN §6).

The module is callable: ``ivjax.sivia(f, X0, Y, eps)`` is :func:`sivia`.
"""

from ._src.sivia import *  # noqa: F403  (the public names: ivjax._src.sivia.__all__)
from ._src.sivia import __all__  # noqa: F401
