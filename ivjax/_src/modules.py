"""Callable modules: a public module that is also the public function of its name."""

from __future__ import annotations

import types
from collections.abc import Callable


def make_callable(module: types.ModuleType, function: Callable) -> types.ModuleType:
    """Make ``module(...)`` call ``function(...)``; ``inspect.signature(module)`` and
    ``module.__wrapped__`` give the function. Returns the module (changed in place)."""

    class CallableModule(types.ModuleType):
        __doc__ = module.__doc__

        def __call__(self, *args, **kwargs):
            return function(*args, **kwargs)

    CallableModule.__name__ = f"{module.__name__.rsplit('.', 1)[-1]}_module"
    module.__class__ = CallableModule
    module.__wrapped__ = function
    return module
