"""Forward-backward contractors over a function's jaxpr (HC4-revise, DESIGN §3):
:func:`contractor` shrinks a box to a smaller one that keeps every ``x`` with ``f(x) ∈ Y``
(``outside=True``: with ``f(x) ∉ Y``), :func:`separator` returns both.

Backward (projection) rules live in the primitive table next to the forward ones
(:func:`ivjax.rules.defbackward`); a primitive without one contracts nothing.
"""

from ._src.contractor import *  # noqa: F403  (the public names: ivjax._src.contractor.__all__)
from ._src.contractor import __all__  # noqa: F401
