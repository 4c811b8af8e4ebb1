r"""Longitudinal flight model of the report's chapter V (equations V.1).

State ``x = (V, α, q, θ)``: airspeed (m/s), angle of attack, pitch rate, pitch angle
(rad, rad/s). Input: elevator deflection ``δm`` (rad, deviation from trim ``δm0``).
With ``q̄ = ρV²/2``:

.. math::

   m\dot V &= -mg\sin(θ-α) - q̄S[C_{x0} + C_{xα}(α-α_0) + C_{xδm}δm],\\
   mV(\dot α - \dot θ) &= mg\cos(θ-α) - q̄S[C_{z0} + C_{zα}(α-α_0) + C_{zq}\tfrac{ql}{V}
        + C_{zδm}δm + C_{z\dot α}\tfrac{\dot α l}{V}],\\
   I_{yy}\dot q &= q̄Sl[C_{mα}(α-α_0) + C_{mq}\tfrac{ql}{V} + C_{m\dot α}\tfrac{\dot α l}{V} + C_{mδm}δm],
   \qquad \dot θ = q.

The second equation is implicit in ``α̇`` but linear in it, so it is solved exactly
(not iterated): ``α̇ = [mg\cos(θ-α) - q̄S(C_{z0} + C_{zα}(α-α_0) + C_{zq}ql/V + C_{zδm}δm) + mVq]
/ [mV + q̄SC_{z\dot α}l/V]``, and ``q̇`` uses that ``α̇``.

**Data.** The report's Dornier 28 wind-tunnel data are unpublished. The numbers here
(``ivjax/data/dornier28_standin.json``, sources in the file) are documented
stand-ins: the report's equations, state, initial box (V.5), error box (V.3), sampling
(h = 0.02 s over 1 s) and ``Czα̇ ∈ [1.7, 1.9]``, with the airframe and derivatives of a
public textbook light aircraft (Roskam's "Airplane A") and a 3-2-1-1 elevator input
(the report's optimal input is not published either).
"""

from __future__ import annotations

import json
from importlib import resources

import jax.numpy as jnp
import numpy as np

from ..interval import Interval
from ._simulate import bounded_noise, rk4_trajectory

__all__ = [
    "rhs",
    "rhs_stability",
    "derivatives",
    "elevator",
    "simulate",
    "X0",
    "X0_TRUE",
    "ERROR",
    "CZAD",
    "STABILITY",
    "STABILITY_TRUE",
    "stability_prior",
    "STATE",
    "H",
    "T_END",
    "CONSTANTS",
]

DATA = json.loads(resources.files("ivjax.data").joinpath("dornier28_standin.json").read_text())
CONSTANTS = DATA["constants"]
STATE = ("V", "alpha", "q", "theta")
H = float(DATA["sampling"]["h"])
T_END = float(DATA["sampling"]["t_end"])
X0 = Interval(np.array(DATA["x0_box"])[:, 0], np.array(DATA["x0_box"])[:, 1])  # (V.5)
X0_TRUE = np.array(DATA["x0_true"])
ERROR = Interval(np.array(DATA["error_box"])[:, 0], np.array(DATA["error_box"])[:, 1])  # (V.3)
CZAD = Interval(np.array([DATA["uncertain"]["Czalphadot"][0]]), np.array([DATA["uncertain"]["Czalphadot"][1]]))
STABILITY = ("Czalphadot", "Czq", "Cmalphadot", "Cmq")
STABILITY_TRUE = np.array([CONSTANTS[k] for k in STABILITY])

_c = CONSTANTS


def derivatives(x, czad, czq, cmad, cmq, dm):
    """``ẋ`` of (V.1) for state ``x = (V, α, q, θ)``, stability derivatives and elevator ``dm``."""
    V, a, q, th = x[0], x[1], x[2], x[3]
    m, g, S, l = _c["m"], _c["g"], _c["S"], _c["l"]
    qbar_s = 0.5 * _c["rho"] * S * V * V
    da = a - _c["alpha0"]
    ddm = dm - _c["dm0"]
    Vdot = (-m * g * jnp.sin(th - a) - qbar_s * (_c["Cx0"] + _c["Cxalpha"] * da + _c["Cxdm"] * ddm)) / m
    num = (
        m * g * jnp.cos(th - a)
        - qbar_s * (_c["Cz0"] + _c["Czalpha"] * da + czq * q * l / V + _c["Czdm"] * ddm)
        + m * V * q
    )
    adot = num / (m * V + qbar_s * czad * l / V)
    qdot = qbar_s * l * (_c["Cmalpha"] * da + cmq * q * l / V + cmad * adot * l / V + _c["Cmdm"] * ddm) / _c["Iyy"]
    return jnp.stack([Vdot, adot, qdot, q])


def rhs(x, p, u):
    """(V.1) with ``p = (Czα̇,)`` (the report's uncertain parameter), the others known; ``u = (δm,)``."""
    return derivatives(x, p[0], _c["Czq"], _c["Cmalphadot"], _c["Cmq"], u[0])


def rhs_stability(x, p, u):
    """(V.1) with the four stability derivatives ``p = (Czα̇, Czq, Cmα̇, Cmq)`` as parameters."""
    return derivatives(x, p[0], p[1], p[2], p[3], u[0])


def stability_prior(fraction: float = 0.3) -> Interval:
    """Prior box of ``±fraction`` around the stand-in values of :data:`STABILITY`."""
    d = np.abs(STABILITY_TRUE) * fraction
    return Interval(STABILITY_TRUE - d, STABILITY_TRUE + d)


def elevator(t) -> np.ndarray:
    """The 3-2-1-1 elevator input on the grid ``t``: one row per interval ``(T-1, 1)``
    (its switches fall on the 0.02 s grid, so it is exactly piecewise constant there)."""
    t = np.asarray(t, dtype=np.float64)
    mids = 0.5 * (t[1:] + t[:-1])
    out = np.full(mids.shape, float(DATA["elevator_input"]["elsewhere"]))
    for a, b, v in DATA["elevator_input"]["segments_s_rad"]:
        out[(mids >= a) & (mids < b)] = v
    return out[:, None]


def simulate(seed: int = 0, x_true=None, czad: float | None = None, t_end: float = T_END, h: float = H):
    """Synthetic flight: the true trajectory from ``x_true`` (default the centre state of
    the data file) with high-accuracy RK4, and measurements ``y = x + e`` with ``e``
    uniform in :data:`ERROR` (seed fixed).

    Returns a dict with ``t0`` (0), ``t`` (measurement times ``h, 2h, ..., t_end``),
    ``grid`` (``t0`` then ``t``), ``u`` (elevator, one row per interval), ``x_true``
    ``(T, 4)`` on the grid and ``y`` ``(T-1, 4)`` at ``t``.
    """
    x_true = X0_TRUE if x_true is None else np.asarray(x_true, dtype=np.float64)
    p = STABILITY_TRUE.copy()
    if czad is not None:
        p[0] = czad
    steps = int(round(t_end / h))
    grid = np.arange(steps + 1) * h
    u = elevator(grid)
    traj = rk4_trajectory(lambda x, uj: derivatives(x, p[0], p[1], p[2], p[3], uj[0]), x_true, grid, u=u)
    noise = bounded_noise(traj[1:].shape, np.asarray(ERROR.lo), np.asarray(ERROR.hi), seed)
    return {"t0": 0.0, "t": grid[1:], "grid": grid, "u": u, "x_true": traj, "y": traj[1:] + noise}
