"""Files written whole or not at all."""

from __future__ import annotations

import contextlib
import os


@contextlib.contextmanager
def atomic_write(path: str, mode: str = "w", **open_args):
    """Write to ``path + ".tmp"``, then rename it over ``path``: a run interrupted (even
    killed) while writing leaves the previous file, never a truncated one. Resumable runs
    rely on it: a sweep takes an existing ``summary.json`` for a finished case."""
    tmp = path + ".tmp"
    with open(tmp, mode, **open_args) as fh:
        yield fh
    os.replace(tmp, path)
