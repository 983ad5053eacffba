"""argparse ``type=`` functions for numeric options: a bad value is one line naming the
option (``argument --sigma-pos-mm: must be a positive number, got '-1'``), exit status 2,
before any work starts. NaN and infinity are never accepted."""

from __future__ import annotations

import argparse
import math

__all__ = ["nonnegative_float", "nonnegative_int", "positive_float", "positive_int"]


def _number(text: str, convert, what: str):
    try:
        v = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got '{text}'") from None
    if isinstance(v, float) and not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be {what}, got '{text}'")
    return v


def positive_float(text: str) -> float:
    """A finite number > 0."""
    v = _number(text, float, "a positive number")
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got '{text}'")
    return v


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    v = _number(text, float, "a non-negative number")
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative number, got '{text}'")
    return v


def positive_int(text: str) -> int:
    """An integer >= 1."""
    v = _number(text, int, "a positive integer")
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got '{text}'")
    return v


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    v = _number(text, int, "a non-negative integer")
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got '{text}'")
    return v
