"""ivjax: guaranteed (interval) state and parameter estimation on JAX."""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from .interval import (  # noqa: E402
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
    interval,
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
from .elementary import (  # noqa: E402
    abs,
    acos,
    asin,
    atan,
    cos,
    cosh,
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

from .lift import LiftError, centered, lift  # noqa: E402
from .paving import Paving  # noqa: E402
from .ode import EnclosureError, IntegratorConfig, ODEResult, integrate, integrate_boxes  # noqa: E402
from .sivia import INNER, REJECTED, UNDETERMINED, SiviaResult, image_sp, sivia, sivia_test  # noqa: E402

__version__ = "0.1.0"
