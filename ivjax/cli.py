r"""The ``ivjax`` command line: estimations and sweeps described in TOML files.

``ivjax estimate PROBLEM.toml [--out DIR] [--quiet]`` runs one parameter (or state)
estimation and writes into the output folder ``paving.npz`` (or ``boxes.npz``),
``summary.json`` and a figure. ``ivjax sweep SWEEP.toml`` runs a grid of such problems,
one folder per case plus ``table.csv``; started again after an interruption it skips
the finished cases and resumes a long SIVIA run from its last checkpoint, with the same
final paving as an uninterrupted run.

A problem file::

    kind = "parameters"                  # or "state"
    [model]
    function = "ivjax.models.compartment:rhs"   # module:function, or path/to/file.py:function
    observation = "pkg.mod:g"            # optional g(x, p); default: the full state
    [data]
    file = "compartment.csv"             # relative to the problem file
    time = "t"                           # the time column
    outputs = ["x1", "x2"]               # one column per measured output
    t0 = 0.0                             # time of the initial box (optional)
    inputs = ["u"]                       # optional columns of piecewise-constant inputs
    [errors]                             # e = y - g(x): lo and hi, one per output
    lo = [-0.05, -0.05]
    hi = [0.05, 0.05]
    [prior]
    x0 = [[1.0, 1.0], [0.0, 0.0]]        # [lo, hi] per state
    p0 = [[0.3, 1.0], [0.05, 0.4]]       # [lo, hi] per parameter ("p" for a state estimation)
    [settings]
    eps = 0.01
    order = 8
    method = "doubleton"

With inputs, an input value is given on the row of the measurement that ends its
interval: the row of ``t_j`` holds on ``(t_{j-1}, t_j]`` (on ``(t0, t_1]`` for the first
row when ``t0`` is given; without ``t0`` the first row's input is not used). A sweep file names a base
problem and the values to combine::

    problem = "compartment.toml"
    [grid]
    "settings.eps" = [0.05, 0.02]
    "errors.scale" = [1.0, 2.0]          # scales lo and hi
"""

from __future__ import annotations

import argparse
import csv
import importlib
import importlib.util
import itertools
import json
import os
import sys
import time
from typing import Any

import numpy as np

from ._src.cache import enable_compilation_cache
from ._src.files import atomic_write

__all__ = ["main", "load_problem", "run_problem", "run_sweep", "ProblemError"]


class ProblemError(ValueError):
    """A problem or sweep file that cannot be run (the message says what to fix)."""


def _toml(path: str) -> dict:
    try:
        import tomllib
    except ModuleNotFoundError as exc:  # Python 3.10
        raise ProblemError("reading TOML needs Python 3.11 (tomllib)") from exc
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ProblemError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{path}: not valid TOML: {exc}") from None


def _function(spec: str, base: str, what: str):
    if not isinstance(spec, str) or ":" not in spec:
        raise ProblemError(f"[model] {what} must be 'module:function' or 'file.py:function', got {spec!r}")
    mod, name = spec.rsplit(":", 1)
    if mod.endswith(".py"):
        path = mod if os.path.isabs(mod) else os.path.join(base, mod)
        if not os.path.exists(path):
            raise ProblemError(f"[model] {what}: no file {path}")
        modname = "ivjax_user_" + os.path.splitext(os.path.basename(path))[0]
        if modname in sys.modules and getattr(sys.modules[modname], "__file__", None) == path:
            module = sys.modules[modname]
        else:
            specm = importlib.util.spec_from_file_location(modname, path)
            module = importlib.util.module_from_spec(specm)
            sys.modules[modname] = module  # one module object per file: compiled kernels are reused
            specm.loader.exec_module(module)
    else:
        try:
            module = importlib.import_module(mod)
        except ImportError as exc:
            raise ProblemError(f"[model] {what}: cannot import {mod!r}: {exc}") from None
    fn = getattr(module, name, None)
    if not callable(fn):
        raise ProblemError(f"[model] {what}: {mod!r} has no function {name!r}")
    return fn


def _pairs(name: str, rows) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(rows, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ProblemError(f"[prior] {name} must be a list of [lo, hi] pairs, got {rows!r}")
    bad = np.nonzero(a[:, 0] > a[:, 1])[0]
    if bad.size:
        raise ProblemError(f"[prior] {name}: lo > hi in components {bad.tolist()} ({a[bad].tolist()})")
    return a[:, 0], a[:, 1]


def _read_csv(path: str, time_col: str, outputs: list, inputs: list):
    try:
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        raise ProblemError(f"[data] file: no such file {path}") from None
    if not rows:
        raise ProblemError(f"[data] {path}: no rows")
    cols = list(rows[0].keys())
    for c in [time_col, *outputs, *inputs]:
        if c not in cols:
            raise ProblemError(f"[data] {path}: no column {c!r} (columns: {cols})")

    def column(c):
        try:
            return np.array([float(r[c]) for r in rows])
        except ValueError as exc:
            raise ProblemError(f"[data] {path}: column {c!r} has a non-number: {exc}") from None

    t = column(time_col)
    if not np.all(np.diff(t) > 0):
        k = int(np.argmax(~(np.diff(t) > 0)))
        raise ProblemError(
            f"[data] {path}: the time column {time_col!r} is not strictly increasing "
            f"(row {k + 2}: {t[k]} then {t[k + 1]})"
        )
    y = np.stack([column(c) for c in outputs], 1)
    u = np.stack([column(c) for c in inputs], 1) if inputs else None
    return t, y, u


def load_problem(path: str, overrides: dict | None = None) -> dict:
    """Read and check a problem file; ``overrides`` maps ``"section.key"`` to values
    (``"errors.scale"`` scales the error bounds). Returns the arguments of the estimator."""
    cfg = _toml(path)
    for key, val in (overrides or {}).items():
        sec, _, k = key.partition(".")
        cfg.setdefault(sec, {})[k] = val
    base = os.path.dirname(os.path.abspath(path))
    kind = cfg.get("kind", "parameters")
    if kind not in ("parameters", "state"):
        raise ProblemError(f"kind must be 'parameters' or 'state', got {kind!r}")
    model = cfg.get("model", {})
    f = _function(model.get("function"), base, "function")
    g = _function(model["observation"], base, "observation") if "observation" in model else None
    data = cfg.get("data", {})
    outputs = list(data.get("outputs", []))
    if not outputs:
        raise ProblemError("[data] outputs: name at least one measured column")
    file = data.get("file")
    if not file:
        raise ProblemError("[data] file: the measurement CSV is missing")
    t, y, u = _read_csv(
        file if os.path.isabs(file) else os.path.join(base, file),
        data.get("time", "t"),
        outputs,
        list(data.get("inputs", [])),
    )
    t0 = data.get("t0")
    if u is not None:  # the row of t_j holds on (t_{j-1}, t_j]
        u = u if t0 is not None else u[1:]
    err = cfg.get("errors", {})
    scale = float(err.get("scale", 1.0))
    elo = np.asarray(err.get("lo", []), dtype=np.float64) * scale
    ehi = np.asarray(err.get("hi", []), dtype=np.float64) * scale
    if elo.shape != (len(outputs),) or ehi.shape != (len(outputs),):
        raise ProblemError(f"[errors] lo and hi need one value per output ({len(outputs)})")
    if np.any(elo > ehi):
        raise ProblemError(f"[errors] lo > hi for outputs {np.nonzero(elo > ehi)[0].tolist()}")
    prior = cfg.get("prior", {})
    if "x0" not in prior:
        raise ProblemError("[prior] x0: the initial box is missing")
    x0 = _pairs("x0", prior["x0"])
    settings = dict(cfg.get("settings", {}))
    out = {
        "kind": kind,
        "f": f,
        "g": g,
        "x0": x0,
        "t": t,
        "y": y,
        "e": (elo, ehi),
        "u": u,
        "t0": t0,
        "settings": settings,
        "source": os.path.abspath(path),
    }
    if kind == "parameters":
        if "p0" not in prior:
            raise ProblemError("[prior] p0: the prior parameter box is missing")
        out["p0"] = _pairs("p0", prior["p0"])
        if "eps" not in settings:
            raise ProblemError("[settings] eps is missing")
    else:
        p = prior.get("p")
        out["p"] = None if p is None else _pairs("p", p)
    return out


def _progress_printer(quiet: bool, label: str):
    if quiet:
        return None
    t0 = time.perf_counter()

    def show(depth, frontier, counts):
        print(
            f"[{label}] level {depth:3d}  frontier {frontier:8d}  inner {counts[0]:7d}  boundary {counts[1]:7d}  "
            f"rejected {counts[2]:7d}  {time.perf_counter() - t0:7.1f} s",
            file=sys.stderr,
            flush=True,
        )

    return show


def run_problem(
    problem: dict, out: str, *, quiet: bool = False, label: str = "estimate", checkpoint: str | None = None
) -> dict:
    """Run a loaded problem, write its results into ``out`` and return the summary."""
    import ivjax as iv

    os.makedirs(out, exist_ok=True)
    s = dict(problem["settings"])
    x0 = iv.Interval(*problem["x0"])
    e = iv.Interval(*problem["e"])
    opts = {k: s[k] for k in ("order", "method", "chunk_size", "block") if k in s}
    tic = time.perf_counter()
    try:
        if problem["kind"] == "parameters":
            res = iv.estimate_parameters(
                problem["f"],
                x0,
                iv.Interval(*problem["p0"]),
                problem["t"],
                problem["y"],
                e,
                float(s["eps"]),
                g=problem["g"],
                u=problem["u"],
                t0=problem["t0"],
                max_boxes=s.get("max_boxes"),
                on_level=_progress_printer(quiet, label),
                checkpoint=checkpoint,
                checkpoint_every=float(s.get("checkpoint_every", 30)),
                **opts,
            )
        else:
            p = None if problem["p"] is None else iv.Interval(*problem["p"])
            res = iv.estimate_state(
                problem["f"],
                x0,
                problem["t"],
                problem["y"],
                e,
                p=p,
                g=problem["g"],
                u=problem["u"],
                t0=problem["t0"],
                causal=bool(s.get("causal", True)),
                **opts,
            )
    except (ValueError, IndexError) as exc:  # argument errors of the estimators, named there
        raise ProblemError(str(exc)) from None
    seconds = time.perf_counter() - tic
    summary: dict[str, Any] = {"problem": problem["source"], "kind": problem["kind"], "seconds": seconds, "settings": s}
    if problem["kind"] == "parameters":
        pav = res.paving
        pav.save(os.path.join(out, "paving.npz"))
        h = pav.hull()
        summary.update(
            inner_boxes=pav.n_inner,
            boundary_boxes=pav.n_boundary,
            boxes_evaluated=res.boxes_evaluated,
            inner_volume=pav.inner_volume,
            outer_volume=pav.outer_volume,
            hull_lo=np.asarray(h.lo).tolist(),
            hull_hi=np.asarray(h.hi).tolist(),
            volume_error=res.volume_error,
        )
        _paving_figure(pav, os.path.join(out, "paving.png"))
    else:
        np.savez_compressed(
            os.path.join(out, "boxes.npz"),
            t=res.t,
            lo=np.asarray(res.boxes.lo),
            hi=np.asarray(res.boxes.hi),
            status=res.status,
        )
        summary.update(
            status=res.message(),
            inconsistent_time=res.inconsistent_time,
            failure_time=res.failure_time,
            sweeps=res.sweeps,
            final_lo=np.asarray(res.boxes.lo)[-1].tolist(),
            final_hi=np.asarray(res.boxes.hi)[-1].tolist(),
        )
    with atomic_write(os.path.join(out, "summary.json")) as fh:  # a sweep's "case finished" mark
        json.dump(summary, fh, indent=1)
    if not quiet:
        print(f"[{label}] done in {seconds:.1f} s -> {out}", file=sys.stderr, flush=True)
    return summary


def _paving_figure(pav, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plot import plot_paving

    fig, ax = plt.subplots(figsize=(5, 5))
    plot_paving(pav, (0, 1) if pav.dim > 1 else (0, 0), ax, show_rejected=False, edges=None)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _cases(grid: dict) -> list[dict]:
    keys = list(grid)
    for k in keys:
        if not isinstance(grid[k], list) or not grid[k]:
            raise ProblemError(f"[grid] {k!r} must be a non-empty list of values")
    return [dict(zip(keys, vals)) for vals in itertools.product(*(grid[k] for k in keys))]


def run_sweep(path: str, out: str, *, quiet: bool = False) -> list[dict]:
    """Run every case of a sweep file (module doc), skipping finished ones; returns the rows
    of ``table.csv``."""
    cfg = _toml(path)
    base = os.path.dirname(os.path.abspath(path))
    if "problem" not in cfg:
        raise ProblemError(f"{path}: 'problem' (the base problem file) is missing")
    problem_path = cfg["problem"] if os.path.isabs(cfg["problem"]) else os.path.join(base, cfg["problem"])
    cases = _cases(cfg.get("grid", {}))
    os.makedirs(out, exist_ok=True)
    rows = []
    for k, case in enumerate(cases):
        folder = os.path.join(out, f"case_{k:03d}")
        done = os.path.join(folder, "summary.json")
        if os.path.exists(done):
            if not quiet:
                print(f"[sweep] case {k + 1}/{len(cases)} {case}: done before, skipped", file=sys.stderr, flush=True)
            with open(done) as fh:
                summary = json.load(fh)
        else:
            if not quiet:
                print(f"[sweep] case {k + 1}/{len(cases)} {case}", file=sys.stderr, flush=True)
            problem = load_problem(problem_path, case)
            os.makedirs(folder, exist_ok=True)
            summary = run_problem(
                problem,
                folder,
                quiet=quiet,
                label=f"case {k + 1}/{len(cases)}",
                checkpoint=os.path.join(folder, "checkpoint.npz"),
            )
            ck = os.path.join(folder, "checkpoint.npz")
            if os.path.exists(ck):
                os.remove(ck)
        row = {"case": k, **{key: case[key] for key in case}}
        row.update(
            {
                key: summary.get(key)
                for key in (
                    "inner_boxes",
                    "boundary_boxes",
                    "inner_volume",
                    "outer_volume",
                    "boxes_evaluated",
                    "seconds",
                    "status",
                )
                if key in summary
            }
        )
        rows.append(row)
        _write_table(os.path.join(out, "table.csv"), rows)
    return rows


def _write_table(path, rows):
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_write(path, newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _cache_arguments(p) -> None:
    p.add_argument(
        "--cache-dir",
        default=None,
        help="persistent cache of compiled kernels (default $IVJAX_CACHE_DIR or ~/.cache/ivjax/xla): "
        "a second run of the same model skips the XLA compile",
    )
    p.add_argument("--no-cache", action="store_true", help="do not read or write the compilation cache")


def use_compilation_cache(args) -> None:
    """Turn on the persistent compilation cache unless ``--no-cache`` (or ``IVJAX_NO_CACHE=1``)."""
    if args.no_cache or os.environ.get("IVJAX_NO_CACHE", "") not in ("", "0"):
        return
    try:
        enable_compilation_cache(args.cache_dir)
    except OSError as exc:  # a read-only home: run without the cache, say so
        print(f"ivjax: compilation cache disabled ({exc})", file=sys.stderr)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ivjax", description="Guaranteed estimation from the command line.")
    sub = ap.add_subparsers(dest="command", required=True)
    est = sub.add_parser("estimate", help="run one estimation described in a TOML file")
    est.add_argument("problem")
    est.add_argument("--out", default=None, help="output folder (default: next to the problem, <name>_out)")
    est.add_argument("--quiet", action="store_true")
    sw = sub.add_parser("sweep", help="run a grid of estimations; restart to resume")
    sw.add_argument("sweep")
    sw.add_argument("--out", default=None)
    sw.add_argument("--quiet", action="store_true")
    for p in (est, sw):
        _cache_arguments(p)
    args = ap.parse_args(argv)
    use_compilation_cache(args)
    try:
        if args.command == "estimate":
            out = args.out or os.path.splitext(args.problem)[0] + "_out"
            problem = load_problem(args.problem)
            run_problem(problem, out, quiet=args.quiet)
        else:
            out = args.out or os.path.splitext(args.sweep)[0] + "_out"
            run_sweep(args.sweep, out, quiet=args.quiet)
    except ProblemError as exc:
        print(f"ivjax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
