"""``/api/v1/users`` and ``/api/v1/clinics``: administrators only."""

from __future__ import annotations

import sqlite3

from fastapi import APIRouter, HTTPException, status

from server.app.access import AdminDep, ConsoleDep
from server.app.schemas import ClinicIn, ClinicOut, UserIn, UserOut, UserPatch

router = APIRouter(prefix="/api/v1", tags=["users"])


@router.get("/users")
def list_users(who: AdminDep, console: ConsoleDep) -> list[UserOut]:
    console.store.audit(who.user_id, "read", "users", None)
    return [UserOut(**{**u, "disabled": bool(u["disabled"])})
            for u in console.store.list_users()]


@router.post("/users", status_code=201)
def create_user(body: UserIn, who: AdminDep, console: ConsoleDep) -> UserOut:
    if console.store.get_clinic(body.clinic_id) is None:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                            [{"loc": ["body", "clinic_id"], "msg": f"no clinic "
                              f"{body.clinic_id}", "type": "value_error"}])
    if console.store.user_by_name(body.username) is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"username {body.username!r} is taken")
    try:
        uid = console.store.create_user(body.clinic_id, body.username,
                                        console.passwords.hash(body.password), body.role)
    except sqlite3.IntegrityError:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"username {body.username!r} is taken") from None
    console.store.audit(who.user_id, "create", "user", uid, {"username": body.username,
                                                             "role": body.role})
    user = console.store.get_user(uid)
    assert user is not None
    return UserOut(**{k: user[k] for k in UserOut.model_fields if k != "disabled"},
                   disabled=bool(user["disabled"]))


@router.patch("/users/{user_id}")
def update_user(user_id: int, body: UserPatch, who: AdminDep, console: ConsoleDep) -> UserOut:
    user = console.store.get_user(user_id)
    if user is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no user {user_id}")
    if body.password is not None:
        console.store.set_password_hash(user_id, console.passwords.hash(body.password))
    if body.disabled is not None:
        if user_id == who.user_id and body.disabled:
            raise HTTPException(status.HTTP_409_CONFLICT, "you cannot disable yourself")
        console.store.set_user_disabled(user_id, body.disabled)
    console.store.audit(who.user_id, "update", "user", user_id,
                        {"password": body.password is not None, "disabled": body.disabled})
    user = console.store.get_user(user_id)
    assert user is not None
    return UserOut(**{k: user[k] for k in UserOut.model_fields if k != "disabled"},
                   disabled=bool(user["disabled"]))


@router.get("/clinics")
def list_clinics(who: AdminDep, console: ConsoleDep) -> list[ClinicOut]:
    return [ClinicOut(**c) for c in console.store.list_clinics()]


@router.post("/clinics", status_code=201)
def create_clinic(body: ClinicIn, who: AdminDep, console: ConsoleDep) -> ClinicOut:
    try:
        cid = console.store.create_clinic(body.name)
    except sqlite3.IntegrityError:
        raise HTTPException(status.HTTP_409_CONFLICT, f"clinic {body.name!r} exists") from None
    console.store.audit(who.user_id, "create", "clinic", cid, {"name": body.name})
    clinic = console.store.get_clinic(cid)
    assert clinic is not None
    return ClinicOut(**clinic)
