"""exoconsole server: the command line now; the FastAPI app, storage and viewer come next.

Depends on :mod:`exocore`, never the other way round.
"""

import os

# Before numpy loads (importing any server module runs this first): one BLAS thread. The
# control path is single-threaded numba; OpenBLAS's idle worker threads busy-wait after each
# small linear-algebra call and, on a 2-core machine, steal the core the 1 kHz loop needs
# (seen as blas_thread_server in `perf`). This is the process edge, where configuration
# from the environment belongs; a value the user set is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
