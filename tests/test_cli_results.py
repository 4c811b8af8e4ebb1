"""``ivjax`` results: exit codes, strict JSON, figures, and sweeps whose results belong to
the problem and grid as they are now (never an old problem's)."""

import csv
import json
import os

import numpy as np

import ivjax as iv
from ivjax import cli
from ivjax.cli import main

PROBLEMS = os.path.join(os.path.dirname(__file__), "..", "examples", "problems")
DECAY = os.path.abspath(os.path.join(PROBLEMS, "decay.py")) + ":rhs"  # one module for all tests: one compile


def _strict(path):
    def refuse(c):
        raise ValueError(f"not JSON: {c}")

    return json.loads(open(path).read(), parse_constant=refuse)


def _problem(folder, edit=lambda s: s, csv_edit=lambda s: s, name="decay.toml"):
    """The shipped decay problem in ``folder`` (its model by absolute path), edited."""
    text = open(os.path.join(PROBLEMS, "decay.toml")).read().replace('"decay.py:rhs"', repr(DECAY))
    (folder / name).write_text(edit(text))
    (folder / "decay.csv").write_text(csv_edit(open(os.path.join(PROBLEMS, "decay.csv")).read()))
    return folder / name


def test_parameters_proved_inconsistent_exit_3_with_a_strict_json_summary(tmp_path, capsys):
    path = _problem(
        tmp_path,
        lambda s: s.replace("p0 = [[0.2, 0.8], [0.0, 0.5]]", "p0 = [[5.0, 6.0], [3.0, 4.0]]") + "remainder_tol = inf\n",
    )
    out = tmp_path / "out"
    assert main(["estimate", str(path), "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err
    assert "inconsistent" in err, err
    s = _strict(out / "summary.json")
    assert s["status"] == "inconsistent" and s["exit_code"] == 3
    assert s["inner_boxes"] == s["boundary_boxes"] == 0
    assert s["hull_lo"] is None and s["hull_hi"] is None  # empty, not [inf, -inf]
    assert s["settings"]["remainder_tol"] is None and s["null_values"] == {"settings.remainder_tol": "+inf"}
    assert "null" in s["nulls"] and (out / "paving.png").exists()


def test_parameters_undetermined_for_want_of_an_enclosure_exit_4(tmp_path, capsys):
    path = _problem(tmp_path, lambda s: s + "max_substeps = 1\nremainder_tol = 1e-12\n")
    out = tmp_path / "out"
    assert main(["estimate", str(path), "--out", str(out), "--quiet"]) == 4
    s = _strict(out / "summary.json")
    assert s["status"] == "failed" and s["exit_code"] == 4 and s["inner_boxes"] == 0
    assert s["failed_boundary_boxes"] == s["boundary_boxes"] > 0  # never rejected for it
    assert "integration failed" in capsys.readouterr().err


def test_a_one_parameter_paving_is_drawn_as_intervals_on_one_named_axis(tmp_path):
    (tmp_path / "decay1.py").write_text(
        "import jax.numpy as jnp\n\ndef rhs(x, p):\n    return jnp.stack([-p[0] * x[0] + 0.2])\n"
    )
    path = _problem(
        tmp_path,
        lambda s: (
            s.replace(repr(DECAY), '"decay1.py:rhs"')
            .replace("p0 = [[0.2, 0.8], [0.0, 0.5]]", 'p0 = [[0.2, 0.8]]\nnames = ["k"]')
            .replace("[-0.02]", "[-0.06]")
            .replace("[0.02]", "[0.06]")
        ),
    )
    out = tmp_path / "out"
    assert main(["estimate", str(path), "--out", str(out), "--quiet"]) == 0
    s = _strict(out / "summary.json")
    assert s["parameter_names"] == ["k"] and s["inner_boxes"] > 0 and s["status"] == "consistent"
    assert s["hull_lo"][0] < 0.5 < s["hull_hi"][0]  # the true k
    pav = iv.Paving.load(str(out / "paving.npz"))
    fig = cli._paving_figure(pav, str(tmp_path / "again.png"), ["k"])
    (ax,) = fig.axes
    assert ax.get_xlabel() == "k" and [t.get_text() for t in ax.get_yticklabels()] == ["boundary", "inner"]
    drawn = sorted(
        (float(v[:, 0].min()), float(v[:, 0].max()))
        for c in ax.collections
        for v in (q.vertices for q in c.get_paths())
    )
    assert len(drawn) == pav.n_inner + pav.n_boundary  # every interval, none lost on a diagonal
    got = np.array(drawn)
    want = np.sort(np.concatenate([pav.inner_lo, pav.boundary_lo])[:, 0])
    np.testing.assert_allclose(got[:, 0], want)


def _state(tmp_path, csv_edit=lambda s: s):
    return _problem(
        tmp_path,
        lambda s: (
            s.replace('kind = "parameters"', 'kind = "state"')
            .replace("p0 = [[0.2, 0.8], [0.0, 0.5]]", "p = [[0.5, 0.5], [0.2, 0.2]]")
            .replace("eps = 0.005\n", "")
            .replace("checkpoint_every = 0\n", "")
        ),
        csv_edit,
    )


def test_a_state_problem_draws_its_envelopes_and_exits_3_when_the_data_are_inconsistent(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["estimate", str(_state(tmp_path)), "--out", str(out), "--quiet"]) == 0
    s = _strict(out / "summary.json")
    assert s["status"] == "consistent" and s["inconsistent_time"] is None and (out / "envelopes.png").exists()
    boxes = np.load(out / "boxes.npz")
    assert np.all(boxes["lo"] <= boxes["hi"])

    def shift(text):  # the last four measurements moved far outside the error bounds
        lines = text.splitlines()
        for k in range(5, len(lines)):
            t, x = lines[k].split(",")
            lines[k] = f"{t},{float(x) + 0.5}"
        return "\n".join(lines) + "\n"

    bad = tmp_path / "bad"
    bad.mkdir()
    out = tmp_path / "out_bad"
    capsys.readouterr()
    assert main(["estimate", str(_state(bad, shift)), "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err
    s = _strict(out / "summary.json")
    assert s["status"] == "inconsistent" and s["exit_code"] == 3 and s["inconsistent_time"] is not None
    assert s["message"] in err and "inconsistent" in s["message"].lower()
    assert (out / "envelopes.png").exists()


def test_a_checkpoint_of_another_problem_is_set_aside_and_the_run_starts_again(tmp_path, monkeypatch, capsys):
    old = cli.load_problem(str(_problem(tmp_path, name="old.toml")))
    new_path = _problem(tmp_path, lambda s: s.replace("[-0.02]", "[-0.03]").replace("[0.02]", "[0.03]"))
    new = cli.load_problem(str(new_path))
    ck = tmp_path / "case" / "checkpoint.npz"
    ck.parent.mkdir()
    cli.run_problem(old, str(tmp_path / "old_out"), quiet=True, checkpoint=str(ck))
    assert ck.exists()  # left as a killed run leaves it
    library = iv.estimate_parameters
    calls = []

    def strict_library(*args, checkpoint=None, **kwargs):  # the library's fingerprint check
        calls.append(checkpoint)
        if checkpoint is not None and os.path.exists(checkpoint) and len(calls) == 1:
            raise iv.CheckpointMismatchError(f"{checkpoint}: made by another problem")
        return library(*args, checkpoint=checkpoint, **kwargs)

    monkeypatch.setattr(iv, "estimate_parameters", strict_library)
    capsys.readouterr()
    got = cli.run_problem(new, str(tmp_path / "new_out"), quiet=True, checkpoint=str(ck))
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "belonged to another problem" in err and "from scratch" in err, err
    assert (tmp_path / "case" / "checkpoint.npz.other-problem").exists() and len(calls) == 2
    fresh = cli.run_problem(new, str(tmp_path / "fresh_out"), quiet=True)
    for k in ("inner_boxes", "boundary_boxes", "inner_volume", "outer_volume", "hull_lo", "hull_hi"):
        assert got[k] == fresh[k], k


def _table(out):
    with open(out / "table.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _sweep(tmp_path, grid):
    (tmp_path / "sweep.toml").write_text(f'problem = "decay.toml"\n[grid]\n{grid}\n')
    return str(tmp_path / "sweep.toml")


RESULTS = ("status", "inner_boxes", "boundary_boxes", "inner_volume", "outer_volume", "boxes_evaluated")


def test_a_sweep_restarted_after_editing_the_errors_reports_only_the_new_problem(tmp_path):
    _problem(tmp_path, lambda s: s.replace("eps = 0.005", "eps = 0.02"))
    sweep = _sweep(tmp_path, '"errors.scale" = [1.0, 2.0]')
    out = tmp_path / "out"
    assert main(["sweep", sweep, "--out", str(out), "--quiet"]) == 0
    old_rows = _table(out)
    # a kill during the second case: its result gone, its checkpoint of the old problem left
    running = out / old_rows[1]["folder"]
    os.remove(running / "summary.json")
    cli.run_problem(
        cli.load_problem(str(tmp_path / "decay.toml"), {"errors.scale": 2.0}),
        str(tmp_path / "scratch"),
        quiet=True,
        checkpoint=str(running / "checkpoint.npz"),
    )
    assert (running / "checkpoint.npz").exists()
    _problem(tmp_path, lambda s: s.replace("eps = 0.005", "eps = 0.02").replace("[-0.02]", "[-0.012]"))
    assert main(["sweep", sweep, "--out", str(out), "--quiet"]) == 0
    rows = _table(out)
    fresh_dir = tmp_path / "fresh"
    fresh_dir.mkdir()
    _problem(fresh_dir, lambda s: s.replace("eps = 0.005", "eps = 0.02").replace("[-0.02]", "[-0.012]"))
    assert main(["sweep", _sweep(fresh_dir, '"errors.scale" = [1.0, 2.0]'), "--out", str(fresh_dir / "o")]) == 0
    fresh = _table(fresh_dir / "o")
    assert [r["folder"] for r in rows] == [r["folder"] for r in fresh]  # the new problem's cases
    assert not {r["folder"] for r in rows} & {r["folder"] for r in old_rows}
    for r, f in zip(rows, fresh):
        assert r["errors.scale"] == f["errors.scale"]
        assert [r[k] for k in RESULTS] == [f[k] for k in RESULTS]
        s = _strict(out / r["folder"] / "summary.json")
        assert s["case"]["overrides"] == {"errors.scale": float(r["errors.scale"])}
        a, b = (
            iv.Paving.load(str(out / r["folder"] / "paving.npz")),
            iv.Paving.load(str(fresh_dir / "o" / f["folder"] / "paving.npz")),
        )
        for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi"):
            np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    assert [r[k] for r in rows for k in RESULTS] != [r[k] for r in old_rows for k in RESULTS]  # the edit mattered


def test_a_sweep_rerun_with_another_grid_pairs_each_row_with_its_own_values(tmp_path, capsys):
    _problem(tmp_path)
    out = tmp_path / "out"
    assert main(["sweep", _sweep(tmp_path, '"settings.eps" = [0.04, 0.02]'), "--out", str(out), "--quiet"]) == 0
    first = {r["settings.eps"]: r for r in _table(out)}
    kept = (out / first["0.02"]["folder"] / "summary.json").stat().st_mtime
    assert main(["sweep", _sweep(tmp_path, '"settings.eps" = [0.02, 0.01]'), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.count("done before") == 1  # 0.02 only
    rows = _table(out)
    assert [r["settings.eps"] for r in rows] == ["0.02", "0.01"] and [r["case"] for r in rows] == ["0", "1"]
    assert (out / rows[0]["folder"] / "summary.json").stat().st_mtime == kept
    assert rows[0]["folder"] == first["0.02"]["folder"] and rows[1]["folder"] not in {
        r["folder"] for r in first.values()
    }
    for r in rows:
        s = _strict(out / r["folder"] / "summary.json")
        assert s["case"]["overrides"] == {"settings.eps": float(r["settings.eps"])}
        assert s["settings"]["eps"] == float(r["settings.eps"])
        assert [str(s[k]) for k in RESULTS] == [r[k] for k in RESULTS]
    assert int(rows[1]["boxes_evaluated"]) > int(rows[0]["boxes_evaluated"])  # a finer eps, its own result
    direct = cli.run_problem(
        cli.load_problem(str(tmp_path / "decay.toml"), {"settings.eps": 0.01}), str(tmp_path / "direct"), quiet=True
    )
    assert [str(direct[k]) for k in RESULTS] == [rows[1][k] for k in RESULTS]
    fig = cli._paving_figure(
        iv.Paving.load(str(out / rows[1]["folder"] / "paving.npz")), str(tmp_path / "f.png"), ["p0", "p1"]
    )
    assert (fig.axes[0].get_xlabel(), fig.axes[0].get_ylabel()) == ("p0", "p1")


def test_an_output_path_that_is_a_file_is_refused_before_the_run(tmp_path, capsys):
    path = _problem(tmp_path)
    out = tmp_path / "out"
    out.write_text("x")
    assert main(["estimate", str(path), "--out", str(out), "--quiet"]) == 2
    assert "--out" in capsys.readouterr().err


def test_a_sweep_case_is_bound_to_the_code_its_model_imports_and_survives_an_infinite_value(
    tmp_path, capsys, monkeypatch
):
    import subprocess
    import sys

    (tmp_path / "rates.py").write_text("RATE = 1.0\n")
    body = "    return jnp.stack([-p[0] * x[0] * rates.RATE + p[1]])\n"
    (tmp_path / "model.py").write_text("import jax.numpy as jnp\nimport rates\n\n\ndef rhs(x, p):\n" + body)
    monkeypatch.syspath_prepend(str(tmp_path))
    _problem(tmp_path, lambda s: s.replace(repr(DECAY), '"model.py:rhs"'))
    sweep = _sweep(tmp_path, '"settings.remainder_tol" = [inf]')
    out = tmp_path / "out"
    assert main(["sweep", sweep, "--out", str(out), "--quiet"]) == 0
    # an infinite grid value (saved as null) still names the same finished case
    assert main(["sweep", sweep, "--out", str(out)]) == 0
    assert capsys.readouterr().err.count("done before") == 1
    # the model file is unchanged, the module it imports is not: recomputed (a fresh process,
    # as a user's next run: this one keeps the imported module)
    (tmp_path / "rates.py").write_text("RATE = 1.5\n")
    env = dict(os.environ, PYTHONPATH=str(tmp_path))
    run = subprocess.run([sys.executable, "-m", "ivjax.cli", "sweep", sweep, "--out", str(out)], capture_output=True,
                         text=True, env=env, cwd=str(tmp_path))  # fmt: skip
    assert run.returncode == 0, run.stderr[-2000:]
    assert "done before" not in run.stderr
    assert len(_table(out)) == 1
