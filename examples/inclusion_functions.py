"""Inclusion functions compared (report §II.3, Fig. II.1 and Example II.5).

Kieffer's four forms of ``f(x) = x^2 + x`` evaluated on boxes of shrinking
width around a point, natural (``lift``) against centred (``centered``)
forms, and the minimal form ``(x + 1/2)^2 - 1/4``. Writes
``out/inclusion_functions.png`` and ``out/inclusion_functions.json``.

    python examples/inclusion_functions.py [--out out]
"""

from __future__ import annotations

import json
import os

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import output_dir

import ivjax as iv  # noqa: E402

FORMS = {
    "f1 = x(x+1)": lambda x: x * (x + 1),
    "f2 = x.x + x": lambda x: x * x + x,
    "f3 = x^2 + x": lambda x: x**2 + x,
    "f4 = (x+1/2)^2 - 1/4": lambda x: (x + 0.5) ** 2 - 0.25,
}


def main():
    out = output_dir(__doc__)
    summary = {"example_II_5": {}, "widths": {}}
    x = iv.Interval(-1.0, 1.0)
    for name, f in FORMS.items():
        r = iv.lift(f)(x)
        summary["example_II_5"][name] = [float(r.lo), float(r.hi)]
        print(f"[{name}]([-1, 1]) = [{float(r.lo):.17g}, {float(r.hi):.17g}]")
    c = -0.3
    widths = np.logspace(-6, 0, 25)
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for name, f in FORMS.items():
        nat, cen = [], []
        for w in widths:
            box = iv.Interval(np.array(c - w / 2), np.array(c + w / 2))
            nat.append(float(iv.width(iv.lift(f)(box))))
            cen.append(float(iv.width(iv.centered(f)(box))))
        summary["widths"][name] = {"natural": nat, "centered": cen}
        ax.loglog(widths, nat, label=f"natural {name}")
        if name.startswith("f1"):
            ax.loglog(widths, cen, "k--", label="centred (any form)")
    true_w = [abs((c + w / 2) ** 2 + (c + w / 2) - ((c - w / 2) ** 2 + (c - w / 2))) for w in widths]
    ax.loglog(widths, true_w, "k:", label="true image width")
    ax.set_xlabel("width of [x] (centre -0.3)")
    ax.set_ylabel("width of the enclosure")
    ax.set_title("Inclusion functions of x² + x (report Fig. II.1)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    png = os.path.join(out, "inclusion_functions.png")
    fig.savefig(png, dpi=120)
    summary["widths"]["box_widths"] = widths.tolist()
    with open(os.path.join(out, "inclusion_functions.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print("wrote", png)


if __name__ == "__main__":
    main()
