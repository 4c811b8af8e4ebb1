r"""The ``ivjax`` command line: estimations and sweeps described in TOML files.

``ivjax estimate PROBLEM.toml [--out DIR] [--quiet]`` runs one parameter (or state)
estimation and writes into the output folder (created once the problem file has been
checked, so a bad file leaves nothing behind) ``paving.npz`` and ``paving.png`` (or
``boxes.npz`` and ``envelopes.png``) and ``summary.json``. ``ivjax sweep SWEEP.toml``
runs a grid of such problems, one folder per case plus ``table.csv``; started again
after an interruption it skips the finished cases and resumes a long SIVIA run from its
last checkpoint, with the same final paving as an uninterrupted run.

A problem file (every section and key: ``ivjax estimate --help``, generated from
:data:`SCHEMA`, the table the files are checked against; unknown keys are refused)::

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
    names = ["k1", "k2"]                 # optional names of the parameters (figure axes)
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

Each case has its own folder ``case-<id>``, ``<id>`` a hash of the case's overrides and
of the fingerprint of the base problem (its parsed TOML and the bytes of the data and
model files it references): editing the problem or the grid gives new folders, so no
result of an old problem is reported for a new one. ``table.csv`` has one row per case,
read from that case's own ``summary.json`` (which records the overrides and the
fingerprint, checked when it is read).

Exit codes (:data:`EXIT_CODES`): 0 done; 2 a bad problem or sweep file (one line naming
the key, nothing written); 3 the data are proved inconsistent with the model, errors
and prior (results and status written); 4 the estimation could not be completed (an
enclosure failed, or ``max_boxes`` was reached). A sweep runs every case and exits with
the largest code of its cases; 5 ``sweep --merge`` found cases not finished.

On a job scheduler, ``ivjax sweep SWEEP.toml --out DIR --shard K/N`` runs the cases
``k`` with ``k % N == K`` (task ``K`` of a job array, ``0 <= K < N``), each resumable
as above, its rows in ``table-shard-K-of-N.csv``; the shards share ``DIR`` (one folder
per case). ``ivjax sweep SWEEP.toml --out DIR --merge`` then writes ``table.csv`` from the
finished cases, the table an unsharded run writes, and lists the missing ones (exit 5).
"""

from __future__ import annotations

import argparse
import csv
import difflib
import hashlib
import importlib
import importlib.util
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np

from ._src.cache import enable_compilation_cache
from ._src.errors import ProcessLostError
from ._src.files import atomic_write
from ._src.processes import barrier, initialize, is_leader

__all__ = [
    "main",
    "load_problem",
    "run_problem",
    "run_sweep",
    "merge_sweep",
    "ProblemError",
    "SCHEMA",
    "EXIT_CODES",
    "case_id",
]

EXIT_CODES = {
    0: "done",
    2: "bad problem or sweep file (nothing written)",
    3: "data proved inconsistent (results and status written)",
    4: "the estimation could not be completed (enclosure failure, max_boxes reached)",
    5: "sweep --merge: some cases are not finished (table.csv written with the others, the missing listed)",
    6: "a process of a multi-process run was lost (start them all again: the run resumes from its checkpoint)",
}
_EXIT_OF_STATUS = {"consistent": 0, "undetermined": 0, "inconsistent": 3, "failed": 4}
README_SECTION = "README.md, section 'Command line'"


class ProblemError(ValueError):
    """A problem or sweep file that cannot be run (the message says what to fix)."""


# --- the table of valid keys ----------------------------------------------------------

PAR, STA = ("parameters",), ("state",)
BOTH = PAR + STA


class Key(NamedTuple):
    kinds: tuple  # the kinds of problem that take the key
    check: Callable  # check(where, value) -> the value, converted; raises ProblemError
    help: str
    required: tuple = ()  # the kinds for which it is required
    to: str | None = None  # "call": passed to the estimator as a keyword argument


def _what(text):
    def mark(check):
        check.what = text
        return check

    return mark


def _bad(where, what, v):
    raise ProblemError(f"{where} must be {what}, got {v!r}")


def _is_num(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(lo=None, strict=True, finite=True):
    what = "a finite number" if finite else "a number (inf allowed)"
    if lo is not None:
        what += f" {'>' if strict else '>='} {lo}"

    @_what(what)
    def check(where, v):
        if not _is_num(v) or math.isnan(v) or (finite and math.isinf(v)):
            _bad(where, what, v)
        if lo is not None and (v <= lo if strict else v < lo):
            _bad(where, what, v)
        return float(v)

    return check


def _integer(lo):
    @_what(f"integer >= {lo}")
    def check(where, v):
        if not isinstance(v, int) or isinstance(v, bool) or v < lo:
            _bad(where, f"an integer >= {lo}", v)
        return v

    return check


@_what("true/false")
def _boolean(where, v):
    if not isinstance(v, bool):
        _bad(where, "true or false", v)
    return v


def _choice(*options):
    @_what(" | ".join(f'"{o}"' for o in options))
    def check(where, v):
        if v not in options:
            _bad(where, "one of " + ", ".join(f'"{o}"' for o in options), v)
        return v

    return check


@_what("string")
def _string(where, v):
    if not isinstance(v, str) or not v:
        _bad(where, "a non-empty string", v)
    return v


@_what('"module:function"')
def _spec(where, v):
    if not isinstance(v, str) or ":" not in v:
        _bad(where, "'module:function' or 'file.py:function'", v)
    return v


@_what('["name", ...]')
def _strings(where, v):
    if not isinstance(v, list) or not all(isinstance(s, str) and s for s in v):
        _bad(where, "a list of non-empty strings", v)
    if len(set(v)) != len(v):
        _bad(where, "a list of distinct names", v)
    return list(v)


@_what("[number, ...]")
def _numbers(where, v):
    if not isinstance(v, list) or not v or not all(_is_num(x) for x in v):
        _bad(where, "a non-empty list of numbers", v)
    a = np.asarray(v, dtype=np.float64)
    if np.any(np.isnan(a)):
        raise ProblemError(f"{where}: nan in components {np.nonzero(np.isnan(a))[0].tolist()}: give numbers")
    return a


@_what("[[lo, hi], ...]")
def _pairs(where, v):
    ok = isinstance(v, list) and v and all(isinstance(r, list) and len(r) == 2 and all(map(_is_num, r)) for r in v)
    if not ok:
        _bad(where, "a non-empty list of [lo, hi] pairs of numbers", v)
    a = np.asarray(v, dtype=np.float64)
    bad = np.nonzero(~np.all(np.isfinite(a), 1))[0]
    if bad.size:
        raise ProblemError(f"{where}: components {bad.tolist()} are not finite ({a[bad].tolist()}): give finite bounds")
    bad = np.nonzero(a[:, 0] > a[:, 1])[0]
    if bad.size:
        raise ProblemError(f"{where}: lo > hi in components {bad.tolist()} ({a[bad].tolist()})")
    return a[:, 0], a[:, 1]


def _methods():
    from ._src.ode import METHODS

    return METHODS


SCHEMA: dict[str, dict[str, Key]] = {
    "": {"kind": Key(BOTH, _choice("parameters", "state"), "default parameters (SIVIA over p0)")},
    "model": {
        "function": Key(BOTH, _spec, "right-hand side f(x, p[, u]) (or 'file.py:function')", BOTH),
        "observation": Key(BOTH, _spec, "observation g(x, p) (default: the full state)"),
    },
    "data": {
        "file": Key(BOTH, _string, "the measurement CSV, relative to the problem file", BOTH),
        "time": Key(BOTH, _string, 'the time column (default "t")'),
        "outputs": Key(BOTH, _strings, "the measured columns, one per output of g", BOTH),
        "t0": Key(BOTH, _number(), "time of the initial box x0 (default: x0 is at the first measurement)"),
        "inputs": Key(BOTH, _strings, "columns of piecewise-constant inputs u (the row of t_j holds on (t_j-1, t_j])"),
    },
    "errors": {
        "lo": Key(BOTH, _numbers, "lower bounds of e = y - g(x), one per output", BOTH),
        "hi": Key(BOTH, _numbers, "upper bounds of e = y - g(x), one per output", BOTH),
        "scale": Key(BOTH, _number(0.0), "factor applied to lo and hi (default 1; handy in sweeps)"),
    },
    "prior": {
        "x0": Key(BOTH, _pairs, "the initial box, [lo, hi] per state", BOTH),
        "p0": Key(PAR, _pairs, "the prior parameter box, [lo, hi] per parameter", PAR),
        "p": Key(STA, _pairs, "uncertain parameters, [lo, hi] each, estimated with the state (default: none)"),
        "names": Key(BOTH, _strings, "names of the parameters (figure axes; default p0, p1, ...)"),
    },
    "settings": {
        "eps": Key(PAR, _number(0.0), "boxes narrower than this are not bisected", PAR, "call"),
        "order": Key(BOTH, _integer(1), "Taylor order (default 8)", (), "call"),
        "method": Key(
            BOTH, _choice(*_methods()), "set representation of the integrator (default doubleton)", (), "call"
        ),
        "enclosure": Key(BOTH, _choice("first_order", "taylor"), "a priori enclosure test", (), "call"),
        "min_step": Key(BOTH, _number(0.0), "smallest step before an enclosure failure", (), "call"),
        "max_substeps": Key(BOTH, _integer(1), "sub-steps allowed per measurement interval", (), "call"),
        "iterations": Key(BOTH, _integer(1), "inflation iterations of the enclosure test", (), "call"),
        "remainder_tol": Key(BOTH, _number(0.0, finite=False), "step control tolerance (inf: off)", (), "call"),
        "accuracy_halvings": Key(BOTH, _integer(1), "most step halvings of the step control", (), "call"),
        "unroll": Key(BOTH, _boolean, "unroll the Taylor orders (default: by batch size)", (), "call"),
        "contractor_depth": Key(BOTH, _integer(1), "bisections of the correction for a general g", (), "call"),
        "time_dependent": Key(BOTH, _boolean, "f takes the time first: f(t, x, p[, u]) (default false)", (), "call"),
        "correction": Key(
            BOTH, _choice("sivia", "contractor", "both"), "correction for a general g (default both)", (), "call"
        ),
        "chunk_size": Key(BOTH, _integer(1), "boxes per kernel call (the smallest batch shape)", (), "call"),
        "max_chunk_size": Key(PAR, _integer(1), "the largest batch shape of the filter (default 512)", (), "call"),
        "block": Key(BOTH, _integer(1), "measurement intervals between two compactions", (), "call"),
        "devices": Key(BOTH, _integer(1), "local devices sharing each chunk (default one)", (), "call"),
        "bisect_x0": Key(PAR, _boolean, "bisect the initial state too (paving projected onto p)", (), "call"),
        "max_boxes": Key(PAR, _integer(1), "stop (exit code 4) after this many box evaluations", (), "call"),
        "max_memory": Key(PAR, _number(0.0), "bytes the search may keep (default: half the memory)", (), "call"),
        "domain_reduction": Key(PAR, _boolean, "shrink boxes to their filtered parameters (default true)", (), "call"),
        "lookahead": Key(PAR, _boolean, "fill kernel calls with descendants (default true)", (), "call"),
        "keep_rejected": Key(PAR, _boolean, "keep the rejected boxes in paving.npz", (), "call"),
        "checkpoint_every": Key(PAR, _number(0.0, strict=False), "seconds between sweep checkpoints (0: every level)"),
        "causal": Key(STA, _boolean, "true (default): causal filter; false: forward-backward sweeps", (), "call"),
        "max_sweeps": Key(STA, _integer(1), "most passes of the non-causal estimator", (), "call"),
        "tol": Key(STA, _number(0.0, strict=False), "the sweeps stop below this relative shrink", (), "call"),
        "contract_set": Key(STA, _boolean, "contract the Lohner set by each correction", (), "call"),
    },
}

# arguments of the estimators that a problem file does not set as settings, and why
NOT_SETTINGS = {
    "f": "[model] function",
    "g": "[model] observation",
    "x0": "[prior] x0",
    "p0": "[prior] p0",
    "p": "[prior] p",
    "t": "[data] time",
    "y": "[data] outputs",
    "e": "[errors] lo and hi",
    "u": "[data] inputs",
    "t0": "[data] t0",
    "config": "[settings]: its keys are the IntegratorConfig's fields (order, method, min_step, ...)",
}
REFUSED_SETTINGS = {
    "progress": "the command line prints its own progress (--quiet silences it)",
    "on_level": "the command line prints its own progress (--quiet silences it)",
    "checkpoint": "sweeps keep one checkpoint per case folder; `ivjax estimate` runs without one",
}


def _suggest(key, valid):
    close = difflib.get_close_matches(key, list(valid), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _key_error(sec, key, kind):
    where = f"[{sec}]" if sec else "the top level"
    if sec == "settings" and key in NOT_SETTINGS:
        return f"[settings] {key}: not a setting, it is given by {NOT_SETTINGS[key]}"
    if sec == "settings" and key in REFUSED_SETTINGS:
        return f"[settings] {key}: not accepted: {REFUSED_SETTINGS[key]}"
    entry = SCHEMA.get(sec, {}).get(key)
    if entry is not None:  # a key of the other kind of problem
        return f"[{sec}] {key} is for kind = {entry.kinds[0]!r} problems; this one is kind = {kind!r}: remove it"
    valid = [k for k, e in SCHEMA.get(sec, {}).items() if kind in e.kinds]
    if not sec:
        valid += [s for s in SCHEMA if s]
    return f"{where}: unknown key {key!r}{_suggest(key, valid)}; valid keys: {', '.join(valid)}"


def check_config(cfg: dict) -> dict:
    """Check a parsed problem against :data:`SCHEMA`; returns ``{section: {key: value}}``
    with the values converted (raises :class:`ProblemError` naming the first bad key)."""
    kind = cfg.get("kind", "parameters")
    kind = SCHEMA[""]["kind"].check("kind", kind)
    out: dict[str, dict] = {"": {"kind": kind}}
    for sec in cfg:
        if sec == "kind":
            continue
        if sec not in SCHEMA or not sec:
            raise ProblemError(_key_error("", sec, kind))
        if not isinstance(cfg[sec], dict):
            raise ProblemError(f"[{sec}] must be a table (a [{sec}] section), got {cfg[sec]!r}")
    for sec, keys in SCHEMA.items():
        if not sec:
            continue
        given = cfg.get(sec, {})
        for key in given:
            if key not in keys or kind not in keys[key].kinds:
                raise ProblemError(_key_error(sec, key, kind))
        out[sec] = {}
        for key, entry in keys.items():
            if key in given:
                out[sec][key] = entry.check(f"[{sec}] {key}", given[key])
            elif kind in entry.required:
                raise ProblemError(f"[{sec}] {key} is missing: {entry.help}")
    return out


def _epilog() -> str:
    lines = [
        "problem file (TOML; documented in " + README_SECTION + " and `pydoc ivjax.cli`;",
        "examples in examples/problems/). Unknown keys are refused. Sections and keys",
        "(* required; (parameters) / (state): only for that kind):",
    ]
    for sec, keys in SCHEMA.items():
        lines.append(f"  [{sec}]" if sec else "  top level")
        for key, e in keys.items():
            star = "*" if e.required else " "
            only = "" if len(e.kinds) == 2 else f" ({e.kinds[0]})"
            lines.append(f"   {star}{key:18s} {e.check.what}: {e.help}{only}")
    lines.append("exit codes: " + "; ".join(f"{c} {w}" for c, w in EXIT_CODES.items()))
    return "\n".join(lines)


# --- reading a problem ------------------------------------------------------------------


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
    except IsADirectoryError:
        raise ProblemError(f"{path}: a folder, not a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{path}: not valid TOML: {exc}") from None


def _function(spec: str, base: str, what: str):
    """The function of ``spec`` and the file that defines it (None if unknown)."""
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
    return fn, getattr(module, "__file__", None)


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
            a = np.array([float(r[c]) for r in rows])
        except (TypeError, ValueError) as exc:
            raise ProblemError(f"[data] {path}: column {c!r} has a non-number: {exc}") from None
        if not np.all(np.isfinite(a)):
            k = int(np.argmax(~np.isfinite(a)))
            raise ProblemError(f"[data] {path}: column {c!r} has {a[k]} on row {k + 2}: give finite numbers")
        return a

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


def _problem_fingerprint(raw: dict, data_file: str, f, g, n: int, n_par: int, u) -> str:
    """What a finished sweep case is bound to (:class:`ivjax._src.fingerprint.Fingerprint`):
    the parsed problem file, the data file's bytes, the traced programs of ``f`` and ``g``
    with the constants they capture (so an edit in a module the model imports counts too)
    and the ivjax version (a library fix recomputes old cases)."""
    import jax
    import jax.numpy as jnp

    from . import __version__
    from ._src.fingerprint import Fingerprint

    with open(data_file, "rb") as fh:
        fp = Fingerprint().add("problem", raw).add("data.file", np.frombuffer(fh.read(), np.uint8))
    fp.add("ivjax", __version__)
    x = jax.ShapeDtypeStruct((n,), jnp.float64)
    p = (jax.ShapeDtypeStruct((n_par,), jnp.float64),) if n_par else ()
    uu = () if u is None else (jax.ShapeDtypeStruct(u.shape[1:], jnp.float64),)
    try:
        fp.add_program("model.function", f, x, *p, *uu).add_program("model.observation", g, x, *p)
    except Exception:  # noqa: BLE001 - a model that does not trace: the run names the error, before any result
        fp.add("model.untraceable", repr((f, g)))
    return fp.hexdigest()


def _canonical(v) -> str:
    return json.dumps(v, sort_keys=True, default=str, separators=(",", ":"))


def _apply_overrides(cfg: dict, overrides: dict) -> dict:
    cfg = {k: (dict(v) if isinstance(v, dict) else v) for k, v in cfg.items()}
    for key, val in overrides.items():
        sec, k = _override_key(key)
        if sec:
            if not isinstance(cfg.setdefault(sec, {}), dict):
                raise ProblemError(f"[{sec}] must be a table (a [{sec}] section), got {cfg[sec]!r}")
            cfg[sec][k] = val
        else:
            cfg[k] = val
    return cfg


def _override_key(key: str) -> tuple[str, str]:
    """``"section.key"`` (or ``"kind"``) of a sweep's grid, checked against :data:`SCHEMA`."""
    if key in SCHEMA[""]:
        return "", key
    sec, dot, k = key.partition(".")
    sections = [s for s in SCHEMA if s]
    if not dot or sec not in SCHEMA or not sec:
        raise ProblemError(
            f"[grid] {key!r}: not 'section.key'{_suggest(sec, sections)}; sections: {', '.join(sections)}"
        )
    if k not in SCHEMA[sec]:
        raise ProblemError(f"[grid] {key!r}: {_key_error(sec, k, 'parameters').split(': ', 1)[1]}")
    return sec, k


def load_problem(path: str, overrides: dict | None = None) -> dict:
    """Read and check a problem file (everything is checked here, before anything is
    compiled); ``overrides`` maps ``"section.key"`` to values (``"errors.scale"`` scales
    the error bounds). Returns the arguments of the estimator, with ``fingerprint``: the
    sha256 of the parsed file and of the bytes of the data and model files it uses."""
    raw = _toml(path)
    cfg = check_config(_apply_overrides(raw, overrides or {}))
    base = os.path.dirname(os.path.abspath(path))
    kind = cfg[""]["kind"]
    model, data, err, prior, settings = (cfg[s] for s in ("model", "data", "errors", "prior", "settings"))
    f, f_file = _function(model["function"], base, "function")
    g, g_file = _function(model["observation"], base, "observation") if "observation" in model else (None, None)
    outputs = data["outputs"]
    if not outputs:
        raise ProblemError("[data] outputs: name at least one measured column")
    file = data["file"] if os.path.isabs(data["file"]) else os.path.join(base, data["file"])
    inputs = data.get("inputs", [])
    t, y, u = _read_csv(file, data.get("time", "t"), outputs, inputs)
    t0 = data.get("t0")
    if t0 is not None and not t0 < t[0]:
        raise ProblemError(f"[data] t0 = {t0} must be before the first measurement time {t[0]}")
    if u is not None:  # the row of t_j holds on (t_{j-1}, t_j]
        u = u if t0 is not None else u[1:]
        if u.shape[0] == 0:
            raise ProblemError("[data] inputs: without t0 the first row's input is unused: give t0 or more rows")
    scale = err.get("scale", 1.0)
    elo, ehi = err["lo"] * scale, err["hi"] * scale
    if elo.shape != (len(outputs),) or ehi.shape != (len(outputs),):
        raise ProblemError(f"[errors] lo and hi need one value per output ({len(outputs)}: {outputs})")
    if np.any(elo > ehi):
        raise ProblemError(f"[errors] lo > hi for outputs {np.nonzero(elo > ehi)[0].tolist()}")
    x0 = prior["x0"]
    pbox = prior.get("p0" if kind == "parameters" else "p")
    n_par = 0 if pbox is None else pbox[0].shape[0]
    names = prior.get("names")
    if names is not None and len(names) != n_par:
        raise ProblemError(f"[prior] names: {len(names)} names for {n_par} parameters: give one per parameter")
    _check_settings(settings, kind)
    fingerprint = _problem_fingerprint(raw, file, f, g, x0[0].shape[0], n_par, u)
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
        "names": names or [f"p{i}" for i in range(n_par)],
        "outputs": outputs,
        "source": os.path.abspath(path),
        "fingerprint": fingerprint,
    }
    if kind == "parameters":
        out["p0"] = pbox
    else:
        out["p"] = pbox
    return out


def _check_settings(settings: dict, kind: str) -> None:
    """The checks of the library that need no compile, run here with the key's name."""
    from ._src.arguments import check_devices
    from ._src.ode import IntegratorConfig

    fields = IntegratorConfig.__dataclass_fields__
    try:
        IntegratorConfig(**{k: v for k, v in settings.items() if k in fields})
    except ValueError as exc:
        raise ProblemError(f"[settings] {str(exc).split(': ', 1)[-1]}") from None
    if "devices" in settings:
        try:
            check_devices(settings["devices"], "ivjax")
        except ValueError as exc:
            raise ProblemError(f"[settings] {str(exc).split(': ', 1)[-1]}") from None


# --- running a problem ------------------------------------------------------------------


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


NULLS_NOTE = (
    "JSON has no inf or nan: such numbers are written as null and listed in null_values "
    "('+inf' / '-inf': unbounded, 'nan'); other nulls mean none (no inconsistent time, an empty hull)"
)


def _jsonable(v, path: str, nulls: dict):
    if isinstance(v, dict):
        return {str(k): _jsonable(x, f"{path}.{k}" if path else str(k), nulls) for k, x in v.items()}
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, (list, tuple)):
        return [_jsonable(x, f"{path}[{i}]", nulls) for i, x in enumerate(v)]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isfinite(v):
            return v
        nulls[path] = "nan" if math.isnan(v) else ("+inf" if v > 0 else "-inf")
        return None
    return v


def write_summary(path: str, summary: dict) -> dict:
    """Write ``summary`` as strict JSON (inf / nan as null, listed in ``null_values``)."""
    nulls: dict = {}
    clean = _jsonable(summary, "", nulls)
    clean["nulls"] = NULLS_NOTE
    clean["null_values"] = nulls
    with atomic_write(path) as fh:  # a sweep's "case finished" mark
        json.dump(clean, fh, indent=1, allow_nan=False)
    return clean


class LimitReached(Exception):
    """``max_boxes`` was reached (exit code 4)."""


def run_problem(
    problem: dict,
    out: str,
    *,
    quiet: bool = False,
    label: str = "estimate",
    checkpoint: str | None = None,
    extra: dict | None = None,
) -> dict:
    """Run a loaded problem, write its results into ``out`` (created when the results are
    there) and return the summary; ``extra`` is added to the summary (a sweep's case)."""
    import ivjax as iv

    s = dict(problem["settings"])
    x0 = iv.Interval(*problem["x0"])
    e = iv.Interval(*problem["e"])
    opts = {k: v for k, v in s.items() if SCHEMA["settings"][k].to == "call" and k != "eps"}

    def estimate(ck):
        if problem["kind"] == "parameters":
            return iv.estimate_parameters(
                problem["f"],
                x0,
                iv.Interval(*problem["p0"]),
                problem["t"],
                problem["y"],
                e,
                s["eps"],
                g=problem["g"],
                u=problem["u"],
                t0=problem["t0"],
                on_level=_progress_printer(quiet, label),
                checkpoint=ck,
                checkpoint_every=s.get("checkpoint_every", 30.0),
                **opts,
            )
        p = None if problem["p"] is None else iv.Interval(*problem["p"])
        return iv.estimate_state(
            problem["f"],
            x0,
            problem["t"],
            problem["y"],
            e,
            p=p,
            g=problem["g"],
            u=problem["u"],
            t0=problem["t0"],
            **opts,
        )

    try:
        try:
            res = estimate(checkpoint)
        except iv.CheckpointMismatchError:
            aside = checkpoint + ".other-problem"
            if is_leader():
                os.replace(checkpoint, aside)
            barrier("the checkpoint set aside")
            print(
                f"[{label}] the checkpoint {checkpoint} belonged to another problem: moved to {aside}; "
                "running this one from scratch",
                file=sys.stderr,
                flush=True,
            )
            res = estimate(checkpoint)
    except iv.SiviaLimitError as exc:
        kept = (
            f"; the run so far is kept in {checkpoint}: raise the limit and run again to resume"
            if checkpoint is not None
            else ""
        )
        limits = f"[settings] max_boxes = {s.get('max_boxes')}, max_memory = {s.get('max_memory')}"
        raise LimitReached(f"{exc} ({limits}){kept}") from None
    except (ValueError, IndexError, TypeError) as exc:  # argument errors of the estimators, named there
        raise ProblemError(str(exc)) from None
    summary: dict[str, Any] = {"problem": problem["source"], "kind": problem["kind"], **(extra or {})}
    summary.update(settings=s, fingerprint=problem["fingerprint"])
    leader = is_leader()  # a multi-process run: process 0 writes the results
    if leader:
        os.makedirs(out, exist_ok=True)
    if problem["kind"] == "parameters":
        pav = res.paving
        if leader:
            pav.save(os.path.join(out, "paving.npz"))
        code, message = res.status.code, res.status.message()
        if code == "undetermined" and res.status.failed_boundary:
            code = "failed"  # undetermined for want of an enclosure: exit 4, as for a state problem
        empty = pav.n_inner + pav.n_boundary == 0
        h = pav.hull()
        meta = {k: pav.meta[k] for k in ("box_steps", "kernel_seconds", "lookahead") if k in pav.meta}
        summary.update(
            status=code,
            message=message,
            failed_boundary_boxes=res.status.failed_boundary,
            seconds=res.seconds,  # the library's total (a resumed run included)
            inner_boxes=pav.n_inner,
            boundary_boxes=pav.n_boundary,
            boxes_evaluated=res.boxes_evaluated,
            inner_volume=pav.inner_volume,
            outer_volume=pav.outer_volume,
            hull_lo=None if empty else np.asarray(h.lo),
            hull_hi=None if empty else np.asarray(h.hi),
            volume_error=res.volume_error,
            parameter_names=problem["names"],
            **meta,
        )
        if leader:
            _paving_figure(pav, os.path.join(out, "paving.png"), problem["names"])
    else:
        np.savez_compressed(
            os.path.join(out, "boxes.npz"),
            t=res.t,
            lo=np.asarray(res.boxes.lo),
            hi=np.asarray(res.boxes.hi),
            status=res.status,
        )
        code = "inconsistent" if not res.consistent else ("failed" if res.failure_time is not None else "consistent")
        message = res.message()
        summary.update(
            status=code,
            message=message,
            seconds=res.seconds,
            inconsistent_time=res.inconsistent_time,
            failure_time=res.failure_time,
            sweeps=res.sweeps,
            final_lo=np.asarray(res.boxes.lo)[-1],
            final_hi=np.asarray(res.boxes.hi)[-1],
        )
        _envelope_figure(res, problem, os.path.join(out, "envelopes.png"))
    summary["exit_code"] = _EXIT_OF_STATUS.get(code, 0)
    if not leader:
        return summary
    summary = write_summary(os.path.join(out, "summary.json"), summary)
    if code in ("inconsistent", "failed"):
        print(f"[{label}] {message}", file=sys.stderr, flush=True)
    if not quiet:
        print(f"[{label}] {code} ({summary['seconds']:.1f} s) -> {out}", file=sys.stderr, flush=True)
    return summary


def _figure_module():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _paving_figure(pav, path, names):
    """2-D pavings (projected onto the first two parameters) as boxes; one parameter as
    intervals on one axis (inner and boundary on two rows)."""
    plt = _figure_module()
    from .plot import COLORS, plot_paving

    if pav.dim == 1:
        fig, ax = plt.subplots(figsize=(6, 2.2))
        for row, kind in enumerate(("boundary", "inner")):
            lo, hi = getattr(pav, f"{kind}_lo")[:, 0], getattr(pav, f"{kind}_hi")[:, 0]
            ax.broken_barh(
                list(zip(lo, hi - lo)), (row - 0.35, 0.7), facecolors=COLORS[kind], edgecolors="k", linewidths=0.3
            )
        ax.set_xlim(pav.prior_lo[0], pav.prior_hi[0])
        ax.set_ylim(-0.6, 1.6)
        ax.set_yticks([0, 1], ["boundary", "inner"])
        ax.set_xlabel(names[0])
        fig.tight_layout()
    else:
        fig, ax = plt.subplots(figsize=(5, 5))
        plot_paving(pav, (0, 1), ax, show_rejected=False, edges=None, labels=names[:2])
        if pav.dim > 2:
            ax.set_title(f"projection onto ({names[0]}, {names[1]})", fontsize=9)
        fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


def _envelope_figure(res, problem, path):
    plt = _figure_module()
    from .plot import plot_envelopes

    n = np.asarray(res.boxes.lo).shape[-1]
    full = problem["g"] is None  # the outputs are the states: draw the measurements too
    names = problem["outputs"] if full else [f"x{i}" for i in range(n)]
    lo, hi = np.asarray(res.boxes.lo), np.asarray(res.boxes.hi)
    ok = np.all(np.isfinite(lo) & np.isfinite(hi) & (lo <= hi), 1)  # empty boxes after an inconsistency
    boxes = SimpleNamespace(lo=np.where(ok[:, None], lo, np.nan), hi=np.where(ok[:, None], hi, np.nan))
    axs = plot_envelopes(
        res.t,
        boxes,
        names=names,
        measurements=problem["y"] if full else None,
        measurement_t=problem["t"] if full else None,
    )
    fig = axs[0].figure
    fig.suptitle(f"state estimate (status: {res.message()})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return fig


# --- sweeps -------------------------------------------------------------------------------

SWEEP_KEYS = {
    "problem": "the base problem file, relative to the sweep file",
    "grid": "a table 'section.key' = [values]",
}
TABLE_KEYS = (
    "status",
    "inner_boxes",
    "boundary_boxes",
    "inner_volume",
    "outer_volume",
    "boxes_evaluated",
    "box_steps",
    "seconds",
    "inconsistent_time",
    "failure_time",
)


def _cases(grid: dict) -> list[dict]:
    if not isinstance(grid, dict) or not grid:
        raise ProblemError("[grid] must be a table of 'section.key' = [values] with at least one key")
    keys = list(grid)
    for k in keys:
        _override_key(k)
        vals = grid[k]
        if not isinstance(vals, list) or not vals:
            raise ProblemError(f"[grid] {k!r} must be a non-empty list of values")
        seen = [_canonical(v) for v in vals]
        if len(set(seen)) != len(seen):
            raise ProblemError(f"[grid] {k!r} lists a value twice ({vals!r}): give each value once")
    return [dict(zip(keys, vals)) for vals in itertools.product(*(grid[k] for k in keys))]


def case_id(fingerprint: str, overrides: dict) -> str:
    """The name of a sweep case: a hash of its overrides and of its problem's fingerprint."""
    return hashlib.sha256(_canonical({"fingerprint": fingerprint, "overrides": overrides}).encode()).hexdigest()[:16]


def _case_name(problem: dict, overrides: dict) -> str:
    """The folder of a sweep case: ``case-<id>``."""
    return f"case-{case_id(problem['fingerprint'], overrides)}"


def _saved_case(folder: str, fingerprint: str, overrides: dict) -> dict | None:
    """The summary saved in ``folder`` if it is the result of this very case, else None."""
    done = os.path.join(folder, "summary.json")
    if not os.path.exists(done):
        return None
    try:
        with open(done) as fh:
            summary = json.load(fh)
    except (OSError, ValueError):
        return None
    case = summary.get("case", {})
    # the id hashes the fingerprint and the overrides as given (the saved overrides hold null
    # for an infinite value, so they are not compared themselves)
    if case.get("fingerprint") != fingerprint or case.get("id") != f"case-{case_id(fingerprint, overrides)}":
        return None
    return summary


def parse_shard(text: str) -> tuple[int, int]:
    """``"K/N"`` (``0 <= K < N``) as ``(K, N)``: shard ``K`` of a sweep split ``N`` ways,
    for job arrays (SLURM's ``$SLURM_ARRAY_TASK_ID`` with ``--array=0-(N-1)``, a Kubernetes
    indexed job's ``$JOB_COMPLETION_INDEX``)."""
    try:
        k, n = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise ProblemError(f"--shard {text!r}: give K/N, shard K (0 to N-1) of N, e.g. --shard 0/4") from None
    if not (n >= 1 and 0 <= k < n):
        raise ProblemError(f"--shard {text!r}: shards are numbered 0 to N-1 (N >= 1), e.g. --shard 0/{max(n, 1)}")
    return k, n


def _sweep_cases(path: str, out: str) -> tuple[list[dict], list[dict]]:
    """The cases of a sweep file and their checked problems (every case is checked before
    anything runs); the output folder is refused if it is a file."""
    cfg = _toml(path)
    for key in cfg:
        if key not in SWEEP_KEYS:
            raise ProblemError(
                f"{path}: unknown key {key!r}{_suggest(key, SWEEP_KEYS)}; valid keys: {', '.join(SWEEP_KEYS)}"
            )
    base = os.path.dirname(os.path.abspath(path))
    if "problem" not in cfg:
        raise ProblemError(f"{path}: 'problem' (the base problem file) is missing")
    problem_path = _string("problem", cfg["problem"])
    problem_path = problem_path if os.path.isabs(problem_path) else os.path.join(base, problem_path)
    cases = _cases(cfg.get("grid", {}))
    problems = []
    for case in cases:  # every case is checked before anything runs
        try:
            problems.append(load_problem(problem_path, case))
        except ProblemError as exc:
            raise ProblemError(f"case {case}: {exc}") from None
    if os.path.exists(out) and not os.path.isdir(out):
        raise ProblemError(f"--out {out}: a file, not a folder")
    return cases, problems


def _case_row(k: int, case: dict, name: str, summary: dict) -> dict:
    row: dict[str, Any] = {"case": k, **case, "folder": name}
    row.update({key: summary.get(key) for key in TABLE_KEYS if key in summary})
    row["exit_code"] = summary.get("exit_code", 0)
    return row


def run_sweep(path: str, out: str, *, quiet: bool = False, shard: tuple[int, int] | None = None) -> list[dict]:
    """Run every case of a sweep file (module doc), skipping the cases finished before;
    returns the rows of ``table.csv`` (each with the case's ``exit_code``).

    ``shard=(K, N)``: only the cases ``k`` with ``k % N == K`` (a job array's task ``K``),
    their rows in ``table-shard-K-of-N.csv``; the shards may run at the same time on one
    output folder (each case has its own), and :func:`merge_sweep` then writes ``table.csv``.
    """
    cases, problems = _sweep_cases(path, out)
    os.makedirs(out, exist_ok=True)
    rows = []
    for k, (case, problem) in enumerate(zip(cases, problems)):
        if shard is not None and k % shard[1] != shard[0]:
            continue
        fp, name = problem["fingerprint"], _case_name(problem, case)
        folder = os.path.join(out, name)
        label = f"case {k + 1}/{len(cases)}"
        summary = _saved_case(folder, fp, case)
        if summary is not None:
            if not quiet:
                print(f"[sweep] {label} {case}: done before ({name}), skipped", file=sys.stderr, flush=True)
        else:
            if not quiet:
                print(f"[sweep] {label} {case} -> {name}", file=sys.stderr, flush=True)
            for stale in ("summary.json", "paving.npz", "boxes.npz", "paving.png", "envelopes.png"):
                if os.path.exists(os.path.join(folder, stale)):  # not this case's (a collision, or a copy)
                    os.remove(os.path.join(folder, stale))
            os.makedirs(folder, exist_ok=True)
            info = {"overrides": case, "fingerprint": fp, "id": name, "problem": problem["source"]}
            with atomic_write(os.path.join(folder, "case.json")) as fh:
                json.dump(info, fh, indent=1)
            ck = os.path.join(folder, "checkpoint.npz")
            try:
                summary = run_problem(problem, folder, quiet=quiet, label=label, checkpoint=ck, extra={"case": info})
            except LimitReached as exc:
                print(f"[sweep] {label}: {exc}", file=sys.stderr, flush=True)
                summary = {"status": "failed", "exit_code": 4}
            else:
                if os.path.exists(ck):
                    os.remove(ck)
        rows.append(_case_row(k, case, name, summary))
        table = "table.csv" if shard is None else f"table-shard-{shard[0]}-of-{shard[1]}.csv"
        _write_table(os.path.join(out, table), rows)
    return rows


def merge_sweep(path: str, out: str, *, quiet: bool = False) -> tuple[list[dict], list[int]]:
    """``table.csv`` of a sweep from its finished cases in ``out`` (each read from its own
    ``summary.json``, checked against the case: :func:`_saved_case`), in the sweep's case
    order, as one unsharded run writes it. Returns ``(rows, missing)``, ``missing`` the
    indices of the cases not finished (none run, or stopped: run their shard again to
    resume them), each reported on stderr."""
    cases, problems = _sweep_cases(path, out)
    rows, missing = [], []
    for k, (case, problem) in enumerate(zip(cases, problems)):
        name = _case_name(problem, case)
        summary = _saved_case(os.path.join(out, name), problem["fingerprint"], case)
        if summary is None:
            missing.append(k)
            started = os.path.exists(os.path.join(out, name, "checkpoint.npz"))
            why = "stopped, a checkpoint to resume from" if started else "not run"
            print(f"[sweep] case {k + 1}/{len(cases)} {case}: missing ({name}: {why})", file=sys.stderr, flush=True)
        else:
            rows.append(_case_row(k, case, name, summary))
    os.makedirs(out, exist_ok=True)
    _write_table(os.path.join(out, "table.csv"), rows)
    if not quiet:
        print(
            f"[sweep] table.csv: {len(rows)} of {len(cases)} cases" + (f", {len(missing)} missing" if missing else ""),
            file=sys.stderr,
            flush=True,
        )
    return rows, missing


def _write_table(path, rows):
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_write(path, newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


# --- the command ----------------------------------------------------------------------------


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
    raw = argparse.RawDescriptionHelpFormatter
    ap = argparse.ArgumentParser(prog="ivjax", description="Guaranteed estimation from the command line.")
    sub = ap.add_subparsers(dest="command", required=True)
    est = sub.add_parser(
        "estimate",
        help="run one estimation described in a TOML file",
        description="Run one estimation described in a TOML problem file.",
        epilog=_epilog(),
        formatter_class=raw,
    )
    est.add_argument("problem")
    est.add_argument("--out", default=None, help="output folder (default: next to the problem, <name>_out)")
    est.add_argument("--quiet", action="store_true")
    est.add_argument(
        "--checkpoint",
        default=None,
        help="resumable checkpoint of a parameter estimation (a file; an existing one of this problem is resumed)",
    )
    est.add_argument(
        "--processes",
        type=int,
        default=None,
        metavar="N",
        help="run the estimation in N local processes sharing each frontier level (JAX's multi-process runtime)",
    )
    est.add_argument(
        "--coordinator",
        default=None,
        metavar="HOST:PORT",
        help="one process of a multi-process run (with --num-processes and --process-id): process 0's address",
    )
    est.add_argument("--num-processes", type=int, default=None, metavar="N", help="processes of the run")
    est.add_argument("--process-id", type=int, default=None, metavar="I", help="this process's index, 0 to N-1")
    est.add_argument(
        "--distributed",
        action="store_true",
        help="one process of a multi-process run started by a scheduler (SLURM): JAX reads the coordinator, the "
        "number of processes and this one's index from the scheduler's environment",
    )
    sweep_epilog = (
        "sweep file (TOML): "
        + "; ".join(f"{k}: {v}" for k, v in SWEEP_KEYS.items())
        + ".\nEach case runs in a folder case-<hash of its overrides and of the problem's files>;"
        "\ntable.csv has one row per case. Problem files: `ivjax estimate --help`, " + README_SECTION + "."
    )
    sw = sub.add_parser(
        "sweep",
        help="run a grid of estimations; restart to resume",
        description="Run a grid of estimations; started again, it skips the finished cases.",
        epilog=sweep_epilog,
        formatter_class=raw,
    )
    sw.add_argument("sweep")
    sw.add_argument("--out", default=None, help="output folder (default: next to the sweep file, <name>_out)")
    sw.add_argument("--quiet", action="store_true")
    sw.add_argument(
        "--shard",
        default=None,
        metavar="K/N",
        help="run only the cases k with k %% N == K (0 <= K < N): one task of a job array; "
        "then --merge writes table.csv",
    )
    sw.add_argument(
        "--merge",
        action="store_true",
        help="write table.csv from the finished cases in --out (nothing is run); exit 5 if some are missing",
    )
    for p in (est, sw):
        _cache_arguments(p)
    argv = list(sys.argv[1:] if argv is None else argv)
    # "--shard -1/3": argparse takes a value that starts with "-" for an option; joined, the
    # shard check names what is wrong with it
    for i in range(len(argv) - 1):
        if argv[i] == "--shard" and argv[i + 1].startswith("-"):
            argv[i : i + 2] = [f"--shard={argv[i + 1]}"]
            break
    args = ap.parse_args(argv)
    try:
        if args.command == "estimate":
            out = args.out or os.path.splitext(args.problem)[0] + "_out"
            if args.processes is not None:
                return _local_processes(args, argv, out)
            _join_processes(args)  # before anything starts JAX's backend
            problem = load_problem(args.problem)
            _one_process_if_state(problem, args.num_processes or 1)
            if os.path.exists(out) and not os.path.isdir(out):
                raise ProblemError(f"--out {out}: a file, not a folder")
            use_compilation_cache(args)
            return run_problem(problem, out, quiet=args.quiet, checkpoint=args.checkpoint)["exit_code"]
        out = args.out or os.path.splitext(args.sweep)[0] + "_out"
        if args.merge:
            if args.shard is not None:
                raise ProblemError("--merge reads every shard's cases: give it without --shard")
            rows, missing = merge_sweep(args.sweep, out, quiet=args.quiet)
            return 5 if missing else max([r["exit_code"] for r in rows], default=0)
        shard = None if args.shard is None else parse_shard(args.shard)
        use_compilation_cache(args)
        rows = run_sweep(args.sweep, out, quiet=args.quiet, shard=shard)
        return max([r["exit_code"] for r in rows], default=0)
    except ProblemError as exc:
        print(f"ivjax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except LimitReached as exc:
        print(f"ivjax {args.command}: {exc}", file=sys.stderr)
        return 4
    except ProcessLostError as exc:
        print(f"ivjax {args.command}: {exc}", file=sys.stderr, flush=True)
        sys.stdout.flush()
        # not a return: at exit JAX's runtime would wait for the lost process at its shutdown
        # barrier, then abort this one with a stack trace instead of this exit code
        os._exit(6)


# --- several processes ----------------------------------------------------------------------

#: Seconds without a heartbeat after which JAX declares a process of a run lost.
HEARTBEAT_S = 20


def _join_processes(args) -> None:
    """Join a multi-process run (``--coordinator/--num-processes/--process-id`` or
    ``--distributed``): :func:`ivjax._src.processes.initialize`."""
    given = [args.coordinator, args.num_processes, args.process_id]
    if args.distributed:
        if any(v is not None for v in given):
            raise ProblemError("--distributed reads the run from the scheduler: give it without --coordinator etc.")
        initialize(None, None, None, HEARTBEAT_S)
    elif any(v is not None for v in given):
        if any(v is None for v in given):
            raise ProblemError("a process of a multi-process run needs --coordinator, --num-processes and --process-id")
        if not (args.num_processes >= 1 and 0 <= args.process_id < args.num_processes):
            raise ProblemError(
                f"--process-id {args.process_id} of --num-processes {args.num_processes}: give 0 <= I < N, N >= 1"
            )
        initialize(args.coordinator, args.num_processes, args.process_id, HEARTBEAT_S)


def _one_process_if_state(problem: dict, processes: int) -> None:
    if processes > 1 and problem["kind"] != "parameters":
        raise ProblemError(
            "a state estimation is one box through the filter: it runs in one process; give --processes (and "
            "--num-processes) to parameter problems only"
        )


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _without(argv: list, option: str) -> list:
    """``argv`` without ``option`` and its value (``--opt V`` or ``--opt=V``)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == option:
            skip = True
        elif not a.startswith(option + "="):
            out.append(a)
    return out


def _local_processes(args, argv: list, out: str) -> int:
    """``ivjax estimate --processes N``: the same command in ``N`` local processes joined by
    JAX's runtime (coordinator on a free local port), process 0 writing the results. When
    one process fails, the others stop within the heartbeat time (their gather fails) and
    are ended after it; the exit code is process 0's, or the worst one."""
    import subprocess

    n = args.processes
    if n < 1:
        raise ProblemError(f"--processes {n}: give N >= 1")
    if args.coordinator is not None or args.num_processes is not None or args.process_id is not None:
        raise ProblemError("--processes starts the processes itself: give it without --coordinator etc.")
    _one_process_if_state(load_problem(args.problem), n)  # a bad file is refused once, before any process starts
    if os.path.exists(out) and not os.path.isdir(out):
        raise ProblemError(f"--out {out}: a file, not a folder")
    base = _without(argv, "--processes")
    address = f"127.0.0.1:{_free_port()}"
    procs = []
    for i in range(n):
        cmd = [sys.executable, "-m", "ivjax.cli", *base, "--coordinator", address]
        cmd += ["--num-processes", str(n), "--process-id", str(i)]
        if i > 0 and "--quiet" not in cmd:
            cmd.append("--quiet")
        procs.append(subprocess.Popen(cmd))
    codes: dict[int, int] = {}
    failed_at = None
    while len(codes) < n:
        for i, p in enumerate(procs):
            if i not in codes and p.poll() is not None:
                codes[i] = p.returncode
                if p.returncode != 0 and failed_at is None:
                    failed_at = time.time()
        if failed_at is not None and time.time() - failed_at > 2 * HEARTBEAT_S:
            for i, p in enumerate(procs):
                if i not in codes:
                    p.kill()
                    codes[i] = p.wait()
        time.sleep(0.1)
    # process 0 finishes only if every level was gathered from every process: its code is
    # the run's (a process lost after that changes nothing); a lost or killed process 0: 6
    return codes[0] if codes[0] in (0, 2, 3, 4) else 6


if __name__ == "__main__":
    sys.exit(main())
