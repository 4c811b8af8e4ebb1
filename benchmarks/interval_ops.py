"""Throughput of rigorous interval operations next to the float ones (same run).

Prints a table and writes benchmarks/results/interval_ops.json. The ratio
column is the cost of rigour: interval elements/s divided by float
elements/s, both measured here, now, under ``jit``.

    python benchmarks/interval_ops.py [--sizes 10000 100000 1000000]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from _common import best_time, write_json

import ivjax as iv


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    ops = {
        "add": (lambda a, b: a + b, lambda a, b: a + b),
        "mul": (lambda a, b: a * b, lambda a, b: a * b),
        "div": (lambda a, b: a / b, lambda a, b: a / b),
        "exp": (lambda a, b: iv.exp(a), lambda a, b: jnp.exp(a)),
        "sin": (lambda a, b: iv.sin(a), lambda a, b: jnp.sin(a)),
    }
    rows = []
    print(f"{'op':6s} {'n':>9s} {'interval el/s':>14s} {'float el/s':>14s} {'ratio':>8s}")
    for n in args.sizes:
        lo = rng.uniform(-3, 3, n)
        a = iv.Interval(lo, lo + rng.uniform(0, 1e-3, n))
        blo = rng.uniform(1, 3, n)
        b = iv.Interval(blo, blo + 1e-3)
        fa, fb = jnp.asarray(lo), jnp.asarray(blo)
        for name, (ivf, ff) in ops.items():
            ti = best_time(jax.jit(ivf), a, b)
            tf = best_time(jax.jit(ff), fa, fb)
            rows.append({"op": name, "n": n, "interval_per_s": n / ti, "float_per_s": n / tf, "ratio": tf / ti})
            print(f"{name:6s} {n:9d} {n / ti:14.3e} {n / tf:14.3e} {tf / ti:8.3f}")
    # lift-ed evaluation of x0^2 + x1^2 on boxes
    lifted = jax.jit(iv.lift(lambda x: x[..., 0] ** 2 + x[..., 1] ** 2))
    box_rows = []
    for n in (10_000, 1_000_000):
        lo = rng.uniform(-3, 3, (n, 2))
        boxes = iv.Interval(lo, lo + 0.01)
        t0 = time.perf_counter()
        jax.block_until_ready(lifted(boxes))
        compile_s = time.perf_counter() - t0
        t = best_time(lifted, boxes)
        box_rows.append({"n_boxes": n, "boxes_per_s": n / t, "first_call_s": compile_s})
        print(f"lift(x0^2 + x1^2) {n:9d} boxes: {n / t:.3e} boxes/s (first call {compile_s:.2f} s)")
    path = write_json("interval_ops", {"ops": rows, "lift_norm2": box_rows})
    print("wrote", path)


if __name__ == "__main__":
    main()
