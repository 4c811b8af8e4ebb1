"""The ``ivjax`` command line: estimate, sweep, resume after a kill, clear errors."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import ivjax as iv
from ivjax.cli import main
from ivjax.models import compartment as cm

PROBLEMS = os.path.join(os.path.dirname(__file__), "..", "examples", "problems")


def test_estimate_on_the_shipped_example_equals_the_library_call(tmp_path):
    out = tmp_path / "out"
    assert main(["estimate", os.path.join(PROBLEMS, "compartment.toml"), "--out", str(out), "--quiet"]) == 0
    cli = iv.Paving.load(str(out / "paving.npz"))
    data = np.genfromtxt(os.path.join(PROBLEMS, "compartment.csv"), delimiter=",", names=True)
    lib = iv.estimate_parameters(
        cm.rhs,
        iv.Interval(np.array([1.0, 0.0])),
        iv.Interval(np.array([0.3, 0.05]), np.array([1.0, 0.4])),
        data["t"],
        np.column_stack([data["x1"], data["x2"]]),
        iv.Interval(np.full(2, -0.05), np.full(2, 0.05)),
        0.01,
        t0=0.0,
    ).paving
    for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi"):
        np.testing.assert_array_equal(getattr(cli, k), getattr(lib, k))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["inner_boxes"] == lib.n_inner and (out / "paving.png").exists()


def _copy_problem(tmp_path, edit=None, csv_edit=None):
    for name in ("compartment.toml", "compartment.csv"):
        shutil.copy(os.path.join(PROBLEMS, name), tmp_path / name)
    if edit:
        text = (tmp_path / "compartment.toml").read_text()
        (tmp_path / "compartment.toml").write_text(edit(text))
    if csv_edit:
        text = (tmp_path / "compartment.csv").read_text()
        (tmp_path / "compartment.csv").write_text(csv_edit(text))
    return tmp_path / "compartment.toml"


@pytest.mark.parametrize(
    "case, match",
    [
        ("missing_column", "no column 'x2'"),
        ("time_order", "not strictly increasing"),
        ("prior_reversed", "lo > hi"),
        ("wrong_shape", "f must return an array of shape (2,)"),
        ("no_module", "cannot import"),
    ],
)
def test_bad_problems_exit_nonzero_with_a_clear_error_and_write_nothing(tmp_path, capsys, case, match):
    edit = csv_edit = None
    if case == "missing_column":
        csv_edit = lambda s: s.replace("t,x1,x2", "t,x1,y2")  # noqa: E731
    elif case == "time_order":

        def csv_edit(s):
            lines = s.splitlines()
            lines[2], lines[3] = lines[3], lines[2]
            return "\n".join(lines) + "\n"
    elif case == "prior_reversed":
        edit = lambda s: s.replace("p0 = [[0.3, 1.0]", "p0 = [[1.0, 0.3]")  # noqa: E731
    elif case == "wrong_shape":
        (tmp_path / "scalar_model.py").write_text("def rhs(x, p):\n    return x[0] * p[0]\n")
        edit = lambda s: s.replace("ivjax.models.compartment:rhs", "scalar_model.py:rhs")  # noqa: E731
    elif case == "no_module":
        edit = lambda s: s.replace("ivjax.models.compartment:rhs", "no_such_module:rhs")  # noqa: E731
    path = _copy_problem(tmp_path, edit, csv_edit)
    out = tmp_path / "out"
    assert main(["estimate", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "error" in err and match in err, err
    assert not (out / "summary.json").exists() and not (out / "paving.npz").exists()


def _sweep_files(folder):
    for name in ("decay.py", "decay.csv", "decay.toml"):
        shutil.copy(os.path.join(PROBLEMS, name), folder / name)
    (folder / "sweep.toml").write_text(
        'problem = "decay.toml"\n[grid]\n"settings.eps" = [0.02, 0.0015]\n"errors.scale" = [2.0]\n'
    )
    return folder / "sweep.toml"


def _sweep(args, cache):
    """``ivjax sweep`` in a new process with the compilation cache in ``cache``, as a user's
    sweeps have it by default (the suite's ``IVJAX_NO_CACHE`` lifted): a resumed or second
    sweep of the same model reuses the first one's compiled kernel."""
    env = {k: v for k, v in os.environ.items() if k != "IVJAX_NO_CACHE"}
    cmd = [sys.executable, "-m", "ivjax.cli", "sweep", *args, "--quiet", "--cache-dir", str(cache)]
    return subprocess.Popen(cmd, env=env)


def _case_folders(out):
    """The case folders of a sweep, in the order of its grid (table.csv's folder column)."""
    with open(out / "table.csv", newline="") as fh:
        return [out / row["folder"] for row in csv.DictReader(fh)]


def test_a_killed_sweep_resumes_and_ends_as_an_uninterrupted_one(tmp_path):
    sweep = _sweep_files(tmp_path)
    killed, clean, cache = tmp_path / "killed", tmp_path / "clean", tmp_path / "xla"
    proc = _sweep([str(sweep), "--out", str(killed)], cache)

    def second_case_checkpoint():  # the first case done (in table.csv), the second one's checkpoint written
        if not (killed / "table.csv").exists():
            return None
        done = {c.name for c in _case_folders(killed)}
        return next((c.parent for c in killed.glob("case-*/checkpoint.npz") if c.parent.name not in done), None)

    deadline = time.time() + 240
    while second_case_checkpoint() is None and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    running = second_case_checkpoint()
    assert running is not None, "the long case never wrote a checkpoint"
    time.sleep(0.3)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    (first,) = _case_folders(killed)  # the table has the finished case only
    assert (first / "summary.json").exists() and not (running / "summary.json").exists()
    first_done = (first / "summary.json").stat().st_mtime
    assert _sweep([str(sweep), "--out", str(killed)], cache).wait() == 0  # resume
    assert _sweep([str(sweep), "--out", str(clean)], cache).wait() == 0  # uninterrupted
    assert (first / "summary.json").stat().st_mtime == first_done  # not redone
    assert [c.name for c in _case_folders(killed)] == [first.name, running.name]
    assert [c.name for c in _case_folders(clean)] == [first.name, running.name]  # named by the case, not the run
    for case in (first.name, running.name):
        a, b = iv.Paving.load(str(killed / case / "paving.npz")), iv.Paving.load(str(clean / case / "paving.npz"))
        for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert not (running / "checkpoint.npz").exists()
    rows_k = (killed / "table.csv").read_text().splitlines()
    rows_c = (clean / "table.csv").read_text().splitlines()
    assert len(rows_k) == len(rows_c) == 3


def test_the_compilation_cache_is_written_and_reused_by_a_second_process(tmp_path):
    code = (
        "import sys, jax, jax.numpy as jnp, ivjax as iv\n"
        "jax.config.update('jax_explain_cache_misses', True)\n"
        "iv.enable_compilation_cache(sys.argv[1], min_compile_seconds=0)\n"
        "f = jax.jit(lambda x: iv.lift(lambda v: jnp.sin(v) * jnp.exp(v))(iv.Interval(x, x + 1)).hi)\n"
        "print(float(f(0.5)))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "IVJAX_NO_CACHE"}
    first = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, env=env)
    assert first.returncode == 0, first.stderr
    assert "PERSISTENT COMPILATION CACHE MISS" in first.stderr and any(tmp_path.iterdir())
    second = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, env=env)
    assert second.returncode == 0 and second.stdout == first.stdout
    assert "PERSISTENT COMPILATION CACHE MISS" not in second.stderr, second.stderr  # loaded, not compiled


def test_compiled_programs_are_the_same_in_every_process_so_the_cache_can_hit():
    # the persistent cache is keyed by the program's text: iterating a set of names (whose
    # order changes with PYTHONHASHSEED) while tracing would make every process miss
    code = (
        "import hashlib, jax, jax.numpy as jnp, numpy as np, ivjax as iv\n"
        "f = lambda x: jnp.stack([x[1] / (1 + x[0] ** 2), -jnp.sin(x[0] - x[1]) + jnp.cos(x[0] - x[1])])\n"
        "g = lambda lo, hi: iv.taylor.taylor_coefficients(f, iv.Interval._raw(lo, hi), 4, jacobians=True)[1].hi\n"
        "text = jax.jit(g).lower(jnp.zeros(2), jnp.ones(2)).as_text()\n"
        "print(hashlib.sha256(text.encode()).hexdigest())\n"
    )
    outs = []
    for seed in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stderr
        outs.append(r.stdout)
    assert outs[0] == outs[1]


def _table(path):
    """table.csv's rows without the timings (a run's own)."""
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(fh)]


def test_sweep_shards_run_in_parallel_and_merged_give_the_unsharded_table(tmp_path, capsys):
    for name in ("decay.py", "decay.csv", "decay.toml"):
        shutil.copy(os.path.join(PROBLEMS, name), tmp_path / name)
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('problem = "decay.toml"\n[grid]\n"settings.eps" = [0.1, 0.05, 0.03]\n')
    out, plain, cache = tmp_path / "sharded", tmp_path / "plain", tmp_path / "xla"
    # nothing run yet: every case is missing, an empty table, exit 5
    assert main(["sweep", str(sweep), "--out", str(out), "--merge", "--quiet"]) == 5
    assert capsys.readouterr().err.count("missing") == 3 and _table(out / "table.csv") == []
    shards = [_sweep([str(sweep), "--out", str(out), "--shard", f"{k}/2"], cache) for k in (0, 1)]
    assert [p.wait(timeout=300) for p in shards] == [0, 0]
    assert len(_table(out / "table-shard-0-of-2.csv")) == 2 and len(_table(out / "table-shard-1-of-2.csv")) == 1
    assert main(["sweep", str(sweep), "--out", str(out), "--merge", "--quiet"]) == 0
    assert "missing" not in capsys.readouterr().err
    assert main(["sweep", str(sweep), "--out", str(plain), "--quiet", "--no-cache"]) == 0
    merged = _table(out / "table.csv")
    assert merged == _table(plain / "table.csv") and [r["case"] for r in merged] == ["0", "1", "2"]
    for row in merged:
        a = iv.Paving.load(str(out / row["folder"] / "paving.npz"))
        b = iv.Paving.load(str(plain / row["folder"] / "paving.npz"))
        for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    # a case removed: reported missing again, the others kept
    shutil.rmtree(out / merged[1]["folder"])
    assert main(["sweep", str(sweep), "--out", str(out), "--merge", "--quiet"]) == 5
    assert capsys.readouterr().err.count("missing") == 1
    assert [r["case"] for r in _table(out / "table.csv")] == ["0", "2"]


@pytest.mark.parametrize("shard", ["2/2", "-1/2", "1", "a/b", "0/0"])
def test_a_bad_shard_is_refused_by_name(tmp_path, capsys, shard):
    sweep = _sweep_files(tmp_path)
    for given in ([f"--shard={shard}"], ["--shard", shard]):  # "--shard -1/2" too
        assert main(["sweep", str(sweep), "--out", str(tmp_path / "o"), *given, "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "--shard" in err and "0 to N-1" in err, err
    assert not (tmp_path / "o").exists()
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "o"), "--shard", "0/2", "--merge"]) == 2
    assert "without --shard" in capsys.readouterr().err
