"""Path parameters that name a stored object: a positive SQLite rowid.

SQLite's INTEGER is a signed 64-bit number; a larger id cannot name a row and, passed to
the driver, overflows (an ``OverflowError``, a 500). Declaring the range refuses it with a 422
naming the parameter before any query runs.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Path

#: The largest rowid SQLite can store.
MAX_ROWID = 2**63 - 1


def object_id(name: str) -> object:
    """``Path`` bounds for an id parameter called ``name`` (1 to 2^63 − 1)."""
    return Path(ge=1, le=MAX_ROWID, description=f"the {name}'s id (1 to 2^63 - 1)")


PatientId = Annotated[int, object_id("patient")]
SessionId = Annotated[int, object_id("session")]
RoutineId = Annotated[int, object_id("routine")]
UserId = Annotated[int, object_id("user")]
TokenId = Annotated[int, object_id("API token")]
