"""The run folder of ``elastocal run`` (``--out``): what lives in it, how a stage's folder
is replaced in one step, and the clean-up of what an interrupted run left behind.

::

    OUT/.elastocal-run.lock          the lock of the running run (pipeline.runlock)
    OUT/.elastocal-digests.json      remembered content digests of the dataset's files
                                     (pipeline.cache.FileDigests)
    OUT/<stage>/                     a committed stage: its files, stage.json last
    OUT/report.html                  a copy of OUT/report/report.html
    OUT/run.json                     what the last run did
    OUT/.<stage>.tmp-<pid>-<hex>/    a stage being written
    OUT/.<stage>.old-<pid>-<hex>/    a replaced stage being deleted

A stage writes into a fresh temporary folder next to its final one (:func:`new_stage_dir`),
``stage.json`` last, and :func:`swap_into_place` then renames the committed folder aside,
renames the new one in and deletes the old one. Between the two renames ``OUT/<stage>``
does not exist: a run killed right there finds the stage missing and runs it again, as if
it had been killed while the stage ran. That is all the cache needs, because it trusts a
stage folder only after checking its ``stage.json`` and the hash of every file listed
there (:func:`pipeline.cache.cached`): a folder is either a complete committed stage or it
is run again. ``renameat2(RENAME_EXCHANGE)`` would also close the moment without the
folder, which matters only to someone reading ``OUT`` while a run writes it (nothing
promises them a stable view: the lock keeps out writers, not readers); it would need
ctypes into libc, Linux 3.15 or later and a file system that supports it (not every NFS
or overlay mount does), so a rename-aside fallback would be needed anyway and be the
rarely exercised path. Two plain renames are the one path, everywhere.

:func:`remove_leftovers` runs with the lock held (so no other run is writing ``OUT``) and
deletes the temporary folders and files of earlier, interrupted runs.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
from pathlib import Path

from calib.utils.fileio import atomic_write_bytes
from pipeline import cache
from pipeline.options import STAGES

#: the run folder's own files (temporaries of their atomic writes are leftovers too)
RUN_FILES = ("run.json", "report.html", cache.DIGESTS_NAME)

_STAGE = "|".join(re.escape(s) for s in STAGES)
_FILE = "|".join(re.escape(f.lstrip(".")) for f in RUN_FILES)
#: names of what an interrupted run leaves in OUT: stage folders being written or deleted;
#: temporaries of calib.utils.fileio's atomic writes (``.<name>.<12 hex>[.tmp]``, the lab's
#: ``.lab.old``) of a stage folder or a run file
LEFTOVER = re.compile(
    rf"^\.(?:(?:{_STAGE})\.(?:tmp|old)-\d+-[0-9a-f]+"
    rf"|(?:{_STAGE})\.(?:[0-9a-f]{{12}}|old)"
    rf"|\.?(?:{_FILE})\.[0-9a-f]{{12}}\.tmp)$")


def _new_name(out: Path, name: str, kind: str) -> Path:
    return out / f".{name}.{kind}-{os.getpid()}-{secrets.token_hex(4)}"


def new_stage_dir(out: Path, name: str) -> Path:
    """A new, empty temporary folder for stage ``name`` in ``out`` (mode ``0o777 & ~umask``)."""
    while True:
        d = _new_name(out, name, "tmp")
        try:
            os.mkdir(d, 0o777)
            return d
        except FileExistsError:
            continue


def swap_into_place(tmp: Path, final: Path) -> None:
    """Make the complete folder ``tmp`` the folder ``final`` (see the module docstring)."""
    old = None
    if final.exists():
        old = _new_name(final.parent, final.name, "old")
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def discard(tmp: Path) -> None:
    """Delete a temporary stage folder (a stage that did not finish)."""
    shutil.rmtree(tmp, ignore_errors=True)


def remove_leftovers(out: Path) -> list[str]:
    """Delete what interrupted runs left in ``out`` (names of :data:`LEFTOVER`); call it
    only with the folder's lock held. Returns the names deleted."""
    gone = []
    for p in sorted(Path(out).iterdir()):
        if not LEFTOVER.match(p.name):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        gone.append(p.name)
    return gone


def publish(src: Path, dest: Path) -> bool:
    """Copy ``src`` to ``dest`` atomically unless ``dest`` already has the same content;
    True when it wrote."""
    data = src.read_bytes()
    if dest.is_file() and dest.read_bytes() == data:
        return False
    atomic_write_bytes(dest, data)
    return True
