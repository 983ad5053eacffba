"""BLAS thread limits for small problems.

Multi-threaded BLAS gains little on the (hundreds x hundreds) matrices of a typical
calibration and loses badly when the cores are shared (OpenBLAS threads spin while waiting:
measured here, the identification tests took 4 s single-threaded and 97 s with two threads
on a loaded 2-core machine). Small problems therefore run single-threaded, through
``threadpoolctl`` when it is installed (without it nothing changes).
"""

from __future__ import annotations

import contextlib

#: problems with fewer floating-point operations per linearisation (m * P^2) run on one thread
SINGLE_THREAD_FLOPS = 2e9


_CONTROLLER = []


def _controller():
    """One cached ``threadpoolctl.ThreadpoolController`` (None without threadpoolctl)."""
    if not _CONTROLLER:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:
            _CONTROLLER.append(None)
        else:
            _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0]


def blas_threads(n_threads: int | None):
    """Context manager limiting BLAS to ``n_threads`` (None: no change)."""
    ctl = _controller() if n_threads is not None else None
    if ctl is None:
        return contextlib.nullcontext()
    return ctl.limit(limits=int(n_threads), user_api="blas")


def for_size(n_rows: int, n_params: int):
    """Single-threaded BLAS for a least-squares problem of ``n_rows`` x ``n_params`` whose
    normal equations cost less than :data:`SINGLE_THREAD_FLOPS`, else unchanged."""
    small = float(n_rows) * float(n_params) ** 2 < SINGLE_THREAD_FLOPS
    return blas_threads(1 if small else None)
