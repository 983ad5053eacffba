"""calib.utils.workers: a pool whose workers ignore Ctrl-C, die with their parent (also on
SIGKILL) and are killed when the parent stops early; SIGTERM as an exception."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from proctree import OUTLIVE_S, alive, still_running

from calib.utils.workers import Terminated, WorkerPool, sigterm_raises

REPO = Path(__file__).resolve().parents[1]


def _sleep_then(x):
    time.sleep(x[0])
    if x[1]:
        raise ValueError(x[1])
    return x[0]


def test_map_keeps_order_and_calls_done():
    seen = []
    with WorkerPool(2) as pool:
        out = pool.map(_sleep_then, [(0.2, ""), (0.0, ""), (0.1, "")],
                       done=lambda i, r: seen.append(i))
    assert out == [0.2, 0.0, 0.1]
    assert sorted(seen) == [0, 1, 2]


def test_workers_ignore_sigint_and_a_task_error_kills_the_others_at_once():
    pool = WorkerPool(2)
    assert pool.map(_sleep_then, [(0.0, ""), (0.0, "")]) == [0.0, 0.0]  # workers started
    pids = pool.pids
    assert len(pids) == 2
    for pid in pids:  # what a terminal's Ctrl-C sends to the whole process group
        os.kill(pid, signal.SIGINT)
    time.sleep(0.3)
    assert all(alive(p) for p in pids)
    t0 = time.monotonic()
    with pytest.raises(ValueError, match="bad"):
        pool.map(_sleep_then, [(60.0, ""), (0.2, "bad")])
    # the 60 s task is not waited for: the pool was aborted (its workers killed)
    assert time.monotonic() - t0 < 20
    assert still_running(pids, OUTLIVE_S) == []


def test_sigterm_raises_terminated_and_the_old_handler_comes_back():
    old = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated), sigterm_raises():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises before this ends
    assert signal.getsignal(signal.SIGTERM) == old


PARENT = textwrap.dedent("""
    import sys, time
    from calib.utils.workers import WorkerPool

    def nap(x):
        time.sleep(x)
        return x

    if __name__ == "__main__":
        pool = WorkerPool(2, start_method=sys.argv[1])
        pool.map(nap, [0.0, 0.0])
        print(" ".join(map(str, pool.pids)), flush=True)
        pool.map(nap, [60.0, 60.0])
""")


@pytest.mark.parametrize("start_method", ["fork", "spawn"])
def test_workers_die_with_a_parent_killed_by_sigkill(tmp_path, start_method):
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.Popen([sys.executable, str(script), start_method], stdout=subprocess.PIPE,
                         text=True, env=env, start_new_session=True)
    pids = []
    try:
        pids = [int(x) for x in p.stdout.readline().split()]
        assert len(pids) == 2 and all(alive(x) for x in pids)
        time.sleep(0.5)  # the workers are in their 60 s tasks
        p.kill()
        p.wait(timeout=30)
        assert still_running(pids, OUTLIVE_S) == []
    finally:
        if p.poll() is None:
            p.kill()
        p.stdout.close()
        still_running(pids, 0.0)
