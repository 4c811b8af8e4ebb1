"""An opt-in persistent cache of compiled kernels (JAX's compilation cache)."""

from __future__ import annotations

import os

import jax

DEFAULT_DIRECTORY = os.path.join("~", ".cache", "ivjax", "xla")


def enable_compilation_cache(directory: str | None = None, min_compile_seconds: float = 1.0) -> str:
    """Keep the compiled XLA programs of this process in ``directory`` and reuse them in
    later processes: a second ``ivjax estimate`` or ``python -m ivjax.demo`` of the same
    model skips the XLA compile of its filter kernel (the flight kernel's ~1 minute);
    tracing the model still runs.

    Args:
        directory: the cache folder (created if needed); default ``$IVJAX_CACHE_DIR`` or
            ``~/.cache/ivjax/xla``.
        min_compile_seconds: programs that compile faster than this are not stored.

    Returns:
        The folder used. This sets process-wide JAX options
        (``jax_compilation_cache_dir`` and its thresholds); the command line and the demo
        call it unless given ``--no-cache``; a library user opts in.
    """
    directory = directory or os.environ.get("IVJAX_CACHE_DIR") or DEFAULT_DIRECTORY
    directory = os.path.abspath(os.path.expanduser(directory))
    os.makedirs(directory, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", directory)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return directory
