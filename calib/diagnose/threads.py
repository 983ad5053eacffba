"""Limit the BLAS thread pool while the lab works on its (small) matrices.

The lab's matrices are a few thousand by a few hundred: one thread does them as fast as
several on an idle machine, and on a shared machine a multi-threaded OpenBLAS that
competes for cores was measured 10-20 times slower (benchmarks/bench_diagnose.py prints
both). ``blas_threads(1)`` sets every loaded OpenBLAS to one thread and restores the old
count on exit; where no OpenBLAS is found it does nothing.
"""

from __future__ import annotations

import contextlib
import ctypes

_SETTERS = ("openblas_set_num_threads", "scipy_openblas_set_num_threads",
            "scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_")
_GETTERS = ("openblas_get_num_threads", "scipy_openblas_get_num_threads",
            "scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_")


def _openblas_libs() -> list:
    try:
        with open("/proc/self/maps", encoding="utf-8") as f:
            paths = {line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line}
    except OSError:
        return []
    out = []
    for p in sorted(paths):
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        setter = next((getattr(lib, s) for s in _SETTERS if hasattr(lib, s)), None)
        getter = next((getattr(lib, s) for s in _GETTERS if hasattr(lib, s)), None)
        if setter is not None and getter is not None:
            getter.restype = ctypes.c_int
            out.append((setter, getter))
    return out


@contextlib.contextmanager
def blas_threads(n: int | None = 1):
    """Context manager: BLAS with ``n`` threads inside (``None`` leaves it alone)."""
    if n is None:
        yield
        return
    libs = _openblas_libs()
    old = [g() for _, g in libs]
    try:
        for s, _ in libs:
            s(int(n))
        yield
    finally:
        for (s, _), o in zip(libs, old):
            s(int(o))
