"""What the example scripts share: a headless matplotlib and the ``--out`` folder."""

from __future__ import annotations

import argparse
import os

import matplotlib

matplotlib.use("Agg")  # before any pyplot import: examples run without a screen


def output_dir(description: str) -> str:
    """Parse ``--out`` (default ``out``), create the folder and return it."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--out", default="out")
    out = ap.parse_args().out
    os.makedirs(out, exist_ok=True)
    return out
