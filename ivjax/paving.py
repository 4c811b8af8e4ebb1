"""Pavings: inner and boundary boxes of a set, volumes, save/load."""

from ._src.paving import *  # noqa: F403  (the public names: ivjax._src.paving.__all__)
from ._src.paving import __all__  # noqa: F401
