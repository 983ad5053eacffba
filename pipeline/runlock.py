"""The lock of a run folder: one ``elastocal run`` at a time per ``--out``.

``OUT/.elastocal-run.lock`` is locked with ``fcntl.flock`` on an open descriptor for as
long as the run lasts and holds one JSON line: pid, host and start time of the run that
holds it. A second run on the same folder stops at once with one line naming that pid.
The kernel releases a ``flock`` when the last descriptor of it closes, so the lock of a
killed run is free again: the next run takes it over silently (whatever pid the file
still names). A process forked while the lock is held closes its copy of the descriptor
at once (``os.register_at_fork``), so that a worker pool which outlives the run (an
executor passed to :func:`pipeline.run.run_pipeline`) does not keep the folder locked;
spawned processes do not get it at all (``O_CLOEXEC``).

The file stays after the run (unlocked): removing it would race with a run that has just
opened it.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path

from calib.utils.errors import InputError

LOCK_NAME = ".elastocal-run.lock"

#: descriptors of the locks this process holds (closed in forked children)
_HELD: set[int] = set()


def _close_held_in_child() -> None:
    for fd in _HELD:
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD.clear()


os.register_at_fork(after_in_child=_close_held_in_child)


def _holder(fd: int) -> str:
    """'pid 123 on host, started ...' from the lock file, or what is known."""
    try:
        d = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
    except (OSError, ValueError):
        d = {}
    if "pid" not in d:
        return "pid unknown: it is just starting"
    return f"pid {d['pid']} on {d.get('host', '?')}, started {d.get('started', '?')}"


class RunLock:
    """The lock of run folder ``out`` (see the module docstring); a context manager."""

    def __init__(self, out):
        self.path = Path(out) / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> RunLock:
        """Take the lock, or raise :class:`calib.utils.errors.InputError` (one line with the pid
        of the run that holds it)."""
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise InputError(f"another elastocal run is using this output folder ({holder}); "
                             "wait for it to end or choose another --out",
                             path=self.path.parent) from None
        except BaseException:
            os.close(fd)
            raise
        me = {"pid": os.getpid(), "host": socket.gethostname(),
              "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(me) + "\n").encode(), 0)
        self._fd = fd
        _HELD.add(fd)
        return self

    def release(self) -> None:
        if self._fd is not None:
            _HELD.discard(self._fd)
            os.close(self._fd)  # drops the flock
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
