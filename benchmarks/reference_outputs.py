"""Bit-for-bit reference outputs for refactors: record before, compare after.

A refactor that should not change behaviour (moving code between modules, new set
objects, a new rule-table key) must give the same doubles. This script computes a fixed
set of outputs through the public API and writes, for each, a sha256 of its bytes and a
few readable numbers:

- Van der Pol (μ = 1) boxes for every integration method (order 6, 2 s);
- the flight model's causal state estimate (``ivjax.models.flight``, 10 intervals);
- the two-compartment parameter paving (``ivjax.models.compartment``, eps 0.05);
- ``iv.lift`` and ``iv.centered`` of the flight right-hand side on a box;
- a SIVIA paving of the annulus (eps 0.05).

    python benchmarks/reference_outputs.py --record before.json
    ... refactor ...
    python benchmarks/reference_outputs.py --compare before.json   # exit 1 on any difference

This is a tool, not a test: its digests are of this code's own outputs, so they say
"unchanged", never "right" (the tests say that).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys

import jax.numpy as jnp
import numpy as np

import ivjax as iv
from ivjax.models import compartment as cm
from ivjax.models import flight as fl


def _digest(*arrays) -> dict:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    flat = np.concatenate([np.ravel(np.asarray(a, dtype=np.float64)) for a in arrays])
    finite = flat[np.isfinite(flat)]
    return {"sha256": h.hexdigest(), "size": int(flat.size), "sum_finite": float(np.sum(finite))}


def van_der_pol(x):
    return jnp.stack([x[1], (1 - x[0] ** 2) * x[1] - x[0]])


def outputs() -> dict:
    out = {}
    x0 = iv.Interval(np.array([1.9, -0.1]), np.array([2.1, 0.1]))
    t = np.linspace(0.0, 2.0, 11)
    for method in iv.ode.METHODS:
        res = iv.integrate(van_der_pol, x0, t, order=6, method=method, raise_on_failure=False)
        out[f"van_der_pol/{method}"] = _digest(res.boxes.lo, res.boxes.hi, res.status)

    d = fl.simulate(seed=0)
    k = 10
    est = iv.estimate_state(fl.rhs, fl.X0, d["t"][:k], d["y"][:k], fl.ERROR, p=fl.CZAD, u=d["u"][:k], t0=0.0)
    out["flight/causal_state"] = _digest(est.boxes.lo, est.boxes.hi, est.status)

    c = cm.simulate(n=6, t_end=6.0, noise=0.05, seed=3)
    res = iv.estimate_parameters(
        cm.rhs, iv.Interval(cm.X0_TRUE), iv.Interval([0.3, 0.05], [1.0, 0.4]), c["t"], c["y"], c["e"], 0.05, t0=0.0
    )
    pav = res.paving
    out["compartment/paving"] = _digest(pav.inner_lo, pav.inner_hi, pav.boundary_lo, pav.boundary_hi)

    z = iv.Interval(np.asarray(fl.X0.lo), np.asarray(fl.X0.hi))
    u = np.asarray(d["u"][0])
    for name, form in (("lift", iv.lift), ("centered", iv.centered)):
        img = form(lambda x: fl.rhs(x, np.asarray(fl.CZAD.lo), u))(z)
        out[f"flight/{name}"] = _digest(img.lo, img.hi)

    box = iv.Interval(np.array([-3.0, -3.0]), np.array([3.0, 3.0]))
    ring = iv.sivia(lambda x: x[0] ** 2 + x[1] ** 2, box, iv.Interval(np.array([1.0]), np.array([2.0])), 0.05)
    p = ring.paving
    out["sivia/annulus"] = _digest(p.inner_lo, p.inner_hi, p.boundary_lo, p.boundary_hi)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--record", metavar="FILE")
    g.add_argument("--compare", metavar="FILE")
    args = ap.parse_args(argv)
    now = outputs()
    if args.record:
        with open(args.record, "w") as fh:
            json.dump(now, fh, indent=2)
        print(f"recorded {len(now)} outputs in {args.record}")
        return 0
    with open(args.compare) as fh:
        before = json.load(fh)
    keys = sorted(set(before) | set(now))
    changed = [k for k in keys if before.get(k, {}).get("sha256") != now.get(k, {}).get("sha256")]
    for k in sorted(now):
        print(f"{'CHANGED' if k in changed else 'same   '} {k}: {now[k]['sum_finite']:.17g}")
    print(f"{len(changed)} of {len(now)} outputs changed")
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main())
