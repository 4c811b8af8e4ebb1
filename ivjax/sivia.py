"""Set inversion by breadth-first SIVIA over a frontier of boxes, and ImageSP (DESIGN §6).

The module is callable: ``ivjax.sivia(f, X0, Y, eps)`` is :func:`sivia`.
"""

from ._src.sivia import (
    INNER,
    REJECTED,
    UNDETERMINED,
    SiviaResult,
    bisect_boxes,
    image_sp,
    inclusion_test,
    sivia,
    sivia_test,
)

__all__ = [
    "sivia",
    "sivia_test",
    "image_sp",
    "SiviaResult",
    "REJECTED",
    "INNER",
    "UNDETERMINED",
    "bisect_boxes",
    "inclusion_test",
]
