"""The exceptions ivjax raises when it cannot compute what was asked (all are
:class:`IvjaxError`).
"""

from ._src.errors import *  # noqa: F403  (the public names: ivjax._src.errors.__all__)
from ._src.errors import __all__  # noqa: F401
