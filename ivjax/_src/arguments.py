"""The arguments of the public entry points: converted and checked here, once.

Every public function that takes a box, a time grid, a precision, devices, batch sizes or
a model (:func:`ivjax.integrate`, :func:`ivjax.integrate_boxes`, :func:`ivjax.sivia`,
:func:`ivjax.sivia_test`, :func:`ivjax.image_sp`, :func:`ivjax.estimate_state`,
:func:`ivjax.estimate_parameters`, the command line) checks them with the functions of this
module, before anything is traced or compiled. Each check raises the error type the
function documents (``ValueError`` for a wrong value, ``TypeError`` for a wrong kind of
argument), names the argument after the function (``"ivjax.integrate: x0 has infinite
bounds ..."``) and says what to give instead.

Checked once: a public entry point checks its arguments and hands the checked values to
the modules it calls, which do not check them again. A box checked for SIVIA travels as a
:class:`HostBox` (concrete, bounded, non-empty float64 bounds), which
:func:`ivjax._src.sivia.frontier_sivia` takes as checked; ``estimate_parameters`` checks
its prior ``p0`` once, as ``p0``, and gives it to the filter as the uncertain parameters
and to SIVIA as the search box.

Layer 3 (``tests/test_structure.py``): it imports the interval layer and below only.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .interval import Interval
from .rounding import sanitize_hi, sanitize_lo

__all__: list = []  # internal: the checks of the public functions

#: Why SIVIA refuses an unbounded search box (the end of the message).
SIVIA_BOUNDED = ": SIVIA bisects X0, give a bounded box"
#: The end of a message refusing an unbounded box when the caller gives no reason.
BOUNDED = ": give a bounded box (finite lo and hi in every component)"


# --- boxes ----------------------------------------------------------------------------------


def check_box_bounds(name: str, lo, hi, *, who: str = "", bounded: bool = True, why: str = "") -> None:
    """Raise ``ValueError`` naming the argument ``name`` (after ``who: ``) when the concrete
    box ``[lo, hi]`` has NaN bounds, empty components or, if ``bounded``, infinite bounds
    (``why`` says why those are refused and what to give; default :data:`BOUNDED`). The one
    check of the bounds of boxes given by users."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    at = f"{who}: " if who else ""

    def where(mask):
        return np.argwhere(mask).tolist()

    nan = np.isnan(lo) | np.isnan(hi)
    if nan.any():
        unknown = "" if bounded else ", -inf or inf where it is unknown"
        raise ValueError(
            f"{at}{name} has NaN bounds in components {where(nan)}: give numbers (the component's range{unknown})"
        )
    if np.any(lo > hi):
        raise ValueError(
            f"{at}{name} has lo > hi: {name} is empty in components {where(lo > hi)}; give lo <= hi in every "
            "component (are the bounds swapped?)"
        )
    infinite = ~(np.isfinite(lo) & np.isfinite(hi))
    if bounded and infinite.any():
        raise ValueError(f"{at}{name} has infinite bounds in components {where(infinite)}{why or BOUNDED}")


@dataclass(frozen=True, eq=False)
class HostBox:
    """A box checked by :func:`host_box` (or assembled from checked boxes): concrete
    float64 bounds ``lo``, ``hi`` of shape ``(n,)``, finite, NaN-free, ``lo <= hi``. A
    function given one does not check it again."""

    lo: np.ndarray
    hi: np.ndarray

    @property
    def n(self) -> int:
        return self.lo.shape[0]


def refuse_traced_box(X, name: str, who: str) -> None:
    """``TypeError`` for a box traced by ``jax.jit``/``vmap``: SIVIA decides on the host."""
    if isinstance(X.lo, jax.core.Tracer) or isinstance(X.hi, jax.core.Tracer):
        raise TypeError(
            f"{who or 'SIVIA'} runs on the host (it decides on the host how many boxes come next), so it cannot "
            f"be called under jax.jit/vmap with a traced {name}; call it outside jit: the inclusion "
            "test is what is compiled"
        )


def host_box(X, name: str = "X0", who: str = "", why: str = SIVIA_BOUNDED) -> HostBox:
    """The box argument ``name`` (of ``who``) of a host algorithm (SIVIA, ImageSP) as a
    :class:`HostBox`, refusing what is not a bounded, non-empty, concrete :class:`Interval`
    with a message naming it (``why``: why an unbounded one is refused)."""
    at = f"{who}: " if who else ""
    if not isinstance(X, Interval):
        raise TypeError(
            f"{at}{name} must be an ivjax.Interval box of shape (n,), got {type(X).__name__}; "
            f"write {name}=ivjax.Interval(lo, hi)"
        )
    refuse_traced_box(X, name, who)
    lo = np.asarray(X.lo, dtype=float).reshape(-1)
    hi = np.asarray(X.hi, dtype=float).reshape(-1)
    check_box_bounds(name, lo, hi, who=who, why=why)
    return HostBox(lo, hi)


def target_box(Y) -> Interval:
    """SIVIA's target ``Y``: an :class:`Interval`, or a ``(lo, hi)`` pair (checked by the
    :class:`Interval` constructor), flattened to ``(m,)``."""
    Y = Y if isinstance(Y, Interval) else Interval(*Y)
    return Interval._raw(jnp.reshape(Y.lo, (-1,)), jnp.reshape(Y.hi, (-1,)))


def short_float(a) -> bool:
    a = np.asarray(a)
    return np.issubdtype(a.dtype, np.floating) and a.dtype.itemsize < 8


def widened_to_double(lo, hi):
    """Bounds given in float32 / float16 stand for decimals the user wrote
    (``np.float32(0.9)`` is 0.89999998): each bound moves out by one ulp of its own
    format, which encloses every decimal that rounds to it, then is read exactly in
    float64."""
    lo, hi = np.asarray(lo), np.asarray(hi)
    if short_float(lo):
        lo = np.nextafter(lo, np.array(-np.inf, lo.dtype))
    if short_float(hi):
        hi = np.nextafter(hi, np.array(np.inf, hi.dtype))
    return lo.astype(np.float64), hi.astype(np.float64)


def box_argument(name: str, x, shape_hint: str, finite: bool = True, point: bool = True) -> Interval:
    """An estimator's box argument: an ``Interval``, a ``(lo, hi)`` pair of arrays, or (if
    ``point``) a point array, checked. Bounds in a shorter float format are widened outward
    (:func:`widened_to_double`)."""
    if isinstance(x, Interval):
        lo, hi = np.asarray(x.lo), np.asarray(x.hi)
    elif isinstance(x, tuple) and len(x) == 2:
        try:
            lo, hi = widened_to_double(np.asarray(x[0]), np.asarray(x[1]))
        except Exception as exc:  # noqa: BLE001 - re-raised with the argument's name
            raise TypeError(f"{name}: the (lo, hi) pair must hold numbers or arrays of numbers") from exc
        if lo.shape != hi.shape:
            raise ValueError(
                f"{name}: lo and hi have different shapes {lo.shape} and {hi.shape}; give both {shape_hint}"
            )
    elif not point:
        advice = (
            f"for errors of at most ±b write {name}=(-b, b) or ivjax.Interval(-b, b)"
            if name == "e"
            else f"write {name}=(lo, hi) with lo and hi arrays {shape_hint}, or ivjax.Interval(lo, hi) (a known "
            "component has lo = hi)"
        )
        raise TypeError(
            f"{name} must be an ivjax.Interval {shape_hint} or a (lo, hi) pair, not a plain array or list: it "
            f"would be read as a box of zero width, which is almost never meant; {advice}"
        )
    else:
        try:
            lo, hi = widened_to_double(np.asarray(x), np.asarray(x))
        except Exception as exc:  # noqa: BLE001 - re-raised with the argument's name
            raise TypeError(f"{name} must be an ivjax.Interval {shape_hint} or a (lo, hi) pair") from exc
    check_box_bounds(name, lo, hi, bounded=finite)
    return Interval._raw(jnp.asarray(lo), jnp.asarray(hi))


def one_dimensional(box: Interval) -> Interval:
    """A scalar box (``(0.1, 1.0)``, ``Interval(0.1, 1.0)``) is the box of one component."""
    return Interval._raw(box.lo.reshape(1), box.hi.reshape(1)) if box.ndim == 0 else box


#: The shape refusal of each estimator box (as the estimators word it).
_VECTOR_SHAPES = {
    "x0": ("of shape (n,)", "x0 must be a box of shape (n,), got shape {}"),
    "p": ("of shape (m,)", "p must have shape (m,), got {}"),
    "p0": ("of shape (m,)", "p0 must be a box of shape (m,), got shape {}"),
}


def vector_box(name: str, x, who: str, point: bool = True) -> Interval:
    """An estimator's box of shape ``(n,)``: ``x0``, ``p`` or ``p0`` (:func:`box_argument`),
    a scalar read as the box of one component, more axes refused."""
    hint, refusal = _VECTOR_SHAPES[name]
    box = one_dimensional(box_argument(name, x, hint, point=point))
    if box.ndim != 1:
        raise ValueError(f"{who}: {refusal.format(box.shape)}")
    return box


def refuse_traced(who: str, *args) -> None:
    """``TypeError`` when a host algorithm (an estimator) is given traced arguments."""
    if any(isinstance(v, jax.core.Tracer) for v in jax.tree_util.tree_leaves(args)):
        raise TypeError(
            f"{who} runs on the host (the frontier's size and the number of sweeps depend on the "
            "data), so it cannot be called under jax.jit/vmap with traced arguments; call it "
            "outside jit: its filter kernel is what is compiled"
        )


# --- time grids -----------------------------------------------------------------------------


def output_times(t, who: str):
    """The integrator's output times as float64 (a JAX array): when concrete, a 1-D array
    of at least two finite times, strictly monotone. A traced grid is checked by the
    kernel (status ``INVALID_TIME_GRID``)."""
    t = jnp.asarray(t, dtype=jnp.float64)
    if not isinstance(t, jax.core.Tracer):
        tn = np.asarray(t)
        d = np.diff(tn) if tn.ndim == 1 else np.zeros(0)
        if tn.ndim != 1 or tn.size < 2 or not np.all(np.isfinite(tn)) or not (np.all(d > 0) or np.all(d < 0)):
            raise ValueError(
                f"{who}: t must be a 1-D array of at least 2 finite times, "
                f"strictly increasing or strictly decreasing; got {tn!r}"
            )
    return t


def measurement_times(t, t0, who: str):
    """``(t, grid)``: an estimator's measurement times ``t`` (float64, 1-D) and its
    integration grid (``t0`` first when given), finite and strictly increasing."""
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or t.size < 1:
        raise ValueError(f"{who}: t must be a 1-D array of measurement times, got shape {t.shape}")
    grid = t if t0 is None else np.concatenate([[float(t0)], t])
    if grid.size < 2:
        raise ValueError(
            f"{who}: at least two times are needed (t0 and one measurement, or two measurements); got grid {grid!r}"
        )
    if not np.all(np.isfinite(grid)) or not np.all(np.diff(grid) > 0):
        raise ValueError(f"{who}: t (after t0) must be finite and strictly increasing; got grid {grid!r}")
    return t, grid


def check_input_rows(u_shape: tuple, n_times: int, who: str) -> None:
    """The integrator's inputs ``u``: one row per output interval, shape ``(T - 1, q)``
    (static shapes: checked under ``jit`` too)."""
    if len(u_shape) != 2 or u_shape[0] != n_times - 1:
        raise ValueError(
            f"{who}: u needs one row per time interval, shape ({n_times - 1}, q) for "
            f"{n_times} output times; got shape {tuple(u_shape)}"
        )


# --- numbers --------------------------------------------------------------------------------


def check_eps(eps, label: str) -> None:
    """SIVIA's and ImageSP's precision: a finite real number > 0."""
    if (
        isinstance(eps, bool)
        or not isinstance(eps, (int, float, np.integer, np.floating))
        or not (eps > 0)
        or not np.isfinite(eps)
    ):
        raise ValueError(
            f"{label}: eps must be a finite number > 0, got {eps!r} (the side below which boxes are not divided, "
            "e.g. eps=0.01)"
        )


def check_positive_integers(who: str, **values) -> None:
    """Counts and sizes (``chunk_size``, ``block``, ``max_sweeps``, ...): integers >= 1
    (not bools; numpy integers accepted), in the order given."""
    for name, v in values.items():
        if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1):
            raise ValueError(f"{who}: {name} must be an integer >= 1, got {v!r}")


def check_tolerance(tol, who: str) -> None:
    """The non-causal estimator's stopping tolerance: a number >= 0 (a relative width)."""
    if not (tol >= 0):
        raise ValueError(f"{who}: tol must be >= 0, got {tol!r} (a relative width reduction, e.g. tol=1e-3)")


# --- devices --------------------------------------------------------------------------------


def check_devices(devices, who: str) -> list:
    """Raise a ``ValueError`` naming ``devices`` unless it is ``None`` or a count of local
    devices (an integer, not a bool, in ``1..len(jax.local_devices())``). Returns the local
    devices it checked against (what ``None`` means is the caller's)."""
    available = jax.local_devices()
    if devices is not None and (
        isinstance(devices, bool) or not (isinstance(devices, (int, np.integer)) and 1 <= devices <= len(available))
    ):
        raise ValueError(
            f"{who}: devices must be an integer in 1..{len(available)} (local devices), got {devices!r}; more host "
            "devices: XLA_FLAGS=--xla_force_host_platform_device_count=N, set before JAX starts"
        )
    return available


def estimator_devices(devices, who: str) -> int:
    """The estimators' ``devices``, checked: ``None`` is one device."""
    check_devices(devices, who)
    return 1 if devices is None else int(devices)


def devices_for_chunk(devices, count: int, chunk_size: int, who: str) -> int:
    """The devices a chunk of ``chunk_size`` boxes is split over, for ``count`` checked
    devices (:func:`estimator_devices` of ``devices``): a chunk that does not split evenly
    runs on one device by default, and is refused for an explicit ``devices``."""
    if chunk_size % count:
        if devices is not None:
            raise ValueError(
                f"{who}: chunk_size={chunk_size} must be a multiple of devices={count}; give a chunk_size that "
                f"{count} devices share evenly, or fewer devices"
            )
        return 1
    return count


# --- the estimators' data -------------------------------------------------------------------


def measurement_boxes(y, e, t, has_t0: bool, n: int, full_state: bool, who: str):
    """``(ylo, yhi, has_y)``: the outward-rounded boxes ``y - E`` per time."""
    y = np.asarray(y)
    if not (np.issubdtype(y.dtype, np.floating) or np.issubdtype(y.dtype, np.integer)):
        raise TypeError(f"{who}: y must be an array of real numbers, got dtype {y.dtype}")
    y_lo, y_hi = widened_to_double(y, y)  # float32 data: the decimals they stand for
    if y_lo.ndim == 1:
        y_lo, y_hi = y_lo[:, None], y_hi[:, None]
    y = y_lo
    if y.ndim != 2 or y.shape[0] != t.size:
        raise ValueError(f"{who}: y must have shape (N, m) with N = len(t) = {t.size}; got {y.shape}")
    if not np.all(np.isfinite(y) & np.isfinite(y_hi)):
        bad = np.argwhere(~(np.isfinite(y) & np.isfinite(y_hi)))[:5].tolist()
        raise ValueError(
            f"{who}: y has NaN or infinite entries at (time, output) {bad}; every output must be measured at "
            "every time: drop those times, or those outputs"
        )
    m = y.shape[1]
    if full_state and m != n:
        raise ValueError(f"{who}: without g the measurements are the full state: y needs {n} columns, got {m}")
    e = box_argument("e", e, f"of shape ({m},) or ({t.size}, {m})", point=False)
    if e.ndim == 0:  # e = (-b, b) with scalars: the same bound on every output
        e = Interval._raw(jnp.full((m,), e.lo), jnp.full((m,), e.hi))
    if e.shape not in ((m,), (t.size, m)):
        raise ValueError(f"{who}: e must have shape ({m},) or ({t.size}, {m}) to match y; got {e.shape}")
    elo = np.broadcast_to(np.asarray(e.lo), y.shape)
    ehi = np.broadcast_to(np.asarray(e.hi), y.shape)
    # y = g(x) + e with e in E  =>  g(x) in y - E: one correctly rounded subtraction, widened
    # by one ulp, then subnormals rounded outward (XLA would read them as zero)
    ylo = sanitize_lo(np.nextafter(y_lo - ehi, -np.inf))
    yhi = sanitize_hi(np.nextafter(y_hi - elo, np.inf))
    has_y = np.ones(t.size, bool)
    if has_t0:
        ylo = np.concatenate([np.full((1, m), -np.inf), ylo])
        yhi = np.concatenate([np.full((1, m), np.inf), yhi])
        has_y = np.concatenate([[False], has_y])
    return ylo, yhi, has_y


def parameters(p, who: str):
    """``(p, kind)``: an interval box (``"interval"``), an exact point array
    (``"point"``), or ``None`` (``"none"``)."""
    if isinstance(p, Interval):
        return vector_box("p", p, who), "interval"
    if p is None:
        return None, "none"
    warn_short_point("p", p, who)
    p = np.atleast_1d(np.asarray(p, dtype=np.float64))
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{who}: p has NaN or infinite entries; give finite values, or an ivjax.Interval if uncertain")
    return p, "point"


def warn_short_point(name: str, x, who: str) -> None:
    """A point argument in float32 is used at its float32 values (a point has no width
    to widen into): say so, since ``np.float32(0.9)`` is not 0.9."""
    if short_float(x):
        hint = ", or an ivjax.Interval to cover the decimals' rounding" if name == "p" else ""
        warnings.warn(
            f"{who}: {name} is {np.asarray(x).dtype}: it is used at its {np.asarray(x).dtype} values exactly "
            f"(np.float32(0.9) is 0.8999999761...), not at the decimals they were rounded from; pass float64 "
            f"values{hint}",
            stacklevel=_outside_ivjax(),
        )


def _outside_ivjax() -> int:
    """The ``stacklevel`` of a warning issued by its caller that points at the first frame
    outside the ivjax package: the user's call."""
    package = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep
    frame, level = sys._getframe(1), 1  # the function that warns: stacklevel 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(package):
        frame, level = frame.f_back, level + 1
    return level


def inputs(u, n_intervals: int, who: str):
    """An estimator's piecewise-constant inputs: ``(n_intervals, q)`` float64, finite
    (a 1-D ``u`` is one input), or ``None``."""
    if u is None:
        return None
    warn_short_point("u", u, who)
    u = np.asarray(u, dtype=np.float64)
    if u.ndim == 1:
        u = u[:, None]
    if u.shape[0] != n_intervals:
        raise ValueError(
            f"{who}: u needs one row per time interval, {n_intervals} rows "
            f"(piecewise constant on the measurement grid); got {u.shape[0]}"
        )
    if not np.all(np.isfinite(u)):
        raise ValueError(f"{who}: u has NaN or infinite entries")
    return u


# --- the integrator's arguments ---------------------------------------------------------------


def check_integration(f, x0: Interval, t, p, u, who: str, time_dependent: bool = False) -> None:
    """The checks of :func:`ivjax.integrate` made before compiling (each names the
    argument): ``x0`` a box ``(n,)`` or a batch ``(B, n)``, bounded when concrete; ``u``
    one row per interval; a batch of parameter boxes only with a batch of initial boxes;
    ``f``'s output (:func:`check_rhs_shape`)."""
    if x0.ndim not in (1, 2) or x0.shape[-1] == 0:
        raise ValueError(f"{who}: x0 must be a box of shape (n,) or a batch (B, n); got shape {x0.shape}")
    if not isinstance(x0.lo, jax.core.Tracer):
        why = ": an unbounded initial set has no validated flow; give a bounded box"
        check_box_bounds("x0", x0.lo, x0.hi, who=who, why=why)
    n = x0.shape[-1]
    if u is not None:
        check_input_rows(np.shape(u), t.shape[0], who)
    if p is not None and not isinstance(p, Interval) and not isinstance(p, jax.core.Tracer):
        bad = ~np.isfinite(np.asarray(p, dtype=np.float64))
        if np.any(bad):
            raise ValueError(
                f"{who}: the parameters p must be finite numbers (a point) or an ivjax.Interval (uncertain); "
                f"p has a NaN or infinite value at {np.argwhere(bad).ravel().tolist()}"
            )
    pshape = None if p is None else (p.shape[-1:] if isinstance(p, Interval) else np.shape(p))
    check_rhs_shape(f, n, pshape, None if u is None else np.shape(u)[1:], who, time_dependent)
    if isinstance(p, Interval) and p.ndim == 2 and x0.ndim == 1:
        raise ValueError(f"{who}: a batch of parameter boxes needs a batch of initial boxes")


# --- model shapes ---------------------------------------------------------------------------


def check_rhs_shape(f, n: int, p_shape, u_shape, who: str, time_dependent: bool = False) -> None:
    """``f(x[, p][, u])`` (``f(t, x[, p][, u])`` when ``time_dependent``, ``t`` a float64
    scalar) must accept ``x`` of shape ``(n,)`` and return a real float64 array of shape
    ``(n,)``: checked on shapes and dtypes only (``jax.eval_shape``), before anything is
    compiled.

    Any other output dtype is refused, integers included: with float64 ``x`` (and ``p``,
    ``u``) an integer or boolean output is a constant or comes from a rounding or a
    comparison of the state, with no Taylor series, and casting it to float would not
    make it one; a complex output has no interval enclosure; float32 would round."""
    args = [jax.ShapeDtypeStruct(tuple(sh), jnp.float64) for sh in (p_shape, u_shape) if sh is not None]
    if time_dependent:
        args = [jax.ShapeDtypeStruct((n,), jnp.float64), *args]
        first, tail = jax.ShapeDtypeStruct((), jnp.float64), "t, x"
    else:
        first, tail = jax.ShapeDtypeStruct((n,), jnp.float64), "x"
    try:
        out = jax.eval_shape(f, first, *args)
    except IndexError:
        raise
    except Exception as exc:  # noqa: BLE001 - re-raised with what was tried
        if time_dependent:
            hint = " (with time_dependent=True, f takes the time first: f(t, x), f(t, x, p), f(t, x, p, u))"
        elif isinstance(exc, TypeError) and "positional argument" in str(exc):
            hint = " (an f that takes the time first, f(t, x[, p][, u]), needs time_dependent=True)"
        else:
            hint = ""
        raise ValueError(
            f"{who}: calling f({tail}{', p' if p_shape is not None else ''}"
            f"{', u' if u_shape is not None else ''}) with x of shape ({n},) failed: {exc}{hint}"
        ) from exc
    if getattr(out, "shape", None) != (n,):
        raise ValueError(
            f"{who}: f must return an array of shape ({n},) like x0; got {getattr(out, 'shape', type(out).__name__)}"
        )
    dtype = jnp.dtype(out.dtype)
    if dtype != jnp.float64:
        kinds = (
            (jnp.complexfloating, "complex", "write the real and imaginary parts as separate real states"),
            (jnp.floating, "lower-precision float", "do not cast to a lower precision (it rounds): compute in float64"),
            (jnp.integer, "integer", "an integer output is a constant or a rounding of the state, without a Taylor "
             "series: compute dx/dt in float64 from x with jax.numpy"),
            (jnp.bool_, "boolean", "a boolean output is a comparison of the state, without a Taylor series: "
             "compute dx/dt in float64 from x with jax.numpy"),
        )  # fmt: skip
        kind, hint = next(
            ((k, h) for t, k, h in kinds if jnp.issubdtype(dtype, t)),
            ("non-numeric", "compute dx/dt in float64 from x with jax.numpy"),
        )
        raise ValueError(
            f"{who}: f must return real float64 values (the right-hand side dx/dt of a real ODE); it returns "
            f"{kind} dtype {dtype}: {hint}."
        )


def check_model_shapes(f, g, n: int, p, p_kind: str, u, m: int, who: str, time_dependent: bool = False) -> None:
    """An estimator's model: ``f`` (:func:`check_rhs_shape`) and the observation ``g(x[,
    p])``, which must return ``m`` real floats (a row of ``y``)."""
    p_shape = None if p_kind == "none" else np.shape(p.lo if isinstance(p, Interval) else p)
    check_rhs_shape(f, n, p_shape, None if u is None else u.shape[1:], who, time_dependent)
    if g is not None:
        gargs = [jax.ShapeDtypeStruct(p_shape, jnp.float64)] if p_shape is not None else []
        try:
            out = jax.eval_shape(lambda *a: jnp.atleast_1d(g(*a)), jax.ShapeDtypeStruct((n,), jnp.float64), *gargs)
        except Exception as exc:  # noqa: BLE001 - re-raised with what was tried
            call = "g(x, p)" if p_shape is not None else "g(x)"
            raise ValueError(
                f"{who}: calling {call} with x of shape ({n},)"
                f"{f' and p of shape {p_shape}' if p_shape is not None else ''} failed: {exc} (with parameters, "
                "g takes them too: g(x, p))"
            ) from exc
        if not jnp.issubdtype(out.dtype, jnp.floating):
            raise ValueError(f"{who}: g must return real floating-point values; got dtype {out.dtype}")
        if out.shape != (m,):
            raise ValueError(f"{who}: g must return shape ({m},) like a row of y; got {out.shape}")


def check_map_shape(f: Callable, n: int, Y: Interval, who: str) -> None:
    """SIVIA's ``f``: evaluable on a vector ``(n,)``, float-valued, one output per
    component of the target ``Y`` (a scalar output is one component)."""
    try:
        out = jax.eval_shape(lambda x: jnp.atleast_1d(f(x)), jax.ShapeDtypeStruct((n,), jnp.float64))
    except Exception as e:  # noqa: BLE001 - report what the user function did
        raise ValueError(f"{who}: f cannot be evaluated on a vector of shape ({n},): {e}") from e
    if not jnp.issubdtype(out.dtype, jnp.floating):
        raise ValueError(
            f"{who}: f must return floats, got dtype {out.dtype} (cast its result, e.g. "
            "jnp.asarray(y, float), if an integer-valued function is meant)"
        )
    if out.shape != Y.shape:
        raise ValueError(
            f"{who}: f returns shape {out.shape} but Y has shape {Y.shape}; give Y one interval per output"
        )


def check_flag(value, name: str, who: str) -> None:
    """A ``True`` / ``False`` option (numpy booleans too); anything else is refused by name
    (``"no"`` or ``1`` would otherwise pass as true)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{who}: {name} must be True or False, not {value!r}")


#: the corrections of the estimators for a general ``g`` (``correction=``): the small SIVIA on
#: the state box, the forward-backward contractor of ``g(z) ∈ Y``, or the contractor then the
#: small SIVIA
CORRECTIONS = ("sivia", "contractor", "both")


def check_correction(correction, who: str) -> None:
    if correction not in CORRECTIONS:
        raise ValueError(
            f"{who}: correction must be one of {CORRECTIONS} (the small SIVIA on the state box, the "
            f"forward-backward contractor of g, or the contractor then the SIVIA); got {correction!r}"
        )
