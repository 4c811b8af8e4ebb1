"""SIVIA on the annulus and on the IBEX exponential-model estimation problem.

Writes out/sivia_annulus.png, out/sivia_contracted.png (plain and contracting SIVIA side
by side: ``contract=True`` separates each box before classifying it, docs/sivia_contracted.png
in the README) and out/sivia_expmodel.png.

    python examples/sivia_annulus.py [--out out]
"""

from __future__ import annotations

import os

import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import output_dir

import ivjax as iv  # noqa: E402
from ivjax.plot import plot_paving  # noqa: E402


def main():
    out = output_dir(__doc__)
    X0 = iv.Interval(np.array([-3.0, -3.0]), np.array([3.0, 3.0]))
    res = iv.sivia(
        lambda x: x[0] ** 2 + x[1] ** 2, X0, iv.Interval(np.array([1.0]), np.array([2.0])), 0.05, keep_rejected=True
    )
    print(res)
    ax = plot_paving(
        res.paving,
        title=f"{{1 <= x0² + x1² <= 2}}, eps = 0.05\ninner {res.paving.inner_volume:.4f} "
        f"< π < outer {res.paving.outer_volume:.4f}",
    )
    ax.figure.savefig(os.path.join(out, "sivia_annulus.png"), dpi=120)
    fig, axs = plt.subplots(1, 2, figsize=(10, 5))
    for ax, contract in zip(axs, (False, True)):
        r = iv.sivia(
            lambda x: x[0] ** 2 + x[1] ** 2, X0, iv.Interval(1.0, 2.0), 0.1, keep_rejected=True, contract=contract
        )
        plot_paving(
            r.paving,
            ax=ax,
            title=f"{'contract=True' if contract else 'plain'}, eps = 0.1: {r.boxes_evaluated} boxes evaluated\n"
            f"inner {r.paving.inner_volume:.3f}, boundary {r.paving.boundary_volume:.3f}",
        )
    fig.tight_layout()
    fig.savefig(os.path.join(out, "sivia_contracted.png"), dpi=100)
    t = jnp.arange(1.0, 11.0)
    y = iv.Interval(
        np.array([4.5, 0.67, -1, -1.7, -1.9, -1.8, -1.6, -1.4, -1.2, -1]),
        np.array([7.5, 4.6, 2.8, 1.7, 0.93, 0.5, 0.24, 0.09, 0.0089, -0.031]),
    )
    res = iv.sivia(
        lambda p: 20.0 * jnp.exp(-p[0] * t) - 8.0 * jnp.exp(-p[1] * t),
        iv.Interval(np.zeros(2), np.ones(2)),
        y,
        0.002,
        keep_rejected=True,
    )
    print(res)
    ax = plot_paving(res.paving, labels=["p1", "p2"], title="y = 20 exp(-p1 t) - 8 exp(-p2 t): feasible parameters")
    ax.plot([0.5], [0.25], "r+", ms=12)
    ax.figure.savefig(os.path.join(out, "sivia_expmodel.png"), dpi=120)
    plt.close("all")


if __name__ == "__main__":
    main()
