"""Interval linear algebra: outward-rounded matrix products and a verified enclosure of the
inverse of a point matrix.
"""

from ._src.linalg import (
    matmul,
    matvec,
    verified_inverse,
)

__all__ = ["matmul", "matvec", "verified_inverse"]
