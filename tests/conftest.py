"""Test configuration: the ``slow`` marker is deselected by default (pyproject.toml);
shared helpers live in ``tests/helpers.py``."""

import os
import shutil
import tempfile

# The command line and the demo turn on JAX's persistent compilation cache by default; the
# tests (in process and in the subprocesses they start) run without it, so a test run
# writes nothing to the home folder. test_cli checks the cache itself in a temporary folder.
os.environ.setdefault("IVJAX_NO_CACHE", "1")

# One compilation cache for the suite's own processes (pytest and its xdist workers), in a
# folder made for this run (empty on a fresh machine, as in CI) and removed at its end: a
# kernel that several test files compile (the same model and options give the same XLA
# program) is compiled once per run instead of once per worker. The folder is made by the
# first process (xdist's controller) and inherited by the workers through the environment.
_OWN = "IVJAX_SUITE_CACHE" not in os.environ
if _OWN:
    os.environ["IVJAX_SUITE_CACHE"] = tempfile.mkdtemp(prefix="ivjax-suite-xla-")


def pytest_configure(config):
    from ivjax._src.cache import enable_compilation_cache

    enable_compilation_cache(os.environ["IVJAX_SUITE_CACHE"])


def pytest_unconfigure(config):
    if _OWN:
        shutil.rmtree(os.environ.pop("IVJAX_SUITE_CACHE"), ignore_errors=True)
