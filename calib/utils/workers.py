"""Worker processes that stop with the command that started them, and SIGTERM as an
exception.

:class:`WorkerPool` is the process pool of the commands that fan work out over processes
(``elastocal run``'s local scheduler, ``synth``'s renderer, ``vision --workers``):

    >>> with WorkerPool(2) as pool:                                   # doctest: +SKIP
    ...     results = pool.map(render, tasks, done=lambda i, r: bar.update())

- Its workers ignore Ctrl-C. A terminal sends SIGINT to the whole foreground process
  group; the parent alone decides what to do, so no worker prints a traceback. SIGINT and
  SIGTERM are deferred while workers are created (see :func:`_signals_deferred`), until
  the initializer has set them (SIGINT ignored, SIGTERM the default: die), so a spawned
  worker importing its modules cannot be interrupted half-way either.
- Its workers die with the parent, also when the parent is killed with SIGKILL:
  ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` (Linux), then a check of ``os.getppid()`` against
  the parent's pid (the parent may have died before the call). The death signal belongs to
  the thread that created the worker: create pools from a thread that lives as long as
  the process (the main thread does).
- When the parent stops early (Ctrl-C, SIGTERM, a task's exception),
  :meth:`WorkerPool.map` aborts the pool: the workers are killed and the waiting tasks
  dropped instead of waiting for the running ones to finish.

Why not ``concurrent.futures.ProcessPoolExecutor`` alone: its ``shutdown`` waits for the
running tasks, and (Python 3.11) cancelling futures of a pool whose worker then dies kills
the pool's manager thread (``InvalidStateError`` in ``terminate_broken``, seen after
Ctrl-C on ``synth``) before it stops the other workers; a worker that caught the
``KeyboardInterrupt`` inside its task lives on, waiting for work, and the interpreter
waits for it at exit -- most likely the hang ``synth`` once showed. The pool here is a
``ProcessPoolExecutor`` that never cancels a future itself: it shuts the executor down
with ``cancel_futures`` (the executor's own thread drops the waiting tasks) and kills the
worker processes it created.

Within :func:`sigterm_raises`, SIGTERM raises :class:`Terminated` in the main thread, so a
command cleans up on ``kill`` exactly as on Ctrl-C.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing.connection import wait as wait_for_sentinels

#: prctl option: signal the calling process gets when its parent (thread) dies (linux/prctl.h)
PR_SET_PDEATHSIG = 1
#: the signals a worker handles itself (blocked while it is being created)
WORKER_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})
#: how long :meth:`WorkerPool.abort` waits for killed workers to be gone
KILL_WAIT_S = 5.0


class Terminated(BaseException):  # noqa: N818 -- like KeyboardInterrupt, not an error
    """SIGTERM arrived (see :func:`sigterm_raises`); a command handles it like Ctrl-C."""


def _raise_terminated(signum, frame):
    raise Terminated()


@contextlib.contextmanager
def sigterm_raises():
    """Meanwhile SIGTERM raises :class:`Terminated` in the main thread (the old handler is
    back afterwards; in another thread this does nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process ignore SIGINT, die on SIGTERM and be killed when
    ``parent_pid`` dies (Linux; elsewhere only the signal settings apply); exits at once
    when the parent is already gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, WORKER_SIGNALS)
    if os.getppid() != parent_pid:  # the parent died before prctl: nobody will signal us
        os._exit(1)


def _init_worker(parent_pid: int, initializer, initargs) -> None:
    die_with_parent(parent_pid)
    if initializer is not None:
        initializer(*initargs)


class _TrackedContext:
    """A multiprocessing context that remembers the processes it created (the executor
    keeps its own list private), so that :meth:`WorkerPool.abort` can kill them."""

    def __init__(self, base):
        self._base = base
        self.processes: list = []

    def __getattr__(self, name):
        return getattr(self._base, name)

    def Process(self, *args, **kwargs):  # noqa: N802 -- the name multiprocessing calls
        p = self._base.Process(*args, **kwargs)
        self.processes.append(p)
        return p


def _note(got: list):
    def handler(signum, frame):
        got.append(signum)

    return handler


@contextlib.contextmanager
def _signals_deferred():
    """SIGINT and SIGTERM wait until the block ends, then take effect as usual.

    Two halves: this thread blocks them, so a worker created meanwhile starts with them
    blocked (a spawned one keeps that through ``exec`` until :func:`die_with_parent`);
    and, because the kernel hands a process' signal to any thread that does not block it
    (BLAS and OpenCV have their own), the Python-level handlers only note the signal
    meanwhile -- otherwise ``KeyboardInterrupt`` could be raised inside the interpreter's
    fork hooks, which swallow it ("Exception ignored in ..."). Outside the main thread
    only the first half applies.
    """
    got: list[int] = []
    main = threading.current_thread() is threading.main_thread()
    old = {s: signal.signal(s, _note(got)) for s in WORKER_SIGNALS} if main else {}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, WORKER_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for s, handler in old.items():
            if handler is not None:  # None: set outside Python, nothing to put back
                signal.signal(s, handler)
        if got:
            signal.raise_signal(got[0])


def _wait_until_gone(procs, timeout_s: float) -> None:
    """Wait until every process of ``procs`` has exited (without reaping it: the
    executor's thread joins them), at most ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    with contextlib.suppress(OSError, ValueError):
        pending = [p.sentinel for p in procs]
        while pending and (left := deadline - time.monotonic()) > 0:
            ready = wait_for_sentinels(pending, timeout=left)
            pending = [s for s in pending if s not in ready]


class WorkerPool:
    """``workers`` processes (see the module docstring).

    initializer, initargs : run in each worker after its signal set-up (picklable)
    start_method : "fork", "spawn", "forkserver" or None (the platform's default)
    """

    def __init__(self, workers: int, initializer: Callable | None = None,
                 initargs: Iterable = (), start_method: str | None = None):
        self._context = _TrackedContext(mp.get_context(start_method))
        self._executor = ProcessPoolExecutor(
            max_workers=int(workers), mp_context=self._context, initializer=_init_worker,
            initargs=(os.getpid(), initializer, tuple(initargs)))
        self._closed = False

    @property
    def pids(self) -> list[int]:
        """Process ids of the workers started so far."""
        return [p.pid for p in self._context.processes if p.pid is not None]

    def map(self, fn: Callable, items: Iterable,
            done: Callable[[int, object], None] | None = None) -> list:
        """``[fn(item) for item in items]`` in the workers, in the order of ``items``;
        ``done(index, result)`` is called in this process as each task finishes. The first
        exception of a task is raised here; any exception (a task's, Ctrl-C, SIGTERM)
        aborts the pool first."""
        items = list(items)
        try:
            with _signals_deferred():  # workers are created by submit
                futures = {self._executor.submit(fn, it): i for i, it in enumerate(items)}
            out = [None] * len(items)
            for fut in as_completed(futures):
                i = futures[fut]
                out[i] = fut.result()
                if done is not None:
                    done(i, out[i])
        except BaseException:
            self.abort()
            raise
        return out

    def close(self) -> None:
        """Wait for the running tasks and stop the workers."""
        if not self._closed:
            self._closed = True
            self._executor.shutdown(wait=True)

    def abort(self) -> None:
        """Drop the waiting tasks, kill the workers and wait (at most
        :data:`KILL_WAIT_S`) until they are gone."""
        if self._closed:
            return
        self._closed = True
        self._executor.shutdown(wait=False, cancel_futures=True)
        procs = [p for p in self._context.processes if p.pid is not None]
        for p in procs:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                p.kill()
        _wait_until_gone(procs, KILL_WAIT_S)

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
