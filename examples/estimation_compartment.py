"""Parameter and state estimation on the two-compartment model (report chapter IV).

``python examples/estimation_compartment.py [--out out]`` writes
``compartment_parameters.png`` (the paving of the two rate constants, the true value
marked) and ``compartment_states.png`` (causal and non-causal state envelopes with the
rates known and the initial state only known to lie in a box), and prints both results.
"""

import numpy as np
from _common import output_dir

import ivjax as iv
from ivjax.models import compartment as cm
from ivjax.plot import plot_envelopes, plot_paving


def main():
    import matplotlib.pyplot as plt

    out = output_dir(__doc__.splitlines()[0])
    d = cm.simulate(n=6, t_end=6.0, noise=0.05, seed=3)
    x0 = iv.Interval(cm.X0_TRUE)
    p0 = iv.Interval(np.array([0.3, 0.05]), np.array([1.0, 0.4]))
    res = iv.estimate_parameters(cm.rhs, x0, p0, d["t"], d["y"], d["e"], 0.005, t0=0.0, keep_rejected=True)
    print(res)
    print("hull of the feasible parameters:", res.paving.hull(), "true:", cm.P_TRUE)
    ax = plot_paving(
        res.paving,
        (0, 1),
        labels=["p0 (transfer rate)", "p1 (elimination rate)"],
        title="Two-compartment model: feasible rate constants",
    )
    ax.plot(*cm.P_TRUE, "r*", ms=12, label="true")
    ax.figure.savefig(f"{out}/compartment_parameters.png", dpi=120)
    plt.close(ax.figure)

    x0_box = iv.Interval(cm.X0_TRUE - 0.1, cm.X0_TRUE + 0.1)
    est = iv.estimate_state(cm.rhs, x0_box, d["t"], d["y"], d["e"], p=cm.P_TRUE, t0=0.0, causal=False)
    print(est)
    print("initial state: prior", x0_box, "-> non-causal", est.boxes[0])
    axs = plot_envelopes(
        est.t,
        est.causal,
        label="causal",
        style="--",
        names=["x1", "x2"],
        truth=d["x_true"],
        measurements=d["y"],
        measurement_t=d["t"],
    )
    plot_envelopes(est.t, est.boxes, axs, label="non-causal")
    axs[0].legend(fontsize=7)
    axs[0].figure.tight_layout()
    axs[0].figure.savefig(f"{out}/compartment_states.png", dpi=120)
    print(f"wrote {out}/compartment_parameters.png and {out}/compartment_states.png")


if __name__ == "__main__":
    main()
