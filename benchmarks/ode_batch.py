"""Batch throughput of ``integrate`` with the batch sharded over the host devices.

Run as ``XLA_FLAGS=--xla_force_host_platform_device_count=2 python benchmarks/ode_batch.py``
to split the boxes over two CPU devices (one per core), or without the flag
for one device; prints box-steps/s per batch size as JSON lines.
"""

from __future__ import annotations

import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import ivjax as iv
from _common import write_json


def pendulum_case():
    """The batch benchmark's model: 4 states (pendulum + coupled oscillator), one uncertain
    damping, 50 output steps over [0, 1]."""
    pend = lambda x, p: jnp.stack([x[1], -jnp.sin(x[0]) - p[0] * x[1], x[3], -x[2] + 0.1 * x[0]])  # noqa: E731
    return pend, np.linspace(0, 1.0, 51), iv.Interval(np.array([0.09]), np.array([0.11]))


def main():
    sizes = [int(s) for s in (sys.argv[1].split(",") if len(sys.argv) > 1 else ["256", "1024"])]
    pend, t, p = pendulum_case()
    devices = jax.devices()
    mesh = jax.sharding.Mesh(np.array(devices), ("b",))
    shard = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("b", None))
    run = jax.jit(lambda b: iv.integrate(pend, b, t, p=p, order=6, method="qr", raise_on_failure=False).boxes)
    rows = []
    for nb in sizes:
        c = np.random.default_rng(0).uniform(-0.5, 0.5, (nb, 4))
        lo = jax.device_put(jnp.asarray(c - 1e-3), shard)
        hi = jax.device_put(jnp.asarray(c + 1e-3), shard)
        boxes = iv.Interval._raw(lo, hi)
        t0 = time.perf_counter(); jax.block_until_ready(run(boxes)); first = time.perf_counter() - t0
        t0 = time.perf_counter(); jax.block_until_ready(run(boxes)); warm = time.perf_counter() - t0
        rows.append({"devices": len(devices), "boxes": nb, "box_steps_per_s": nb * 50 / warm,
                     "warm_s": warm, "compile_s": first - warm})
        print(json.dumps(rows[-1]))
    print("wrote", write_json(f"ode_batch_{len(devices)}dev", {"rows": rows}))


if __name__ == "__main__":
    main()
