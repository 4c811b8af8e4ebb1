"""Times codac's sivia on the benchmark problems. Run in its own process:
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
        out.append({"problem": "annulus", "eps": eps, "seconds": dt})
    p_ = c.VectorVar(2)
    comps = [20 * c.exp(-p_[0] * t) - 8 * c.exp(-p_[1] * t) for t in range(1, 11)]
    g = c.AnalyticFunction([p_], c.vec(*comps))
    ylo = [4.5, 0.67, -1, -1.7, -1.9, -1.8, -1.6, -1.4, -1.2, -1]
    yhi = [7.5, 4.6, 2.8, 1.7, 0.93, 0.5, 0.24, 0.09, 0.0089, -0.031]
    Y = c.IntervalVector([[a, b] for a, b in zip(ylo, yhi)])
    t = time.perf_counter()
    c.sivia(c.IntervalVector([[0, 1], [0, 1]]), g, Y, 1e-3)
    out.append({"problem": "expmodel", "eps": 1e-3, "seconds": time.perf_counter() - t})
    print(json.dumps(out))


if __name__ == "__main__":
    main()
