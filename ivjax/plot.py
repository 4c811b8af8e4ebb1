"""Matplotlib figures: pavings (inner / boundary / outer), 2-D projections.

Colours follow the usual convention of set-membership tools: inner boxes
red-free green, boundary yellow, rejected (outer) light blue.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .paving import Paving

__all__ = ["plot_paving", "plot_envelopes"]

COLORS = {"inner": "#4caf50", "boundary": "#ffd54f", "rejected": "#90caf9"}


def _rects(ax, lo, hi, axes, color, label, edge):
    from matplotlib.collections import PolyCollection

    if lo is None or lo.shape[0] == 0:
        return
    i, j = axes
    x0, x1, y0, y1 = lo[:, i], hi[:, i], lo[:, j], hi[:, j]
    verts = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1), np.stack([x1, y1], 1), np.stack([x0, y1], 1)], 1)
    ax.add_collection(PolyCollection(verts, facecolors=color, edgecolors=edge, linewidths=0.2, label=label))


def plot_paving(
    paving: Paving,
    axes: Sequence[int] = (0, 1),
    ax=None,
    *,
    show_rejected: bool = True,
    edges: str | None = "k",
    title: str | None = None,
    labels: Sequence[str] | None = None,
):
    """Draw a paving (or its projection onto two ``axes``) and return the matplotlib axes.

    Boxes of a higher-dimensional paving are projected: projected inner
    boxes lie in the projected set, and inner + boundary cover it.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(5, 5))
    axes = tuple(axes) if paving.dim > 1 else (0, 0)
    edge = edges if paving.n_boxes < 20000 else "none"
    if show_rejected:
        _rects(ax, paving.rejected_lo, paving.rejected_hi, axes, COLORS["rejected"], "rejected", edge)
    _rects(ax, paving.boundary_lo, paving.boundary_hi, axes, COLORS["boundary"], "boundary", edge)
    _rects(ax, paving.inner_lo, paving.inner_hi, axes, COLORS["inner"], "inner", edge)
    i, j = axes
    ax.set_xlim(paving.prior_lo[i], paving.prior_hi[i])
    ax.set_ylim(paving.prior_lo[j], paving.prior_hi[j])
    names = labels or [f"x{i}", f"x{j}"]
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])
    ax.set_aspect("auto")
    if ax.get_legend_handles_labels()[0]:  # an empty paving has nothing to name
        ax.legend(loc="upper right", fontsize=7)
    if title:
        ax.set_title(title)
    return ax


def plot_envelopes(
    t,
    boxes,
    axs=None,
    *,
    label: str = "estimate",
    style: str = "-",
    color=None,
    names=None,
    truth=None,
    truth_t=None,
    measurements=None,
    measurement_t=None,
):
    """Lower and upper envelopes of a tube of boxes, one panel per component.

    Args:
        t: times ``(T,)``; boxes: :class:`~ivjax.interval.Interval` ``(T, n)`` (e.g.
            ``StateEstimate.boxes`` or ``.causal``).
        axs: ``n`` matplotlib axes to draw into (new figure if ``None``).
        truth, measurements: optional ``(T', n)`` arrays drawn as a black line and grey
            dots, at ``truth_t`` / ``measurement_t`` (default ``t``).

    Returns the axes (call again with them to overlay another estimator).
    """
    import matplotlib.pyplot as plt

    lo, hi = np.asarray(boxes.lo), np.asarray(boxes.hi)
    n = lo.shape[-1]
    if axs is None:
        cols = min(n, 2)
        _, grid = plt.subplots(
            (n + cols - 1) // cols,
            cols,
            figsize=(5.5 * cols, 3.5 * ((n + cols - 1) // cols)),
            squeeze=False,
            sharex=True,
        )
        axs = grid.ravel()[:n]
    for i, ax in enumerate(axs):
        if measurements is not None:
            ax.plot(
                t if measurement_t is None else measurement_t,
                np.asarray(measurements)[:, i],
                ".",
                ms=3,
                color="0.55",
                label="measurements",
            )
        if truth is not None:
            ax.plot(t if truth_t is None else truth_t, np.asarray(truth)[:, i], "k-", lw=1, label="true")
        line = ax.plot(t, lo[:, i], style, color=color, lw=1, label=f"{label} envelope")[0]
        ax.plot(t, hi[:, i], style, color=line.get_color(), lw=1)
        if names is not None:
            ax.set_title(names[i])
        ax.set_xlabel("t")
    return axs
