"""The API's error shape: FastAPI's 422 ``detail`` list, also for the core's ConfigError."""

from __future__ import annotations

import re
from typing import Any

from fastapi import HTTPException, status
from pydantic import BaseModel

from exocore.validation import ConfigError
from server.app.core.body_limit import JSON_BODY_LIMIT, MAX_UPLOAD_BYTES


def error_loc(field: str, nested: dict[str, dict[str, Any]] | None = None
              ) -> list[str | int]:
    """``patient.rom_min[0]`` → ``["body", "patient", "rom_min", 0]``; a field the request
    sent inside one of its ``nested`` dicts (``options``, ``gains``: the core names a gain
    ``K[1]``, the runtime an option ``session.plant``) is put under that dict's name."""
    parts: list[str | int] = []
    for name, index in re.findall(r"([^.\[\]]+)|\[(\d+)\]", field):
        parts.append(int(index) if index else name)
    # The runtime names a session setting from its own root (``session.plant``); the request
    # sent it in ``options``.
    inner = parts[1:] if len(parts) > 1 and parts[0] == "session" else parts
    for prefix, sent in (nested or {}).items():
        if inner and inner[0] in sent:
            return ["body", prefix, *inner]
    return ["body", *parts]


def unprocessable(loc: list[str | int], message: str, kind: str = "value_error"
                  ) -> HTTPException:
    return HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                         [{"loc": loc, "msg": message, "type": kind}])


def from_config_error(err: ConfigError, nested: dict[str, dict[str, Any]] | None = None
                      ) -> HTTPException:
    """The core's ConfigError as a 422 whose ``loc`` is its dotted field path."""
    return unprocessable(error_loc(err.field, nested), str(err), "config_error")


class ErrorOut(BaseModel):
    """An error that is not a field's: what went wrong, in words."""

    detail: str


#: The answers a route may give besides its success and the 422 (which FastAPI documents
#: itself, with its schema, on every route with a parameter or a body: ``detail[].loc`` names
#: the field), for the OpenAPI's ``responses=`` (so clients and fuzzers know them).
_ANSWERS: dict[int, str] = {
    401: "not logged in (no, or a wrong, cookie or API token)",
    403: "not allowed to the caller's role, or a cookie request without its X-CSRF-Token",
    404: "no such object in the caller's clinic (another clinic's answers the same)",
    409: "the object's state does not allow it (archived, not running, too many running)",
    413: f"request body over its limit: {JSON_BODY_LIMIT} bytes for a JSON document, "
         f"{MAX_UPLOAD_BYTES} for a routine upload (the detail says it)",
    429: "too many attempts: wait (Retry-After) and try again",
}


def answers(*codes: int, **described: str) -> dict[int | str, dict[str, Any]]:
    """``responses=`` for a route that may answer ``codes``; ``described``: a code's own
    description (``_409="the patient is archived"``)."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        out[code] = {"model": ErrorOut,
                     "description": described.get(f"_{code}", _ANSWERS[code])}
    return out
