"""Models shipped with ivjax, one module per model (module-level right-hand sides, so
compiled kernels are reused between calls).

- :mod:`ivjax.models.flight`: the longitudinal flight model of the report's chapter V;
- :mod:`ivjax.models.compartment`: a two-compartment model (two states, two or three
  parameters) for fast examples and tests.
"""

from . import compartment, flight

__all__ = ["flight", "compartment"]
