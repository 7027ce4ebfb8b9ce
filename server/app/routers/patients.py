"""``/api/v1/patients``: the clinic's patients, every profile version, progress.

An update stores a new version (the old ones stay readable); archiving hides a patient from
the default list without deleting anything. Every read and write is audited.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, status

from server.app.access import ConsoleDep, UserDep, patient_for
from server.app.errors import unprocessable
from server.app.schemas import PatientIn, PatientOut, PatientPage, PatientVersion

router = APIRouter(prefix="/api/v1/patients", tags=["patients"])


def patient_out(row: dict[str, Any]) -> PatientOut:
    return PatientOut(**{**row, "archived": bool(row["archived"])})


@router.get("")
def list_patients(who: UserDep, console: ConsoleDep,
                  search: Annotated[str | None, Query(max_length=64)] = None,
                  offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
                  limit: Annotated[int, Query(ge=1, le=500)] = 50,
                  archived: bool = False) -> PatientPage:
    rows, total = console.store.list_patients(who.clinic_id, search, offset, limit, archived)
    console.store.audit(who.user_id, "list", "patient", None,
                        {"search": search, "ids": [r["id"] for r in rows]})
    return PatientPage(items=[patient_out(r) for r in rows], total=total, offset=offset,
                       limit=limit)


@router.post("", status_code=201, responses={409: {"description": "code taken"}})
def create_patient(body: PatientIn, who: UserDep, console: ConsoleDep) -> PatientOut:
    if console.store.patient_code_taken(who.clinic_id, body.code, None):
        raise unprocessable(["body", "code"], f"patient code {body.code!r} is already used "
                            "in this clinic")
    profile = body.model_dump(mode="json")
    pid = console.store.create_patient(who.clinic_id, body.code, body.name, profile,
                                       who.user_id)
    console.store.audit(who.user_id, "create", "patient", pid, {"version": 1})
    return patient_out(patient_for(console, who, pid))


@router.get("/{patient_id}")
def read_patient(patient_id: int, who: UserDep, console: ConsoleDep) -> PatientOut:
    row = patient_for(console, who, patient_id)
    console.store.audit(who.user_id, "read", "patient", patient_id)
    return patient_out(row)


@router.put("/{patient_id}")
def update_patient(patient_id: int, body: PatientIn, who: UserDep,
                   console: ConsoleDep) -> PatientOut:
    row = patient_for(console, who, patient_id)
    if row["archived"]:
        raise HTTPException(status.HTTP_409_CONFLICT, f"patient {patient_id} is archived")
    if console.store.patient_code_taken(who.clinic_id, body.code, patient_id):
        raise unprocessable(["body", "code"], f"patient code {body.code!r} is already used "
                            "in this clinic")
    old = row["profile"]
    profile = body.model_dump(mode="json")
    version = console.store.update_patient(patient_id, body.code, body.name, profile,
                                           who.user_id)
    changed = sorted(k for k in profile if profile[k] != old.get(k))
    console.store.audit(who.user_id, "update", "patient", patient_id,
                        {"version": version, "changed": changed,
                         "limits_changed": "torque_caps" in changed or "rom" in changed})
    return patient_out(patient_for(console, who, patient_id))


@router.post("/{patient_id}/archive")
def archive_patient(patient_id: int, who: UserDep, console: ConsoleDep) -> PatientOut:
    patient_for(console, who, patient_id)
    console.store.archive_patient(patient_id)
    console.store.audit(who.user_id, "archive", "patient", patient_id)
    return patient_out(patient_for(console, who, patient_id))


@router.get("/{patient_id}/versions")
def patient_versions(patient_id: int, who: UserDep, console: ConsoleDep
                     ) -> list[PatientVersion]:
    patient_for(console, who, patient_id)
    console.store.audit(who.user_id, "read_versions", "patient", patient_id)
    return [PatientVersion(**v) for v in console.store.patient_versions(patient_id)]


@router.get("/{patient_id}/progress")
def patient_progress(patient_id: int, who: UserDep, console: ConsoleDep) -> dict[str, Any]:
    """Per session, oldest first: date, routine, status, length, per-joint tracking (RMS,
    degrees) and peak torque, pain and comfort scores."""
    patient_for(console, who, patient_id)
    rows, _ = console.store.list_sessions(who.clinic_id, patient_id, None, 0, 10000)
    sessions = []
    for s in reversed(rows):
        joints = ((s.get("metrics") or {}).get("joints") or {})
        sessions.append({
            "session_id": s["id"], "created_at": s["created_at"], "routine": s["routine"],
            "status": s["status"], "pain_score": s["pain_score"],
            "comfort_score": s["comfort_score"],
            "duration_s": (s["ended_at"] - s["started_at"]
                           if s["ended_at"] and s["started_at"] else None),
            "joints": {name: {"tracking_rmse_deg": (math.degrees(m["rmse"])
                                                    if m.get("rmse") is not None else None),
                              "torque_peak_nm": m.get("torque_peak")}
                       for name, m in joints.items()},
        })
    console.store.audit(who.user_id, "read_progress", "patient", patient_id)
    return {"patient_id": patient_id, "sessions": sessions, "count": len(sessions)}
