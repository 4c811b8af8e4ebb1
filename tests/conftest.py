"""Test configuration: the ``slow`` marker is deselected by default (pyproject.toml);
shared helpers live in ``tests/helpers.py``."""
