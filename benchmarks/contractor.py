"""Contractor benchmark: the annulus 1 <= x² + y² <= 2 on 4,096 random boxes of width
0.05 in [-2, 2]².

For the contractor (f(x) in Y), its complement (f(x) not in Y) and the separator (both in
one program), in TIGHT and FAST arithmetic: compile time (trace, lower and compile of the
vmapped, jitted function), best warm time per call, the fraction of boxes emptied and the
mean volume ratio after / before (an emptied box counts 0). Each jitted once with XLA's
default options (a user's jit) and once with ivjax's kernel options
(``iv.compiler_options``: the classic emitters up to 128 boxes, so the default above).
Writes benchmarks/results/contractor.json.

    python benchmarks/contractor.py
"""

from __future__ import annotations

import time

import jax
import numpy as np
from _common import best_time, write_json

import ivjax as iv

BOXES = 4096
WIDTH = 0.05


def annulus(x):
    return x[0] ** 2 + x[1] ** 2


def boxes(seed: int = 0) -> iv.Interval:
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-2.0, 2.0 - WIDTH, (BOXES, 2))
    return iv.Interval(lo, lo + WIDTH)


def summary(before: iv.Interval, after: iv.Interval) -> dict:
    lo, hi = np.asarray(after.lo), np.asarray(after.hi)
    emptied = np.all(lo > hi, axis=1)
    volume = np.where(emptied, 0.0, np.prod(hi - lo, axis=1)) / np.prod(np.asarray(before.hi - before.lo), axis=1)
    return {"emptied": float(emptied.mean()), "mean_volume_ratio": float(volume.mean())}


def main() -> None:
    X = boxes()
    Y = iv.Interval(1.0, 2.0)
    rows = []
    for tight in (True, False):
        variants = {
            "contractor": iv.contractor(annulus, Y, tight=tight),
            "outside": iv.contractor(annulus, Y, tight=tight, outside=True),
            "separator": iv.separator(annulus, Y, tight=tight),
        }
        for name, fn in variants.items():
            for options in ("default", "ivjax"):
                opts = iv.compiler_options(BOXES) if options == "ivjax" else None
                kernel = jax.jit(jax.vmap(fn), compiler_options=opts)
                t = time.perf_counter()
                compiled = kernel.lower(X).compile()
                compile_s = time.perf_counter() - t
                warm = best_time(compiled, X, repeat=7)
                out = compiled(X)
                row = {"what": name, "tight": tight, "options": options, "compile_s": compile_s, "warm_s": warm}
                if name == "separator":
                    row["inside"], row["outside"] = summary(X, out[0]), summary(X, out[1])
                else:
                    row.update(summary(X, out))
                rows.append(row)
                print(row, flush=True)
    # the eager call (ivjax's own compiled program for the batch)
    C = iv.contractor(annulus, Y)
    t = time.perf_counter()
    jax.block_until_ready(C(X).lo)
    eager_first = time.perf_counter() - t
    eager_warm = best_time(lambda b: C(b).lo, X)
    print({"eager_first_s": eager_first, "eager_warm_s": eager_warm})
    path = write_json(
        "contractor",
        {"boxes": BOXES, "width": WIDTH, "rows": rows, "eager_first_s": eager_first, "eager_warm_s": eager_warm},
    )
    print("wrote", path)


if __name__ == "__main__":
    main()
