"""Full-count containment fuzzing: 10^5 random intervals per function (5·10^5 points).

The normal test-suite runs the same checks (tests/fuzz.py) with 2·10^4
intervals per function; this script runs the full count, prints one line
per function and writes benchmarks/results/fuzz_full.json. Exit status 1
if any enclosure misses its exact value.

    python benchmarks/fuzz_full.py [--n 100000]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
import fuzz  # noqa: E402
from _common import write_json  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000)
    args = ap.parse_args()
    rows, failed = [], 0
    checks = [(f, lambda f=f: fuzz.check_unary(f, args.n, seed=101)) for f in fuzz.UNARY]
    checks += [(op, lambda op=op: fuzz.check_binary(op, args.n, seed=102)) for op in ["add", "sub", "mul", "div"]]
    checks += [(f"pown{k}", lambda k=k: fuzz.check_pown(k, args.n, seed=103)) for k in [2, 3, 5, -1, -2]]
    checks += [("pow", lambda: fuzz.check_pow(args.n, seed=104))]
    for name, run in checks:
        t = time.perf_counter()
        rep = run()
        dt = time.perf_counter() - t
        failed += len(rep.failures)
        rows.append(
            {
                "function": name,
                "intervals": rep.cases,
                "points": rep.points,
                "exact_checks": rep.exact_checks,
                "failures": len(rep.failures),
                "seconds": dt,
            }
        )
        print(f"{rep}  ({dt:.1f} s)")
        for f in rep.failures[:5]:
            print("   FAIL", f)
    print("wrote", write_json("fuzz_full", {"n": args.n, "results": rows}))
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
