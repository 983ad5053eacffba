"""argparse ``type=`` functions for numeric options: a bad value is one line naming the
option (``argument --sigma-pos-mm: must be a positive number, got '-1'``), exit status 2,
before any work starts. NaN and infinity are never accepted."""

from __future__ import annotations

import argparse
import math

__all__ = ["nonnegative_float", "nonnegative_int", "positive_float", "positive_int"]


def _checked(text: str, convert, positive: bool):
    """``convert(text)``, finite, > 0 (``positive``) or >= 0; ArgumentTypeError otherwise."""
    what = ("a positive " if positive else "a non-negative ") + (
        "integer" if convert is int else "number")
    try:
        v = convert(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and (v > 0 if positive else v >= 0)):
        raise argparse.ArgumentTypeError(f"must be {what}, got '{text}'")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0."""
    return _checked(text, float, True)


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    return _checked(text, float, False)


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _checked(text, int, True)


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    return _checked(text, int, False)
