"""Where a command may write: output files and folders that never destroy a user's file.

Every command that writes goes through these checks before it starts working (so that a
refusal costs nothing) and again when it writes:

* **An output file** is refused when it is one of the command's inputs -- the same file by
  device and inode, so also through a symbolic or a hard link --, when it lies inside an
  input folder (``images/``, ``tracker/`` of a dataset...), when it exists as a folder, or
  when one of its parents is a file. Any other file at that path is replaced atomically:
  the user named it as the output.
* **An output folder** may be new or empty. A non-empty folder is accepted only when it
  holds the marker file :data:`MARKER_NAME`, written by the same command (a previous
  output); then the files and folders that the marker lists are replaced and everything
  else in the folder is left alone. A folder written by another command, or by nobody we
  know, is refused. A command may ask for a flag before it replaces its previous output
  (``replace=False``: ``synth`` without ``--force``), and the caching commands reuse
  theirs (``reuse=True``: ``run``, ``demo``).
* Nothing is ever deleted that a marker does not list; nothing outside the output folder
  is touched.

A refusal is an :class:`~calib.utils.errors.InputError` (one line naming the path and the
option, exit status 2).

The API: :func:`check_output_file` for files; :func:`prepare_output_dir` (check early)
and :func:`output_directory` (write: a temporary folder that becomes the output's
contents) for folders; :func:`dataset_parts` lists the inputs inside a dataset folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from calib.utils.errors import InputError
from calib.utils.fileio import atomic_write_json, create_temp_dir, make_parent_dirs

__all__ = ["MARKER_NAME", "OutputDir", "check_distinct", "check_output_file", "dataset_parts",
           "output_directory", "prepare_output_dir", "read_marker"]

#: the marker file of an output folder: which command wrote it and what it wrote
MARKER_NAME = ".elastocal-output.json"
MARKER_FORMAT = "elastocal-output"
_TRASH = ".elastocal-replaced"

#: the parts of a dataset folder (docs/DATASET.md) that commands read, keyed like dataset.json
_DATASET_PARTS = {"manifest": "dataset.json", "robot": "robot.toml", "camera": "camera.json",
                  "markers": "markers.json", "setup": "setup.json", "configs": "configs.csv",
                  "validation_configs": "validation_configs.csv", "images": "images",
                  "tracker": "tracker", "truth": "truth"}


def _paths(inputs: Iterable) -> list[Path]:
    return [Path(p) for p in inputs if p is not None]


def _inode(path: Path) -> tuple[int, int] | None:
    """(device, inode) of what ``path`` points to, or None when it does not exist."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def _location(path: Path) -> Path:
    """Where the directory entry ``path`` lives (its parent resolved, its name kept)."""
    path = Path(os.path.abspath(path))
    return path.parent.resolve() / path.name


def _check_parents(path: Path, option: str) -> None:
    """The nearest existing ancestor of ``path`` must be a folder we may write in."""
    p = Path(os.path.abspath(path)).parent
    while not p.exists() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        raise InputError(f"{option} cannot be written: {p} is a file, not a folder", path=path)
    if not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"{option} cannot be written: no permission to write in {p}",
                         path=path)


def check_output_file(path, inputs: Iterable = (), *, option: str = "--out") -> Path:
    """Check that the file ``path`` may be written by a command that reads ``inputs``
    (files or folders; None entries are skipped). Returns ``Path(path)``.

    Raises InputError when ``path`` is a folder, when a parent of it is a file or not
    writable, when it is the same file as an input (by device and inode: links count),
    or when it lies inside an input folder.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{option} is a folder; give the file to write", path=path)
    _check_parents(path, option)
    here, where = _inode(path), _location(path)
    for inp in _paths(inputs):
        if here is not None and _inode(inp) == here:
            raise InputError(f"{option} is the same file as the input {inp}; an input is "
                             "never overwritten", path=path)
        if inp.is_dir() and where.is_relative_to(inp.resolve()):
            raise InputError(f"{option} lies inside the input folder {inp}; write it "
                             "elsewhere", path=path)
    return path


def check_distinct(paths: dict) -> None:
    """InputError when two outputs (``{option: path}``, None skipped) are the same file."""
    seen: dict = {}
    for option, p in paths.items():
        if p is None:
            continue
        where = _location(Path(p))
        if where in seen:
            raise InputError(f"{option} and {seen[where]} are the same file", path=p)
        seen[where] = option


def read_marker(folder) -> dict | None:
    """The marker of an output folder (``{"command": ..., "entries": [...]}``), None when
    there is none; InputError when it is damaged."""
    path = Path(folder) / MARKER_NAME
    if not path.is_file():
        return None
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise InputError(f"damaged output marker ({e}); remove it if the folder is yours",
                         path=path) from e
    entries = d.get("entries", []) if isinstance(d, dict) else None
    if (not isinstance(d, dict) or d.get("format") != MARKER_FORMAT
            or not isinstance(d.get("command"), str) or not isinstance(entries, list)
            or not all(isinstance(e, str) and e not in ("", ".", "..", MARKER_NAME)
                       and Path(e).name == e for e in entries)):
        raise InputError("damaged output marker; remove it if the folder is yours", path=path)
    return d


def _write_marker(folder: Path, command: str, entries) -> None:
    atomic_write_json(folder / MARKER_NAME, {
        "format": MARKER_FORMAT, "version": 1, "command": command,
        "entries": sorted(entries),
        "note": f"written by 'elastocal {command}': the files and folders listed here are "
                "its output; its next run into this folder replaces them and nothing else",
    })


@dataclass(frozen=True)
class OutputDir:
    """An output folder that passed :func:`prepare_output_dir`.

    path : the folder; command : the command that owns it
    previous : entries of the previous output (from its marker; empty when new or empty)
    exists : whether the folder exists already
    """

    path: Path
    command: str
    previous: tuple[str, ...] = ()
    exists: bool = False

    def claim(self) -> Path:
        """Create the folder (if needed) and mark it as the command's own; for commands
        that manage their folder's contents themselves (``run``). Returns the path."""
        self.path.mkdir(parents=True, exist_ok=True)
        if read_marker(self.path) is None:
            _write_marker(self.path, self.command, ())
        return self.path

    @contextlib.contextmanager
    def writing(self) -> Iterator[Path]:
        """Yield an empty temporary folder; write the output into it. On success a new
        folder is renamed into place; an existing one gets the new entries, its previous
        entries that were not written again are removed, nothing else is touched. On error
        the temporary folder is removed and the output is as it was."""
        if self.exists:
            tmp = create_temp_dir(self.path / "elastocal", ".tmp")
        else:
            make_parent_dirs(self.path)
            tmp = create_temp_dir(self.path)
        try:
            yield tmp
            entries = sorted(e for e in os.listdir(tmp) if e != MARKER_NAME)
            if self.exists:
                self._replace_entries(tmp, entries)
            else:
                _write_marker(tmp, self.command, entries)
                os.rename(tmp, self.path)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def _replace_entries(self, tmp: Path, entries: list[str]) -> None:
        ours = set(self.previous)
        foreign = [e for e in entries if e not in ours and os.path.lexists(self.path / e)]
        if foreign:
            raise InputError(f"would replace '{foreign[0]}', which 'elastocal {self.command}' "
                             "did not write; move it away first", path=self.path)
        _write_marker(self.path, self.command, ours | set(entries))  # a crash keeps all listed
        trash = tmp / _TRASH
        trash.mkdir()
        for e in entries:
            src, dst = tmp / e, self.path / e
            if os.path.lexists(dst) and (src.is_dir() or dst.is_dir()):
                os.replace(dst, trash / e)
            os.replace(src, dst)
        for e in sorted(ours - set(entries)):
            if os.path.lexists(self.path / e):
                os.replace(self.path / e, trash / e)
        _write_marker(self.path, self.command, entries)


def prepare_output_dir(path, command: str, *, inputs: Iterable = (), replace: bool = True,
                       reuse: bool = False, option: str = "--out") -> OutputDir:
    """Check that ``command`` may write the folder ``path`` (see the module docstring).

    inputs : files and folders the command reads (None skipped); the output folder must
        not lie inside an input folder, and no input may be part of the previous output
    replace : a previous output of ``command`` may be replaced (False: refused, with a
        hint to use --force)
    reuse : the command keeps and reuses its previous output (``run``); implies replace
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} exists and is not a folder", path=path)
    if path.is_symlink() and not path.exists():
        raise InputError(f"{option} is a broken symbolic link", path=path)
    if not path.exists():
        _check_parents(path, option)
    elif not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{option} cannot be written: no permission to write in it", path=path)
    where = path.resolve()
    inputs = _paths(inputs)
    for inp in inputs:
        if inp.is_dir() and where.is_relative_to(inp.resolve()):
            raise InputError(f"{option} lies inside the input folder {inp}; write it "
                             "elsewhere", path=path)
    if not path.exists() or not any(e != MARKER_NAME for e in os.listdir(path)):
        return OutputDir(path, command, (), path.exists())
    marker = read_marker(path)
    if marker is None:
        raise InputError(f"{option} is a folder that is not empty and was not written by "
                         f"'elastocal {command}' (it has no {MARKER_NAME}); give a new or "
                         "empty folder", path=path)
    if marker["command"] != command:
        raise InputError(f"{option} holds the output of 'elastocal {marker['command']}', not "
                         f"of 'elastocal {command}'; give another folder", path=path)
    if not (replace or reuse):
        raise InputError(f"{option} holds a previous output of 'elastocal {command}' (use "
                         "--force to replace it)", path=path)
    previous = tuple(marker["entries"])
    for inp in inputs:
        loc = _location(inp)
        if loc.is_relative_to(where) and loc != where and \
                loc.relative_to(where).parts[0] in previous:
            raise InputError(f"the input {inp} is part of the previous output in {path}, "
                             "which this run replaces; copy it elsewhere first", path=path)
    return OutputDir(path, command, previous, True)


@contextlib.contextmanager
def output_directory(path, command: str, *, inputs: Iterable = (), replace: bool = True,
                     option: str = "--out") -> Iterator[Path]:
    """Check the folder ``path`` (:func:`prepare_output_dir`) and yield a temporary folder
    whose contents become the output (:meth:`OutputDir.writing`)."""
    out = prepare_output_dir(path, command, inputs=inputs, replace=replace, option=option)
    with out.writing() as tmp:
        yield tmp


def dataset_parts(root) -> list[Path]:
    """The files and folders of a dataset folder (docs/DATASET.md) that commands read:
    outputs must not overwrite them. Paths from ``dataset.json`` where it names them."""
    root = Path(root)
    manifest: dict = {}
    with contextlib.suppress(OSError, ValueError):
        d = json.loads((root / "dataset.json").read_text(encoding="utf-8"))
        manifest = d if isinstance(d, dict) else {}
    parts = []
    for key, default in _DATASET_PARTS.items():
        name = manifest.get(key, default)
        parts.append(root / (name if isinstance(name, str) else default))
    return parts
