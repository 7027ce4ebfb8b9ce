"""First run: the one-time setup link creates the system administrator and their clinic."""

from __future__ import annotations

import hmac

from fastapi import APIRouter, HTTPException, status

from server.app.access import ConsoleDep
from server.app.core.errors import answers
from server.app.core.schemas import Me, SetupIn, SetupStatus
from server.app.core.settings import RESEARCH_NOTICE

router = APIRouter(prefix="/api/v1/setup", tags=["setup"])


@router.get("")
def setup_status(console: ConsoleDep) -> SetupStatus:
    return SetupStatus(needed=console.still_needs_setup(), notice=RESEARCH_NOTICE)


@router.post("", status_code=201, responses=answers(
    403, 409, 413, _403="wrong setup token", _409="setup has already been done"))
def setup(body: SetupIn, console: ConsoleDep) -> Me:
    token = console.setup_token if console.still_needs_setup() else None
    if token is None:
        raise HTTPException(status.HTTP_409_CONFLICT, "setup has already been done")
    if not hmac.compare_digest(body.token, token):
        raise HTTPException(status.HTTP_403_FORBIDDEN,
                            "wrong setup token (use the link `exoconsole serve` printed)")
    try:
        uid = console.storage.accounts.create_system_admin(body.clinic, body.username,
                                                           console.passwords.hash(body.password))
    except PermissionError as err:
        raise HTTPException(status.HTTP_409_CONFLICT, str(err)) from None
    console.setup_token = None
    user = console.storage.accounts.user(uid)
    assert user is not None
    console.storage.accounts.audit(uid, "setup", "user", uid, {"clinic": body.clinic})
    return Me(id=uid, username=user.username, role=user.role,
              clinic_id=user.clinic_id, clinic=body.clinic, via="setup",
              notice=RESEARCH_NOTICE)
