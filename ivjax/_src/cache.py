"""Compiling kernels: an opt-in persistent cache (JAX's compilation cache), and the XLA
options chosen per kernel by its batch size."""

from __future__ import annotations

import os

import jax

DEFAULT_DIRECTORY = os.path.join("~", ".cache", "ivjax", "xla")

#: Boxes per device up to which :func:`compiler_options` asks for XLA CPU's classic
#: (non-MLIR) fusion emitters.
SMALL_BATCH = 128
CLASSIC_EMITTERS = {"xla_cpu_use_fusion_emitters": False}


def compiler_options(batch_per_device: int) -> dict | None:
    """XLA options for a validated kernel run on ``batch_per_device`` boxes per device.

    XLA CPU's MLIR fusion emitters (its default) generate faster loops over long batches
    but take much longer to compile a validated integrator, whose program is large and
    mostly small loops. On this project's 2-core machine (batch model of
    ``benchmarks/ode_batch.py``, doubleton, order 8; both settings in one session) the
    classic emitters compiled Van der Pol's single-box integrator in 3.8 s instead of
    7.2 s and ran 64 boxes 27 % faster (9,460 against 7,420 box-steps/s), but ran 512
    boxes 14 % and 4096 boxes 22 % slower; the test suite took 354 s instead of 443 s.
    So: the classic emitters up to :data:`SMALL_BATCH` boxes per device, XLA's default
    above. Pass the result as ``jax.jit(..., compiler_options=...)``. The options change
    how XLA generates code, not the arithmetic: every kernel rounds outward the same way.
    """
    return CLASSIC_EMITTERS if batch_per_device <= SMALL_BATCH else None


def at_top_level() -> bool:
    """Whether no JAX transformation is tracing the caller: only then may a ``jax.jit``
    carry ``compiler_options`` (JAX refuses them on a nested jit)."""
    try:
        from jax._src.core import trace_state_clean
    except ImportError:  # pragma: no cover - a JAX without it: never pass options
        return False
    return bool(trace_state_clean())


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
