"""One BLAS thread: at this project's matrix sizes (~100-1000 unknowns) multithreaded BLAS is much
slower, and on a loaded machine catastrophically so (the measurement is in docs/performance.md,
"Small measurements behind design choices").

Environment variables only act before numpy is first imported; hosts (fmpy, FMU importers, user
scripts) usually import numpy first, so the limit is also applied at run time with threadpoolctl.
Set ROTORBEARING_BLAS_THREADS to another number to override (process-wide).
"""
from __future__ import annotations

import os

_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_applied = None  # result of the first default call (True if threadpoolctl applied the limit)


def threads() -> int:
    return max(1, int(os.environ.get("ROTORBEARING_BLAS_THREADS", "1")))


def set_environment() -> None:
    """Before numpy is imported: ask for one BLAS thread unless the user chose otherwise."""
    for var in _VARS:
        os.environ.setdefault(var, str(threads()))


def limit_blas_threads(n: int | None = None) -> bool:
    """Process-wide limit of the BLAS thread pools already loaded: ``n`` threads, or :func:`threads`
    (ROTORBEARING_BLAS_THREADS, default 1) applied once when ``n`` is None. True if threadpoolctl applied it."""
    global _applied
    if n is None and _applied is not None:
        return _applied
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # the environment variables are then the only lever
        ok = False
    else:
        threadpool_limits(limits=threads() if n is None else max(1, int(n)), user_api="blas")
        ok = True
    if n is None:
        _applied = ok
    return ok
