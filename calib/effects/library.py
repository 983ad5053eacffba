"""Imports every built-in effect so that it registers itself."""

from . import chebyshev, geometry  # noqa: F401
