"""Test configuration: the ``slow`` marker is deselected by default (pyproject.toml);
shared helpers live in ``tests/helpers.py``."""

import os

# The command line and the demo turn on JAX's persistent compilation cache by default; the
# tests (in process and in the subprocesses they start) run without it, so a test run
# writes nothing to the home folder. test_cli checks the cache itself in a temporary folder.
os.environ.setdefault("IVJAX_NO_CACHE", "1")
