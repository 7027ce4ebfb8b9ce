"""The API's error shape: FastAPI's 422 ``detail`` list, also for the core's ConfigError."""

from __future__ import annotations

from typing import Any

from fastapi import HTTPException, status

from exocore.validation import ConfigError
from server.app.session_configs import error_loc


def unprocessable(loc: list[str | int], message: str, kind: str = "value_error"
                  ) -> HTTPException:
    return HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                         [{"loc": loc, "msg": message, "type": kind}])


def from_config_error(err: ConfigError, nested: dict[str, dict[str, Any]] | None = None
                      ) -> HTTPException:
    """The core's ConfigError as a 422 whose ``loc`` is its dotted field path."""
    return unprocessable(error_loc(err.field, nested), str(err), "config_error")
