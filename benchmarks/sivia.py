"""SIVIA benchmarks: annulus at eps = 1e-2, 1e-3, 1e-4 and the IBEX exponential model.

For each problem, plain (``iv.sivia``) and contracting (``iv.sivia(..., contract=True)``,
a separator before each classification): wall time of the first call (compilation
included) and of a second call (kernels compiled), boxes evaluated, boxes/s, leaf boxes,
inner/outer areas; the report's one-box-at-a-time stack algorithm (Python loop over the
same compiled test) for the largest eps only; and, when the ``codac`` package is
installed, in a separate process, codac's ``sivia`` (against the plain runs) and its
separator paving ``pave(X0, SepInverse(f, Y), eps)`` (against the contracting ones: time
and outer - inner area). Writes benchmarks/results/sivia.json.

    python benchmarks/sivia.py
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import first_and_warm, write_json

import ivjax as iv
from ivjax.sivia import INNER, UNDETERMINED, bisect_boxes, inclusion_test

HERE = os.path.dirname(os.path.abspath(__file__))


def stack_loop(test, X0, eps):
    kernel = jax.jit(test)
    stack = [(np.asarray(X0.lo, float), np.asarray(X0.hi, float))]
    n_eval = leaves = 0
    while stack:
        lo, hi = stack.pop()
        n_eval += 1
        code = int(kernel(iv.Interval._raw(jnp.asarray(lo[None]), jnp.asarray(hi[None])))[0])
        if code == INNER:
            leaves += 1
        elif code == UNDETERMINED:
            if np.max(hi - lo) <= eps:
                leaves += 1
            else:
                clo, chi = bisect_boxes(lo[None], hi[None])
                stack += [(clo[1], chi[1]), (clo[0], chi[0])]
    return n_eval, leaves


def annulus(x):
    return x[0] ** 2 + x[1] ** 2


EXP_T = jnp.arange(1.0, 11.0)


def expmodel(p):
    return 20.0 * jnp.exp(-p[0] * EXP_T) - 8.0 * jnp.exp(-p[1] * EXP_T)


def run(name, f, X0, Y, eps, rows, contract=False):
    """Times the public ``iv.sivia`` call (what users call): first call (compiles) and a
    second call with the same ``f`` (must not recompile)."""
    res, first, warm = first_and_warm(lambda: iv.sivia(f, X0, Y, eps, contract=contract))
    p = res.paving
    row = {
        "problem": name,
        "contract": contract,
        "eps": eps,
        "first_call_s": first,
        "warm_s": warm,
        "boxes_evaluated": res.boxes_evaluated,
        "boxes_per_s": res.boxes_evaluated / warm,
        "leaf_boxes": p.n_boxes,
        "inner_area": p.inner_volume,
        "outer_area": p.outer_volume,
        "outer_minus_inner": p.boundary_volume,
        "volume_error": res.volume_error,
    }
    rows.append(row)
    print(
        f"{name:9s} {'contract' if contract else 'plain':8s} eps={eps:<7g} first {first:7.3f} s  warm {warm:7.3f} s  "
        f"{res.boxes_evaluated:9d} boxes "
        f"({res.boxes_evaluated / warm:.3e}/s)  leaves {p.n_boxes:8d}  "
        f"inner {p.inner_volume:.6f}  outer {p.outer_volume:.6f}  outer-inner {p.boundary_volume:.3e}"
    )
    return row


def main():
    import argparse

    ap = argparse.ArgumentParser(description="SIVIA benchmarks: annulus, exponential model, stack loop, codac")
    ap.add_argument("--quick", action="store_true", help="eps down to 1e-3 only")
    args = ap.parse_args()
    eps_list = (1e-2, 1e-3) if args.quick else (1e-2, 1e-3, 1e-4)
    rows = []
    X0 = iv.Interval(np.array([-3.0, -3.0]), np.array([3.0, 3.0]))
    Y_ring = iv.Interval(np.array([1.0]), np.array([2.0]))
    ring = inclusion_test(jax.vmap(iv.lift(lambda x: jnp.atleast_1d(annulus(x)))), Y_ring)  # for the stack loop
    for contract in (False, True):
        for eps in eps_list:
            run("annulus", annulus, X0, Y_ring, eps, rows, contract)
    Y = iv.Interval(
        np.array([4.5, 0.67, -1, -1.7, -1.9, -1.8, -1.6, -1.4, -1.2, -1]),
        np.array([7.5, 4.6, 2.8, 1.7, 0.93, 0.5, 0.24, 0.09, 0.0089, -0.031]),
    )
    for contract in (False, True):
        run("expmodel", expmodel, iv.Interval(np.zeros(2), np.ones(2)), Y, 1e-3, rows, contract)

    stack_loop(ring, X0, 0.1)  # compile
    t0 = time.perf_counter()
    n_eval, leaves = stack_loop(ring, X0, 1e-2)
    loop_s = time.perf_counter() - t0
    ours = next(r for r in rows if r["problem"] == "annulus" and r["eps"] == 1e-2 and not r["contract"])
    loop = {
        "problem": "annulus",
        "eps": 1e-2,
        "seconds": loop_s,
        "boxes_evaluated": n_eval,
        "leaf_boxes": leaves,
        "speedup_frontier_vs_loop": loop_s / ours["warm_s"],
    }
    print(
        f"stack loop (report Alg. II.1), annulus eps=1e-2: {loop_s:.3f} s, {n_eval} boxes, "
        f"frontier is {loop['speedup_frontier_vs_loop']:.1f}x faster"
    )

    codac = None
    try:
        out = subprocess.run(
            [sys.executable, os.path.join(HERE, "_codac_sivia.py"), ",".join(map(str, eps_list))],
            capture_output=True,
            text=True,
            timeout=600,
        )
        if out.returncode == 0:
            codac = json.loads(out.stdout.strip().splitlines()[-1])
            for c in codac:
                separator = c["method"] != "sivia"  # against the contracting runs
                ours = next(
                    r
                    for r in rows
                    if r["problem"] == c["problem"] and r["eps"] == c["eps"] and r["contract"] == separator
                )
                c["ivjax_warm_s"] = ours["warm_s"]
                c["speedup"] = c["seconds"] / ours["warm_s"]
                line = f"codac {c['method']:15s} {c['problem']:9s} eps={c['eps']:<7g} {c['seconds']:7.3f} s"
                if separator:
                    c["outer_minus_inner"] = c["outer_area"] - c["inner_area"]
                    c["ivjax_outer_minus_inner"] = ours["outer_minus_inner"]
                    line += f"  outer-inner {c['outer_minus_inner']:.3e} (ivjax {ours['outer_minus_inner']:.3e})"
                print(f"{line}  -> ivjax {c['speedup']:.1f}x faster")
        else:
            print("codac not available:", out.stderr.strip().splitlines()[-1] if out.stderr else out.returncode)
    except Exception as e:  # noqa: BLE001
        print("codac comparison skipped:", e)
    print("wrote", write_json("sivia", {"ivjax": rows, "stack_loop": loop, "codac": codac}))


if __name__ == "__main__":
    main()
