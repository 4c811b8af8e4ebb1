"""What each XLA option of ivjax's kernels costs or gains, and whether it keeps NaN.

One process compiles the batch model's integrator (``ode_batch.py``'s model: 4 states
+ 1 uncertain parameter, doubleton, order 8, 4096 boxes over the host devices, 20
steps) once per option set and times the compiled programs alternately, so that the
machine's drift hits every option set alike:

- XLA's defaults (on jaxlib 0.10, YNNPACK fusions on: they drop NaN in max/min);
- ``SEMANTICS`` (YNNPACK fusions off: what rigour needs, ``ivjax/_src/cache.py``);
- ``SEMANTICS`` + ``VECTORS`` (AVX-512 vectors preferred: what ivjax compiles with).

For each it reports box-steps/s (best of ``--repeats`` alternating runs), compile
seconds, whether the boxes are bit-identical to the previous set's, and whether a NaN
survives a 4096-row ``max`` and ``min`` (``ivjax._src.cache.check_xla_semantics``'s
probe). Writes ``benchmarks/results/xla_options_<devices>dev.json``.

Usage::

    python benchmarks/xla_options.py                 # one host device
    python benchmarks/xla_options.py --devices 2     # two (XLA_FLAGS set by the script)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def measure(boxes: int, steps: int, repeats: int) -> dict:
    import jax
    import numpy as np

    # the backend starts before ivjax is imported, so that ivjax does not put its option
    # into XLA_FLAGS and "xla_defaults" below really are XLA's defaults
    jax.devices()
    import ivjax as iv
    from ivjax._src.cache import SEMANTICS, VECTORS, check_xla_semantics

    sys.path.insert(0, HERE)
    from ode_batch import sharded_batch

    run, start, _ = sharded_batch("doubleton", 8, boxes, steps)
    lo, hi = start.lo, start.hi
    lowered = jax.jit(run).lower(lo, hi)
    sets = {"xla_defaults": {}, "semantics": dict(SEMANTICS), "semantics_and_vectors": {**SEMANTICS, **VECTORS}}
    rows, compiled, previous = {}, {}, None
    for name, options in sets.items():
        a = time.perf_counter()
        compiled[name] = lowered.compile(options or None)
        out = [np.asarray(x) for x in jax.block_until_ready(compiled[name](lo, hi))]
        try:
            check_xla_semantics(tuple(sorted(options.items())))
            keeps_nan = True
        except iv.IvjaxError:
            keeps_nan = False
        same = None if previous is None else all(np.array_equal(x, y) for x, y in zip(out, previous))
        rows[name] = {
            "options": options,
            "compile_s": round(time.perf_counter() - a, 2),
            "keeps_nan": keeps_nan,
            "same_boxes_as_previous": same,
        }
        previous = out
    best = dict.fromkeys(sets, float("inf"))
    for _ in range(repeats):
        for name in sets:
            a = time.perf_counter()
            jax.block_until_ready(compiled[name](lo, hi))
            best[name] = min(best[name], time.perf_counter() - a)
    for name in sets:
        rows[name]["box_steps_per_s"] = round(boxes * steps / best[name])
    return {"devices": len(jax.devices()), "boxes": boxes, "steps": steps, "repeats": repeats, "sets": rows}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--boxes", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--devices", type=int, default=1)
    args = ap.parse_args()
    if args.devices > 1 and "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={args.devices}"
        ).strip()
    res = measure(args.boxes, args.steps, args.repeats)
    for name, row in res["sets"].items():
        print(
            f"{name:22s} {row['box_steps_per_s']:8d} box-steps/s  compile {row['compile_s']:5.2f} s  "
            f"keeps NaN: {row['keeps_nan']!s:5s}  same boxes as the previous set: {row['same_boxes_as_previous']}"
        )
    sys.path.insert(0, HERE)
    from _common import write_json

    print("wrote", write_json(f"xla_options_{res['devices']}dev", res))


if __name__ == "__main__":
    main()
