"""Registry of identification methods, selectable by name.

A method is a function ``solve(problem, x0, **options) -> SolverResult``; register it with
``@register_method("name", summary="...")``. The built-in methods register when the package
``calib.identify`` is imported (its ``__init__`` imports :mod:`.default` and
:mod:`.paper_methods`); this module imports no method.
"""

from __future__ import annotations

import functools

from calib.utils.errors import InputError
from calib.utils.threads import blas_threads_for_size

_METHODS: dict = {}
_SUMMARIES: dict = {}


def register_method(name: str, summary: str = ""):
    """Register ``solve(problem, x0, **options)`` under ``name``.

    The registered callable runs the method with single-threaded BLAS on small problems
    (see :mod:`calib.utils.threads`); the function itself is returned unchanged.
    """
    def deco(fn):
        @functools.wraps(fn)
        def run(problem, x0, **options):
            with blas_threads_for_size(getattr(problem, "n_obs", 0), getattr(problem, "n_params", 0)):
                return fn(problem, x0, **options)

        _METHODS[name] = run
        _SUMMARIES[name] = summary or (fn.__doc__ or "").strip().split("\n")[0]
        return fn

    return deco


def available_methods() -> dict[str, str]:
    """Name -> one-line summary of every identification method."""
    return dict(_SUMMARIES)


def get_method(name: str):
    if name not in _METHODS:
        raise InputError(f"unknown method '{name}' (available: {', '.join(_METHODS)})")
    return _METHODS[name]
