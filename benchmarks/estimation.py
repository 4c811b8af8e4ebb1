"""Estimation benchmarks: what users call (``estimate_state``, ``estimate_parameters``).

- flight model, causal and non-causal state estimation: first call (compilation
  included) and warm call, so compilation is reported separately;
- flight model, Czα̇ alone (state box uncertain) and the four stability derivatives
  (±30 % priors): boxes, box-steps/s, frontier per level, and the split between
  compilation, kernel time and host bookkeeping;
- two-compartment model with three parameters;
- the batched frontier against the report's one-box-at-a-time stack algorithm
  (Alg. IV.3 as corrected: depth-first, one box per kernel call, compiled for one box)
  on the same problem and eps, in the same run, with a check that both pavings agree
  (both without domain reduction);
- domain reduction (``estimate_parameters(domain_reduction=...)``) on and off, warm calls
  in the same run: the two-compartment model with three parameters and only x2 measured
  (15 times, errors ±5e-3, prior [0.01, 1]^3);
- the corrections for a general ``g`` (``correction="sivia" | "contractor" | "both"``): the
  flight model's non-causal state estimation measuring airspeed, vertical speed
  ``V sin(θ - α)``, pitch rate and pitch angle; the rotation with a ``g`` that holds a state
  three times; the compartment model's parameter estimation with x2 measured.

Writes ``benchmarks/results/estimation.json``. ``--quick`` runs only the stack comparison
and the domain reduction at one eps (the flight kernel alone takes 90 s to compile).
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import numpy as np

import ivjax as iv
from ivjax._src.estimation import (
    FilterSpec,
    _build_filter,
    _concrete_problem,
    _Filter,
    _filter_kernels,
    _ParameterTest,
    _problem,
)
from ivjax.models import compartment as cm
from ivjax.models import flight as fl
from ivjax.ode import IntegratorConfig
from ivjax.sivia import INNER, REJECTED

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from _common import first_and_warm, write_json  # noqa: E402


def _parameter_case(name, f, x0, p0, data, e, eps, **kw):
    tic = time.perf_counter()
    r = iv.estimate_parameters(f, x0, p0, data["t"], data["y"], e, eps, t0=data["t0"], **kw)
    wall = time.perf_counter() - tic
    # a second identical call: no compilation, same result
    tic = time.perf_counter()
    r2 = iv.estimate_parameters(f, x0, p0, data["t"], data["y"], e, eps, t0=data["t0"], **kw)
    warm = time.perf_counter() - tic
    assert r2.paving.n_inner == r.paving.n_inner and r2.paving.n_boundary == r.paving.n_boundary
    # the same search without filling the first levels' padded chunks (lookahead=False)
    tic = time.perf_counter()
    r3 = iv.estimate_parameters(f, x0, p0, data["t"], data["y"], e, eps, t0=data["t0"], lookahead=False, **kw)
    plain = time.perf_counter() - tic
    same = all(
        np.array_equal(getattr(r3.paving, k), getattr(r2.paving, k))
        for k in ("inner_lo", "inner_hi", "boundary_lo", "boundary_hi")
    )
    vol0 = float(np.prod(np.asarray(p0.hi - p0.lo)[np.asarray(p0.hi - p0.lo) > 0]))
    steps = r2.paving.meta["box_steps"]
    kern = r2.paving.meta["kernel_seconds"]
    out = {
        "case": name,
        "eps": eps,
        "boxes": r.boxes_evaluated,
        "first_call_s": wall,
        "warm_call_s": warm,
        "warm_call_without_lookahead_s": plain,
        "lookahead_speedup": plain / warm,
        "lookahead_same_paving": bool(same),
        "classified_ahead": r2.paving.meta["lookahead"],
        "compile_s_estimate": wall - warm,
        "kernel_s": kern,
        "host_s": warm - kern,
        "box_steps": steps,
        "box_steps_per_s": steps / kern if kern > 0 else None,
        "frontier_per_level": [lv["frontier"] for lv in r.levels],
        "inner": r.paving.n_inner,
        "boundary": r.paving.n_boundary,
        "kept_fraction": (r.paving.project(np.nonzero(np.asarray(p0.hi - p0.lo) > 0)[0]).outer_volume / vol0),
    }
    print(
        f"{name:28s} eps {eps:<6g} boxes {out['boxes']:6d}  first {wall:7.1f} s  warm {warm:6.1f} s  "
        f"kernel {kern:6.1f} s  host {warm - kern:5.2f} s  {out['box_steps_per_s'] or 0:8.0f} box-steps/s  "
        f"keeps {100 * out['kept_fraction']:5.1f} %  (warm without lookahead {plain:6.1f} s, same paving: {same})",
        flush=True,
    )
    return out


def _stack_sivia(test, lo0, hi0, eps):
    """The report's algorithm: a stack of boxes, one classified per kernel call."""
    stack = [(lo0, hi0)]
    inner, boundary, evaluated = [], [], 0
    while stack:
        lo, hi = stack.pop()
        code = test(lo[None], hi[None])[0]
        evaluated += 1
        if code == INNER:
            inner.append((lo, hi))
        elif code != REJECTED:
            if np.max(hi - lo) <= eps:
                boundary.append((lo, hi))
            else:
                k = int(np.argmax(hi - lo))
                m = min(max(0.5 * lo[k] + 0.5 * hi[k], lo[k]), hi[k])
                l_hi, r_lo = hi.copy(), lo.copy()
                l_hi[k], r_lo[k] = m, m
                stack.append((r_lo, hi))
                stack.append((lo, l_hi))
    return inner, boundary, evaluated


def stack_comparison(eps):
    d = cm.simulate(n=6, t_end=6.0, noise=0.05, seed=3)
    x0 = iv.Interval(cm.X0_TRUE, cm.X0_TRUE)
    p0 = iv.Interval(np.array([0.3, 0.05]), np.array([1.0, 0.4]))
    plain = dict(t0=0.0, domain_reduction=False)  # the stack algorithm bisects only
    iv.estimate_parameters(cm.rhs, x0, p0, d["t"], d["y"], d["e"], eps, **plain)  # compile outside the timing
    tic = time.perf_counter()
    frontier = iv.estimate_parameters(cm.rhs, x0, p0, d["t"], d["y"], d["e"], eps, **plain)
    t_frontier = time.perf_counter() - tic
    prob = _problem(None, x0, d["t"], d["y"], d["e"], p0, None, 0.0, "b")
    single = _ParameterTest(
        _Filter(
            _filter_kernels(cm.rhs, IntegratorConfig(), FilterSpec(None, 2, "interval", False)),
            prob,
            (),
            1,
            10,
        ),
        prob.x0,
        2,
        False,
    )
    single(np.asarray(p0.lo)[None], np.asarray(p0.hi)[None])  # compile the one-box kernel outside the timing
    tic = time.perf_counter()
    inner, boundary, evaluated = _stack_sivia(single, np.asarray(p0.lo), np.asarray(p0.hi), eps)
    t_stack = time.perf_counter() - tic
    same = len(inner) == frontier.paving.n_inner and len(boundary) == frontier.paving.n_boundary
    out = {
        "eps": eps,
        "frontier_s": t_frontier,
        "stack_s": t_stack,
        "speedup": t_stack / t_frontier,
        "boxes_frontier": frontier.boxes_evaluated,
        "boxes_stack": evaluated,
        "same_paving_counts": same,
    }
    print(
        f"two-compartment eps {eps}: frontier {t_frontier:.2f} s ({frontier.boxes_evaluated} boxes), "
        f"stack {t_stack:.2f} s ({evaluated} boxes), {out['speedup']:.1f}x, same paving: {same}",
        flush=True,
    )
    return out


def reduction_cases(eps_list):
    """Domain reduction on and off, warm calls, on the three-parameter compartment model
    with only x2 measured."""
    d = cm.simulate(p=cm.P3_TRUE, n=15, t_end=15.0, noise=5e-3, seed=3)
    y, e = d["y"][:, 1:2], iv.Interval(np.array([-5e-3]), np.array([5e-3]))
    p0, x0 = iv.Interval(np.full(3, 0.01), np.full(3, 1.0)), iv.Interval(cm.X0_TRUE, cm.X0_TRUE)
    rows = []
    for eps in eps_list:
        for reduce in (False, True):
            kw = dict(g=_measures_x2, t0=0.0, domain_reduction=reduce)
            iv.estimate_parameters(cm.rhs3, x0, p0, d["t"], y, e, eps, **kw)  # compiled outside the timing
            tic = time.perf_counter()
            r = iv.estimate_parameters(cm.rhs3, x0, p0, d["t"], y, e, eps, **kw)
            wall = time.perf_counter() - tic
            pav = r.paving
            row = {
                "eps": eps,
                "domain_reduction": reduce,
                "warm_s": wall,
                "boxes": r.boxes_evaluated,
                "boundary_boxes": pav.n_boundary,
                "boundary_volume": pav.boundary_volume,
                "box_steps": pav.meta["box_steps"],
                "truth_kept": bool(pav.contains(cm.P3_TRUE[None])[0] > 0),
            }
            rows.append(row)
            print(
                f"compartment x2 only, eps {eps}, domain_reduction={reduce!s:5s}: {wall:6.2f} s warm, "
                f"{r.boxes_evaluated} boxes, boundary {pav.n_boundary} boxes / {pav.boundary_volume:.3e}, "
                f"truth kept: {row['truth_kept']}",
                flush=True,
            )
    return rows


def _boxes_near(prior: iv.Interval, truth, k: int, seed: int):
    """``k`` parameter boxes of 1 % of the prior's widths, centred within 2 % of the truth:
    boxes a search holds at its deep levels, consistent or boundary, so that every box runs
    to the last measurement in the estimator as it does in ``integrate_boxes``."""
    lo, hi = np.asarray(prior.lo), np.asarray(prior.hi)
    w = hi - lo
    c = np.asarray(truth) + np.random.default_rng(seed).uniform(-0.02, 0.02, (k, lo.size)) * w
    return c - 0.005 * w, c + 0.005 * w


def throughput_cases(batches):
    """Box-intervals per second of the estimators' filter kernel (``_Filter.run``: predict
    and correct every interval, the chunk the batch) against ``integrate_boxes`` (predict
    only) on the same model, the same parameter boxes and the same batch size, warm calls
    in one run (the issue's aim: within 2x)."""
    data = fl.simulate(seed=0)
    prior4 = fl.stability_prior(0.3)
    d3 = cm.simulate(p=cm.P3_TRUE, n=6, t_end=6.0, noise=0.05, seed=3)
    p3 = iv.Interval(np.array([0.3, 0.05, 0.0]), np.array([1.0, 0.4, 0.3]))
    cases = [
        ("compartment, 3 params", cm.rhs3, iv.Interval(cm.X0_TRUE, cm.X0_TRUE), p3, cm.P3_TRUE, d3, d3["e"], None),
        ("flight, 4 derivatives", fl.rhs_stability, fl.X0, prior4, fl.STABILITY_TRUE, data, fl.ERROR, data["u"]),
    ]
    rows = []
    for name, f, x0, prior, truth, d, e, u in cases:
        t = np.concatenate([[0.0], np.asarray(d["t"])])
        prob = _concrete_problem(None, x0, d["t"], d["y"], e, prior, u, 0.0, "benchmark", p_kind="interval")
        for B in batches:
            plo, phi = _boxes_near(prior, truth, B, seed=B)
            x0b = iv.Interval(np.repeat(np.asarray(x0.lo)[None], B, 0), np.repeat(np.asarray(x0.hi)[None], B, 0))
            pb = iv.Interval(plo, phi)
            run = lambda: iv.integrate_boxes(f, x0b, t, p=pb, u=u)  # noqa: E731
            r, first_int, warm_int = first_and_warm(lambda: jax.block_until_ready(run()))
            flt = _build_filter("benchmark", f, None, IntegratorConfig(), prob, (), 8, 1, B, 10, "both")
            zlo, zhi = np.concatenate([x0b.lo, plo], 1), np.concatenate([x0b.hi, phi], 1)
            tic = time.perf_counter()
            flt.run(zlo, zhi)
            first_flt = time.perf_counter() - tic
            flt.box_steps, flt.seconds = 0, 0.0
            out = flt.run(zlo, zhi)
            intervals = t.size - 1
            row = {
                "case": name,
                "batch": B,
                "integrate_boxes_box_intervals_per_s": B * intervals / warm_int,
                "integrate_boxes_first_s": first_int,
                "integrate_boxes_ok": float(np.mean(np.asarray(r.status) == iv.OK)),
                "filter_box_intervals_per_s": flt.box_steps / flt.seconds,
                "filter_first_s": first_flt,
                "filter_box_intervals": flt.box_steps,
                "filter_rejected": int(np.sum(out.rejected)),
            }
            row["ratio"] = row["integrate_boxes_box_intervals_per_s"] / row["filter_box_intervals_per_s"]
            rows.append(row)
            print(
                f"{name}, batch {B}: integrate_boxes {row['integrate_boxes_box_intervals_per_s']:9.0f} box-intervals/s "
                f"(first {first_int:5.1f} s), filter {row['filter_box_intervals_per_s']:9.0f} "
                f"(first {first_flt:5.1f} s, {flt.box_steps} box-intervals, {row['filter_rejected']} rejected): "
                f"ratio {row['ratio']:.2f}",
                flush=True,
            )
    return rows


def _measures_x2(x, p):
    return x[1:2]


def _flight_vertical_speed(x, p):  # airspeed, vertical speed V sin(θ - α), pitch rate, pitch angle
    import jax.numpy as jnp

    return jnp.stack([x[0], x[0] * jnp.sin(x[3] - x[1]), x[2], x[3]])


def _rotation(x):
    import jax.numpy as jnp

    return jnp.stack([x[1], -x[0]])


def _rotation_repeats(x):
    import jax.numpy as jnp

    return jnp.atleast_1d(x[0] * x[1] - x[0] ** 3 + 0.5 * x[1] * x[0] ** 2)


def correction_cases():
    """The three corrections of a general g on three problems: first call (compiling) and
    warm call, mean widths (states) or boxes and boundary (parameters), truth kept."""
    rows = []

    def state_row(name, f, x0, t, y, e, truth, **kw):
        for correction in iv.estimation.CORRECTIONS:
            est, first, warm = first_and_warm(lambda: iv.estimate_state(f, x0, t, y, e, correction=correction, **kw))
            lo, hi = np.asarray(est.boxes.lo), np.asarray(est.boxes.hi)
            row = {
                "problem": name,
                "correction": correction,
                "first_s": first,
                "warm_s": warm,
                "mean_widths": (hi - lo)[1:].mean(0).tolist(),
                "truth_kept": bool(np.all((lo <= truth) & (truth <= hi))),
            }
            rows.append(row)
            print(
                f"{name}, correction={correction:10s}: first {first:6.1f} s, warm {warm:6.3f} s, mean widths "
                f"{np.array2string(np.array(row['mean_widths']), precision=4)}, truth kept: {row['truth_kept']}",
                flush=True,
            )

    d = fl.simulate(seed=0)
    truth = d["x_true"]
    rng = np.random.default_rng(5)
    E = iv.Interval(np.array([-0.15, -0.1, -0.0105, -0.0105]), np.array([0.15, 0.1, 0.0105, 0.0105]))
    x = truth[1:]
    clean = np.stack([x[:, 0], x[:, 0] * np.sin(x[:, 3] - x[:, 1]), x[:, 2], x[:, 3]], 1)
    y = clean + rng.uniform(np.asarray(E.lo), np.asarray(E.hi), clean.shape)
    kw = dict(p=fl.CZAD, u=d["u"], t0=0.0, g=_flight_vertical_speed, causal=False)
    state_row("flight, V, V sin(θ-α), q, θ measured, non-causal", fl.rhs, fl.X0, d["t"], y, E, truth, **kw)

    t = np.linspace(0.1, 3.0, 30)
    grid = np.concatenate([[0.0], t])
    truth = np.stack([np.sin(grid), np.cos(grid)], 1)
    x = truth[1:]
    rng = np.random.default_rng(2)
    y = (x[:, 0] * x[:, 1] - x[:, 0] ** 3 + 0.5 * x[:, 1] * x[:, 0] ** 2 + rng.uniform(-0.01, 0.01, 30))[:, None]
    x0 = iv.Interval(np.array([-0.2, 0.8]), np.array([0.2, 1.2]))
    e = iv.Interval(np.full(1, -0.01), np.full(1, 0.01))
    kw = dict(t0=0.0, g=_rotation_repeats, method="box", order=4)
    state_row("rotation, x0 x1 - x0^3 + x1 x0^2 / 2 measured", _rotation, x0, t, y, e, truth, **kw)

    d = cm.simulate(p=cm.P3_TRUE, n=15, t_end=15.0, noise=5e-3, seed=3)
    y, e = d["y"][:, 1:2], iv.Interval(np.array([-5e-3]), np.array([5e-3]))
    p0, x0 = iv.Interval(np.full(3, 0.01), np.full(3, 1.0)), iv.Interval(cm.X0_TRUE, cm.X0_TRUE)
    for correction in iv.estimation.CORRECTIONS:
        kw = dict(g=_measures_x2, t0=0.0, correction=correction)
        r, first, warm = first_and_warm(lambda: iv.estimate_parameters(cm.rhs3, x0, p0, d["t"], y, e, 0.01, **kw))
        pav = r.paving
        row = {
            "problem": "compartment, x2 measured, eps 0.01",
            "correction": correction,
            "first_s": first,
            "warm_s": warm,
            "boxes": r.boxes_evaluated,
            "boundary_volume": pav.boundary_volume,
            "truth_kept": bool(pav.contains(cm.P3_TRUE[None])[0] > 0),
        }
        rows.append(row)
        print(
            f"{row['problem']}, correction={correction:10s}: first {first:6.1f} s, warm {warm:6.3f} s, "
            f"{r.boxes_evaluated} boxes, boundary {pav.boundary_volume:.3e}, truth kept: {row['truth_kept']}",
            flush=True,
        )
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--throughput", action="store_true", help="only the filter against integrate_boxes")
    args = ap.parse_args()
    if args.throughput:
        print("wrote", write_json("estimation_throughput", {"throughput": throughput_cases((64, 512, 4096))}))
        return
    res = {"state": [], "parameters": [], "stack": [], "domain_reduction": [], "corrections": [], "throughput": []}

    if not args.quick:
        flight_cases(res)
        d3 = cm.simulate(p=cm.P3_TRUE, n=6, t_end=6.0, noise=0.05, seed=3)
        p3 = iv.Interval(np.array([0.3, 0.05, 0.0]), np.array([1.0, 0.4, 0.3]))
        res["parameters"].append(
            _parameter_case(
                "two-compartment, 3 params", cm.rhs3, iv.Interval(cm.X0_TRUE, cm.X0_TRUE), p3, d3, d3["e"], 0.02
            )
        )
    for eps in (0.005,) if args.quick else (0.02, 0.005):
        res["stack"].append(stack_comparison(eps))
    res["domain_reduction"] = reduction_cases((0.01,) if args.quick else (0.01, 0.0025))
    if not args.quick:
        res["corrections"] = correction_cases()
        res["throughput"] = throughput_cases((64, 512, 4096))
    print("wrote", write_json("estimation", res))


def flight_cases(res):
    data = fl.simulate(seed=0)
    truth = fl.STABILITY_TRUE
    p_state = iv.Interval(np.r_[np.asarray(fl.CZAD.lo), truth[1:]], np.r_[np.asarray(fl.CZAD.hi), truth[1:]])
    for causal in (True, False):
        for call in ("first", "warm"):
            tic = time.perf_counter()
            est = iv.estimate_state(
                fl.rhs_stability, fl.X0, data["t"], data["y"], fl.ERROR, p=p_state, u=data["u"], t0=0.0, causal=causal
            )
            wall = time.perf_counter() - tic
            row = {
                "causal": causal,
                "call": call,
                "wall_s": wall,
                "sweeps": est.sweeps,
                "first_pass_s": est.first_pass_seconds,
                "mean_width": np.mean(np.asarray(est.boxes.hi - est.boxes.lo)[1:], 0).tolist(),
            }
            res["state"].append(row)
            print(
                f"flight state, causal={causal!s:5s} {call:5s} call: {wall:7.2f} s ({est.sweeps} passes, "
                f"first pass {est.first_pass_seconds:.2f} s)",
                flush=True,
            )

    prior4 = fl.stability_prior(0.3)
    p1 = iv.Interval(np.r_[np.asarray(prior4.lo)[0], truth[1:]], np.r_[np.asarray(prior4.hi)[0], truth[1:]])
    fdata = dict(data, t0=0.0)
    res["parameters"].append(
        _parameter_case("flight Czα̇ (x0 uncertain)", fl.rhs_stability, fl.X0, p1, fdata, fl.ERROR, 0.02, u=data["u"])
    )
    res["parameters"].append(
        _parameter_case("flight four derivatives", fl.rhs_stability, fl.X0, prior4, fdata, fl.ERROR, 1.0, u=data["u"])
    )


if __name__ == "__main__":
    main()
