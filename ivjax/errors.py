"""The exceptions ivjax raises when it cannot compute what was asked (all are
:class:`IvjaxError`).
"""

from ._src.errors import (
    EnclosureError,
    IvjaxError,
    LiftError,
    SiviaLimitError,
    TaylorError,
)

__all__ = ["IvjaxError", "LiftError", "TaylorError", "EnclosureError", "SiviaLimitError"]
