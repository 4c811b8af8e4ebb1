"""Callable modules: a public module that is also the public function of its name."""

from __future__ import annotations

import inspect
import types
from collections.abc import Callable


def callable_module_doc(module: types.ModuleType, function: Callable) -> str:
    """The docstring of a callable module: the call (the function's signature) and the
    function's docstring first, as ``help(ivjax.sivia)`` is read to learn the call, then the
    module's own docstring (its other names)."""
    name = module.__name__
    try:
        call = f"{name}{inspect.signature(function)}"
    except (TypeError, ValueError):  # no signature to show (a builtin): the name alone
        call = f"{name}(...)"
    parts = [call, inspect.cleandoc(function.__doc__ or "")]
    if module.__doc__:
        parts.append(f"Module ``{name}``\n\n{inspect.cleandoc(module.__doc__)}")
    return "\n\n".join(p for p in parts if p) + "\n"


def make_callable(module: types.ModuleType, function: Callable) -> types.ModuleType:
    """Make ``module(...)`` call ``function(...)``. ``inspect.signature(module)`` and
    ``module.__wrapped__`` give the function; ``module.__doc__`` (what ``help(module)``
    shows) is the call, the function's docstring, then the module's
    (:func:`callable_module_doc`). The module's other names are unchanged. Returns the
    module (changed in place)."""

    class CallableModule(types.ModuleType):
        # pydoc drops a docstring equal to its type's (as inherited): the class has its own
        __doc__ = f"The module {module.__name__}, callable as {function.__name__}."

        def __call__(self, *args, **kwargs):
            return function(*args, **kwargs)

    CallableModule.__name__ = f"{module.__name__.rsplit('.', 1)[-1]}_module"
    module.__doc__ = callable_module_doc(module, function)
    module.__class__ = CallableModule
    module.__wrapped__ = function
    return module
