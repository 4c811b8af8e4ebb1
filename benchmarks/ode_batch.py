"""Batch throughput of the validated integrator, against a plain float Taylor step.

For the batch model (4 states + 1 uncertain parameter, 50 output steps over [0, 1])
it measures, for each method and order, box-steps/s of :func:`ivjax.integrate_boxes`
under ``jit`` (the entry point the estimators call, = what ``integrate`` runs),
trace and compile time separately, and in the same process the throughput of a plain
float64 Taylor step of the same model and order (``jax.experimental.jet``, vmapped,
no intervals, no enclosure), so the cost of rigour is a ratio measured in one run.
The box count is sharded over the host devices; ``--devices 1,2`` runs each device
count in its own process (``XLA_FLAGS=--xla_force_host_platform_device_count``).

Usage::

    python benchmarks/ode_batch.py                       # 1 and 2 devices, 4096 boxes
    python benchmarks/ode_batch.py --boxes 1024 --methods doubleton --orders 8
    python benchmarks/ode_batch.py --quick               # a small smoke run

Each case runs with a time limit (a hung case is reported, not waited for). Prints one
JSON line per case and writes ``benchmarks/results/ode_batch_<boxes>.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def pendulum(x, p):
    """The batch model: a damped pendulum (uncertain damping) and a coupled oscillator."""
    import jax.numpy as jnp

    return jnp.stack([x[1], -jnp.sin(x[0]) - p[0] * x[1], x[3], -x[2] + 0.1 * x[0]])


def sharded_batch(method: str, order: int, nb: int, steps: int):
    """The batch model's integrator over the host devices and its ``nb`` start boxes
    (centres uniform in ``[-0.5, 0.5]^4``, half-width 1e-3, sharded): ``(run, boxes, c)``,
    ``run(lo, hi) -> (lo, hi, status, steps)`` not yet jitted."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import ivjax as iv

    t = jnp.linspace(0.0, 1.0, steps + 1)
    p = iv.Interval(np.array([0.09]), np.array([0.11]))
    cfg = iv.IntegratorConfig(method=method, order=order)
    mesh = jax.sharding.Mesh(np.array(jax.devices()), ("b",))
    shard = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("b", None))
    c = np.random.default_rng(0).uniform(-0.5, 0.5, (nb, 4))
    boxes = iv.Interval._raw(jax.device_put(jnp.asarray(c - 1e-3), shard), jax.device_put(jnp.asarray(c + 1e-3), shard))

    def local(lo, hi):
        r = iv.integrate_boxes(pendulum, iv.Interval._raw(lo, hi), t, p=p, config=cfg)
        return r.boxes.lo, r.boxes.hi, r.status, r.steps

    # shard_map: each device integrates its own slice of the batch, no communication
    # (plain jit sharding replicated the QR custom calls and did not scale)
    spec = jax.sharding.PartitionSpec("b")
    return jax.shard_map(local, mesh=mesh, in_specs=(spec, spec), out_specs=(spec,) * 4, check_vma=False), boxes, c


def run_case(method: str, order: int, nb: int, steps: int = 50) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.experimental import jet

    import ivjax as iv

    devices = jax.devices()
    run, boxes, c = sharded_batch(method, order, nb, steps)
    # what integrate and the estimators use
    fn = jax.jit(run, compiler_options=iv.compiler_options(nb // len(devices)))
    t0 = time.perf_counter()
    lowered = fn.lower(boxes.lo, boxes.hi)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    res = jax.block_until_ready(compiled(boxes.lo, boxes.hi))
    warm = []
    for _ in range(2):
        a = time.perf_counter()
        jax.block_until_ready(compiled(boxes.lo, boxes.hi))
        warm.append(time.perf_counter() - a)
    status_ok = int(np.sum(np.asarray(res[2]) == iv.ode.OK))
    taken = int(np.sum(np.asarray(res[3])))

    # the plain float Taylor step of the same (parameter-extended) model and order
    def ext(z):
        return jnp.concatenate([pendulum(z[:4], z[4:]), jnp.zeros(1)])

    def float_step(z, h):
        cs = [z, ext(z)]
        for k in range(1, order):
            _, ys = jet.jet(ext, (z,), (cs[1:],), factorial_scaled=False)
            cs.append(ys[k - 1] / (k + 1))
        acc = cs[-1]
        for ci in reversed(cs[:-1]):
            acc = ci + h * acc
        return acc

    def float_run(z):
        return jax.lax.fori_loop(0, steps, lambda i, zz: float_step(zz, 1.0 / steps), z)

    z0 = jax.device_put(jnp.asarray(np.concatenate([c, np.full((nb, 1), 0.1)], 1)), boxes.lo.sharding)
    # the float step gets XLA's default options and the validated kernel's: the faster counts
    fw = []
    for options in (None, iv.compiler_options(nb // len(devices))):
        frun = jax.jit(jax.vmap(float_run), compiler_options=options)
        jax.block_until_ready(frun(z0))
        for _ in range(3):
            a = time.perf_counter()
            jax.block_until_ready(frun(z0))
            fw.append(time.perf_counter() - a)
    validated = nb * steps / min(warm)
    plain = nb * steps / min(fw)
    return {
        "devices": len(devices),
        "method": method,
        "order": order,
        "boxes": nb,
        "box_steps_per_s": round(validated),
        "float_steps_per_s": round(plain),
        "cost_of_rigour": round(plain / validated, 1),
        "trace_s": round(t1 - t0, 2),
        "compile_s": round(t2 - t1, 2),
        "warm_s": round(min(warm), 3),
        "boxes_ok": status_ok,
        "taylor_steps": taken,
    }


def child(args):
    for method in args.methods.split(","):
        for order in (int(o) for o in args.orders.split(",")):
            print(json.dumps(run_case(method, order, args.boxes)), flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--boxes", type=int, default=4096)
    ap.add_argument("--methods", default="doubleton,hybrid,qr,parallelepiped,mean_value,box")
    ap.add_argument("--orders", default="8")
    ap.add_argument("--extra-orders", default="4,6", help="orders also run for the default method")
    ap.add_argument("--devices", default=None, help="host device counts to compare (default 1,2)")
    ap.add_argument("--timeout", type=float, default=300.0, help="seconds per case")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    if args.quick:
        args.boxes, args.methods, args.orders, args.extra_orders = 256, "doubleton", "8", ""
    args.devices = args.devices or "1,2"
    cases = [(m, o) for m in args.methods.split(",") for o in args.orders.split(",")]
    cases += [(args.methods.split(",")[0], o) for o in args.extra_orders.split(",") if o]
    rows = []
    for nd in (int(d) for d in args.devices.split(",")):
        env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={nd}")
        for m, o in cases:
            cmd = [sys.executable, __file__, "--child", "--boxes", str(args.boxes), "--methods", m, "--orders", o]
            try:
                out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=args.timeout)
                lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
                row = (
                    json.loads(lines[-1])
                    if lines
                    else {"devices": nd, "method": m, "order": int(o), "error": out.stderr[-500:]}
                )
            except subprocess.TimeoutExpired:
                row = {
                    "devices": nd,
                    "method": m,
                    "order": int(o),
                    "boxes": args.boxes,
                    "error": f"did not finish within {args.timeout:.0f} s (hang?)",
                }
            rows.append(row)
            print(json.dumps(row), flush=True)
    sys.path.insert(0, HERE)
    from _common import write_json

    print("wrote", write_json(f"ode_batch_{args.boxes}", {"rows": rows}))


if __name__ == "__main__":
    main()
