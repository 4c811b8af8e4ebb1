"""Small helpers shared by the benchmark scripts: timing and JSON output."""

from __future__ import annotations

import json
import os
import platform
import time

import jax

RESULTS = os.path.join(os.path.dirname(__file__), "results")


def best_time(fn, *args, repeat: int = 5, number: int = 1) -> float:
    """Best wall time of ``number`` calls (seconds per call), results blocked on."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            out = fn(*args)
        jax.block_until_ready(out)
        best = min(best, (time.perf_counter() - t) / number)
    return best


def first_and_warm(call):
    """``(result of the second call, first call's seconds, second call's seconds)`` of a public
    call made twice: the first compiles, the second must not."""
    t = time.perf_counter()
    call()
    first = time.perf_counter() - t
    t = time.perf_counter()
    out = call()
    return out, first, time.perf_counter() - t


def write_json(name: str, payload: dict) -> str:
    os.makedirs(RESULTS, exist_ok=True)
    payload = dict(payload)
    payload["machine"] = {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
    }
    path = os.path.join(RESULTS, f"{name}.json")
    with open(path, "w") as f:
        json.dump(payload, f, indent=2)
    return path
