"""Pavings: unions of boxes that approximate a set from inside and outside.

A :class:`Paving` from SIVIA holds the *inner* boxes (proved inside the set),
the *boundary* boxes (undecided, narrower than ε) and optionally the
*rejected* boxes (proved outside). With ``S`` the exact set,

    ∪ inner  ⊆  S ∩ X0  ⊆  ∪ inner ∪ ∪ boundary  (the outer approximation).

Boxes are numpy arrays ``(k, n)`` of lower and upper bounds. Volumes are
float sums of float products (not enclosures): for reporting and for the
volume-conservation check of SIVIA.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .interval import Interval

__all__ = ["Paving", "box_volumes"]


def box_volumes(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.prod(hi - lo, axis=-1) if lo.size else np.zeros(lo.shape[:1])


_FORMAT = "ivjax-paving-1"


def _hits(lo: np.ndarray, hi: np.ndarray, pts: np.ndarray, budget: int = 1 << 22) -> np.ndarray:
    """Which points lie in at least one of the boxes ``[lo, hi]`` (closed)."""
    hit = np.zeros(pts.shape[0], bool)
    if lo.shape[0] == 0 or pts.shape[0] == 0:
        return hit
    order = np.argsort(lo[:, 0], kind="stable")
    lo, hi = lo[order], hi[order]
    reach = np.maximum.accumulate(hi[:, 0])  # the largest first-axis upper bound among boxes 0..i
    # boxes that can contain p: lo0 <= p0 (a prefix), and among those only the ones whose
    # hi0 >= p0; reach is monotone, so these lie in a window [first, last)
    by_x = np.argsort(pts[:, 0], kind="stable")  # nearby points share nearby windows
    pts = pts[by_x]
    last = np.searchsorted(lo[:, 0], pts[:, 0], side="right")
    first = np.searchsorted(reach, pts[:, 0], side="left")
    sorted_hit = np.zeros(pts.shape[0], bool)
    start = 0
    while start < pts.shape[0]:  # groups of consecutive points within the comparison budget
        span = np.maximum.accumulate(last[start:]) - first[start]  # window of points start..i
        size = span * np.arange(1, span.size + 1)
        stop = start + max(1, int(np.searchsorted(size, budget // lo.shape[1], side="right")))
        a, b = int(first[start:stop].min()), int(last[start:stop].max())
        if b > a:
            p = pts[start:stop, None, :]
            inside = np.all((lo[None, a:b] <= p) & (p <= hi[None, a:b]), axis=-1)
            sorted_hit[start:stop] = np.any(inside, axis=1)
        start = stop
    hit[by_x] = sorted_hit
    return hit


@dataclass
class Paving:
    """Inner / boundary (/ rejected) boxes of a set inside a prior box ``X0``.

    Attributes:
        inner_lo, inner_hi: ``(k_in, n)`` boxes proved inside.
        boundary_lo, boundary_hi: ``(k_b, n)`` undecided boxes.
        prior_lo, prior_hi: ``(n,)`` the prior box ``X0``.
        rejected_lo, rejected_hi: ``(k_out, n)`` boxes proved outside, if kept.
    """

    inner_lo: np.ndarray
    inner_hi: np.ndarray
    boundary_lo: np.ndarray
    boundary_hi: np.ndarray
    prior_lo: np.ndarray
    prior_hi: np.ndarray
    rejected_lo: np.ndarray | None = None
    rejected_hi: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def dim(self) -> int:
        return int(self.prior_lo.shape[-1])

    @property
    def n_inner(self) -> int:
        return int(self.inner_lo.shape[0])

    @property
    def n_boundary(self) -> int:
        return int(self.boundary_lo.shape[0])

    @property
    def n_boxes(self) -> int:
        return self.n_inner + self.n_boundary

    @property
    def inner(self) -> Interval:
        return Interval(self.inner_lo, self.inner_hi)

    @property
    def boundary(self) -> Interval:
        return Interval(self.boundary_lo, self.boundary_hi)

    @property
    def inner_volume(self) -> float:
        """Volume of the inner approximation (a lower estimate of the set's volume)."""
        return math.fsum(box_volumes(self.inner_lo, self.inner_hi))

    @property
    def boundary_volume(self) -> float:
        return math.fsum(box_volumes(self.boundary_lo, self.boundary_hi))

    @property
    def outer_volume(self) -> float:
        """Volume of inner + boundary (an upper estimate of the set's volume)."""
        return self.inner_volume + self.boundary_volume

    def is_empty(self) -> bool:
        """True when the outer approximation is empty: the set is proved empty."""
        return self.n_boxes == 0

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Classify points ``(p, n)``: 1 in an inner box, 2 only in a boundary box, 0 outside both.

        A point classed 0 that lies in ``X0`` is proved outside the set. The boxes are
        sorted by their lower bound on the first axis, so each point is compared only with
        the boxes whose first side can reach it (fast on regular pavings, where sides are
        small; the same answer as comparing with every box).
        """
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if pts.ndim != 2 or pts.shape[1] != self.dim:
            raise ValueError(f"Paving.contains: points must have shape (p, {self.dim}); got {np.shape(points)}")
        out = np.zeros(pts.shape[0], dtype=np.int8)
        for code, lo, hi in ((2, self.boundary_lo, self.boundary_hi), (1, self.inner_lo, self.inner_hi)):
            out[_hits(lo, hi, pts)] = code
        return out

    def hull(self) -> Interval:
        """Smallest box containing the outer approximation (empty if there is none)."""
        lo = np.concatenate([self.inner_lo, self.boundary_lo])
        hi = np.concatenate([self.inner_hi, self.boundary_hi])
        if lo.shape[0] == 0:
            return Interval(np.full(self.dim, np.inf), np.full(self.dim, -np.inf))
        return Interval(lo.min(0), hi.max(0))

    def project(self, axes: Sequence[int]) -> Paving:
        """Projection onto ``axes``: projected inner boxes lie in the projected set,
        projected inner + boundary boxes cover it. Boxes may overlap."""
        ax = list(axes)

        def p(a):
            return None if a is None else a[:, ax]

        return Paving(
            p(self.inner_lo),
            p(self.inner_hi),
            p(self.boundary_lo),
            p(self.boundary_hi),
            self.prior_lo[ax],
            self.prior_hi[ax],
            p(self.rejected_lo),
            p(self.rejected_hi),
            dict(self.meta, projected_axes=ax),
        )

    def union(self, other: Paving) -> Paving:
        """Union of two pavings of the same dimension (prior: the hull of both priors)."""
        if other.dim != self.dim:
            raise ValueError(f"cannot unite pavings of dimensions {self.dim} and {other.dim}")

        def cat(a, b):
            if a is None or b is None:
                return None
            return np.concatenate([a, b])

        return Paving(
            cat(self.inner_lo, other.inner_lo),
            cat(self.inner_hi, other.inner_hi),
            cat(self.boundary_lo, other.boundary_lo),
            cat(self.boundary_hi, other.boundary_hi),
            np.minimum(self.prior_lo, other.prior_lo),
            np.maximum(self.prior_hi, other.prior_hi),
            cat(self.rejected_lo, other.rejected_lo),
            cat(self.rejected_hi, other.rejected_hi),
        )

    def save(self, path: str) -> None:
        """Write the paving to ``path`` (numpy ``.npz``, no pickles; the suffix is added if
        missing, as numpy does). ``meta`` is kept when it is JSON-serialisable (other
        entries, e.g. a joint paving, are dropped with their names listed in the file)."""
        import json

        arrays = {
            k: np.asarray(getattr(self, k), dtype=np.float64)
            for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi", "prior_lo", "prior_hi")
        }
        if self.rejected_lo is not None:
            arrays["rejected_lo"] = np.asarray(self.rejected_lo, dtype=np.float64)
            arrays["rejected_hi"] = np.asarray(self.rejected_hi, dtype=np.float64)
        meta, dropped = {}, []
        for k, v in self.meta.items():
            try:
                json.dumps(v)
                meta[k] = v
            except TypeError:
                dropped.append(k)
        meta["_dropped"] = dropped
        arrays["format"] = np.array(_FORMAT)
        arrays["meta_json"] = np.array(json.dumps(meta))
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: str) -> Paving:
        """Read a paving written by :meth:`save` (``path`` with or without ``.npz``)."""
        import json
        import os
        import zipfile

        if not os.path.exists(path) and os.path.exists(path + ".npz"):
            path = path + ".npz"
        try:
            d = np.load(path, allow_pickle=False)
        except (zipfile.BadZipFile, ValueError, OSError) as exc:
            raise ValueError(
                f"Paving.load: {path!r} is not a paving file written by Paving.save "
                f"(not a readable .npz archive: {type(exc).__name__})"
            ) from None
        with d:
            if "format" not in d or str(d["format"]) != _FORMAT:
                raise ValueError(f"Paving.load: {path!r} is not a paving file of format {_FORMAT!r}")
            rej = (d["rejected_lo"], d["rejected_hi"]) if "rejected_lo" in d else (None, None)
            meta = json.loads(str(d["meta_json"]))
            meta.pop("_dropped", None)
            return cls(
                d["inner_lo"],
                d["inner_hi"],
                d["boundary_lo"],
                d["boundary_hi"],
                d["prior_lo"],
                d["prior_hi"],
                *rej,
                meta=meta,
            )

    def __repr__(self):
        return (
            f"Paving(dim={self.dim}, inner={self.n_inner} boxes / vol {self.inner_volume:.6g}, "
            f"boundary={self.n_boundary} boxes / vol {self.boundary_volume:.6g})"
        )
