"""``/api/v1/auth``: login (cookie + CSRF token), logout, me, and API tokens for scripts."""

from __future__ import annotations

import time

from fastapi import APIRouter, HTTPException, Request, Response, status

from server.app.access import SESSION_COOKIE, ConsoleDep, Principal, UserDep
from server.app.schemas import LoginIn, Me, TokenIn, TokenOut
from server.app.security import new_token, token_hash
from server.app.settings import RESEARCH_NOTICE

router = APIRouter(prefix="/api/v1/auth", tags=["auth"])


def _me(console: ConsoleDep, who: Principal, csrf: str | None) -> Me:
    clinic = console.store.get_clinic(who.clinic_id)
    return Me(id=who.user_id, username=who.username, role=who.role, clinic_id=who.clinic_id,
              clinic=clinic["name"] if clinic else "", via=who.via, csrf_token=csrf,
              notice=RESEARCH_NOTICE)


@router.post("/login", responses={401: {"description": "wrong credentials"},
                                  429: {"description": "too many failed attempts"}})
def login(body: LoginIn, request: Request, response: Response, console: ConsoleDep) -> Me:
    address = request.client.host if request.client else "unknown"
    keys = (f"user:{body.username}", f"addr:{address}")
    wait = console.limiter.retry_after(*keys)
    if wait > 0:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS,
                            f"too many failed logins; try again in {wait:.0f} s",
                            headers={"Retry-After": str(max(1, round(wait)))})
    user = console.store.user_by_name(body.username)
    ok = console.passwords.verify(user["password_hash"] if user else None,
                                 body.password)
    if not ok or user is None or user["disabled"]:
        console.limiter.failed(*keys)
        console.store.audit(user["id"] if user else None, "login_failed", "user",
                            user["id"] if user else None, {"username": body.username})
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong username or password")
    console.limiter.succeeded(*keys)
    cookie, csrf = new_token(), new_token()
    hours = console.settings.session_hours
    console.store.create_web_session(token_hash(cookie), int(user["id"]), csrf,
                                     time.time() + hours * 3600)
    response.set_cookie(SESSION_COOKIE, cookie, max_age=int(hours * 3600), httponly=True,
                        samesite="strict", secure=console.settings.secure_cookies, path="/")
    console.store.audit(int(user["id"]), "login", "user", int(user["id"]))
    who = Principal(int(user["id"]), user["username"], user["role"], int(user["clinic_id"]),
                    "cookie", csrf)
    return _me(console, who, csrf)


@router.post("/logout", status_code=204)
def logout(request: Request, response: Response, who: UserDep, console: ConsoleDep) -> None:
    cookie = request.cookies.get(SESSION_COOKIE)
    if cookie:
        console.store.delete_web_session(token_hash(cookie))
    response.delete_cookie(SESSION_COOKIE, path="/")
    console.store.audit(who.user_id, "logout", "user", who.user_id)


@router.get("/me")
def me(who: UserDep, console: ConsoleDep) -> Me:
    return _me(console, who, who.csrf)


@router.post("/tokens", status_code=201)
def create_token(body: TokenIn, who: UserDep, console: ConsoleDep) -> TokenOut:
    token = new_token()
    tid = console.store.create_api_token(who.user_id, body.name, token_hash(token))
    console.store.audit(who.user_id, "token_created", "api_token", tid, {"name": body.name})
    return TokenOut(id=tid, name=body.name, created_at=time.time(), token=token)


@router.get("/tokens")
def list_tokens(who: UserDep, console: ConsoleDep) -> list[TokenOut]:
    return [TokenOut(**row) for row in console.store.list_api_tokens(who.user_id)]


@router.delete("/tokens/{token_id}", status_code=204)
def revoke_token(token_id: int, who: UserDep, console: ConsoleDep) -> None:
    if not console.store.revoke_api_token(who.user_id, token_id):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no active token {token_id}")
    console.store.audit(who.user_id, "token_revoked", "api_token", token_id)
