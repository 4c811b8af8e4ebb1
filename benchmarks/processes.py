"""One estimation over several processes (``ivjax._src.processes``) against one process.

The three-parameter compartment model without domain reduction (a frontier of thousands
of boxes per level), in 1 process and in 2 local processes joined by JAX's multi-process
runtime (gloo collectives), each process with one CPU device and the machine's cores shared
between them. Each run is made twice in its processes; the second call is timed (no
compile). Reported: wall seconds of the second call, the levels, the boxes, and the bytes
each process sends per level (its share of the answers: a code, the contracted box and a
flag per box, ``processes.shared_classifier``), with a simple model of where adding
processes stops paying.

Writes ``benchmarks/results/processes.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

EPS = 0.004


def _worker(index: int, count: int, address: str) -> None:
    if count > 1:
        from ivjax._src.processes import initialize

        initialize(address, count, index)
    import numpy as np

    import ivjax as iv
    from ivjax.models import compartment as cm

    d = cm.simulate(p=cm.P3_TRUE, n=6, t_end=6.0, noise=0.05, seed=3)
    p3 = iv.Interval(np.array([0.3, 0.05, 0.0]), np.array([1.0, 0.4, 0.3]))
    x0 = iv.Interval(cm.X0_TRUE, cm.X0_TRUE)
    kw = dict(t0=d["t0"], domain_reduction=False, max_chunk_size=64)
    tic = time.perf_counter()
    iv.estimate_parameters(cm.rhs3, x0, p3, d["t"], d["y"], d["e"], EPS, **kw)
    first = time.perf_counter() - tic
    tic = time.perf_counter()
    r = iv.estimate_parameters(cm.rhs3, x0, p3, d["t"], d["y"], d["e"], EPS, **kw)
    warm = time.perf_counter() - tic
    if index == 0:
        frontier = [lv["frontier"] for lv in r.levels]
        print(
            json.dumps(
                {
                    "processes": count,
                    "first_s": first,
                    "warm_s": warm,
                    "boxes": r.boxes_evaluated,
                    "levels": len(frontier),
                    "largest_level": max(frontier),
                    "inner": r.paving.n_inner,
                    "boundary": r.paving.n_boundary,
                    "kernel_s": r.paving.meta["kernel_seconds"],
                    "box_steps": r.paving.meta["box_steps"],
                    "frontier": frontier,
                }
            ),
            flush=True,
        )


def _run(count: int) -> dict:
    from ivjax.cli import _free_port

    address = f"127.0.0.1:{_free_port()}"
    procs = [
        subprocess.Popen(
            [sys.executable, __file__, "--worker", str(i), str(count), address],
            stdout=subprocess.PIPE,
            text=True,
        )
        for i in range(count)
    ]
    outs = [p.communicate(timeout=1800)[0] for p in procs]
    if any(p.returncode for p in procs):
        raise RuntimeError(f"a worker failed: {[p.returncode for p in procs]}")
    return json.loads(outs[0].strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", nargs=3, metavar=("INDEX", "COUNT", "ADDRESS"))
    args = ap.parse_args()
    if args.worker:
        _worker(int(args.worker[0]), int(args.worker[1]), args.worker[2])
        return
    from _common import write_json

    rows = [_run(1), _run(2)]
    one, two = rows
    m = 3  # the search is over the parameters: the contracted boxes' sides
    per_box = 1 + 2 * m * 8 + 1  # code (int8), contracted box (2 m float64), flag (bool as uint8)
    for row in rows:
        k = row["processes"]
        row["bytes_sent_per_level"] = [int(-(-f // k) * per_box) for f in row["frontier"]]
        row["bytes_sent"] = int(sum(row["bytes_sent_per_level"]))
    # per level: compute ~ frontier / (processes · rate) + one gather (latency + bytes);
    # the gather's latency is what is left when the compute is split: the levels' count
    # times (two-process warm - one-process warm / 2), an upper bound
    overhead = max(two["warm_s"] - one["warm_s"] / 2, 0.0) / two["levels"]
    summary = {
        "speedup_2_processes": one["warm_s"] / two["warm_s"],
        "overhead_per_level_s": overhead,
        "note": "2 processes share this machine's 2 cores: XLA used both for one process already",
    }
    print(
        f"1 process: {one['warm_s']:.2f} s warm ({one['boxes']} boxes, {one['levels']} levels, largest "
        f"{one['largest_level']}); 2 processes: {two['warm_s']:.2f} s warm, {two['bytes_sent'] / 1e6:.2f} MB sent per "
        f"process ({max(two['bytes_sent_per_level']) / 1e3:.0f} kB at the largest level); same paving counts: "
        f"{(one['inner'], one['boundary']) == (two['inner'], two['boundary'])}; overhead per level <= "
        f"{overhead * 1e3:.1f} ms",
        flush=True,
    )
    print("wrote", write_json("processes", {"runs": rows, "summary": summary}))


if __name__ == "__main__":
    main()
