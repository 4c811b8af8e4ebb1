"""Fingerprints: one digest of everything that defines a computation, so that saved
state (a checkpoint, a finished sweep case) is reused only by the problem that made it.

A model enters by its traced program, not by its Python identity or source: the jaxpr
printed at the given argument shapes (every primitive, its parameters and literals) and
the values of the constants it closes over. Two functions that compute the same program
share a fingerprint; editing a coefficient, even one captured from a numpy array,
changes it.
"""

from __future__ import annotations

import dataclasses
import hashlib
from collections.abc import Callable

import jax
import numpy as np

__all__ = ["Fingerprint", "program_text"]


def program_text(fn: Callable, *shapes) -> tuple[str, list[np.ndarray]]:
    """``(jaxpr text, constants)`` of ``fn`` traced at ``shapes`` (``ShapeDtypeStruct``)."""
    closed = jax.make_jaxpr(fn)(*shapes)
    return str(closed.jaxpr), [np.asarray(c) for c in closed.consts]


class Fingerprint:
    """A sha256 fed with labelled pieces; :meth:`hexdigest` is the fingerprint.

    Each piece is written with its label, type, shape and dtype, so that different
    layouts of the same bytes never collide."""

    def __init__(self):
        self._h = hashlib.sha256()

    def _put(self, label: str, kind: str, payload: bytes) -> None:
        head = f"{label}\x00{kind}\x00{len(payload)}\x00".encode()
        self._h.update(head)
        self._h.update(payload)

    def add(self, label: str, value) -> Fingerprint:
        """Add ``value``: ``None``, a number, a string, an array, a dataclass, or a tuple /
        list / dict of those (an ``Interval`` is a dataclass of its two bounds)."""
        if value is None or isinstance(value, (bool, int, float, str)):
            self._put(label, type(value).__name__, repr(value).encode())
        elif isinstance(value, (np.ndarray, np.generic, jax.Array)):
            a = np.ascontiguousarray(np.asarray(value))
            self._put(label, f"array{a.shape}{a.dtype.str}", a.tobytes())
        elif dataclasses.is_dataclass(value):
            self.add(label + ":" + type(value).__name__, dataclasses.asdict(value))
        elif isinstance(value, dict):
            for k in sorted(value, key=str):
                self.add(f"{label}.{k}", value[k])
        elif isinstance(value, (tuple, list)):
            self._put(label, "seq", str(len(value)).encode())
            for i, v in enumerate(value):
                self.add(f"{label}[{i}]", v)
        else:
            raise TypeError(f"fingerprint: cannot fingerprint {label} of type {type(value).__name__}")
        return self

    def add_program(self, label: str, fn: Callable | None, *shapes) -> Fingerprint:
        """Add the traced program of ``fn`` at ``shapes`` (``None``: no function)."""
        if fn is None:
            return self.add(label, None)
        text, consts = program_text(fn, *shapes)
        return self.add(label, (text, consts))

    def hexdigest(self) -> str:
        return self._h.hexdigest()
