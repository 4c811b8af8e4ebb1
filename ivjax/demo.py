"""The main job: the report's chapter V, reproduced. Run ``python -m ivjax.demo``.

1. Simulate 1 s of longitudinal flight (h = 0.02 s, 3-2-1-1 elevator input) from a true
   state inside the initial box (V.5), measurements with uniform errors inside (V.3).
2. Causal (Alg. IV.1) and non-causal (Alg. IV.2, swept to the fixed point) state
   estimation with ``Czα̇ ∈ [1.7, 1.9]``: figure ``flight_states.png`` (the report's
   Fig. V.3: measurements, true trajectory, both estimators' envelopes for V, α, q, θ).
3. Parameter estimation: ``Czα̇`` alone (±30 % prior, initial state uncertain in
   ``X0``), then the four stability derivatives ``Czα̇, Czq, Cmα̇, Cmq`` jointly
   (±30 % priors): ``flight_parameters.png`` (2-D projections of the paving, true
   values marked) and the interval hull of each parameter.
4. ``summary.json``: widths over time, containment of the true state, hulls, timings.

All three estimations use one model function (the four derivatives as parameters,
the known ones as zero-width intervals), so they share one compiled kernel.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from .cli import _cache_arguments, use_compilation_cache


def _log(msg: str, t0: float) -> None:
    print(f"[{time.perf_counter() - t0:7.1f} s] {msg}", file=sys.stderr, flush=True)


def _state_figure(path, data, est):
    import matplotlib.pyplot as plt

    from .plot import plot_envelopes

    names = ["V (m/s)", "α (rad)", "q (rad/s)", "θ (rad)"]
    axs = plot_envelopes(
        est.t,
        est.causal,
        label="causal",
        style="--",
        color="tab:blue",
        names=names,
        truth=data["x_true"],
        truth_t=data["grid"],
        measurements=data["y"],
        measurement_t=data["t"],
    )
    plot_envelopes(est.t, est.boxes, axs, label="non-causal", color="tab:red")
    for i, ax in enumerate(axs):
        lo_all = np.nanmin(np.asarray(est.causal.lo)[1:, i])
        hi_all = np.nanmax(np.asarray(est.causal.hi)[1:, i])
        pad = 0.3 * (hi_all - lo_all)
        ax.set_ylim(min(lo_all, data["y"][:, i].min()) - pad, max(hi_all, data["y"][:, i].max()) + pad)
        ax.set_xlabel("t (s)")
    axs[0].legend(fontsize=7)
    fig = axs[0].figure
    fig.suptitle("Longitudinal flight (report Fig. V.3): guaranteed envelopes, Czα̇ ∈ [1.7, 1.9]")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _parameter_figure(path, res4, truth, names):
    import matplotlib.pyplot as plt

    from .plot import plot_paving

    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    fig, axs = plt.subplots(2, 3, figsize=(13, 8))
    for (i, j), ax in zip(pairs, axs.flat):
        plot_paving(res4.paving, (i, j), ax, show_rejected=False, edges=None, labels=[names[i], names[j]])
        ax.plot(truth[i], truth[j], "r*", ms=10, label="true")
    fig.suptitle("Four stability derivatives: 2-D projections of the paving (green inner, yellow boundary)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _hull_table(res, names, truth):
    h = res.paving.hull()
    lo, hi = np.asarray(h.lo), np.asarray(h.hi)
    rows = []
    for k, name in enumerate(names):
        rows.append(
            {
                "parameter": name,
                "true": float(truth[k]),
                "lo": float(lo[k]),
                "hi": float(hi[k]),
                "contains_true": bool(lo[k] <= truth[k] <= hi[k]),
            }
        )
    return rows


def run(
    out: str = "out/flight",
    *,
    seed: int = 0,
    eps1: float = 0.02,
    eps4: float = 1.0,
    max_boxes4: int = 20000,
    order: int = 8,
    figures: bool = True,
) -> dict:
    """Run the whole job and return the summary (also written to ``out/summary.json``)."""
    t0 = time.perf_counter()
    import ivjax as iv

    from .models import flight as fl

    os.makedirs(out, exist_ok=True)
    data = fl.simulate(seed=seed)
    _log(f"simulated {data['t'].size} measurements (seed {seed})", t0)
    truth = fl.STABILITY_TRUE
    p_state = iv.Interval(np.r_[np.asarray(fl.CZAD.lo), truth[1:]], np.r_[np.asarray(fl.CZAD.hi), truth[1:]])
    common = dict(u=data["u"], t0=data["t0"], order=order)

    _log("state estimation (compiles the flight kernel on first use)", t0)
    # in the parameter estimator's chunk: the two estimators share one compiled kernel
    est = iv.estimate_state(
        fl.rhs_stability,
        fl.X0,
        data["t"],
        data["y"],
        fl.ERROR,
        p=p_state,
        causal=False,
        chunk_size=iv.estimation.CHUNK_SIZE,
        **common,
    )
    _log(
        f"state estimation done: {est.sweeps} passes, first pass {est.first_pass_seconds:.1f} s, "
        f"total {est.seconds:.1f} s, status: {est.message()}",
        t0,
    )
    x = data["x_true"]
    summary = {
        "state": {
            "times": est.t.tolist(),
            "sweeps": est.sweeps,
            "shrink_per_pass": est.shrink,
            "seconds": est.seconds,
            "first_pass_seconds": est.first_pass_seconds,
        }
    }
    table = []
    for label, boxes in (("causal", est.causal), ("non_causal", est.boxes)):
        lo, hi = np.asarray(boxes.lo), np.asarray(boxes.hi)
        inside = (lo <= x) & (x <= hi)
        w = hi - lo
        summary["state"][label] = {
            "widths": w.tolist(),
            "true_state_inside_every_box": bool(inside.all()),
            "mean_width": w[1:].mean(0).tolist(),
            "final_width": w[-1].tolist(),
        }
        table.append((label, inside.all(), w[1:].mean(0), w[-1]))
    e_w = np.asarray(fl.ERROR.hi - fl.ERROR.lo)
    summary["state"]["measurement_box_width"] = e_w.tolist()
    print("\nstate estimation (widths; the measurement box is", np.array2string(e_w, precision=4), ")")
    print(
        f"{'estimator':12s} {'true inside':12s} "
        + " ".join(f"{'mean w ' + s:>12s}" for s in fl.STATE)
        + " "
        + " ".join(f"{'final w ' + s:>13s}" for s in fl.STATE)
    )
    for label, ok, mw, fw in table:
        print(
            f"{label:12s} {str(bool(ok)):12s} "
            + " ".join(f"{v:12.5f}" for v in mw)
            + " "
            + " ".join(f"{v:13.5f}" for v in fw)
        )
    if figures:
        _state_figure(os.path.join(out, "flight_states.png"), data, est)

    names = list(fl.STABILITY)
    prior4 = fl.stability_prior(0.3)
    p1 = iv.Interval(np.r_[np.asarray(prior4.lo)[0], truth[1:]], np.r_[np.asarray(prior4.hi)[0], truth[1:]])
    _log(f"estimating Czα̇ alone in {np.asarray(p1.lo)[0]:.3f}..{np.asarray(p1.hi)[0]:.3f}, eps {eps1}", t0)
    r1 = iv.estimate_parameters(
        fl.rhs_stability, fl.X0, p1, data["t"], data["y"], fl.ERROR, eps1, progress=True, **common
    )
    h1 = _hull_table(r1, names, truth)[0]
    _log(
        f"Czα̇ ∈ [{h1['lo']:.4f}, {h1['hi']:.4f}] (true {h1['true']}), {r1.boxes_evaluated} boxes, {r1.seconds:.1f} s",
        t0,
    )
    summary["czalphadot"] = {
        "eps": eps1,
        "hull": h1,
        "boxes": r1.boxes_evaluated,
        "seconds": r1.seconds,
        "inner_length": r1.paving.project([0]).inner_volume,
        "outer_length": r1.paving.project([0]).outer_volume,
        "box_steps": r1.paving.meta["box_steps"],
        "status": r1.status.code,
        "status_message": r1.status.message(),
    }

    _log(f"estimating {', '.join(names)} jointly from ±30 % priors, eps {eps4}", t0)
    r4 = iv.estimate_parameters(
        fl.rhs_stability,
        fl.X0,
        prior4,
        data["t"],
        data["y"],
        fl.ERROR,
        eps4,
        progress=True,
        max_boxes=max_boxes4,
        **common,
    )
    rows = _hull_table(r4, names, truth)
    vol0 = float(np.prod(np.asarray(prior4.hi - prior4.lo)))
    kept = r4.paving.outer_volume / vol0
    _log(
        f"four derivatives: {r4.boxes_evaluated} boxes, {r4.seconds:.1f} s, outer approximation keeps "
        f"{100 * kept:.1f} % of the prior",
        t0,
    )
    print("\nfour stability derivatives (hull of the outer approximation)")
    for r in rows:
        print(
            f"  {r['parameter']:11s} true {r['true']:8.3f}  in [{r['lo']:8.3f}, {r['hi']:8.3f}]"
            f"  {'contains the true value' if r['contains_true'] else 'DOES NOT contain the true value'}"
        )
    summary["four"] = {
        "eps": eps4,
        "hulls": rows,
        "boxes": r4.boxes_evaluated,
        "seconds": r4.seconds,
        "fraction_of_prior_kept": kept,
        "inner_fraction": r4.paving.inner_volume / vol0,
        "volume_error": r4.volume_error,
        "levels": r4.levels,
        "box_steps": r4.paving.meta["box_steps"],
        "true_in_paving": bool(r4.paving.contains(truth[None])[0] > 0),
        "status": r4.status.code,
        "status_message": r4.status.message(),
    }
    if figures:
        _parameter_figure(os.path.join(out, "flight_parameters.png"), r4, truth, names)
        r4.paving.save(os.path.join(out, "four_derivatives_paving.npz"))
    summary["seconds_total"] = time.perf_counter() - t0
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    _log(f"wrote {out}/summary.json" + (", flight_states.png, flight_parameters.png" if figures else ""), t0)
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ivjax.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/flight", help="output folder (default out/flight)")
    ap.add_argument("--seed", type=int, default=0, help="noise seed of the simulated measurements")
    ap.add_argument("--eps1", type=float, default=0.02, help="eps of the Czα̇ estimation")
    ap.add_argument("--eps4", type=float, default=1.0, help="eps of the four-parameter estimation")
    ap.add_argument("--order", type=int, default=8, help="Taylor order of the validated integrator")
    _cache_arguments(ap)
    args = ap.parse_args(argv)
    use_compilation_cache(args)
    import matplotlib

    matplotlib.use("Agg")
    summary = run(args.out, seed=args.seed, eps1=args.eps1, eps4=args.eps4, order=args.order)
    ok = (
        summary["state"]["causal"]["true_state_inside_every_box"]
        and summary["state"]["non_causal"]["true_state_inside_every_box"]
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
