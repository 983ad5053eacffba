"""Lazy re-exports for package ``__init__`` files (PEP 562), so that importing a package
to register its commands does not load SciPy, OpenCV or trimesh.

    __getattr__, __dir__, __all__ = attach(__name__, {"Camera": ".camera", ...})
"""

from __future__ import annotations

import importlib
import sys


def attach(package: str, names: dict[str, str]):
    """``(__getattr__, __dir__, __all__)`` for a package that re-exports ``names``
    (public name -> relative module)."""

    def __getattr__(name: str):
        if name in names:
            value = getattr(importlib.import_module(names[name], package), name)
            setattr(sys.modules[package], name, value)
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__():
        return sorted(set(vars(sys.modules[package])) | set(names))

    return __getattr__, __dir__, sorted(names)
