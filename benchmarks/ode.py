"""Validated integration benchmarks (issue: ODE layer).

1. Final widths and wall time for Van der Pol (μ = 1), Lotka–Volterra and
   Moore's rotation, next to the width of the true reachable hull estimated
   from 1000 boundary points integrated with a tight RK4 reference.
2. Compile time of the Taylor-plus-Jacobian kernel for the 6-state
   extended flight model (sin/cos, division) at orders 4, 6, 10.
3. Batch throughput of ``integrate`` (4-state model + 1 uncertain
   parameter, 50 steps) for 1 ... N boxes at once vs a loop over single boxes.

Writes benchmarks/results/ode.json.

    python benchmarks/ode.py [--max-batch 4096]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import write_json
from ode_batch import pendulum_case

import ivjax as iv
from ivjax.taylor import ode_taylor_kernel

HERE = os.path.dirname(os.path.abspath(__file__))


def rk4_hull(f_np, x0_lo, x0_hi, t_end, n_pts=1000, h=1e-3):
    """Hull of the flow of the boundary of a 2-D box (a tight float reference)."""
    s = np.linspace(0, 1, n_pts // 4, endpoint=False)
    lo, hi = np.asarray(x0_lo), np.asarray(x0_hi)
    edges = [
        np.stack([lo[0] + s * (hi[0] - lo[0]), np.full_like(s, lo[1])], 1),
        np.stack([np.full_like(s, hi[0]), lo[1] + s * (hi[1] - lo[1])], 1),
        np.stack([hi[0] - s * (hi[0] - lo[0]), np.full_like(s, hi[1])], 1),
        np.stack([np.full_like(s, lo[0]), hi[1] - s * (hi[1] - lo[1])], 1),
    ]
    x = np.concatenate(edges)
    steps = int(round(t_end / h))
    h = t_end / steps
    for _ in range(steps):
        k1 = f_np(x)
        k2 = f_np(x + h / 2 * k1)
        k3 = f_np(x + h / 2 * k2)
        k4 = f_np(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x.max(0) - x.min(0)


def widths_case(name, f, f_np, c, w, t_end, n_out, order, rows, method="hybrid"):
    c = np.asarray(c, float)
    x0 = iv.Interval(c - w / 2, c + w / 2)
    t = np.linspace(0, t_end, n_out + 1)
    run = jax.jit(lambda b: iv.integrate(f, b, t, order=order, method=method, raise_on_failure=False))
    t0 = time.perf_counter()
    r = jax.block_until_ready(run(x0))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = jax.block_until_ready(run(x0))
    warm = time.perf_counter() - t0
    width = np.asarray(r.boxes.hi[-1] - r.boxes.lo[-1])
    true = rk4_hull(f_np, c - w / 2, c + w / 2, t_end)
    row = {
        "system": name,
        "method": method,
        "t_end": t_end,
        "outputs": n_out,
        "order": order,
        "steps": int(r.steps),
        "status": int(r.status),
        "width": width.tolist(),
        "true_hull_width": true.tolist(),
        "ratio": (width / true).tolist(),
        "warm_s": warm,
        "compile_s": first - warm,
    }
    rows.append(row)
    print(
        f"{name:15s} {method:14s} t={t_end:5.3f} order {order:2d} steps {int(r.steps):4d}  "
        f"width {np.array2string(width, precision=4)}"
        f"  true {np.array2string(true, precision=4)}  ratio {np.array2string(width / true, precision=3)}"
        f"  {warm:.3f} s (+{first - warm:.1f} s compile)"
    )


def flight_rhs(consts):
    """Longitudinal flight model (report ch. V, stand-in data) with Czalphadot, Czq as states."""
    k = consts
    g, m, rho, S, l, Iyy = k["g"], k["m"], k["rho"], k["S"], k["l"], k["Iyy"]

    def f(z, u):
        V, a, q, th, czad, czq = z[0], z[1], z[2], z[3], z[4], z[5]
        dm = u[0]
        qbar = 0.5 * rho * V * V
        cz = k["Cz0"] + k["Czalpha"] * (a - k["alpha0"]) + czq * q * l / V + k["Czdm"] * (dm - k["dm0"])
        adot = (m * g * jnp.cos(th - a) - qbar * S * cz + m * V * q) / (m * V + qbar * S * czad * l / V)
        cx = k["Cx0"] + k["Cxalpha"] * (a - k["alpha0"]) + k["Cxdm"] * dm
        vdot = (-qbar * S * cx - m * g * jnp.sin(th - a)) / m
        cm = k["Cmalpha"] * (a - k["alpha0"]) + k["Cmq"] * q * l / V + k["Cmalphadot"] * adot * l / V + k["Cmdm"] * dm
        qdot = qbar * S * l * cm / Iyy
        return jnp.stack([vdot, adot, qdot, q, 0.0 * V, 0.0 * V])  # (V, alpha, q, theta, Czad, Czq)

    return f


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-batch", type=int, default=4096)
    args = ap.parse_args()
    rows = []
    vdp = lambda x: jnp.stack([x[1], (1 - x[0] ** 2) * x[1] - x[0]])  # noqa: E731
    vdp_np = lambda x: np.stack([x[:, 1], (1 - x[:, 0] ** 2) * x[:, 1] - x[:, 0]], 1)  # noqa: E731
    lv = lambda x: jnp.stack([1.5 * x[0] - x[0] * x[1], -3 * x[1] + x[0] * x[1]])  # noqa: E731
    lv_np = lambda x: np.stack([1.5 * x[:, 0] - x[:, 0] * x[:, 1], -3 * x[:, 1] + x[:, 0] * x[:, 1]], 1)  # noqa: E731
    rot = lambda x: jnp.stack([x[1], -x[0]])  # noqa: E731
    rot_np = lambda x: np.stack([x[:, 1], -x[:, 0]], 1)  # noqa: E731
    for method in ("hybrid", "qr", "parallelepiped"):
        widths_case("van_der_pol", vdp, vdp_np, [1.4, 2.4], 1e-3, 5.0, 100, 8, rows, method)
        widths_case("lotka_volterra", lv, lv_np, [5.0, 2.0], 1e-3, 5.0, 100, 8, rows, method)
        widths_case("rotation", rot, rot_np, [0.0, 1.0], 0.2, 2 * np.pi, 40, 8, rows, method)

    with open(os.path.join(os.path.dirname(iv.__file__), "data", "dornier28_standin.json")) as fh:
        consts = json.load(fh)["constants"]
    f6 = flight_rhs(consts)
    z = iv.Interval(
        np.array([28.4771, 0.1094, -0.004, -0.0384, 1.7, 3.8]), np.array([28.5029, 0.1174, 0.004, 0.0464, 1.9, 4.0])
    )
    compile_rows = []
    for order in (4, 6, 10):
        kern = jax.jit(lambda b, u, order=order: ode_taylor_kernel(f6, b, order, u))
        t0 = time.perf_counter()
        lowered = kern.lower(z, jnp.zeros(1))
        t1 = time.perf_counter()
        lowered.compile()
        t2 = time.perf_counter()
        hlo_lines = len(lowered.as_text().splitlines())
        compile_rows.append({"order": order, "trace_lower_s": t1 - t0, "compile_s": t2 - t1, "hlo_lines": hlo_lines})
        print(
            f"flight model (6 states) Taylor+Jacobian kernel, order {order:2d}: trace+lower {t1 - t0:.1f} s, "
            f"compile {t2 - t1:.1f} s, {hlo_lines} HLO lines"
        )

    # batch throughput: damped pendulum with an uncertain damping, 50 steps
    pend, t, p = pendulum_case()
    batch_rows = []
    run = jax.jit(lambda b: iv.integrate(pend, b, t, p=p, order=6, raise_on_failure=False).boxes)
    for nb in [1, 16, 256, 4096, 16384]:
        if nb > args.max_batch:
            break
        c = np.random.default_rng(0).uniform(-0.5, 0.5, (nb, 4))
        boxes = iv.Interval(c - 1e-3, c + 1e-3)
        t0 = time.perf_counter()
        jax.block_until_ready(run(boxes))
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        jax.block_until_ready(run(boxes))
        warm = time.perf_counter() - t0
        batch_rows.append({"boxes": nb, "box_steps_per_s": nb * 50 / warm, "warm_s": warm, "compile_s": first - warm})
        print(f"batch {nb:6d} boxes: {nb * 50 / warm:.3e} box-steps/s  ({warm:.3f} s, compile {first - warm:.1f} s)")
    single = jax.jit(lambda b: iv.integrate(pend, b, t, p=p, order=6, raise_on_failure=False).boxes)
    c = np.random.default_rng(0).uniform(-0.5, 0.5, (16, 4))
    jax.block_until_ready(single(iv.Interval(c[0] - 1e-3, c[0] + 1e-3)))
    t0 = time.perf_counter()
    for k in range(16):
        jax.block_until_ready(single(iv.Interval(c[k] - 1e-3, c[k] + 1e-3)))
    loop_s = time.perf_counter() - t0
    print(f"loop over 16 single boxes: {16 * 50 / loop_s:.3e} box-steps/s")
    print(
        "wrote",
        write_json(
            "ode",
            {
                "widths": rows,
                "flight_kernel_compile": compile_rows,
                "batch": batch_rows,
                "single_box_loop_box_steps_per_s": 16 * 50 / loop_s,
                "devices": [str(d) for d in jax.devices()],
            },
        ),
    )


if __name__ == "__main__":
    main()
