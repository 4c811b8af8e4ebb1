"""Containment and tightness fuzzing of interval functions against exact oracles.

Used by ``tests/test_fuzz.py`` (normal suite, smaller counts) and by
``benchmarks/fuzz_full.py`` (>= 10^5 intervals per function).

Containment. For each random interval (or pair), sample points inside it
(both end points and interior points) and check that the true image of
every point lies in the computed enclosure. The truth is mpmath at 50
digits for elementary functions and exact rationals (``Fraction``) for
``+ - * /``. To keep 10^5 cases per function affordable, a point whose
float64 estimate (numpy / glibc, accurate to a few ulps) lies deep inside
the enclosure (more than 64 ulps from both bounds, relative to the larger
magnitude) is accepted on that estimate; every other point, and a random 2 %
of the deep ones, goes to the exact oracle. A failure can only hide behind
an estimate that is more than 60 ulps wrong, which glibc never is.

Where python-flint is installed (the ``test`` extra), a point goes to Arb's ball
arithmetic first: a ball that lies inside the enclosure proves the point contained
(about 30× cheaper than mpmath, which made mpmath the fuzz's main cost). A ball that does
not, such as one touching a bound, goes to mpmath, which alone reports failures. So the
verdicts are mpmath's whether or not python-flint is there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import mpmath
import numpy as np

import ivjax as iv

try:
    import flint
except ImportError:  # the oracle is mpmath alone: slower, the same verdicts
    flint = None

mpmath.mp.dps = 50
if flint is not None:
    flint.ctx.prec = 200
HALF_PI = np.pi / 2

MP = {
    "exp": mpmath.exp,
    "expm1": mpmath.expm1,
    "log": mpmath.log,
    "log1p": mpmath.log1p,
    "sqrt": mpmath.sqrt,
    "sin": mpmath.sin,
    "cos": mpmath.cos,
    "tan": mpmath.tan,
    "atan": mpmath.atan,
    "tanh": mpmath.tanh,
    "sinh": mpmath.sinh,
    "cosh": mpmath.cosh,
    "asin": mpmath.asin,
    "acos": mpmath.acos,
    "sqr": lambda x: x * x,
    "abs": abs,
}


def _mp_erfc(x):
    # mpmath overflows on erfc(1e300); beyond 30, erfc(x) <= erfc(30) < 3e-393, below every
    # positive double, so erfc(30) stands in with the same verdicts on double bounds
    # (lo <= v iff lo <= 0, v <= hi iff hi > 0)
    return mpmath.erfc(min(x, mpmath.mpf(30)))


def _mp_cbrt(x):
    return mpmath.cbrt(x) if x >= 0 else -mpmath.cbrt(-x)  # the real root (mpmath's is complex)


# the functions added later, fuzzed by tests/test_more_primitives.py (and benchmarks/fuzz_full.py
# through UNARY): oracles and estimates
MP_MORE = {
    "erf": mpmath.erf,
    "erfc": _mp_erfc,
    "cbrt": _mp_cbrt,
    "asinh": mpmath.asinh,
    "acosh": mpmath.acosh,
    "atanh": mpmath.atanh,
}
MP.update(MP_MORE)


def _arb_value(fname: str, x: float):
    """``fname(x)`` as an Arb ball (python-flint's ``arb`` has methods of the same names)."""
    a = flint.arb(x)
    if fname == "sqr":
        return a * a
    if fname == "abs":
        return abs(a)
    if fname == "cbrt":
        r = abs(a).root(3)
        return -r if x < 0 else r
    return getattr(a, fname)()


def arb_proves_inside(fname: str, x: float, lo: float, hi: float) -> bool:
    """Whether Arb's ball of ``fname(x)`` lies inside ``[lo, hi]`` (a proof: an Arb
    comparison is true only when it holds for every point of the balls). ``False`` means
    "not proved" (no python-flint, a ball touching a bound, a value outside the domain):
    the caller asks mpmath."""
    if flint is None:
        return False
    v = _arb_value(fname, x)
    if not v.is_finite():
        return False
    return bool((lo == -np.inf or flint.arb(lo) <= v) and (hi == np.inf or v <= flint.arb(hi)))


NP = {
    "exp": np.exp,
    "expm1": np.expm1,
    "log": np.log,
    "log1p": np.log1p,
    "sqrt": np.sqrt,
    "sin": np.sin,
    "cos": np.cos,
    "tan": np.tan,
    "atan": np.arctan,
    "tanh": np.tanh,
    "sinh": np.sinh,
    "cosh": np.cosh,
    "asin": np.arcsin,
    "acos": np.arccos,
    "sqr": np.square,
    "abs": np.abs,
}
# the unary functions fuzzed by tests/test_fuzz.py
UNARY_BASE = list(NP)
# numpy has no erf: the C library's, element by element (a few ulps, as the estimates need)
NP.update(
    {
        "erf": np.frompyfunc(math.erf, 1, 1),
        "erfc": np.frompyfunc(math.erfc, 1, 1),
        "cbrt": np.cbrt,
        "asinh": np.arcsinh,
        "acosh": np.arccosh,
        "atanh": np.arctanh,
    }
)
# every unary function fuzzed (benchmarks/fuzz_full.py)
UNARY = list(NP)
# domain of each function (closed), for samples
DOMAIN = {
    "log": (0.0, np.inf),
    "sqrt": (0.0, np.inf),
    "log1p": (-1.0, np.inf),
    "asin": (-1.0, 1.0),
    "acos": (-1.0, 1.0),
    "acosh": (1.0, np.inf),
    "atanh": (np.nextafter(-1.0, 0.0), np.nextafter(1.0, 0.0)),  # open: no value at ±1
}
PERIODIC = {"sin", "cos", "tan"}


def random_intervals(n: int, rng: np.random.Generator, fname: str = "") -> tuple[np.ndarray, np.ndarray]:
    """``n`` intervals over many scales (see module doc); ``lo <= hi``."""
    cats = 10
    per = n // cats + 1
    sign = lambda m: rng.choice([-1.0, 1.0], m)  # noqa: E731
    parts = []
    u = rng.uniform(-4, 4, (per, 2))
    parts.append(u)
    parts.append(sign(per)[:, None] * 10.0 ** rng.uniform(-300, 300, (per, 2)))
    parts.append(sign(per)[:, None] * 10.0 ** rng.uniform(-310, -290, (per, 2)))  # subnormal zone
    parts.append(sign(per)[:, None] * 10.0 ** rng.uniform(290, 308.2, (per, 2)))
    a = rng.uniform(-50, 50, per)
    inf_side = rng.choice([-np.inf, np.inf], per)
    parts.append(np.stack([a, inf_side], 1))
    p = np.concatenate(
        [rng.uniform(-10, 10, per // 2), sign(per - per // 2) * 10.0 ** rng.uniform(-20, 20, per - per // 2)]
    )
    parts.append(np.stack([p, p], 1))
    parts.append(np.stack([-(10.0 ** rng.uniform(-20, 3, per)), 10.0 ** rng.uniform(-20, 3, per)], 1))
    k = rng.integers(-2000, 2000, (per, 1)).astype(float)
    d = sign(2 * per).reshape(per, 2) * 10.0 ** rng.uniform(-17, -1, (per, 2))
    parts.append(k * HALF_PI + d)
    parts.append(1.0 + sign(2 * per).reshape(per, 2) * 10.0 ** rng.uniform(-16, -0.5, (per, 2)))
    parts.append(rng.uniform(-1, 1, (per, 2)) * rng.choice([1.0, 1.0 + 1e-12], (per, 1)))
    b = np.concatenate(parts)[:n]
    if fname in ("exp", "expm1", "sinh", "cosh", "tanh"):
        # exercise the overflow / underflow boundaries too
        m = n // 10
        b[:m] = rng.uniform(-760, 760, (m, 2))
    rng.shuffle(b)
    return np.minimum(b[:, 0], b[:, 1]), np.maximum(b[:, 0], b[:, 1])


def sample_points(lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator, inner: int = 3) -> np.ndarray:
    """``(n, inner + 2)`` doubles inside each interval: both ends and interior points."""
    n = lo.shape[0]
    t = rng.uniform(0, 1, (n, inner))
    flo = np.where(np.isfinite(lo), lo, np.where(np.isfinite(hi), hi - 1e3, -1e300))
    fhi = np.where(np.isfinite(hi), hi, np.where(np.isfinite(lo), lo + 1e3, 1e300))
    with np.errstate(over="ignore", invalid="ignore"):
        lin = flo[:, None] + t * (fhi[:, None] - flo[:, None])
        lin = np.where(np.isfinite(lin), lin, flo[:, None] * (1 - t) + fhi[:, None] * t)
    lin = np.clip(lin, flo[:, None], fhi[:, None])
    # a third of the interior samples log-uniformly in magnitude where the interval is wide
    pos = (flo > 0)[:, None] & (rng.uniform(size=(n, inner)) < 0.33)
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.exp(np.log(np.maximum(flo, 1e-300))[:, None] * (1 - t) + np.log(np.maximum(fhi, 1e-300))[:, None] * t)
    lin = np.where(pos & np.isfinite(lg), np.clip(lg, flo[:, None], fhi[:, None]), lin)
    return np.concatenate([lo[:, None], lin, hi[:, None]], axis=1)


@dataclass
class Report:
    name: str
    cases: int
    points: int
    exact_checks: int
    failures: list

    def __str__(self):
        return (
            f"{self.name}: {self.cases} intervals, {self.points} points, "
            f"{self.exact_checks} exact-oracle checks, {len(self.failures)} failures"
        )


def _near(est: np.ndarray, lo: np.ndarray, hi: np.ndarray, ulps: float = 64.0) -> np.ndarray:
    """Points whose estimate is not deep inside ``[lo, hi]`` (or not finite)."""
    with np.errstate(invalid="ignore", over="ignore"):
        scale = np.maximum(
            np.abs(est), np.maximum(np.abs(np.where(np.isfinite(lo), lo, 0)), np.abs(np.where(np.isfinite(hi), hi, 0)))
        )
        margin = ulps * np.spacing(np.maximum(scale, 1e-300)) + 1e-300
        deep = (est - lo > margin) & (hi - est > margin)
    return ~(deep & np.isfinite(est))


def check_unary(fname: str, n: int, seed: int = 0, inner: int = 3, impl=None) -> Report:
    """Containment of ``fname`` (``impl``: the implementation under test, default ``iv.<fname>``)."""
    rng = np.random.default_rng(seed)
    lo, hi = random_intervals(n, rng, fname)
    fn = impl or getattr(iv, fname)
    res = fn(iv.Interval(lo, hi))
    rlo, rhi = np.asarray(res.lo), np.asarray(res.hi)
    pts = sample_points(lo, hi, rng, inner)
    dom = DOMAIN.get(fname, (-np.inf, np.inf))
    valid = (pts >= dom[0]) & (pts <= dom[1])
    if fname in PERIODIC:
        valid &= np.isfinite(pts)
    if fname == "tan":  # tan is undefined at the (non-representable) poles: every double is fine
        pass
    with np.errstate(all="ignore"):
        est = np.asarray(NP[fname](pts), dtype=np.float64)
    near = _near(est, rlo[:, None], rhi[:, None]) | (rng.uniform(size=pts.shape) < 0.02)
    fails = []
    # an empty result must have no valid sample point
    empty = rlo > rhi
    bad_empty = empty[:, None] & valid
    for i, j in zip(*np.nonzero(bad_empty)):
        fails.append((fname, lo[i], hi[i], pts[i, j], "empty result"))
    todo = np.nonzero(near & valid & ~empty[:, None])
    f = MP[fname]
    for i, j in zip(*todo):
        x = float(pts[i, j])
        if arb_proves_inside(fname, x, float(rlo[i]), float(rhi[i])):
            continue
        v = f(mpmath.mpf(x))
        if isinstance(v, mpmath.mpc) or v != v:
            continue
        if not (mpmath.mpf(float(rlo[i])) <= v <= mpmath.mpf(float(rhi[i]))):
            fails.append((fname, lo[i], hi[i], x, (float(rlo[i]), float(rhi[i])), mpmath.nstr(v, 20)))
    return Report(fname, n, int(valid.sum()), len(todo[0]), fails)


_BIN = {
    "add": (lambda a, b: a + b, np.add),
    "sub": (lambda a, b: a - b, np.subtract),
    "mul": (lambda a, b: a * b, np.multiply),
    "div": (lambda a, b: a / b, np.divide),
}


def check_binary(op: str, n: int, seed: int = 0, inner: int = 2, impl=None, finite_operands: bool = False) -> Report:
    """Containment of ``a op b`` for sampled points of random interval pairs.

    ``impl``: the implementation under test (default the operator); ``finite_operands``:
    the bulk-kernel contract (finite operands only; a result with a non-finite bound is
    rejected by the caller, so only finite results are checked)."""
    rng = np.random.default_rng(seed)
    alo, ahi = random_intervals(n, rng)
    blo, bhi = random_intervals(n, rng)
    perm = rng.permutation(n)
    blo, bhi = blo[perm], bhi[perm]
    if finite_operands:
        keep = np.isfinite(alo) & np.isfinite(ahi) & np.isfinite(blo) & np.isfinite(bhi)
        alo, ahi, blo, bhi = alo[keep], ahi[keep], blo[keep], bhi[keep]
    impl = impl or _BIN[op][0]
    res = impl(iv.Interval(alo, ahi), iv.Interval(blo, bhi))
    rlo, rhi = np.asarray(res.lo), np.asarray(res.hi)
    checked = np.isfinite(rlo) & np.isfinite(rhi) if finite_operands else np.ones(rlo.shape, bool)
    pa = sample_points(alo, ahi, rng, inner)
    pb = sample_points(blo, bhi, rng, inner)[:, rng.permutation(inner + 2)]
    exact_f, np_f = _BIN[op]
    with np.errstate(all="ignore"):
        est = np_f(pa, pb)
    finite = np.isfinite(pa) & np.isfinite(pb)
    if op == "div":
        finite &= pb != 0
    near = _near(est, rlo[:, None], rhi[:, None]) | (rng.uniform(size=pa.shape) < 0.02)
    fails = []
    empty = rlo > rhi
    for i, _ in zip(*np.nonzero(empty[:, None] & finite)):
        fails.append((op, (alo[i], ahi[i]), (blo[i], bhi[i]), "empty result"))
    todo = np.nonzero(near & finite & ~empty[:, None] & checked[:, None])
    for i, j in zip(*todo):
        v = exact_f(Fraction(float(pa[i, j])), Fraction(float(pb[i, j])))
        lo_ok = rlo[i] == -np.inf or Fraction(float(rlo[i])) <= v
        hi_ok = rhi[i] == np.inf or v <= Fraction(float(rhi[i]))
        if not (lo_ok and hi_ok):
            fails.append((op, (alo[i], ahi[i]), (blo[i], bhi[i]), (pa[i, j], pb[i, j]), (rlo[i], rhi[i])))
    return Report(op, int(alo.size), int((finite & checked[:, None]).sum()), len(todo[0]), fails)


def check_pown(n_exp: int, n: int, seed: int = 0) -> Report:
    rng = np.random.default_rng(seed)
    lo, hi = random_intervals(n, rng)
    res = iv.pown(iv.Interval(lo, hi), n_exp)
    rlo, rhi = np.asarray(res.lo), np.asarray(res.hi)
    pts = sample_points(lo, hi, rng, 2)
    fails = []
    with np.errstate(all="ignore"):
        est = np.power(pts, float(n_exp))
    finite = np.isfinite(pts) & ((pts != 0) | (n_exp > 0))
    near = _near(est, rlo[:, None], rhi[:, None]) | (rng.uniform(size=pts.shape) < 0.02)
    todo = np.nonzero(near & finite)
    for i, j in zip(*todo):
        v = Fraction(float(pts[i, j])) ** n_exp
        lo_ok = rlo[i] == -np.inf or Fraction(float(rlo[i])) <= v
        hi_ok = rhi[i] == np.inf or v <= Fraction(float(rhi[i]))
        if not (lo_ok and hi_ok):
            fails.append(("pown", n_exp, lo[i], hi[i], pts[i, j], (rlo[i], rhi[i])))
    return Report(f"pown{n_exp}", n, int(finite.sum()), len(todo[0]), fails)


def check_pow(n: int, seed: int = 0) -> Report:
    rng = np.random.default_rng(seed)
    xl = 10.0 ** rng.uniform(-5, 5, (n, 2))
    xl[: n // 10, 0] = 0.0
    yl = rng.uniform(-20, 20, (n, 2))
    xlo, xhi = xl.min(1), xl.max(1)
    ylo, yhi = yl.min(1), yl.max(1)
    res = iv.pow(iv.Interval(xlo, xhi), iv.Interval(ylo, yhi))
    rlo, rhi = np.asarray(res.lo), np.asarray(res.hi)
    px = sample_points(xlo, xhi, rng, 2)
    py = sample_points(ylo, yhi, rng, 2)
    with np.errstate(all="ignore"):
        est = np.power(px, py)
    ok = (px > 0) | (py > 0)
    near = _near(est, rlo[:, None], rhi[:, None]) | (rng.uniform(size=px.shape) < 0.02)
    todo = np.nonzero(near & ok)
    fails = []
    for i, j in zip(*todo):
        v = mpmath.power(mpmath.mpf(float(px[i, j])), mpmath.mpf(float(py[i, j])))
        if not (mpmath.mpf(float(rlo[i])) <= v <= mpmath.mpf(float(rhi[i]))):
            fails.append(("pow", px[i, j], py[i, j], (rlo[i], rhi[i])))
    return Report("pow", n, int(ok.sum()), len(todo[0]), fails)


def check_atan2(n: int, seed: int = 0) -> Report:
    """``atan2([y], [x])`` on boxes in every quadrant, across the axes, at the origin, with
    a zero or infinite side; mpmath's ``atan2`` (``π`` on the negative x-axis) at sampled
    points, the origin left out (undefined; every box holding it gets ``[-π, π]``)."""
    rng = np.random.default_rng(seed)
    corners = rng.uniform(-4, 4, (n, 4)) * 10.0 ** rng.uniform(-3, 2, (n, 1))
    k = n // 8
    corners[:k, 0] = 0.0  # y touching zero
    corners[k : 2 * k, 1] = 0.0
    corners[2 * k : 3 * k, 2] = 0.0  # x touching zero
    corners[3 * k : 4 * k, :2] = 0.0  # y exactly zero
    ylo, yhi = corners[:, :2].min(1), corners[:, :2].max(1)
    xlo, xhi = corners[:, 2:].min(1), corners[:, 2:].max(1)
    xlo[4 * k : 4 * k + k // 2] = -np.inf
    yhi[4 * k + k // 2 : 5 * k] = np.inf
    res = iv.elementary.atan2(iv.Interval(ylo, yhi), iv.Interval(xlo, xhi))
    rlo, rhi = np.asarray(res.lo), np.asarray(res.hi)
    fin = lambda a: np.where(np.isfinite(a), a, np.sign(a) * 1e300)  # noqa: E731
    py = sample_points(fin(ylo), fin(yhi), rng, 3)
    px = sample_points(fin(xlo), fin(xhi), rng, 3)
    ok = (px != 0) | (py != 0)
    fails, checked = [], 0
    for i, j in zip(*np.nonzero(ok)):
        checked += 1
        v = mpmath.atan2(mpmath.mpf(float(py[i, j])), mpmath.mpf(float(px[i, j])))
        if not (mpmath.mpf(float(rlo[i])) <= v <= mpmath.mpf(float(rhi[i]))):
            fails.append(("atan2", py[i, j], px[i, j], (rlo[i], rhi[i])))
    return Report("atan2", n, int(ok.sum()), checked, fails)


# --- tightness -----------------------------------------------------------------------

MONOTONE_UP = {"exp", "expm1", "log", "log1p", "sqrt", "atan", "tanh", "sinh", "asin"}
MONOTONE_UP |= {"erf", "cbrt", "asinh", "acosh", "atanh"}


def _true_hull(fname: str, a: float, b: float):
    f = MP[fname]
    A, B = mpmath.mpf(a), mpmath.mpf(b)
    if fname in MONOTONE_UP:
        return f(A), f(B)
    if fname in ("acos", "erfc"):
        return f(B), f(A)
    if fname == "cosh":
        m = 0 if a <= 0 <= b else min(abs(a), abs(b))
        return f(mpmath.mpf(m)), f(max(abs(A), abs(B)))
    if fname in ("sin", "cos"):
        vals = [f(A), f(B)]
        shift = 0 if fname == "sin" else 1
        j0 = int(mpmath.ceil(A / (mpmath.pi / 2)))
        j1 = int(mpmath.floor(B / (mpmath.pi / 2)))
        for j in range(j0, min(j1, j0 + 8) + 1):
            vals.append(mpmath.mpf(1) if (j + shift) % 4 == 1 else mpmath.mpf(-1) if (j + shift) % 4 == 3 else f(A))
        return min(vals), max(vals)
    raise KeyError(fname)


def tightness_ulps(fname: str, n: int, seed: int = 1, batch: int | None = None, span=None) -> float:
    """Largest excess width, in ulps of the true bound, over well-conditioned intervals.

    ``batch``: evaluate the ``n`` intervals repeated to this many (elementwise, so the
    same bounds), the shape of an earlier call whose compiled program is then reused.
    ``span``: ``(a, b)``, the range of the end points (default: the function's own below)."""
    rng = np.random.default_rng(seed)
    ranges = {
        "exp": (-700, 700),
        "expm1": (-30, 30),
        "log": (1e-5, 1e5),
        "log1p": (-0.9, 1e5),
        "sqrt": (0, 1e6),
        "sin": (-100, 100),
        "cos": (-100, 100),
        "atan": (-1e3, 1e3),
        "tanh": (-20, 20),
        "sinh": (-700, 700),
        "cosh": (-700, 700),
        "asin": (-1, 1),
        "acos": (-1, 1),
        "erf": (-6.5, 6.5),
        "erfc": (-3, 26),
        "cbrt": (-1e6, 1e6),
        "asinh": (-1e3, 1e3),
        "acosh": (1, 1e3),
        "atanh": (-1, 1),
    }
    a, b = ranges[fname] if span is None else span
    x = rng.uniform(a, b, (n, 2))
    if fname in ("log", "sqrt", "log1p"):
        x = 10.0 ** rng.uniform(-5, 5, (n, 2)) + (a if fname == "log1p" else 0)
    lo, hi = x.min(1), x.max(1)
    size = n if batch is None else max(batch, n)
    res = getattr(iv, fname)(iv.Interval(np.resize(lo, size), np.resize(hi, size)))
    rlo, rhi = np.asarray(res.lo)[:n], np.asarray(res.hi)[:n]
    worst = 0.0
    for i in range(n):
        tl, th = _true_hull(fname, lo[i], hi[i])
        for t, r in ((tl, rlo[i]), (th, rhi[i])):
            ft = float(t)
            if ft == 0 or abs(ft) < 1e-12:  # near a zero the error is absolute, see docs
                continue
            worst = max(worst, float(abs(mpmath.mpf(float(r)) - t)) / float(np.spacing(abs(ft))))
    return worst
