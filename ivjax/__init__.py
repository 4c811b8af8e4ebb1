"""ivjax: guaranteed (interval) state and parameter estimation on JAX."""

# Process-wide settings, made once at import (documented in README, "Global state"):
# float64 everywhere, intervals being pairs of float64 arrays; and, when no JAX backend has
# started yet, XLA CPU's YNNPACK fusions off (their max/min drop NaN, which the proofs
# assume propagates: ivjax/_src/cache.py), so that eager operations and a user's own jit
# around ivjax calls get XLA's semantics too. ivjax's kernels pass that option themselves.
# (The deadlock that once needed XLA CPU's concurrency-optimised scheduler off came from
# LAPACK kernels waiting inside XLA's thread pool, and the kernels no longer call any;
# see ivjax/_src/linalg.py.)
import jax as _jax

from ._src.cache import set_semantics_flag_before_jax_starts as _set_semantics_flag

_jax.config.update("jax_enable_x64", True)
_set_semantics_flag()

# the layer modules (ivjax.interval, ivjax.lift, ivjax.sivia and ivjax.contractor are made
# callable below)
from . import (
    contractor,
    elementary,
    errors,
    estimation,
    interval,
    lift,
    linalg,
    ode,
    paving,
    rules,
    sivia,
    taylor,
)
from ._src.cache import compiler_options, enable_compilation_cache
from ._src.modules import make_callable as _make_callable
from .contractor import separator
from .elementary import (
    abs,
    acos,
    acosh,
    asin,
    asinh,
    atan,
    atanh,
    cbrt,
    cos,
    cosh,
    erf,
    erfc,
    exp,
    expm1,
    log,
    log1p,
    maximum,
    minimum,
    pow,
    pown,
    rsqrt,
    sin,
    sinh,
    sqr,
    sqrt,
    tan,
    tanh,
)
from .errors import (
    CheckpointMismatchError,
    EnclosureError,
    IvjaxError,
    LiftError,
    ProcessLostError,
    ProcessMismatchError,
    SiviaLimitError,
    TaylorError,
)
from .estimation import ParameterEstimate, ParameterStatus, StateEstimate, estimate_parameters, estimate_state
from .interval import (
    Interval,
    as_interval,
    bisect,
    box_width,
    concatenate,
    contains,
    disjoint,
    empty,
    entire,
    hull,
    interior_subset,
    intersect,
    is_empty,
    mag,
    mid,
    mig,
    rad,
    stack,
    subset,
    volume,
    width,
)
from .lift import centered
from .ode import (
    ENCLOSURE_FAILED,
    INCONSISTENT,
    INVALID_TIME_GRID,
    OK,
    STATUS_MESSAGES,
    SUBSTEPS_EXHAUSTED,
    IntegratorConfig,
    ODEResult,
    integrate,
    integrate_boxes,
)
from .paving import Paving
from .sivia import FAILED, INNER, REJECTED, UNDETERMINED, SiviaResult, image_sp, sivia_test

# ``ivjax.interval``, ``ivjax.lift``, ``ivjax.sivia`` and ``ivjax.contractor`` are both public
# modules (``import ivjax.lift as L; L.register``) and the public functions of DESIGN §8
# (``iv.lift(f)``): a module and a function cannot share one attribute of the package, so the
# module calls the function of its name; its docstring (``help(ivjax.sivia)``) is the
# function's signature and docstring, then the module's.
_make_callable(interval, interval.interval)
_make_callable(lift, lift.lift)
_make_callable(sivia, sivia.sivia)
_make_callable(contractor, contractor.contractor)

__version__ = "0.1.0"

__all__ = [
    # intervals and boxes (DESIGN §8)
    "Interval",
    "interval",
    "as_interval",
    "empty",
    "entire",
    "width",
    "mid",
    "rad",
    "mag",
    "mig",
    "hull",
    "intersect",
    "is_empty",
    "subset",
    "interior_subset",
    "disjoint",
    "contains",
    "bisect",
    "box_width",
    "volume",
    "stack",
    "concatenate",
    # elementary functions
    "sqr",
    "sqrt",
    "rsqrt",
    "exp",
    "expm1",
    "log",
    "log1p",
    "sin",
    "cos",
    "tan",
    "atan",
    "asin",
    "acos",
    "sinh",
    "cosh",
    "tanh",
    "asinh",
    "acosh",
    "atanh",
    "erf",
    "erfc",
    "cbrt",
    "abs",
    "pown",
    "pow",
    "minimum",
    "maximum",
    # inclusion functions, set inversion, pavings
    "lift",
    "centered",
    "contractor",
    "separator",
    "sivia",
    "sivia_test",
    "image_sp",
    "SiviaResult",
    "FAILED",
    "Paving",
    "INNER",
    "REJECTED",
    "UNDETERMINED",
    # validated integration
    "integrate",
    "integrate_boxes",
    "IntegratorConfig",
    "ODEResult",
    "OK",
    "ENCLOSURE_FAILED",
    "INVALID_TIME_GRID",
    "STATUS_MESSAGES",
    "SUBSTEPS_EXHAUSTED",
    # estimation and models
    "estimate_state",
    "estimate_parameters",
    "StateEstimate",
    "INCONSISTENT",
    "ParameterEstimate",
    "ParameterStatus",
    # modules: the layers of DESIGN §1 (ivjax.lift, ivjax.sivia and ivjax.interval are also the
    # functions of their names), the primitive table, ready models
    "elementary",
    "linalg",
    "taylor",
    "ode",
    "paving",
    "estimation",
    "errors",
    "rules",
    "models",
    # persistent cache of compiled kernels (opt-in)
    "enable_compilation_cache",
    "compiler_options",
    # errors
    "IvjaxError",
    "LiftError",
    "TaylorError",
    "EnclosureError",
    "SiviaLimitError",
    "CheckpointMismatchError",
    "ProcessLostError",
    "ProcessMismatchError",
]


def __getattr__(name):
    # ``ivjax.models`` builds its models' boxes when imported, which starts JAX's backend: it is
    # imported on first use, so that ``import ivjax`` can come before
    # ``jax.distributed.initialize()`` (which must run before the backend starts).
    if name == "models":
        import importlib

        return importlib.import_module(".models", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
