"""One estimation over several processes (``ivjax._src.processes``, ``ivjax estimate
--processes N`` and the scheduler's ``--coordinator/--num-processes/--process-id``): JAX's
multi-process runtime on local CPU processes (gloo)."""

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

PROBLEMS = os.path.join(os.path.dirname(__file__), "..", "examples", "problems")


def _decay_problem(folder, eps):
    for name in ("decay.py", "decay.csv", "decay.toml"):
        shutil.copy(os.path.join(PROBLEMS, name), folder / name)
    text = (folder / "decay.toml").read_text().replace("eps = 0.005", f"eps = {eps}")
    (folder / "decay.toml").write_text(text)
    return folder / "decay.toml"


def _estimate(args, cache):
    """``ivjax estimate`` in a new process, the compilation cache in ``cache`` (as ``_sweep``)."""
    env = {k: v for k, v in os.environ.items() if k != "IVJAX_NO_CACHE"}
    cmd = [sys.executable, "-m", "ivjax.cli", "estimate", *args, "--quiet", "--cache-dir", str(cache)]
    return subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=env)


def _same_paving(a, b):
    a, b = iv.Paving.load(str(a / "paving.npz")), iv.Paving.load(str(b / "paving.npz"))
    for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    return a


def test_two_processes_give_the_paving_of_one_and_a_killed_one_stops_the_other_and_resumes(tmp_path):
    """JAX's multi-process runtime (two local processes, gloo): the same paving box for box;
    one process killed: the other stops with a clear error in bounded time (exit 6), and the
    run started again resumes from process 0's checkpoint to the uninterrupted paving (and the
    same number of boxes evaluated: nothing done twice but the levels after the checkpoint)."""
    problem = _decay_problem(tmp_path, 0.003)
    one, two, killed, cache = tmp_path / "one", tmp_path / "two", tmp_path / "killed", tmp_path / "xla"
    ones = _estimate([str(problem), "--out", str(one)], cache)
    assert ones.wait(timeout=300) == 0, ones.stderr.read()
    twos = _estimate([str(problem), "--out", str(two), "--processes", "2"], cache)
    assert twos.wait(timeout=300) == 0, twos.stderr.read()
    pav = _same_paving(one, two)
    assert pav.contains(np.array([[0.5, 0.2]]))[0] > 0  # decay.csv's truth (make_data.py)
    # the scheduler's form of the same run: each process started with its index
    ck = tmp_path / "run.npz"
    port = subprocess.check_output([sys.executable, "-c", "from ivjax.cli import _free_port; print(_free_port())"])
    address = f"127.0.0.1:{int(port)}"
    procs = [
        _estimate(
            [str(problem), "--out", str(killed), "--checkpoint", str(ck), "--coordinator", address]
            + ["--num-processes", "2", "--process-id", str(i)],
            cache,
        )
        for i in (0, 1)
    ]
    deadline = time.time() + 240

    def levels_saved():  # the checkpoint's levels: the search is under way, not just started
        try:
            with np.load(ck) as d:
                return int(d["evaluated"])
        except (OSError, ValueError, KeyError, EOFError):
            return 0

    while levels_saved() == 0 and procs[0].poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert levels_saved() > 0, "process 0 never wrote a checkpoint of a level"
    procs[1].send_signal(signal.SIGKILL)
    tic = time.time()
    code = procs[0].wait(timeout=120)
    err = procs[0].stderr.read()
    assert code == 6 and time.time() - tic < 100, (code, err)
    assert "could not gather" in err and "resumes from its last checkpoint" in err, err
    assert not (killed / "summary.json").exists()
    # a checkpoint holds the search, not its processes: one process resumes it
    again = _estimate([str(problem), "--out", str(killed), "--checkpoint", str(ck)], cache)
    assert again.wait(timeout=300) == 0, again.stderr.read()
    _same_paving(one, killed)
    summary = json.loads((killed / "summary.json").read_text())
    assert summary["boxes_evaluated"] == json.loads((one / "summary.json").read_text())["boxes_evaluated"]


@pytest.mark.parametrize(
    "args, match",
    [
        (["--processes", "0"], "--processes 0: give N >= 1"),
        (["--processes", "2", "--process-id", "0"], "without --coordinator"),
        (["--coordinator", "127.0.0.1:1", "--num-processes", "2"], "needs --coordinator, --num-processes and"),
        (["--coordinator", "127.0.0.1:1", "--num-processes", "2", "--process-id", "2"], "give 0 <= I < N"),
        (["--distributed", "--process-id", "0"], "--distributed reads the run from the scheduler"),
        (["--processes", "2", "STATE"], "a state estimation is one box through the filter"),
    ],
)
def test_bad_process_options_are_refused_before_anything_runs(tmp_path, capsys, args, match):
    problem = _decay_problem(tmp_path, 0.05)
    if "STATE" in args:  # the shipped state problem
        args = [a for a in args if a != "STATE"]
        problem = tmp_path / "flight.toml"
        for name in ("flight.toml", "flight.csv"):
            shutil.copy(os.path.join(PROBLEMS, name), tmp_path / name)
    assert main(["estimate", str(problem), "--out", str(tmp_path / "o"), *args]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_processes_given_different_problems_are_refused(tmp_path):
    """Each process's share of a search belongs to its own problem: processes started on two
    different problems (other error bounds) must all refuse (exit 2), never file a paving."""
    problem = _decay_problem(tmp_path, 0.05)
    other = tmp_path / "other.toml"
    other.write_text(problem.read_text().replace("lo = [-0.02]", "lo = [-0.03]"))
    port = subprocess.check_output([sys.executable, "-c", "from ivjax.cli import _free_port; print(_free_port())"])
    address = f"127.0.0.1:{int(port)}"
    procs = [
        _estimate(
            [str(p), "--out", str(tmp_path / f"o{i}"), "--coordinator", address]
            + ["--num-processes", "2", "--process-id", str(i)],
            tmp_path / "xla",
        )
        for i, p in enumerate((problem, other))
    ]
    codes = [p.wait(timeout=300) for p in procs]
    errs = [p.stderr.read() for p in procs]
    assert codes == [2, 2], (codes, errs)
    assert all("not given the same problem" in err for err in errs), errs
    assert not (tmp_path / "o0" / "summary.json").exists() and not (tmp_path / "o0" / "paving.npz").exists()
