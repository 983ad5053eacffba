"""Cells of CSV tables read into numbers, with errors that name the file, row and column.

Shared by the readers of pose tables (calib.posetable), tracker touches
(handeye.trackerfile) and camera poses (handeye.poses_cam), so that a bad cell reads the
same in every file: ``FILE, row R, column 'C': 'x' is not a number``. Row 0 is the header,
data rows count from 1.
"""

from __future__ import annotations

import math

from .errors import InputError

__all__ = ["check_width", "parse_integer", "parse_number", "parse_numbers", "require_columns"]


def parse_number(text: str, path, row: int, column: str, *, finite: bool = True) -> float:
    """``float(text)``; InputError "'text' is not a number" otherwise, and "value is text
    (must be finite)" for NaN or infinity unless ``finite=False``. The text is used as
    given (strip it first where the message should not show the spaces)."""
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"'{text}' is not a number", path=path, row=row, column=column) from None
    if finite and not math.isfinite(v):
        raise InputError(f"value is {text} (must be finite)", path=path, row=row, column=column)
    return v


def parse_numbers(line, col: dict, columns, path, row: int) -> list[float]:
    """Finite numbers in ``columns`` of one data row (``col``: column name -> index)."""
    return [parse_number(line[col[c]], path, row, c) for c in columns]


def parse_integer(text: str, path, row: int, column: str) -> int:
    """``int(text)``; InputError "'text' is not an integer" otherwise."""
    try:
        return int(text)
    except ValueError:
        raise InputError(f"'{text}' is not an integer", path=path, row=row,
                         column=column) from None


def require_columns(header, columns, path, message: str = "missing column") -> None:
    """InputError (row 0, the first missing column) unless every one of ``columns`` is in
    ``header``."""
    for c in columns:
        if c not in header:
            raise InputError(message, path=path, row=0, column=c)


def check_width(line, header, path, row: int) -> None:
    """InputError when data row ``row`` has another number of fields than the header."""
    if len(line) != len(header):
        raise InputError(f"has {len(line)} fields, header has {len(header)}", path=path, row=row)
