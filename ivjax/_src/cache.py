"""Compiling kernels: an opt-in persistent cache (JAX's compilation cache), the XLA
options of every kernel: the one XLA's NaN semantics need (:data:`SEMANTICS`), a speed one
(:data:`VECTORS`), and the emitters chosen by batch size; the notices that a long
compile has begun (:data:`compile_log`); and the one cache of kernels built per user
function (:func:`kernel_cache`)."""

from __future__ import annotations

import collections
import dataclasses
import functools
import logging
import os
import sys
import threading

import jax
import jax.numpy as jnp
import numpy as np

DEFAULT_DIRECTORY = os.path.join("~", ".cache", "ivjax", "xla")

#: The package's logger (README, "Global state"): its notices are INFO records, shown on
#: stderr by default (:func:`install_notice_handler`); ``logging.getLogger("ivjax")
#: .setLevel(logging.WARNING)`` silences them.
LOGGER_NAME = "ivjax"
#: Notices that a kernel is being compiled (seconds to minutes: without one, a first call
#: looks like a hang): ``"ivjax.compile"``, INFO.
compile_log = logging.getLogger(f"{LOGGER_NAME}.compile")


class _NoticeHandler(logging.Handler):
    """The notices on ``sys.stderr`` as it is when they are emitted (so a redirected stderr
    gets them), the message alone, as the bare lines they replaced. It stands aside when
    another handler the record reaches would show it (an application's own logging
    configuration, ``logging.basicConfig``), so a notice is never shown twice."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.setFormatter(logging.Formatter("%(message)s"))

    def _shown_elsewhere(self, record: logging.LogRecord) -> bool:
        logger = logging.getLogger(record.name)
        while logger is not None:
            if any(h is not self and record.levelno >= h.level for h in logger.handlers):
                return True
            logger = logger.parent if logger.propagate else None
        return False

    def emit(self, record: logging.LogRecord) -> None:
        if self._shown_elsewhere(record):
            return
        try:
            stream = sys.stderr
            stream.write(self.format(record) + "\n")
            stream.flush()
        except Exception:  # noqa: BLE001 - logging's own policy: report, never raise
            self.handleError(record)


def install_notice_handler() -> bool:
    """Show ivjax's notices on stderr by default: if the ``"ivjax"`` logger has no handler
    yet, give it one that writes INFO and above to stderr (standing aside where the
    application's own handlers show the record) and, if its level is unset, set it to
    INFO. Run once, when ivjax is imported; a handler or level set before is kept. Returns
    whether it added the handler."""
    logger = logging.getLogger(LOGGER_NAME)
    if logger.handlers:
        return False
    logger.addHandler(_NoticeHandler())
    if logger.level == logging.NOTSET:
        logger.setLevel(logging.INFO)
    return True


install_notice_handler()

#: Boxes per device up to which :func:`compiler_options` asks for XLA CPU's classic
#: (non-MLIR) fusion emitters.
SMALL_BATCH = 128
CLASSIC_EMITTERS = {"xla_cpu_use_fusion_emitters": False}

#: The XLA option every ivjax kernel needs for XLA's operation semantics to hold. From
#: jaxlib 0.10, XLA CPU hands each reduction, with the elementwise operations around it,
#: to the YNNPACK library, whose ``max`` and ``min`` drop a NaN operand instead of
#: returning NaN as XLA's ``maximum``/``minimum``/``reduce_max`` are specified to (jaxlib
#: 0.10.2 on this project's machine: ``jnp.max(a, axis=1)`` of a ``(4096, 8, 5)`` array
#: with one NaN returns a number; ``(64, 8, 5)`` still returns NaN). ivjax's proofs assume
#: the specified semantics: a bound that is NaN means "no bound" and must stay NaN (hence
#: become the whole line) through every product and sum of the bulk kernels, of the
#: Lohner and doubleton steps and of the verified inverse. Turning YNNPACK's fusions off
#: restores them, at a small cost in the batch integrator's throughput (docs/HISTORY.md,
#: "Measurements moved from docstrings").
SEMANTICS = {"xla_cpu_experimental_ynn_fusion_type": ""}

#: A speed option: AVX-512 vectors where the CPU has them (XLA's default prefers 256-bit
#: ones). The batch integrator runs faster with it (docs/HISTORY.md, "Measurements moved
#: from docstrings") and gives bit-identical boxes: the same correctly rounded operations
#: on wider vectors.
VECTORS = {"xla_cpu_prefer_vector_width": 512}


@functools.cache
def _known(name: str, value) -> bool:
    """Whether this XLA accepts the compile option (older and newer ones may not know it:
    JAX then refuses the whole ``compiler_options``)."""
    try:
        jax.jit(lambda x: x + 1.0).lower(np.float64(1.0)).compile({name: value})
    except Exception:  # noqa: BLE001 - any refusal means "not known"
        return False
    return True


def _available(options: dict) -> dict:
    return {k: v for k, v in options.items() if _known(k, v)}


def compiler_options(batch_per_device: int | None = None) -> dict | None:
    """XLA options for a validated kernel run on ``batch_per_device`` boxes per device
    (``None``: a large or unknown batch).

    Always :data:`SEMANTICS` (XLA's NaN semantics for ``max``/``min``, which ivjax's
    proofs assume) and :data:`VECTORS` (speed), where this XLA knows them; checked once per
    process by :func:`check_xla_semantics`, which raises if NaN is still dropped.

    XLA CPU's MLIR fusion emitters (its default) generate faster loops over long batches
    but take much longer to compile a validated integrator, whose program is large and
    mostly small loops. XLA CPU's classic emitters compile a single-box integrator about
    twice as fast and run small batches faster, but run batches of hundreds of boxes and
    more slower (docs/HISTORY.md, "Measurements moved from docstrings"). So: the classic
    emitters up to :data:`SMALL_BATCH` boxes per device, XLA's default
    above. Pass the result as ``jax.jit(..., compiler_options=...)`` (a nested ``jit``
    cannot carry options: the outermost one's apply). The options change how XLA generates
    code, not the rounding: every kernel rounds outward the same way (without YNNPACK a
    reduction may add its terms in another order, which the error bounds allow for).
    """
    options = {**_available(SEMANTICS), **_available(VECTORS)}
    if batch_per_device is not None and batch_per_device <= SMALL_BATCH:
        options.update(_available(CLASSIC_EMITTERS))
    check_xla_semantics(tuple(sorted(options.items())))
    return options or None


@functools.cache
def check_xla_semantics(options: tuple = ()) -> None:
    """Raise :class:`ivjax.IvjaxError` if kernels compiled with ``options`` drop NaN in a
    ``max`` reduction at a batch size where XLA CPU's YNNPACK fusions did (jaxlib 0.10.2).

    Once per process and option set: one small compile. The remedy is in the message."""
    from .errors import IvjaxError

    a = np.zeros((4096, 8, 5))
    a[0, 3, 2] = a[4095, 7, 4] = np.nan
    b = np.ones_like(a)
    kernel = jax.jit(lambda a, b: (jnp.max(a, axis=1), jnp.sum(jnp.minimum(a, b), axis=1)))
    m, s = kernel.lower(a, b).compile(dict(options) or None)(a, b)
    kept = [bool(np.isnan(np.asarray(r)[i, j])) for r in (m, s) for i, j in ((0, 2), (4095, 4))]
    if not all(kept):
        raise IvjaxError(
            "this XLA drops NaN operands of max/min reductions (XLA CPU's YNNPACK fusions), so "
            "ivjax's enclosures cannot be guaranteed; upgrade or downgrade jaxlib, or turn the "
            "fusions off with XLA_FLAGS=--xla_cpu_experimental_ynn_fusion_type= (set before "
            "JAX starts) if this jaxlib knows that flag"
        )


def set_semantics_flag_before_jax_starts() -> bool:
    """Put :data:`SEMANTICS` into ``XLA_FLAGS`` when no JAX backend has started yet, so
    that every program of the process (eager operations, a user's own ``jit`` around ivjax
    calls, whose options are the outermost ``jit``'s) has XLA's NaN semantics too.

    Only for jaxlib versions known to accept the flag (0.9 to 0.11: an unknown flag in
    ``XLA_FLAGS`` aborts the process), never over a setting of the user's, and not with
    ``IVJAX_KEEP_XLA_FLAGS=1`` (child processes inherit ``XLA_FLAGS``: one running an XLA
    that does not know the flag would abort). Returns whether it set the flag. ivjax's own
    kernels pass the option themselves (:func:`compiler_options`), whatever this did."""
    if os.environ.get("IVJAX_KEEP_XLA_FLAGS", "") not in ("", "0"):
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    try:
        import jaxlib
        from jax._src import xla_bridge

        started = xla_bridge.backends_are_initialized()
        version = tuple(int(v) for v in jaxlib.__version__.split(".")[:2])
    except (ImportError, AttributeError, ValueError):  # a JAX whose internals differ: leave it
        return False
    if any(name in flags for name in SEMANTICS) or started or not (0, 9) <= version < (0, 12):
        return False
    os.environ["XLA_FLAGS"] = " ".join([flags, *(f"--{k}={v}" for k, v in SEMANTICS.items())]).strip()
    return True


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


def at_top_level() -> bool:
    """Whether no JAX transformation is tracing the caller (eager code): only then may a
    ``jax.jit`` carry ``compiler_options`` (JAX refuses them on a nested jit), and only
    then does :func:`compiled_when_eager` compile its call."""
    try:
        from jax._src.core import trace_state_clean
    except ImportError:  # pragma: no cover - a JAX without it: never compiled separately
        return False
    return bool(trace_state_clean())


_EAGER_PROGRAMS = 64  # compiled signatures kept per wrapped function (least recently used dropped)


def _static_key(x):
    """``x`` as part of a signature: ``True``, ``1`` and ``1.0`` are equal in Python, and so
    are ``0.0`` and ``-0.0``, but they are different constants of a program."""
    return (type(x), repr(x)) if isinstance(x, float) else (type(x), x)


def as_python_number(x):
    """A numpy scalar or a concrete 0-d array as the Python number it holds; anything else
    (a tracer, an array, an interval, a Python value) as it is. For parameters that are read
    in Python (``pown``'s ``n``, ``pow``'s integral ``y``, an order)."""
    if isinstance(x, np.generic) or (
        isinstance(x, (np.ndarray, jax.Array)) and np.ndim(x) == 0 and not isinstance(x, jax.core.Tracer)
    ):
        return x.item()
    return x


def compiled_when_eager(fn=None, *, prepare=None):
    """``fn`` run as one compiled XLA program when called eagerly; as itself when traced.

    Eager JAX runs a function one primitive at a time, compiling each primitive once per
    shape: an interval ``exp`` of a new shape compiled dozens of small programs and was
    slow at every later call too, its Horner loops compiling their bodies anew each time
    (docs/HISTORY.md, "Measurements moved from docstrings"). Compiled whole, the first call
    of a shape costs one compile and later calls one dispatch (as each ``jax.numpy`` function is a
    ``jit`` of its own). Inside a transformation (``jit``, ``vmap``, a kernel's trace)
    ``fn`` is inlined: a nested ``jit`` would only add a call to trace and lower.

    Array leaves of the arguments (``jax.Array``, numpy arrays and float scalars, the bounds
    of an :class:`~ivjax.Interval`) are the program's inputs; every other leaf (Python
    numbers, numpy integer and bool scalars, strings, ``None``) is static, part of the
    signature, like ``functools.partial``. A call whose static leaves are not hashable runs
    eagerly. ``prepare(args) -> args`` runs eagerly first, on the positional arguments
    (:func:`ivjax._src.interval.compiled_on_intervals` converts operands there). The
    program is ``jax.jit(fn)``'s with :func:`compiler_options` for a small batch (XLA's
    NaN semantics, which the proofs assume, and the emitters that compile small programs
    fastest). An eager result and ``fn`` under a user's ``jit`` are both enclosures; they
    may differ in a last bit where XLA fuses differently (an FMA contraction, the order of
    a reduction's terms), which every error bound allows for.
    """
    if fn is None:
        return functools.partial(compiled_when_eager, prepare=prepare)
    programs: dict = {}

    @functools.wraps(fn)
    def call(*args, **kwargs):
        if not at_top_level():
            return fn(*args, **kwargs)
        if prepare is not None:
            args = prepare(args)
        leaves, treedef = jax.tree_util.tree_flatten((args, kwargs))
        # numpy integer and bool scalars are structure (an order, a count, a flag), as
        # Python's are: static, as the numbers they hold
        leaves = [as_python_number(x) if isinstance(x, (np.integer, np.bool_)) else x for x in leaves]
        dynamic = tuple(isinstance(x, (jax.Array, np.ndarray, np.generic)) for x in leaves)
        key = (treedef, dynamic, tuple(_static_key(x) for x, d in zip(leaves, dynamic) if not d))
        try:
            program = programs.pop(key)
        except TypeError:  # an unhashable static argument
            return fn(*args, **kwargs)
        except KeyError:

            def flat(*inputs):
                it = iter(inputs)
                a, kw = jax.tree_util.tree_unflatten(treedef, [next(it) if d else x for x, d in zip(leaves, dynamic)])
                return fn(*a, **kw)

            program = jax.jit(flat, compiler_options=compiler_options(1))
            if len(programs) >= _EAGER_PROGRAMS:
                programs.pop(next(iter(programs), None), None)  # None: another thread emptied it
        programs[key] = program  # most recently used last
        return program(*(x for x, d in zip(leaves, dynamic) if d))

    return call


# --- kernels built per user function ----------------------------------------------------------

CacheInfo = collections.namedtuple("CacheInfo", ["hits", "misses", "maxsize", "currsize"])


class _Same:
    """A part of a cache key that is not hashable, keyed by identity: equal only to a key
    part holding the same object. It keeps the object alive, so its ``id`` cannot be given
    to another object while the entry lives."""

    __slots__ = ("obj",)

    def __init__(self, obj):
        self.obj = obj

    def __hash__(self):
        return id(self.obj)

    def __eq__(self, other):
        return isinstance(other, _Same) and other.obj is self.obj


class _Parts:
    """An unhashable tuple, list or ivjax dataclass of the key, taken apart: its type and
    the keys of its items (e.g. a ``FilterSpec`` holding an unhashable observation function)."""

    __slots__ = ("kind", "items", "_hash")

    def __init__(self, kind, items):
        self.kind, self.items = kind, items
        self._hash = hash((kind, items))

    def __hash__(self):
        return self._hash

    def __eq__(self, other):
        return isinstance(other, _Parts) and other.kind is self.kind and other.items == self.items


def _key_part(x):
    """``x`` as part of a cache key: itself when hashable (sameness is ``==``, Python's
    contract for hashable objects, as for ``jax.jit``'s static arguments); else, for
    ivjax's own containers (tuples, lists, ivjax's dataclasses such as a ``FilterSpec``),
    taken apart down to the unhashable objects; an unhashable object of the user's is keyed
    by identity (:class:`_Same`), never by its fields or its ``__eq__``."""
    try:
        hash(x)
    except TypeError:
        pass
    else:
        return x
    if type(x) in (tuple, list):
        return _Parts(type(x), tuple(_key_part(v) for v in x))
    if dataclasses.is_dataclass(x) and not isinstance(x, type) and type(x).__module__.startswith("ivjax."):
        fields = tuple((f.name, _key_part(getattr(x, f.name))) for f in dataclasses.fields(x))
        return _Parts(type(x), fields)
    return _Same(x)


class KernelCache:
    """``builder(f, *key)``, built once per key and kept (least recently used dropped
    beyond ``maxsize``): the one cache of the kernels ivjax compiles per user function
    (:func:`ivjax.integrate`, :func:`ivjax.sivia`, :func:`ivjax.sivia_test`,
    :func:`ivjax.image_sp`, both estimators).

    Contract:

    - **Hashable key parts** (a function, a bound method, a ``functools.partial``, a
      configuration) are the same when ``==`` (Python's contract for hashable objects,
      and ``jax.jit``'s for static arguments).
    - **Unhashable key parts** (a model object that defines ``__eq__`` without
      ``__hash__``, such as an ``equinox.Module`` with array fields, or a frozen dataclass
      key holding one) are keyed by *identity*: the entry holds a strong reference to the
      object, so its ``id`` cannot be reused by another object while the entry lives, and a
      lookup matches only the same object (``is``). Another object, even an equal one, gets
      a kernel of its own: a kernel is never used for a function other than the one it was
      built from.
    - A kernel is the trace of ``f`` as it was when it was built, as with ``jax.jit``: a
      model mutated in place afterwards is not seen. Change a model by making a new object
      (``dataclasses.replace``, ``equinox.tree_at``): it gets its own kernel.
    - Thread-safe; ``maxsize`` bounds the kernels (and the user objects) kept alive.

    ``cache(f, *key)`` returns the kernel; :meth:`lookup` also says whether it was built by
    this call (for a compile notice); :meth:`cache_info` and :meth:`cache_clear` as for
    ``functools.lru_cache``; ``__wrapped__`` is the builder.
    """

    def __init__(self, builder, maxsize: int):
        self.__wrapped__ = builder
        functools.update_wrapper(self, builder)
        self.maxsize = int(maxsize)
        self._entries: collections.OrderedDict = collections.OrderedDict()
        self._lock = threading.Lock()
        self._hits = self._misses = 0

    def lookup(self, *args):
        """``(kernel, built)``: the kernel for ``args`` (``f`` first), and whether this call
        built it."""
        key = tuple(_key_part(a) for a in args)
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                self._hits += 1
                return self._entries[key], False
        kernel = self.__wrapped__(*args)  # outside the lock: a builder may take a while
        with self._lock:
            self._misses += 1
            self._entries[key] = kernel
            self._entries.move_to_end(key)
            while len(self._entries) > self.maxsize:
                self._entries.popitem(last=False)
        return kernel, True

    def __call__(self, *args):
        return self.lookup(*args)[0]

    def cache_info(self) -> CacheInfo:
        with self._lock:
            return CacheInfo(self._hits, self._misses, self.maxsize, len(self._entries))

    def cache_clear(self) -> None:
        with self._lock:
            self._entries.clear()
            self._hits = self._misses = 0


def kernel_cache(maxsize: int):
    """Decorator: ``builder(f, *key)`` cached as a :class:`KernelCache` of ``maxsize``
    kernels."""
    return functools.partial(KernelCache, maxsize=maxsize)
