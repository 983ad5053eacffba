"""Helpers of the tests that start and signal processes: which processes run, read from
/proc (psutil is not a dependency)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

#: how long a worker may outlive its parent (the acceptance of issue 10)
OUTLIVE_S = 2.0


def _stat(pid: int) -> list[str] | None:
    """The fields of /proc/<pid>/stat after the command name (state, ppid, ...), or None."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def alive(pid: int) -> bool:
    """``pid`` runs (exists and is no zombie)."""
    st = _stat(pid)
    return st is not None and st[0] != "Z"


def cmdline(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def children(pid: int) -> list[int]:
    """Running processes whose parent is ``pid``."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit() and (st := _stat(int(d))) is not None:
            if int(st[1]) == pid and st[0] != "Z":
                out.append(int(d))
    return out


def still_running(pids, seconds: float = OUTLIVE_S) -> list[int]:
    """The pids of ``pids`` still running after ``seconds``; they are killed then, so that
    a failing test leaves no process behind."""
    deadline = time.monotonic() + seconds
    left = [p for p in pids if alive(p)]
    while left and time.monotonic() < deadline:
        time.sleep(0.05)
        left = [p for p in left if alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    return left
