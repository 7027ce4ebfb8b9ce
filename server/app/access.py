"""Who is asking, and may they: cookie or bearer authentication, CSRF, roles, per-object checks.

Browser sessions are an opaque cookie (HttpOnly, SameSite=Strict) whose SHA-256 is stored;
a state-changing request with that cookie must also carry the session's CSRF token in
``X-CSRF-Token`` (SameSite already stops cross-site posts in current browsers; the token
covers the rest). Scripts use ``Authorization: Bearer <API token>`` and need no CSRF token
(a browser never attaches it on its own).

Roles (docs/security.md): a therapist reaches only the patients and sessions of their own
clinic; a clinic admin also manages that clinic's users, their tokens and its audit trail;
the system administrator (the account made at setup, never made by the demo) creates
clinics and manages users and audit across clinics. Patient data stays per clinic for every
role. Another clinic's object answers 404, exactly like a missing one, so ids do not leak
what exists; the refusal is audited.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, WebSocket, status
from starlette.concurrency import run_in_threadpool

from server.app.console import Console
from server.app.core.security import token_hash
from server.storage.accounts import User
from server.storage.patients import Patient
from server.storage.sessions import SessionRow

SESSION_COOKIE = "exo_session"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


@dataclass(frozen=True, slots=True)
class Principal:
    user_id: int
    username: str
    role: str  # therapist, admin or system
    clinic_id: int
    via: str  # "cookie" or "token"
    csrf: str | None = None
    #: The cookie's stored hash (a user changing their own password keeps this session).
    session_hash: str | None = None

    @property
    def is_admin(self) -> bool:
        """A clinic admin or the system administrator."""
        return self.role in ("admin", "system")

    @property
    def is_system(self) -> bool:
        return self.role == "system"

    @property
    def clinic_scope(self) -> int | None:
        """The clinic whose accounts and audit this principal manages (None: every one)."""
        return None if self.is_system else self.clinic_id


def get_console(request: Request) -> Console:
    console: Console = request.app.state.console
    return console


ConsoleDep = Annotated[Console, Depends(get_console)]


def principal(user: User, via: str, csrf: str | None = None,
              session_hash: str | None = None) -> Principal:
    return Principal(user.id, user.username, user.role, user.clinic_id, via, csrf,
                     session_hash)


def authenticate(console: Console, headers: Any, cookies: Any) -> Principal | None:
    """The principal behind a request's credentials (None: none or not valid)."""
    auth = headers.get("authorization")
    if auth:
        scheme, _, token = auth.partition(" ")
        if scheme.lower() != "bearer" or not token:
            return None
        user = console.storage.accounts.user_by_api_token(token_hash(token.strip()))
        if user is None or user.disabled:
            return None
        return principal(user, "token")
    cookie = cookies.get(SESSION_COOKIE)
    if cookie:
        hashed = token_hash(cookie)
        login = console.storage.accounts.web_login(hashed)
        if login is None or login.user.disabled or login.expires_at < time.time():
            return None
        return principal(login.user, "cookie", login.csrf, hashed)
    return None


def current_user(request: Request, console: ConsoleDep) -> Principal:
    who = authenticate(console, request.headers, request.cookies)
    if who is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "not logged in (log in, or send "
                            "'Authorization: Bearer <API token>')",
                            headers={"WWW-Authenticate": "Bearer"})
    if who.via == "cookie" and request.method not in SAFE_METHODS \
            and request.headers.get(CSRF_HEADER) != who.csrf:
        raise HTTPException(status.HTTP_403_FORBIDDEN,
                            f"missing or wrong {CSRF_HEADER} header (the csrf_token given at "
                            "login)")
    return who


UserDep = Annotated[Principal, Depends(current_user)]


def require_admin(who: UserDep) -> Principal:
    if not who.is_admin:
        raise HTTPException(status.HTTP_403_FORBIDDEN, "administrators only")
    return who


AdminDep = Annotated[Principal, Depends(require_admin)]


def require_system(who: UserDep) -> Principal:
    if not who.is_system:
        raise HTTPException(status.HTTP_403_FORBIDDEN,
                            "the system administrator only (the account made at setup)")
    return who


SystemDep = Annotated[Principal, Depends(require_system)]


def refuse_other_clinic(console: Console, who: Principal, object_type: str,
                        object_id: int, clinic_id: int) -> HTTPException:
    """Audit a reach into another clinic and answer as for a missing object."""
    console.storage.accounts.audit(who.user_id, "access_refused", object_type, object_id,
                                   {"object_clinic_id": clinic_id, "clinic_id": who.clinic_id})
    return HTTPException(status.HTTP_404_NOT_FOUND, f"no {object_type} {object_id}")


def patient_for(console: Console, who: Principal, patient_id: int) -> Patient:
    # Scoped in the query itself: another clinic's row never leaves the database here.
    row = console.storage.patients.get(patient_id, clinic_id=who.clinic_id)
    if row is not None:
        return row
    # Unscoped only to audit a refused reach across clinics.
    other = console.storage.patients.get(patient_id, clinic_id=None)
    if other is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no patient {patient_id}")
    raise refuse_other_clinic(console, who, "patient", patient_id, other.clinic_id)


def session_for(console: Console, who: Principal, session_id: int) -> SessionRow:
    # Scoped in the query itself: another clinic's row never leaves the database here.
    row = console.storage.sessions.get(session_id, clinic_id=who.clinic_id)
    if row is not None:
        return row
    # Unscoped only to audit a refused reach across clinics.
    other = console.storage.sessions.get(session_id, clinic_id=None)
    if other is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no session {session_id}")
    raise refuse_other_clinic(console, who, "session", session_id, other.clinic_id)


def other_station_refusal(console: Console, row: SessionRow) -> str | None:
    """Why this console may not command ``row``: it runs on another station (the message
    names it, and its URL when known), or None when it may (this station's, ended, or
    recorded before stations were). For a WebSocket's close reason as for a 409."""
    if row.station is None or row.station == console.settings.station:
        return None
    if row.ended_at is not None or row.status == "failed":
        return None  # nothing runs: the caller answers as for any ended session
    where = f" ({row.station_url})" if row.station_url else ""
    return f"session {row.id} runs on station {row.station}{where}: command it there"


def require_this_station(console: Console, row: SessionRow) -> None:
    """409 unless this station runs ``row``: only the station whose loop drives the
    exoskeleton commands it (start, stop, E-STOP, heartbeats, control)."""
    refusal = other_station_refusal(console, row)
    if refusal is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, refusal)


def user_for(console: Console, who: AdminDep, user_id: int) -> User:
    """A user the administrator may manage: their own clinic's (any clinic's for the system
    administrator); a clinic admin never manages the system administrator."""
    user = console.storage.accounts.user(user_id)
    if user is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no user {user_id}")
    if who.clinic_scope is not None and (user.clinic_id != who.clinic_scope
                                         or user.role == "system"):
        raise refuse_other_clinic(console, who, "user", user_id, user.clinic_id)
    return user


def websocket_principal(console: Console, ws: WebSocket) -> Principal | None:
    """The WebSocket's principal, or None when it must be refused (credentials or Origin).

    Browsers send cookies on cross-site WebSocket handshakes and SameSite does not stop a
    same-site attacker page, so the Origin must be one of ours; a client without an Origin
    header (a script) is judged on its credentials alone.
    """
    origin = ws.headers.get("origin")
    if origin is not None and origin not in console.allowed_origins(ws.headers.get("host")):
        return None
    return authenticate(console, ws.headers, ws.cookies)


#: The WebSocket close code for a refused connection (RFC 6455: policy violation).
POLICY_VIOLATION = 1008


async def accept_session_socket(ws: WebSocket, session_id: int
                                ) -> tuple[Console, Principal, SessionRow] | None:
    """Authenticate a session's WebSocket (cookie or bearer, Origin checked), accept it,
    and return (console, principal, session row); a caller who may not see the session is
    closed with 1008 and None is returned. Shared by the live and the heartbeat sockets."""
    console: Console = ws.app.state.console
    who = await run_in_threadpool(websocket_principal, console, ws)
    row = None
    if who is not None:
        # Scoped in the query (another clinic's session is refused and audited there).
        with contextlib.suppress(HTTPException):
            row = await run_in_threadpool(session_for, console, who, session_id)
    await ws.accept()
    if who is None or row is None:
        await ws.close(POLICY_VIOLATION, "not allowed" if who is None else
                       f"no session {session_id}")
        return None
    return console, who, row
