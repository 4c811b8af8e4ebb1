"""XLA's operation semantics, which every proof in ivjax assumes, hold in ivjax's kernels.

jaxlib 0.10's XLA CPU hands reductions (with the elementwise operations around them) to
YNNPACK, whose max and min drop NaN operands at large batches; ivjax turns those fusions
off (``ivjax._src.cache``). These tests run in a fresh process whose JAX backend starts
*before* ``import ivjax``, the case where ivjax cannot set ``XLA_FLAGS`` and only the
options of its own kernels protect them, and in one where ivjax is imported first.
"""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

import ivjax as iv
from ivjax._src.cache import (
    CLASSIC_EMITTERS,
    SEMANTICS,
    SMALL_BATCH,
    VECTORS,
    _known,
    set_semantics_flag_before_jax_starts,
)

_BACKEND_FIRST = r"""
import json, numpy as np, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
jax.devices()  # the backend starts here, before ivjax is imported
import ivjax as iv
from ivjax._src.cache import check_xla_semantics

a = np.zeros((4096, 8, 5)); a[0, 3, 2] = a[4095, 7, 4] = np.nan
b = np.ones_like(a)
def probe(a, b):
    sums = jnp.sum(jnp.maximum(a, b), axis=1), jnp.sum(jnp.minimum(a, b), axis=1)
    return (jnp.max(a, axis=1), jnp.min(a, axis=1)) + sums
def nan_kept(options):
    outs = jax.jit(probe).lower(a, b).compile(options)(a, b)
    return all(bool(np.isnan(np.asarray(o)[i, j])) for o in outs for i, j in ((0, 2), (4095, 4)))
out = {"plain_jit_keeps_nan": nan_kept(None), "ivjax_options_keep_nan": nan_kept(iv.compiler_options()),
       "ivjax_small_batch_options_keep_nan": nan_kept(iv.compiler_options(1))}
try:
    check_xla_semantics(())
    out["check_without_options"] = "passed"
except iv.IvjaxError as e:
    out["check_without_options"] = str(e)

# a library entry point: sivia's classifier for a chunk of 4096 boxes (a sum reduction in f)
from ivjax._src.sivia import _inclusion_kernel
def ring(x):
    return jnp.sum(x**2, keepdims=True)
boxes = iv.Interval(np.zeros((4096, 3)), np.ones((4096, 3)))
hlo = _inclusion_kernel(ring, "natural").lower(boxes, np.zeros(1), np.ones(1)).compile().as_text()
out["sivia_kernel_ynn_fusions"] = hlo.count("__ynn_fusion")
print(json.dumps(out))
"""

_IVJAX_FIRST = r"""
import json, os, numpy as np
import ivjax as iv, jax.numpy as jnp
a = np.zeros((4096, 8, 5)); a[0, 3, 2] = np.nan
print(json.dumps({"flags": os.environ.get("XLA_FLAGS", ""), "devices": len(iv._jax.devices()),
                  "eager_max_keeps_nan": bool(np.isnan(np.asarray(jnp.max(a, axis=1))[0, 2]))}))
"""


def _run(code: str, xla_flags: str | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "IVJAX_KEEP_XLA_FLAGS")}
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_compiler_options_always_carry_the_semantics_option():
    known = iv.compiler_options(SMALL_BATCH + 1) or {}
    # every option this XLA accepts is there (on this project's jaxlib 0.10, both)
    for options in (SEMANTICS, VECTORS):
        for k, v in options.items():
            assert (known.get(k) == v) == _known(k, v)
    assert iv.compiler_options(1) == {**known, **CLASSIC_EMITTERS}
    assert iv.compiler_options(None) == iv.compiler_options(SMALL_BATCH + 1)


def test_kernels_keep_nan_through_max_and_min_even_when_the_backend_started_first():
    r = _run(_BACKEND_FIRST)
    assert r["ivjax_options_keep_nan"] and r["ivjax_small_batch_options_keep_nan"]
    assert r["sivia_kernel_ynn_fusions"] == 0
    # XLA's own default drops NaN on jaxlib 0.10 (the defect); where it does, the
    # once-per-process check refuses kernels compiled without ivjax's options
    if not r["plain_jit_keeps_nan"]:
        assert "drops NaN" in r["check_without_options"]
    else:
        assert r["check_without_options"] == "passed"


def test_importing_ivjax_first_gives_every_program_of_the_process_the_semantics():
    # the flag is added to the user's own flags, which still apply
    r = _run(_IVJAX_FIRST, "--xla_force_host_platform_device_count=2")
    assert r["eager_max_keeps_nan"] and r["devices"] == 2
    assert r["flags"].split() == ["--xla_force_host_platform_device_count=2", "--xla_cpu_experimental_ynn_fusion_type="]


def test_the_flag_is_never_set_over_the_users_nor_for_an_unknown_jaxlib_nor_once_jax_runs(monkeypatch):
    import jaxlib
    from jax._src import xla_bridge

    monkeypatch.delenv("IVJAX_KEEP_XLA_FLAGS", raising=False)
    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: False)
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_experimental_ynn_fusion_type=")
    assert not set_semantics_flag_before_jax_starts()  # a setting of the user's own
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_experimental_ynn_fusion_type="
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    for version in ("0.8.3", "0.12.0", "1.0.0"):  # outside the versions known to take it
        monkeypatch.setattr(jaxlib, "__version__", version)
        assert not set_semantics_flag_before_jax_starts()
        assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/x"
    monkeypatch.setattr(jaxlib, "__version__", "0.10.2")
    monkeypatch.setenv("IVJAX_KEEP_XLA_FLAGS", "1")  # the opt-out
    assert not set_semantics_flag_before_jax_starts()
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/x"
    monkeypatch.delenv("IVJAX_KEEP_XLA_FLAGS")
    assert set_semantics_flag_before_jax_starts()
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/x --xla_cpu_experimental_ynn_fusion_type="
    monkeypatch.setenv("XLA_FLAGS", "--xla_dump_to=/tmp/x")
    monkeypatch.setattr(xla_bridge, "backends_are_initialized", lambda: True)  # too late
    assert not set_semantics_flag_before_jax_starts()
    assert os.environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/x"


def _kinked(x):
    """One state (n = 1): a jump (``where``), kinks (``abs``), steps (``floor``, ``sign``), a
    product that overflows for ``x > 0.5`` and a ``0 * x`` that is ``0 * inf`` on an
    unbounded box, all through reductions (``sum``, ``max``) over an axis of length 3."""
    terms = jnp.stack(
        [jnp.where(x[0] > 0.5, x[0] * 1e308 * 4.0, jnp.abs(x[0] - 1.0)), jnp.floor(x[0]) * jnp.sign(x[0]), 0.0 * x[0]]
    )
    return jnp.stack([jnp.sum(terms), jnp.max(terms)])


def _kinked_points(p):
    with np.errstate(over="ignore", invalid="ignore"):
        terms = np.stack([np.where(p > 0.5, p * 1e308 * 4.0, np.abs(p - 1.0)), np.floor(p) * np.sign(p), 0.0 * p])
    return np.stack([terms.sum(0), terms.max(0)], -1)


def test_large_batch_kernels_enclose_a_kinked_overflowing_one_state_function_under_jit():
    # 4096 traced boxes in one kernel compiled with ivjax's options (the batch at which
    # XLA's YNNPACK fusions dropped NaN; the NaN checks themselves are the tests above: this
    # one checks the enclosures there); boxes straddle the jump, the kinks and the steps
    rng = np.random.default_rng(7)
    c = rng.uniform(-2.0, 2.0, 4096)
    c[:8] = [0.5, 0.0, 1.0, -1.0, 0.49, 0.51, 2.0, -2.0]
    w = rng.uniform(0.0, 0.05, 4096)
    lo, hi = (c - w)[:, None], (c + w)[:, None]
    lo[-1], hi[-1] = 0.0, np.inf  # an unbounded box: 0 * inf inside
    for kw in ({}, {"bulk": True}):
        F = iv.lift(_kinked, **kw)
        run = jax.jit(
            jax.vmap(lambda a, b: (lambda r: (r.lo, r.hi))(F(iv.Interval._raw(a, b)))),
            compiler_options=iv.compiler_options(),
        )
        rlo, rhi = map(np.asarray, run(jnp.asarray(lo), jnp.asarray(hi)))
        assert not np.isnan(rlo).any() and not np.isnan(rhi).any(), kw
        assert np.all(rlo <= rhi), kw
        # every box contains f at its ends and midpoint (the float value, whose rounding
        # is far inside an ulp-widened enclosure: a tolerance of 1e-12 relative)
        for p in (lo[:-1, 0], hi[:-1, 0], c[:-1]):
            v = _kinked_points(p)
            tol = 1e-12 * np.where(np.isfinite(v), np.abs(v), 0.0)
            assert np.all(rlo[:-1] <= v + tol) and np.all(v - tol <= rhi[:-1]), kw
        assert rlo[-1, 0] <= 0.0 and rhi[-1, 0] == np.inf, kw  # [0, inf]: the sum is unbounded above
