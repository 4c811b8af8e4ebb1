"""Times codac's sivia, and its separator paving ``pave(X, SepInverse(f, Y), eps)`` (with
its inner and outer areas), on the benchmark problems. Run in its own process:
importing codac changes the FPU rounding mode of the whole process."""

import json
import sys
import time

import codac as c


def main():
    eps_list = [float(e) for e in sys.argv[1].split(",")]
    out = []
    x = c.VectorVar(2)
    f = c.AnalyticFunction([x], c.sqr(x[0]) + c.sqr(x[1]))
    X0 = c.IntervalVector([[-3, 3], [-3, 3]])
    for eps in eps_list:
        t = time.perf_counter()
        c.sivia(X0, f, c.Interval(1, 2), eps)
        dt = time.perf_counter() - t
        out.append({"problem": "annulus", "method": "sivia", "eps": eps, "seconds": dt})
    sep = c.SepInverse(f, c.Interval(1, 2))
    for eps in eps_list:
        t = time.perf_counter()
        pav = c.pave(X0, sep, eps)
        dt = time.perf_counter() - t
        inner = sum(b.volume() for b in pav.boxes(c.PavingInOut.inner))
        outer = sum(b.volume() for b in pav.boxes(c.PavingInOut.outer))
        out.append(
            {
                "problem": "annulus",
                "method": "pave SepInverse",
                "eps": eps,
                "seconds": dt,
                "inner_area": inner,
                "outer_area": outer,
            }  # fmt: skip
        )
    p_ = c.VectorVar(2)
    comps = [20 * c.exp(-p_[0] * t) - 8 * c.exp(-p_[1] * t) for t in range(1, 11)]
    g = c.AnalyticFunction([p_], c.vec(*comps))
    ylo = [4.5, 0.67, -1, -1.7, -1.9, -1.8, -1.6, -1.4, -1.2, -1]
    yhi = [7.5, 4.6, 2.8, 1.7, 0.93, 0.5, 0.24, 0.09, 0.0089, -0.031]
    Y = c.IntervalVector([[a, b] for a, b in zip(ylo, yhi)])
    t = time.perf_counter()
    c.sivia(c.IntervalVector([[0, 1], [0, 1]]), g, Y, 1e-3)
    out.append({"problem": "expmodel", "method": "sivia", "eps": 1e-3, "seconds": time.perf_counter() - t})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
