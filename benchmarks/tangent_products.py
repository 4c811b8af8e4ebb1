"""Midpoint–radius against inf–sup for the tangents' Cauchy products (issue 33's lever).

The tangent run's products are ``Σ_j d_j · v_{i-j}``: tangents ``d`` (``n`` directions per
coefficient) times values ``v`` shared by the ``n`` directions. Two ways, on the same
data, in the same run, under ``jit``:

- *inf–sup* (what :mod:`ivjax._src.tangents` does): ``mul_bulk`` (four products, min/max,
  two widenings) and ``interval_sum_bulk`` (three sums);
- *midpoint–radius* (Rump, BIT 1999), the tangents kept as ``(m, r)`` and the values
  converted once per element: ``mid = m · vm``,
  ``rad = |m| vr + r (|vm| + vr)``, then ``Σ mid`` and ``Σ rad`` with the error bound
  ``(K + 2)u·Σ|mid| + (1 + 4(K + 2)u)·Σ rad + tiny`` (``m·vm`` rounded once, ``rad`` three
  times, each sum's error ``γ_K`` of its magnitude, as in ``interval_sum_bulk``), the bound's
  own roundings covered by ``1 + 8u``, the end points rounded outward.

Reports elements/s of each and the mean width ratio (mid–rad / inf–sup) of the results; it
also checks a sample of the mid–rad results for containment against exact rationals.
Writes ``benchmarks/results/tangent_products.json``.
"""

from __future__ import annotations

import sys
import time
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _common import write_json  # noqa: E402

from ivjax._src import interval as ivm  # noqa: E402
from ivjax._src.interval import Interval  # noqa: E402
from ivjax._src.rounding import down_finite, up_finite  # noqa: E402

U = 2.0**-53
TINY = 2.0**-1074


def inf_sup(dlo, dhi, vlo, vhi):
    p = ivm.mul_bulk(Interval._raw(dlo, dhi), Interval._raw(vlo[..., None], vhi[..., None]))
    s = ivm.interval_sum_bulk(p, (1,))
    return s.lo, s.hi


def mid_rad(dm, dr, vlo, vhi):
    K = vlo.shape[1]
    vm = 0.5 * (vlo + vhi)
    vr = up_finite(jnp.maximum(vhi - vm, vm - vlo))  # one rounding of each difference
    vm, vr = vm[..., None], vr[..., None]
    mid = dm * vm
    rad = jnp.abs(dm) * vr + dr * (jnp.abs(vm) + vr)
    smid = jnp.sum(mid, axis=1)
    srad = jnp.sum(rad, axis=1)
    smag = jnp.sum(jnp.abs(mid), axis=1)
    g = (K + 2) * U
    # the bound's own four roundings: 4u more, then the end points rounded outward
    err = (g * smag + (1 + 4 * g) * srad + K * 4 * TINY) * (1 + 8 * U)
    return down_finite(smid - err), up_finite(smid + err)


def _rate(fn, args, elements, repeats=5):
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return elements / best


def main():
    rng = np.random.default_rng(0)
    rows = []
    for B, K, nv, n in ((1024, 9, 8, 8), (4096, 9, 5, 5)):
        shape = (B, K, nv)
        vc = rng.normal(size=shape)
        vlo, vhi = vc - rng.uniform(0, 0.05, shape), vc + rng.uniform(0, 0.05, shape)
        dc = rng.normal(size=shape + (n,))
        dw = rng.uniform(0, 0.02, shape + (n,))
        dlo, dhi = dc - dw, dc + dw
        dm, dr = dc, up_finite(dw)  # the tangents kept as midpoint and radius
        f_is = jax.jit(inf_sup)
        f_mr = jax.jit(mid_rad)
        elements = B * K * nv * n
        r_is = _rate(f_is, (dlo, dhi, vlo, vhi), elements)
        r_mr = _rate(f_mr, (dm, dr, vlo, vhi), elements)
        lo_is, hi_is = (np.asarray(a) for a in f_is(dlo, dhi, vlo, vhi))
        lo_mr, hi_mr = (np.asarray(a) for a in f_mr(dm, dr, vlo, vhi))
        width_ratio = float(np.mean((hi_mr - lo_mr) / (hi_is - lo_is)))
        # containment of the exact product sums of the end points (the extremes of each term)
        bad = 0
        for b in range(4):
            for c in range(2):
                for k in range(2):
                    total_lo = total_hi = Fraction(0)
                    for j in range(K):
                        ends = [
                            Fraction(float(x)) * Fraction(float(y))
                            for x in (dm[b, j, c, k] - dr[b, j, c, k], dm[b, j, c, k] + dr[b, j, c, k])
                            for y in (vlo[b, j, c], vhi[b, j, c])
                        ]
                        total_lo += min(ends)
                        total_hi += max(ends)
                    bad += not (
                        Fraction(float(lo_mr[b, c, k])) <= total_lo and total_hi <= Fraction(float(hi_mr[b, c, k]))
                    )
        row = {
            "batch": B,
            "terms": K,
            "values": nv,
            "directions": n,
            "inf_sup_elements_per_s": r_is,
            "mid_rad_elements_per_s": r_mr,
            "speedup": r_mr / r_is,
            "width_ratio_mid_rad_over_inf_sup": width_ratio,
            "containment_failures_of_16": bad,
        }
        rows.append(row)
        print(
            f"B={B} K={K} values={nv} directions={n}: inf-sup {r_is:.3e} el/s, mid-rad {r_mr:.3e} el/s "
            f"({row['speedup']:.2f}x), widths x{width_ratio:.4f}, containment failures {bad}/16",
            flush=True,
        )
    print("wrote", write_json("tangent_products", {"rows": rows}))


if __name__ == "__main__":
    main()
