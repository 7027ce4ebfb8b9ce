"""Spawning worker processes (the loop process, the sweep's workers).

``OPENBLAS_NUM_THREADS`` = 1 in the children: the control path is single-threaded numba, and
OpenBLAS's idle worker threads busy-wait after each small linear-algebra call and, on a
2-core machine, steal the core the 1 kHz loop needs (seen as blas_thread_server in `perf`).
A child reads the variable when it loads numpy, so it is set around the spawn and restored
after: nothing changes this process's environment for good (no import-time side effect).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

BLAS_THREADS = "OPENBLAS_NUM_THREADS"


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """``OPENBLAS_NUM_THREADS`` = 1 (unless the user set it) for processes spawned inside;
    restored on leaving."""
    before = os.environ.get(BLAS_THREADS)
    os.environ.setdefault(BLAS_THREADS, "1")
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(BLAS_THREADS, None)
