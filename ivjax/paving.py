"""Pavings: inner and boundary boxes of a set, volumes, save/load."""

from ._src.paving import (
    Paving,
    box_volumes,
)

__all__ = ["Paving", "box_volumes"]
