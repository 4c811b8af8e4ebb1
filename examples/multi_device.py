"""Beyond one core: the same code on several devices (and, with ``jax.distributed``, processes).

Run: ``python examples/multi_device.py``. It makes JAX expose the two CPU cores as two
host devices (``--xla_force_host_platform_device_count=2``, set before JAX starts), then

1. ``sivia`` shards each chunk of the frontier over all local devices (automatically);
2. a batch of boxes goes through the pure integrator ``integrate_boxes`` under
   ``jax.shard_map``: each device integrates its slice of the batch, with no
   communication (plain ``jit`` sharding of the batch axis replicated the QR custom calls
   and did not scale in our measurements, so use ``shard_map``).

Several processes: ``estimate_parameters`` and ``sivia`` share each frontier level between
the processes of a ``jax.distributed`` run by themselves (``ivjax._src.processes``; README,
"One estimation over several processes"): call
``jax.config.update("jax_cpu_collectives_implementation", "gloo")`` and
``jax.distributed.initialize(...)`` first in every process, then the same call in each, or
use ``ivjax estimate PROBLEM.toml --processes N``. A batch of ``integrate_boxes`` runs on all
of the run's devices with the same ``Mesh`` over ``jax.devices()`` and ``shard_map``, each
process feeding its addressable shard (``jax.make_array_from_process_local_data``). Sweeps:
``ivjax sweep SWEEP.toml --shard K/N`` on each machine (a job array), then ``--merge``.
"""

import os

os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2").strip()

import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import ivjax as iv  # noqa: E402


def annulus(x):
    return x[0] ** 2 + x[1] ** 2


def rotation(x):
    return jnp.stack([x[1], -x[0]])


def main():
    devices = jax.devices()
    print(f"{len(devices)} devices: {devices}")
    res = iv.sivia(
        annulus, iv.Interval(np.full(2, -3.0), np.full(2, 3.0)), iv.Interval(np.array([1.0]), np.array([2.0])), 1e-3
    )
    print(f"sivia on {len(devices)} devices: {res}")

    mesh = jax.sharding.Mesh(np.array(devices), ("b",))
    spec = jax.sharding.PartitionSpec("b")
    t = jnp.linspace(0.0, 1.0, 11)
    cfg = iv.IntegratorConfig(order=6, method="box")

    def local(lo, hi):  # one device's slice of the batch
        r = iv.integrate_boxes(rotation, iv.Interval(lo, hi), t, config=cfg)
        return r.boxes.lo, r.boxes.hi, r.status

    run = jax.jit(jax.shard_map(local, mesh=mesh, in_specs=(spec, spec), out_specs=(spec,) * 3, check_vma=False))
    centres = np.random.default_rng(0).uniform(-1, 1, (256, 2))
    lo, hi = centres - 0.01, centres + 0.01
    tic = time.perf_counter()
    blo, bhi, status = jax.block_until_ready(run(lo, hi))
    print(
        f"integrate_boxes, 256 boxes sharded over {len(devices)} devices: {time.perf_counter() - tic:.1f} s "
        f"(compile included), all ok: {bool(np.all(np.asarray(status) == iv.OK))}, "
        f"shards on {sorted({str(s.device) for s in blo.addressable_shards})}"
    )


if __name__ == "__main__":
    main()
