"""User-facing exceptions: one line that names the file, row, column or parameter at fault.

The ``elastocal`` command prints ``str(error)`` of these and exits non-zero, never a
traceback. Library code raises them; other exceptions are bugs.
"""

from __future__ import annotations


class ElastocalError(Exception):
    """Base class of every error meant for the user (exit status 2)."""

    exit_code = 2


class InputError(ElastocalError, ValueError):
    """Bad input data: a file, row, column or value that cannot be used."""

    def __init__(self, message: str, *, path=None, row=None, column=None):
        where = []
        if path is not None:
            where.append(str(path))
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column '{column}'")
        self.path, self.row, self.column = path, row, column
        super().__init__(f"{': '.join([', '.join(where), message]) if where else message}")


class IdentifiabilityError(ElastocalError):
    """The data cannot determine the model (too few rows, rank deficiency)."""


class NotConvergedError(ElastocalError):
    """An identification ended without meeting its stopping rule (exit status 4; the
    commands accept such a fit with ``--allow-unconverged``)."""

    exit_code = 4


def describe_os_error(e: OSError) -> str:
    """One line for an environment error (no permission, full disk, read-only file system,
    a file where a folder is expected...): the path first, then the system's reason."""
    reason = e.strerror or type(e).__name__
    if e.filename is None:
        return reason
    if e.filename2 is not None:
        return f"{e.filename} -> {e.filename2}: {reason}"
    return f"{e.filename}: {reason}"
