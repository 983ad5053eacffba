"""BLAS thread limits for calib's small matrices (one helper, through ``threadpoolctl``).

Multi-threaded BLAS gains little on the matrices of a calibration or a diagnosis (hundreds
to a few thousand rows by hundreds of columns) and loses badly when the cores are shared:
OpenBLAS threads spin while they wait. Measured on the two shared cores of the development
machine, the identification tests took 4 s single-threaded and 97 s with two threads, and
``diagnose`` was 4-17 times slower with BLAS's own setting than with one thread
(``python benchmarks/bench_diagnose.py`` prints that ratio). So identification methods run
single-threaded on small problems (:func:`blas_threads_for_size`), and the model lab
(``diagnose``, its report, ``run_lab``) and the paper study run on one thread
(:func:`blas_threads`).
"""

from __future__ import annotations

import contextlib

from threadpoolctl import ThreadpoolController

#: problems with fewer floating-point operations per linearisation (m * P^2) run on one thread
SINGLE_THREAD_FLOPS = 2e9


def blas_threads(n_threads: int | None = 1):
    """Context manager: every loaded BLAS (NumPy's and SciPy's OpenBLAS, MKL, ...) runs
    ``n_threads`` threads inside and gets its old setting back on exit; ``None`` leaves the
    setting alone."""
    if n_threads is None:
        return contextlib.nullcontext()
    # SciPy's BLAS is a library of its own, loaded with scipy.linalg: load it now so that
    # it is limited too (calib imports SciPy lazily, to start light commands fast)
    import scipy.linalg  # noqa: F401

    return ThreadpoolController().limit(limits=int(n_threads), user_api="blas")


def blas_threads_for_size(n_rows: int, n_params: int):
    """One BLAS thread for a least-squares problem of ``n_rows`` x ``n_params`` whose normal
    equations cost less than :data:`SINGLE_THREAD_FLOPS`, else no change."""
    small = float(n_rows) * float(n_params) ** 2 < SINGLE_THREAD_FLOPS
    return blas_threads(1 if small else None)
