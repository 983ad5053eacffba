"""Atomic writes (temp file, then rename) and small readers shared by all packages.

Files come out with mode ``0o666 & ~umask`` and folders with ``0o777 & ~umask``, like
``open()`` and ``mkdir`` give (``tempfile.mkstemp``/``mkdtemp`` would give 0600/0700): the
temporary file or folder is created with ``os.open(..., 0o666)`` / ``os.mkdir(..., 0o777)``
so that the kernel applies the user's umask (and a default ACL of the folder) itself --
nothing reads or sets the process-wide umask, which would not be thread-safe.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import shutil
from pathlib import Path

import numpy as np

from calib.utils.errors import InputError


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same folder, then rename."""
    return atomic_write_bytes(path, text.encode("utf-8"))


_TEMP_FILE_FLAGS = (os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
                    | getattr(os, "O_CLOEXEC", 0))
_TEMP_ATTEMPTS = 100


def _temp_name(target: Path, suffix: str) -> Path:
    return target.with_name(f".{target.name}.{secrets.token_hex(6)}{suffix}")


def _create_temp_file(target: Path) -> tuple[int, Path]:
    """A new, uniquely named file next to ``target``, open for writing, with mode
    ``0o666 & ~umask``: (file descriptor, path)."""
    for _ in range(_TEMP_ATTEMPTS):
        tmp = _temp_name(target, ".tmp")
        try:
            return os.open(tmp, _TEMP_FILE_FLAGS, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name next to {target}")


def create_temp_dir(target: Path, suffix: str = "") -> Path:
    """A new, uniquely named hidden folder next to ``target`` (``.NAME.<hex><suffix>``) with
    mode ``0o777 & ~umask``."""
    for _ in range(_TEMP_ATTEMPTS):
        tmp = _temp_name(target, suffix)
        try:
            os.mkdir(tmp, 0o777)
            return tmp
        except FileExistsError:
            continue
        except OSError as e:  # name the folder the user asked for, not our temporary one
            e.filename, e.filename2 = str(target), None
            raise
    raise FileExistsError(f"no free temporary name next to {target}")


def make_parent_dirs(path: Path) -> None:
    """Create the parent folders of ``path``; ``NotADirectoryError`` naming the ancestor
    when one of them is a file (``mkdir`` itself says "File exists")."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError as e:
        raise NotADirectoryError(errno.ENOTDIR, "is a file, not a folder", e.filename) from e


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (mode ``0o666 & ~umask``); parent folders are
    created.

    An ``OSError`` (full disk, read-only file system, no permission) names ``path`` in its
    ``filename`` (not the temporary file), so that the command's one-line message names
    the file the user asked for."""
    path = Path(path)
    tmp = None
    try:
        make_parent_dirs(path)
        fd, tmp = _create_temp_file(path)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException as e:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        if isinstance(e, OSError) and e.filename in (None, str(tmp)):
            e.filename, e.filename2 = str(path), None
        raise
    return path


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def to_json(obj, indent: int = 1) -> str:
    """JSON text of ``obj`` with NumPy arrays and scalars converted; NaN written as null."""
    text = json.dumps(obj, default=_json_default, indent=indent, allow_nan=True)
    return text.replace("NaN", "null")


def atomic_write_json(path, obj, indent: int = 1) -> Path:
    """Write ``obj`` as JSON atomically."""
    return atomic_write_text(path, to_json(obj, indent) + "\n")


def read_json(path, what: str = "JSON file"):
    """Read a JSON file with one clear error if it is missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} not found", path=path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"not valid JSON ({e})", path=path) from e


def read_csv_rows(path, what: str = "table") -> tuple[list[str], list[list[str]]]:
    """Header (stripped names) and data rows of a CSV file, blank lines dropped; one clear
    InputError if it is missing, not text, or empty."""
    import csv
    import io

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{what} not found", path=path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(f"not a text file ({e})", path=path) from e
    rows = [r for r in csv.reader(io.StringIO(text)) if any(c.strip() for c in r)]
    if not rows:
        raise InputError("empty file (expected a header line)", path=path)
    return [h.strip() for h in rows[0]], rows[1:]


@contextlib.contextmanager
def atomic_directory(path):
    """Context manager giving a temporary folder that replaces ``path`` on success.

    Files are written into the yielded folder; on normal exit it is renamed to ``path``
    (an existing ``path`` is replaced); on error it is removed and ``path`` is untouched.
    The folder has mode ``0o777 & ~umask``.
    """
    path = Path(path)
    make_parent_dirs(path)
    tmp = create_temp_dir(path)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if path.exists():
        old = path.with_name(f".{path.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, path)
