"""Imports every built-in effect so that it registers itself."""

from . import (  # noqa: F401
    backlash,
    camera_scale,
    chebyshev,
    compliance,
    coupling,
    drift,
    friction,
    geometry,
    handeye,
    harmonic,
    lookup,
    marker,
    payload,
    registration,
    tool_points,
)
