"""Moore's rotation example (report §III.3.2, Fig. III.1): the wrapping effect.

x' = y, y' = -x from the box [-0.1, 0.1] x [0.9, 1.1] over one turn, with
the naive box method, the mean-value (direct) method and Lohner's method
(parallelepiped and QR). Writes out/wrapping_moore.png and .json.

    python examples/wrapping_moore.py [--out out]
"""

from __future__ import annotations

import json
import os

import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import output_dir
from matplotlib.patches import Rectangle  # noqa: E402

import ivjax as iv  # noqa: E402


def main():
    out = output_dir(__doc__)
    rot = lambda x: jnp.stack([x[1], -x[0]])  # noqa: E731
    x0 = iv.Interval(np.array([-0.1, 0.9]), np.array([0.1, 1.1]))
    n = 24
    t = np.linspace(0, 2 * np.pi, n + 1)
    methods = ["box", "mean_value", "parallelepiped", "qr"]
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.4))
    summary = {}
    true_w = 0.2 * (np.abs(np.cos(t)) + np.abs(np.sin(t)))
    for ax, m in zip(axes, methods):
        r = iv.integrate(rot, x0, t, method=m, order=8)
        lo, hi = np.asarray(r.boxes.lo), np.asarray(r.boxes.hi)
        for k in range(n + 1):
            ax.add_patch(Rectangle(lo[k], *(hi[k] - lo[k]), fill=False, lw=0.6, color=plt.cm.viridis(k / n)))
        th = np.linspace(0, 2 * np.pi, 200)
        ax.plot(np.sin(th), np.cos(th), "k:", lw=0.5)
        lim = max(1.3, float(np.max(np.abs(np.concatenate([lo, hi])))))
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        wf = hi[-1, 0] - lo[-1, 0]
        ax.set_title(f"{m}: width at 2π = {wf:.4g}")
        summary[m] = {"width_final": float(wf), "width_over_true_max": float(np.max((hi[:, 0] - lo[:, 0]) / true_w))}
        print(
            f"{m:15s} final width {wf:.6g} (true 0.2), max width/true hull over the turn "
            f"{summary[m]['width_over_true_max']:.4f}"
        )
    fig.suptitle("Moore's example x' = y, y' = -x, h = 2π/24: naive boxes wrap, Lohner does not")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "wrapping_moore.png"), dpi=110)
    with open(os.path.join(out, "wrapping_moore.json"), "w") as f:
        json.dump(summary, f, indent=2)


if __name__ == "__main__":
    main()
