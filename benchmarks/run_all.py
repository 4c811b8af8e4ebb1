"""Every benchmark of the project, for a 2-core machine: one JSON file and one markdown table.

``python benchmarks/run_all.py [--quick]``. Each benchmark runs in its own process (a
peer library that changes the FPU rounding mode, codac in ``sivia.py``, runs in a
process of its own there too), with a time limit; its JSON output is gathered into
``results/run_all.json`` and its tables into ``results/run_all.md`` with the machine
information (cores, JAX version, devices). ``--quick`` runs small sizes of each and
finishes in about two minutes; a benchmark that fails or runs out of time is reported
as such, the others still run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")

# (name, full arguments, quick arguments, JSON written, seconds allowed full / quick)
BENCHMARKS = [
    ("interval_ops", [], ["--sizes", "10000", "100000"], "interval_ops.json", 900, 60),
    ("sivia", [], ["--quick"], "sivia.json", 1800, 90),
    ("ode", [], None, "ode.json", 2400, 0),  # compiles the flight kernel: not in --quick
    ("ode_batch", [], ["--quick", "--devices", "1"], None, 3600, 240),
    ("estimation", [], ["--quick"], "estimation.json", 2400, 120),
    ("flight_kernel", ["--repeat", "3"], None, "flight_kernel.json", 600, 0),  # a compile: not in --quick
    ("xla_options", [], ["--boxes", "512", "--steps", "5", "--repeats", "2"], "xla_options_1dev.json", 600, 120),
]


def _machine() -> dict:
    import jax

    return {
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "devices": [str(d) for d in jax.devices()],
    }


def _tables(name: str, payload, limit: int = 12) -> list[str]:
    """Markdown tables of every list of flat records in a benchmark's JSON."""
    out = []

    def walk(key, val):
        if isinstance(val, list) and val and all(isinstance(r, dict) for r in val):
            cols = [c for c in val[0] if all(not isinstance(r.get(c), (list, dict)) for r in val)]
            if cols:
                out.append(f"\n**{name} / {key}**\n")
                out.append("| " + " | ".join(cols) + " |")
                out.append("|" + "---|" * len(cols))
                for r in val[:limit]:
                    out.append("| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |")
                if len(val) > limit:
                    out.append(f"| … {len(val) - limit} more rows |" + " |" * (len(cols) - 1))
        elif isinstance(val, dict):
            for k, v in val.items():
                if k != "machine":
                    walk(f"{key}.{k}" if key else k, v)

    walk("", payload)
    return out


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default=None, help="comma-separated benchmark names")
    args = ap.parse_args()
    only = set(args.only.split(",")) if args.only else None
    report = {"machine": _machine(), "quick": args.quick, "benchmarks": {}}
    md = [
        "# ivjax benchmarks",
        "",
        f"machine: {report['machine']['cores']} cores, {report['machine']['platform']}, "
        f"jax {report['machine']['jax']}, devices {report['machine']['devices']}; quick: {args.quick}",
        "",
    ]
    t_all = time.perf_counter()
    for name, full, quick, result, limit_full, limit_quick in BENCHMARKS:
        if (only and name not in only) or (args.quick and quick is None):
            continue
        argv = [sys.executable, os.path.join(HERE, f"{name}.py"), *(quick if args.quick else full)]
        limit = limit_quick if args.quick else limit_full
        print(f"== {name}: {' '.join(argv[1:])} (limit {limit} s)", flush=True)
        tic = time.perf_counter()
        started = time.time()
        try:
            proc = subprocess.run(argv, cwd=HERE, capture_output=True, text=True, timeout=limit)
            status = "ok" if proc.returncode == 0 else f"failed (exit {proc.returncode})"
            stdout, stderr = proc.stdout, proc.stderr
        except subprocess.TimeoutExpired as exc:
            status = f"out of time ({limit} s)"
            stdout = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            stderr = ""
        seconds = time.perf_counter() - tic
        print(stdout[-3000:], flush=True)
        if status != "ok":
            print(stderr[-2000:], file=sys.stderr, flush=True)
        entry = {"status": status, "seconds": seconds, "stdout_tail": stdout[-4000:]}
        files = [result] if result else [f for f in os.listdir(RESULTS) if f.startswith(name + "_")]
        for f in files:
            path = os.path.join(RESULTS, f)
            if os.path.exists(path) and os.path.getmtime(path) >= started:  # written by this run
                with open(path) as fh:
                    entry.setdefault("results", {})[f] = json.load(fh)
        report["benchmarks"][name] = entry
        md.append(f"## {name} — {status}, {seconds:.0f} s")
        for f, payload in entry.get("results", {}).items():
            md.extend(_tables(os.path.splitext(f)[0], payload))
        md.append("")
    report["seconds"] = time.perf_counter() - t_all
    os.makedirs(RESULTS, exist_ok=True)
    with open(os.path.join(RESULTS, "run_all.json"), "w") as fh:
        json.dump(report, fh, indent=1)
    with open(os.path.join(RESULTS, "run_all.md"), "w") as fh:
        fh.write("\n".join(md) + f"\n\ntotal: {report['seconds']:.0f} s\n")
    print(f"wrote {RESULTS}/run_all.json and run_all.md ({report['seconds']:.0f} s)")


if __name__ == "__main__":
    main()
