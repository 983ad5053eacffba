"""Where parallel work runs: a local process pool (default), Dask, or in-process.

    >>> with make_executor("local", workers=2) as ex:              # doctest: +SKIP
    ...     results = ex.map(process_config, items, desc="vision")
    >>> with make_executor("tcp://10.0.0.5:8786") as ex: ...        # a Dask scheduler

``map`` keeps the order of ``items``, shows a progress bar (counts and time left) and
re-raises the first worker exception; an exception (a task's, Ctrl-C, SIGTERM) drops the
remaining tasks (the local pool kills its workers, Dask cancels its futures).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable

from calib.utils.errors import InputError
from calib.utils.extras import MissingExtraError
from calib.utils.workers import WorkerPool


def _bar(total: int, desc: str, quiet: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit="item", disable=quiet, leave=True,
                dynamic_ncols=True)


class Executor:
    """Common interface; subclasses implement :meth:`map`."""

    name = "serial"

    def __init__(self, quiet: bool = False):
        self.quiet = quiet

    def map(self, fn: Callable, items: Iterable, desc: str = "") -> list:
        items = list(items)
        out = []
        with _bar(len(items), desc, self.quiet) as bar:
            for it in items:
                out.append(fn(it))
                bar.update()
        return out

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class LocalPoolExecutor(Executor):
    """A :class:`calib.utils.workers.WorkerPool` of ``workers`` processes (default: CPU count, max
    8), kept from the first parallel ``map`` to :meth:`close`. Its workers ignore Ctrl-C and
    die with this process; an interrupt or a task's error kills them (and a later ``map``
    starts a new pool)."""

    name = "local"

    def __init__(self, workers: int | None = None, quiet: bool = False):
        super().__init__(quiet)
        self.workers = workers or min(os.cpu_count() or 1, 8)
        self._pool = None

    def map(self, fn, items, desc=""):
        items = list(items)
        if self.workers <= 1 or len(items) <= 1:
            return super().map(fn, items, desc)
        if self._pool is None:
            self._pool = WorkerPool(self.workers)
        with _bar(len(items), desc, self.quiet) as bar:
            try:
                return self._pool.map(fn, items, done=lambda i, r: bar.update())
            except BaseException:
                self._pool = None  # aborted by its map
                raise

    @property
    def worker_pids(self) -> list[int]:
        """Process ids of the pool's workers (none before the first parallel map)."""
        return [] if self._pool is None else self._pool.pids

    def close(self):
        if self._pool is not None:
            self._pool.close()
            self._pool = None


class DaskExecutor(Executor):
    """Runs on a Dask cluster: ``address`` of a scheduler (``tcp://host:port``) or an
    existing ``distributed.Client``."""

    name = "dask"

    def __init__(self, address, quiet: bool = False):
        super().__init__(quiet)
        try:
            from distributed import Client
        except ImportError:  # the dask extra is not installed
            raise MissingExtraError("distributed", "the Dask scheduler") from None
        if isinstance(address, Client):
            self.client, self._own = address, False
        else:
            try:
                self.client, self._own = Client(address, timeout="10s"), True
            except OSError as e:
                raise InputError(f"cannot reach the Dask scheduler at {address} ({e})") from e
        self.address = str(self.client.scheduler.address)

    def map(self, fn, items, desc=""):
        from distributed import as_completed as das_completed

        items = list(items)
        futures = self.client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out = [None] * len(items)
        try:
            with _bar(len(items), desc, self.quiet) as bar:
                for fut in das_completed(futures):
                    out[index[fut.key]] = fut.result()
                    bar.update()
        except BaseException:  # Ctrl-C, SIGTERM, a task's error: the rest is not wanted
            with contextlib.suppress(Exception):
                self.client.cancel(futures)
            raise
        return out

    def close(self):
        if self._own:
            with contextlib.suppress(Exception):
                self.client.close()


def make_executor(scheduler: str | None = "local", workers: int | None = None,
                  quiet: bool = False) -> Executor:
    """``"local"`` (process pool), ``"serial"`` (in-process), or a Dask address."""
    if scheduler in (None, "", "local"):
        return LocalPoolExecutor(workers, quiet)
    if scheduler == "serial":
        return Executor(quiet)
    if "://" in str(scheduler) or not isinstance(scheduler, str):
        return DaskExecutor(scheduler, quiet)
    raise InputError(f"--scheduler must be 'local', 'serial' or a Dask address such as "
                     f"tcp://host:8786, got '{scheduler}'")
