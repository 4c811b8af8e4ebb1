"""``ivjax`` problem files are checked against one table of keys, before anything compiles."""

import dataclasses
import inspect
import os
import shutil

import pytest

import ivjax as iv
from ivjax import cli
from ivjax._src.ode import IntegratorConfig
from ivjax.cli import SCHEMA, main

PROBLEMS = os.path.join(os.path.dirname(__file__), "..", "examples", "problems")


class _Called(Exception):
    pass


@pytest.fixture
def no_estimation(monkeypatch):
    """The estimators raise if called: a check that fails must come before them."""

    def called(*args, **kwargs):
        raise _Called(kwargs)

    monkeypatch.setattr(iv, "estimate_parameters", called)
    monkeypatch.setattr(iv, "estimate_state", called)


def _decay(tmp_path, edit):
    for name in ("decay.py", "decay.csv"):
        shutil.copy(os.path.join(PROBLEMS, name), tmp_path / name)
    text = open(os.path.join(PROBLEMS, "decay.toml")).read()
    (tmp_path / "decay.toml").write_text(edit(text))
    return tmp_path / "decay.toml"


@pytest.mark.parametrize(
    "old, new, match",
    [
        ("order = 4", "ordr = 3", "[settings]: unknown key 'ordr' (did you mean 'order'?); valid keys: eps, order"),
        ('method = "box"', 'methd = "box"', "unknown key 'methd' (did you mean 'method'?)"),
        ("[settings]", "[setings]", "unknown key 'setings' (did you mean 'settings'?)"),
        ('time = "t"', 'tme = "t"', "[data]: unknown key 'tme' (did you mean 'time'?)"),
        ("order = 4", "causal = true", "[settings] causal is for kind = 'state' problems"),
        ("order = 4", "progress = true", "[settings] progress: not accepted"),
        ("order = 4", "checkpoint = 'a.npz'", "[settings] checkpoint: not accepted"),
        ("order = 4", "x0 = [[1, 1]]", "[settings] x0: not a setting, it is given by [prior] x0"),
        ("x0 = [[1.0, 1.0]]", "x0 = [[1.9, nan]]", "[prior] x0: components [0] are not finite"),
        ("p0 = [[0.2, 0.8]", "p0 = [[0.2, inf]", "[prior] p0: components [0] are not finite"),
        ("x0 = [[1.0, 1.0]]", "x0 = [1.0, 1.0]", "[prior] x0 must be a non-empty list of [lo, hi] pairs"),
        ("eps = 0.005", 'eps = "abc"', "[settings] eps must be a finite number > 0.0, got 'abc'"),
        ("eps = 0.005", "eps = 0", "[settings] eps must be a finite number > 0.0, got 0"),
        ("eps = 0.005", "eps = -1e-3", "[settings] eps must be a finite number > 0.0, got -0.001"),
        ("eps = 0.005", "eps = nan", "[settings] eps must be a finite number > 0.0, got nan"),
        ("eps = 0.005\n", "", "[settings] eps is missing"),
        ("order = 4", "order = 4.0", "[settings] order must be an integer >= 1, got 4.0"),
        ("order = 4", "order = true", "[settings] order must be an integer >= 1, got True"),
        ('method = "box"', 'method = "boxx"', '[settings] method must be one of "doubleton"'),
        ("order = 4", "min_step = 0", "[settings] min_step must be a finite number > 0.0"),
        ("order = 4", "remainder_tol = 'x'", "[settings] remainder_tol must be a number (inf allowed) > 0.0"),
        ("order = 4", "devices = 64", "[settings] devices must be an integer in 1.."),
        ("order = 4", "lookahead = 1", "[settings] lookahead must be true or false, got 1"),
        ("lo = [-0.02]", "lo = [nan]", "[errors] lo: nan in components [0]"),
        ("lo = [-0.02]", "lo = [-0.02, -0.01]", "[errors] lo and hi need one value per output (1"),
        ("hi = [0.02]", "hi = [0.02]\nscale = 0", "[errors] scale must be a finite number > 0.0"),
        ("[prior]", '[prior]\nnames = ["k"]', "[prior] names: 1 names for 2 parameters"),
        ('kind = "parameters"', 'kind = "states"', 'kind must be one of "parameters", "state"'),
        ("t0 = 0.0", "t0 = 1.0", "[data] t0 = 1.0 must be before the first measurement time 0.5"),
    ],
)
def test_a_bad_key_or_value_is_one_line_naming_it_before_anything_runs(
    tmp_path, capsys, no_estimation, old, new, match
):
    path = _decay(tmp_path, lambda s: s.replace(old, new, 1))
    assert old in open(os.path.join(PROBLEMS, "decay.toml")).read()
    out = tmp_path / "out"
    assert main(["estimate", str(path), "--out", str(out), "--quiet"]) == 2  # not _Called: checked first
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ivjax estimate: error: ") and match in err, err
    assert not out.exists()  # the output folder is made only when a run starts


def test_a_sweep_checks_every_case_before_it_runs_one(tmp_path, capsys, no_estimation):
    _decay(tmp_path, lambda s: s)
    sweep = tmp_path / "sweep.toml"
    out = tmp_path / "out"
    for grid, match in [
        ('"settings.eps" = [0.02, -1.0]', "case {'settings.eps': -1.0}: [settings] eps must be a finite number > 0.0"),
        ('"settings.ordr" = [3]', "[grid] 'settings.ordr': unknown key 'ordr' (did you mean 'order'?)"),
        ('"setings.order" = [3]', "[grid] 'setings.order': not 'section.key' (did you mean 'settings'?)"),
        ('"settings.eps" = [0.02, 0.02]', "[grid] 'settings.eps' lists a value twice"),
    ]:
        sweep.write_text(f'problem = "decay.toml"\n[grid]\n{grid}\n')
        assert main(["sweep", str(sweep), "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and match in err, err
        assert not out.exists()
    sweep.write_text('problem = "decay.toml"\ngird = 3\n')
    assert main(["sweep", str(sweep), "--out", str(out), "--quiet"]) == 2
    assert "unknown key 'gird' (did you mean 'grid'?)" in capsys.readouterr().err


def test_every_option_of_the_estimators_is_a_key_or_refused_by_name():
    settings = SCHEMA["settings"]
    for fn, kind in ((iv.estimate_parameters, "parameters"), (iv.estimate_state, "state")):
        names = [
            p.name for p in inspect.signature(fn).parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD
        ]
        names += [f.name for f in dataclasses.fields(IntegratorConfig)]
        for name in names:
            accepted = name in settings and kind in settings[name].kinds
            assert accepted or name in cli.NOT_SETTINGS or name in cli.REFUSED_SETTINGS, (fn.__name__, name)
    takes = set(inspect.signature(iv.estimate_parameters).parameters)
    takes |= set(inspect.signature(iv.estimate_state).parameters)
    for name in settings:  # and every key is something the library takes
        assert name in takes or name in IntegratorConfig.__dataclass_fields__, name


def test_the_settings_reach_the_library_as_given(tmp_path, monkeypatch):
    seen = {}

    def fake(*args, **kwargs):
        seen.update(kwargs, eps=args[6])
        raise _Called

    monkeypatch.setattr(iv, "estimate_parameters", fake)
    extra = (
        "min_step = 1e-6\nremainder_tol = inf\ncontractor_depth = 3\nmax_substeps = 20\naccuracy_halvings = 2\n"
        "chunk_size = 16\nblock = 4\nbisect_x0 = true\nmax_boxes = 999\nlookahead = false\ndevices = 1\n"
    )
    path = _decay(tmp_path, lambda s: s + extra)
    with pytest.raises(_Called):
        cli.run_problem(cli.load_problem(str(path)), str(tmp_path / "out"), quiet=True)
    want = dict(min_step=1e-6, remainder_tol=float("inf"), contractor_depth=3, max_substeps=20, accuracy_halvings=2)
    want.update(chunk_size=16, block=4, bisect_x0=True, max_boxes=999, lookahead=False, devices=1)
    want.update(eps=0.005, order=4, method="box", checkpoint_every=0.0, checkpoint=None)
    assert {k: seen[k] for k in want} == want


def test_help_describes_every_key_and_points_to_the_readme(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["estimate", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "README.md, section 'Command line'" in text
    for sec, keys in SCHEMA.items():
        if sec:
            assert f"[{sec}]" in text
        for key, entry in keys.items():
            assert any(
                line.split()[0].lstrip("*") == key and entry.help in line for line in text.splitlines() if line.strip()
            ), key
    assert "3 data proved inconsistent" in text
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    assert "case-<hash" in capsys.readouterr().out
