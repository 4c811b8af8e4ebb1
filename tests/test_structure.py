"""Package structure: public modules vs functions, the primitive table, layer order."""

import ast
import inspect
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.extend.core import Primitive

import ivjax as iv

SRC = pathlib.Path(iv.__file__).parent / "_src"

# DESIGN §1, bottom to top: a module may only import modules of a lower layer
LAYERS = {
    "rounding": 0, "errors": 0, "modules": 0, "rules": 0, "files": 0, "loops": 0, "fingerprint": 0,
    "cache": 1, "program": 1, "processes": 1,
    "interval": 2, "elementary": 3, "arguments": 3, "uncertain": 3, "interval_rules": 4,
    "lift": 5, "linalg": 5, "tangents": 5, "contractor": 6, "series_rules": 6, "taylor": 7, "ode": 8,
    "paving": 9, "sivia": 10, "estimation": 11,
}  # fmt: skip


def _relative_imports(path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 1:
            if node.module:
                yield node.module.split(".")[0]
            else:
                yield from (a.name for a in node.names)


def test_every_implementation_module_imports_only_lower_layers():
    found = {p.stem for p in SRC.glob("*.py")} - {"__init__"}
    assert found == set(LAYERS), f"modules not placed in a layer: {found ^ set(LAYERS)}"
    for path in SRC.glob("*.py"):
        if path.stem == "__init__":
            continue
        for dep in _relative_imports(path):
            assert LAYERS[dep] < LAYERS[path.stem], f"{path.stem} imports {dep}, a layer at or above it"


def test_no_sys_modules_lookups_or_name_checks_in_the_library():
    for path in list(SRC.glob("*.py")) + list(SRC.parent.glob("*.py")):
        text = path.read_text()
        if path.name != "cli.py":  # the command line registers the user's model files it loads
            assert "sys.modules" not in text, path
        assert '__name__ == "Literal"' not in text and "__name__ != " not in text, path


def test_every_kernel_loop_goes_through_the_batched_loop_wrappers():
    # a loop whose carry starts unbatched makes vmap re-batch its body (and every loop
    # nested in it) until a fixpoint: the integrator's trace time doubled (loops.py)
    for path in SRC.glob("*.py"):
        if path.stem == "loops":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("while_loop", "scan", "fori_loop"):
                raise AssertionError(f"{path.name}:{node.lineno} calls {node.attr}; use loops.batched_{node.attr}")


def test_public_modules_and_functions_share_their_names():
    # in a fresh interpreter: `import ivjax.lift as L` must give the module, with `register`
    code = "import ivjax.lift as L, types; print(isinstance(L, types.ModuleType), callable(L.register))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "True"], out.stdout
    assert iv.lift.lift is iv.lift.__wrapped__ and iv.sivia.sivia is iv.sivia.__wrapped__
    assert float(iv.interval("0.1").lo) < 0.1 <= float(iv.interval("0.1").hi)
    for name in iv.__all__:
        assert hasattr(iv, name), name


def test_a_rule_registered_through_ivjax_rules_is_used_by_lift_and_named_when_missing():
    clip = Primitive("ivjax_test_clip01")
    clip.def_impl(lambda x: jnp.clip(x, 0, 1))
    clip.def_abstract_eval(lambda x: x)

    def f(x):
        return clip.bind(x) * 2.0

    with pytest.raises(iv.LiftError, match="ivjax_test_clip01.*ivjax.rules.definterval"):
        iv.lift(f)(iv.Interval(-0.5, 0.3))

    @iv.rules.definterval(clip)
    def _clip_rule(eqn, invals):
        x = iv.as_interval(invals[0])
        return [iv.Interval(jnp.clip(x.lo, 0, 1), jnp.clip(x.hi, 0, 1))]

    try:
        r = iv.lift(f)(iv.Interval(-0.5, 0.3))
        assert float(r.lo) == 0.0 and 0.6 <= float(r.hi) <= 0.6 + 1e-15
        # a jump declared in the table makes centered fall back to the natural form
        iv.rules.defjump(clip)
        box = iv.Interval(np.array([-0.5]), np.array([0.3]))
        np.testing.assert_array_equal(np.asarray(iv.centered(f)(box).hi), np.asarray(iv.lift(f)(box).hi))
        assert iv.rules.entry(clip).jump
    finally:
        del iv.rules.PRIMITIVES[clip]


def test_the_rule_table_is_keyed_by_primitive_objects():
    # as jax.experimental.jet's jet_rules[lax.exp_p]: no name strings, no alias lists
    from jax import lax

    assert iv.rules.PRIMITIVES and all(isinstance(p, Primitive) for p in iv.rules.PRIMITIVES)
    assert lax.exp_p in iv.rules.PRIMITIVES and "exp" not in iv.rules.PRIMITIVES
    # the interpreters look an equation's rule up by its primitive object, never by its name
    for path in (SRC / "lift.py", SRC / "taylor.py", SRC / "rules.py"):
        text = path.read_text()
        assert "entry(eqn.primitive.name)" not in text and "entry(name)" not in text, path
    with pytest.raises(TypeError, match="pass the Primitive object itself"):
        iv.rules.defexact("ivjax_test_no_such_primitive")


def test_the_two_interpreters_read_one_table():
    # every primitive the series interpreter treats as linear has an interval rule (the
    # linear rule is lift's rule applied to the coefficients), and every call primitive is
    # inlined by both
    for name, info in iv.rules.PRIMITIVES.items():
        if info.linear:
            assert info.interval is not None, name
        if info.call:
            assert info.interval is not None, name
    assert iv.rules.entry("sin").series is not None and iv.rules.entry("sin").hidden is not None
    with pytest.raises(TypeError, match="primitive names"):
        iv.rules.definterval(lambda eqn, invals: None)


def test_the_estimators_use_only_the_integrators_package_interface():
    # estimation reads the integrator's sets through ode's functions (initial_set,
    # output_interval, contract_set), never its private helpers or layouts
    tree = ast.parse((SRC / "estimation.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module == "ode":
            private = [a.name for a in node.names if a.name.startswith("_")]
            assert not private, f"estimation imports private names of ode: {private}"


def test_every_integration_method_has_a_set_with_its_step_and_contraction():
    from ivjax._src.ode import METHODS, SET_TYPES, IntegratorSet, contract_set

    assert set(METHODS) == set(SET_TYPES)
    box = iv.Interval(np.array([0.0, 1.0]), np.array([0.5, 2.0]))
    for method, cls in SET_TYPES.items():
        assert cls.method == method
        for part in ("step", "initial", "contraction"):  # each its own, none the abstract base's
            assert inspect.getattr_static(cls, part) is not inspect.getattr_static(IntegratorSet, part), (method, part)
        s = cls.initial(box)
        assert np.array_equal(s.hull().lo, box.lo) and np.array_equal(s.hull().hi, box.hi)
        # a frozen pytree: flattened and rebuilt as the same representation
        leaves, tree = jax.tree_util.tree_flatten(s)
        assert type(jax.tree_util.tree_unflatten(tree, leaves)) is cls
        with pytest.raises(AttributeError, match="frozen"):
            s.box = box
        met, gone = s.contract(iv.Interval(np.array([0.1, 1.0]), np.array([0.2, 1.5])))
        assert type(met) is cls and not bool(gone) and float(met.box.hi[0]) <= 0.2
    with pytest.raises(ValueError, match="no contraction for the set of method 'tripleton'"):
        contract_set("tripleton", ((), iv.Interval(0.0, 1.0)), iv.Interval(0.0, 1.0))
