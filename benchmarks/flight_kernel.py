"""Compile time of the flight filter kernel, split into its phases.

The kernel that ``iv.estimate_parameters`` compiles (and ``iv.estimate_state`` given
``chunk_size=CHUNK_SIZE``, which shares it) for the report's flight model
(``ivjax.models.flight.rhs_stability``: 4 states, the 4 stability derivatives as
uncertain parameters, the elevator as input; doubleton, order 8; a 64-box chunk over a
block of 10 measurement intervals): Python trace, lowering to StableHLO, XLA's compile
(wall and CPU seconds), the size of the program (jaxpr equations at the top level,
StableHLO lines) and the run time of one compiled call.
The first call of an estimation pays the first three; ``benchmarks/estimation.py``
times that call as a whole.

Usage::

    python benchmarks/flight_kernel.py            # one fresh measurement
    python benchmarks/flight_kernel.py --repeat 3  # three, in fresh processes
    git worktree add /tmp/base HEAD~3
    python benchmarks/flight_kernel.py --repeat 3 --baseline /tmp/base
        # each measurement alternates with one of the ivjax in /tmp/base (same run, same
        # machine state: compare the ratios, not the figures of different runs)

Writes ``benchmarks/results/flight_kernel.json``.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


class _Captured(Exception):
    """Raised by the wrapped block kernel once it has recorded its arguments."""


def measure() -> dict:
    import jax
    import numpy as np

    import ivjax as iv
    from ivjax._src import estimation as E
    from ivjax.models import flight as fl

    data = fl.simulate(seed=0)
    truth = fl.STABILITY_TRUE
    p = iv.Interval(np.r_[np.asarray(fl.CZAD.lo), truth[1:]], np.r_[np.asarray(fl.CZAD.hi), truth[1:]])
    defaults = {k: v.default for k, v in inspect.signature(iv.estimate_state).parameters.items()}
    config = iv.IntegratorConfig()  # the estimators' defaults (order 8, doubleton)
    prob = E._problem(None, fl.X0, data["t"], data["y"], fl.ERROR, p, data["u"], data["t0"], "flight_kernel")
    flt = E._build_filter(
        "flight_kernel",
        fl.rhs_stability,
        None,
        config,
        prob,
        (),
        defaults["contractor_depth"],
        1,  # one device
        E.CHUNK_SIZE,  # the kernel both estimators share
        defaults["block"],
    )
    start, kernel = flt.kernels(E.CHUNK_SIZE)
    captured = {}

    def capture(*args):
        captured["args"] = args
        raise _Captured

    flt._compiled[E.CHUNK_SIZE] = (start, capture)
    zlo = np.concatenate([np.asarray(fl.X0.lo), np.asarray(p.lo)])[None]
    zhi = np.concatenate([np.asarray(fl.X0.hi), np.asarray(p.hi)])[None]
    try:
        flt.run(zlo, zhi, contract=True, keep_boxes=True)
    except _Captured:
        pass
    args = captured["args"]
    # wall and CPU seconds of each phase: on a shared machine the wall time of the
    # (single-threaded) trace moves by up to 2x between runs, its CPU time by ~10 %
    t0, p0 = time.perf_counter(), time.process_time()
    traced = kernel.trace(*args)
    t1, p1 = time.perf_counter(), time.process_time()
    lowered = traced.lower()
    t2, p2 = time.perf_counter(), time.process_time()
    compiled = lowered.compile()
    t3, c1 = time.perf_counter(), time.process_time()
    jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(3):
        a = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - a)
    return {
        "trace_s": round(t1 - t0, 2),
        "trace_cpu_s": round(p1 - p0, 2),
        "lower_s": round(t2 - t1, 2),
        "lower_cpu_s": round(p2 - p1, 2),
        "compile_wall_s": round(t3 - t2, 2),
        "compile_cpu_s": round(c1 - p2, 2),
        "first_call_s": round(t3 - t0, 2),
        "jaxpr_equations": len(traced.jaxpr.eqns),
        "stablehlo_lines": lowered.as_text().count("\n"),
        "run_s": round(min(runs), 4),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=1, help="fresh processes to measure in")
    ap.add_argument("--baseline", help="a checkout of another ivjax version to alternate with")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(measure()))
        return
    sys.path.insert(0, HERE)
    from _common import write_json

    env = dict(os.environ, IVJAX_NO_CACHE="1")  # a fresh compile, not the persistent cache
    versions = {"this": os.path.dirname(HERE)}
    if args.baseline:
        versions["baseline"] = os.path.abspath(args.baseline)
    rows = []
    for _ in range(args.repeat):
        for name, root in versions.items():
            run_env = dict(env, PYTHONPATH=os.pathsep.join([root, env.get("PYTHONPATH", "")]).rstrip(os.pathsep))
            out = subprocess.run([sys.executable, __file__, "--child"], capture_output=True, text=True, env=run_env)
            if out.returncode != 0:
                raise SystemExit(out.stderr[-2000:])
            row = {"version": name, **json.loads(out.stdout.strip().splitlines()[-1])}
            rows.append(row)
            print(
                f"{name}: flight filter kernel: trace {row['trace_s']} s ({row['trace_cpu_s']} CPU s), lower "
                f"{row['lower_s']} s ({row['lower_cpu_s']} CPU s), XLA compile "
                f"{row['compile_wall_s']} s wall ({row['compile_cpu_s']} CPU s); trace to compiled "
                f"{row['first_call_s']} s; {row['stablehlo_lines']} StableHLO lines; one call {row['run_s']} s"
            )
    print("wrote", write_json("flight_kernel", {"rows": rows}))


if __name__ == "__main__":
    main()
