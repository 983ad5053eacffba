"""Cells of CSV tables read into numbers, with errors that name the file, row and column.

Shared by the readers of pose tables (calib.tables.posetable), tracker touches
(handeye.trackerfile) and camera poses (handeye.poses_cam), so that a bad cell reads the
same in every file: ``FILE, row R, column 'C': 'x' is not a number``. Row 0 is the header,
data rows count from 1.

Numbers are also checked against a plausible range per unit (:func:`plausible_limit`, from
the column name's unit suffix): a value like 1e300 mm is a broken cell, and left in, it
ends as overflow warnings and a rank message far from the file.
"""

from __future__ import annotations

import math

from calib.utils.errors import InputError

__all__ = ["check_width", "parse_integer", "parse_number", "parse_numbers", "plausible_limit",
           "require_columns"]

#: largest plausible |value| per unit suffix of a column name; far beyond any real arm,
#: tracker or camera (10 km, 100 000 deg = 278 turns, 3000 years, 100 t, 1e6 px), so that
#: only broken cells trip them
PLAUSIBLE_LIMITS = {"_mm": 1e7, "_deg": 1e5, "_rad": 1e3, "_s": 1e11, "_kg": 1e5, "_px": 1e6}
#: the limit of columns without a unit suffix (quaternion components, counts)
DEFAULT_LIMIT = 1e12


def plausible_limit(column: str) -> float:
    """Largest plausible |value| of a column, from its unit suffix (``x_mm``: 1e7 mm)."""
    for suffix, limit in PLAUSIBLE_LIMITS.items():
        if column.endswith(suffix):
            return limit
    return DEFAULT_LIMIT


def parse_number(text: str, path, row: int, column: str, *, finite: bool = True) -> float:
    """``float(text)``; InputError "'text' is not a number" otherwise, "value is text
    (must be finite)" for NaN or infinity unless ``finite=False``, and "out of the
    plausible range" beyond :func:`plausible_limit` of ``column``. The text is used as
    given (strip it first where the message should not show the spaces)."""
    try:
        v = float(text)
    except ValueError:
        raise InputError(f"'{text}' is not a number", path=path, row=row, column=column) from None
    if finite and not math.isfinite(v):
        raise InputError(f"value is {text} (must be finite)", path=path, row=row, column=column)
    limit = plausible_limit(column)
    if math.isfinite(v) and abs(v) > limit:
        raise InputError(f"value {text} is out of the plausible range (|value| <= {limit:g})",
                         path=path, row=row, column=column)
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
