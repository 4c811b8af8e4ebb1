"""The primitive table shared by ``lift`` (interval rules) and the Taylor interpreter
(series rules): the public way to teach ivjax a new primitive.

The table is keyed by :class:`jax.extend.core.Primitive` objects, and an equation finds its
rule through its ``eqn.primitive`` object, never its name (a primitive of your own named
``exp`` does not get the exponential's rule). Register a rule for the primitive object.
Example: an interval rule for a primitive ``my_clip01_p`` that clips to ``[0, 1]`` (monotone,
so it maps the bounds)::

    import ivjax as iv
    from jax.extend.core import Primitive

    my_clip01_p = Primitive("my_clip01")

    @iv.rules.definterval(my_clip01_p)
    def _clip01(eqn, invals):
        x = iv.as_interval(invals[0])
        return [iv.Interval(jnp.clip(x.lo, 0, 1), jnp.clip(x.hi, 0, 1))]

A string is accepted only as the name of a primitive that JAX itself exports (``"sin"``
stands for ``lax.sin_p``), resolved to that object once, when the rule is registered; any
other string is refused with a ``TypeError`` asking for the Primitive object.

A rule must return, for every output, a value that encloses the primitive's result at
every point of the input intervals, rounding included. ``defjump`` marks a primitive
whose output can jump (``centered`` then falls back to the natural form), ``defexact``
one that is exact on points, ``deflinear`` one that the Taylor interpreter may apply to
the series coefficients one order at a time. ``defseries`` rules use the series
interpreter's internal context (see ``ivjax/_src/taylor.py``) and are for advanced use.
"""

from ._src.rules import *  # noqa: F403  (the public names: ivjax._src.rules.__all__)
from ._src.rules import __all__  # noqa: F401
