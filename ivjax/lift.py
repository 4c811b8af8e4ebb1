"""Inclusion functions by interpreting a function's jaxpr on intervals (DESIGN §3):
:func:`lift` (natural extension) and :func:`centered` (mean-value form).

The module is callable: ``ivjax.lift(f)`` is :func:`lift`. A primitive without a rule
raises :class:`LiftError`; :func:`register` adds an interval rule for a new primitive
(see :mod:`ivjax.rules` for the other kinds of rule).
"""

from ._src.lift import *  # noqa: F403  (the public names: ivjax._src.lift.__all__)
from ._src.lift import __all__  # noqa: F401
