"""Compilation options shared by every numba kernel of the control path.

* ``cache``: compiled code is stored beside the sources, so only the first run compiles;
* ``error_model="numpy"``: a division by zero gives inf/NaN instead of raising — the control
  path must never raise; the simulator checks the state for non-finite values instead;
* ``fastmath={"contract"}``: fused multiply-add only. NaN/inf semantics are kept (no
  ``nnan``/``ninf``), so the finiteness checks stay meaningful.
"""

from typing import Any

KERNEL_OPTIONS: dict[str, Any] = {"cache": True, "error_model": "numpy",
                                  "fastmath": {"contract"}}
