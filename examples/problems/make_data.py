"""Writes the measurement files of the example problems (seeded simulations, run once;
the CSV files are committed). ``python examples/problems/make_data.py``."""

import csv
import os

import numpy as np

from ivjax.models import compartment as cm
from ivjax.models import flight as fl
from ivjax.models._simulate import bounded_noise, rk4_trajectory

HERE = os.path.dirname(os.path.abspath(__file__))


def write(name, header, rows):
    with open(os.path.join(HERE, name), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for r in rows:
            w.writerow([repr(float(v)) for v in r])


d = cm.simulate(n=6, t_end=6.0, noise=0.05, seed=3)  # the data of tests/test_estimation.py
write("compartment.csv", ["t", "x1", "x2"], np.column_stack([d["t"], d["y"]]))

f = fl.simulate(seed=0)
write("flight.csv", ["t", "V", "alpha", "q", "theta", "dm"], np.column_stack([f["t"], f["y"], f["u"][:, 0]]))

# one state, two parameters: x' = -p0 x + p1, x(0) = 1, p = (0.5, 0.2); a quick case for sweeps
t = np.linspace(0.0, 4.0, 9)
x = rk4_trajectory(lambda z: -0.5 * z + 0.2, np.array([1.0]), t)
y = x[1:] + bounded_noise(x[1:].shape, -0.02, 0.02, 5)
write("decay.csv", ["t", "x"], np.column_stack([t[1:], y]))
