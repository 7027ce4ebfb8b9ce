"""The whole suite's set-up: compiled kernels that match the sources under test.

numba's disk cache (``cache=True``, exocore.kernel_options) keys each cached kernel by its
own source file's time stamp, not by the files of the kernels it calls and inlines: after
an edit of ``exocore/supervisor_kernel.py``, the loop's compiled steady period
(``exocore/runtime/period_kernel.py``, unchanged) still ran the old supervisor, and a test
run judged code that was no longer there. The suite keeps its compiled kernels in a cache
directory of its own per content of ``exocore/`` (``NUMBA_CACHE_DIR``, read when numba is
first imported, inherited by the loop processes the tests spawn): a changed source compiles
afresh, an unchanged tree reuses its cache.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

_EXOCORE = Path(__file__).resolve().parent.parent / "exocore"


def _sources_digest() -> str:
    digest = hashlib.sha256()
    for path in sorted(_EXOCORE.rglob("*.py")):
        digest.update(path.relative_to(_EXOCORE).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


if "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = str(Path(tempfile.gettempdir())
                                        / f"exocore-numba-{_sources_digest()}")
