"""The ``exoconsole`` console script: the process edge, where configuration from the
environment belongs.

Before numpy loads (``server.cli.main`` is imported after): one BLAS thread for this process,
unless the user set one (see :mod:`exocore.spawn` for why); the loop and sweep processes get
the same where they are spawned. Importing a server module changes nothing.
"""

from __future__ import annotations

import os

from exocore.spawn import BLAS_THREADS


def main() -> int:
    os.environ.setdefault(BLAS_THREADS, "1")
    from server.cli.main import main as cli_main

    return cli_main()
