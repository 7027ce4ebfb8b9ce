"""``/api/v1/patients``: the clinic's patients, every profile version, progress.

An update stores a new version (the old ones stay readable); archiving hides a patient from
the default list without deleting anything. Every read and write is audited.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, status

from exocore.session import ROUTINE_DEVICES
from server.app.access import ConsoleDep, UserDep, patient_for
from server.app.core.errors import answers, unprocessable
from server.app.core.ids import PatientId
from server.app.core.schemas import PatientIn, PatientOut, PatientPage, PatientVersion
from server.app.services.recordings import ROM_REACHED_PART
from server.app.services.session_preview import effective_rom
from server.storage.patients import Patient
from server.storage.sessions import SessionRow

router = APIRouter(prefix="/api/v1/patients", tags=["patients"], responses=answers(401))


def patient_out(row: Patient) -> PatientOut:
    return PatientOut(**asdict(row))


@router.get("")
def list_patients(who: UserDep, console: ConsoleDep,
                  search: Annotated[str | None, Query(max_length=64)] = None,
                  offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
                  limit: Annotated[int, Query(ge=1, le=500)] = 50,
                  archived: bool = False) -> PatientPage:
    rows, total = console.storage.patients.page(who.clinic_id, search, offset, limit, archived)
    console.storage.accounts.audit(who.user_id, "list", "patient", None,
                                   {"search": search, "ids": [r.id for r in rows]})
    return PatientPage(items=[patient_out(r) for r in rows], total=total, offset=offset,
                       limit=limit)


@router.post("", status_code=201, responses=answers(413))
def create_patient(body: PatientIn, who: UserDep, console: ConsoleDep) -> PatientOut:
    if console.storage.patients.code_taken(who.clinic_id, body.code, None):
        raise unprocessable(["body", "code"], f"patient code {body.code!r} is already used "
                            "in this clinic")
    profile = body.model_dump(mode="json")
    pid = console.storage.patients.create(who.clinic_id, body.code, body.name, profile,
                                          who.user_id)
    console.storage.accounts.audit(who.user_id, "create", "patient", pid, {"version": 1})
    return patient_out(patient_for(console, who, pid))


@router.get("/{patient_id}", responses=answers(404))
def read_patient(patient_id: PatientId, who: UserDep, console: ConsoleDep) -> PatientOut:
    row = patient_for(console, who, patient_id)
    console.storage.accounts.audit(who.user_id, "read", "patient", patient_id)
    return patient_out(row)


@router.put("/{patient_id}", responses=answers(
    404, 409, 413, _409="the patient is archived"))
def update_patient(patient_id: PatientId, body: PatientIn, who: UserDep,
                   console: ConsoleDep) -> PatientOut:
    row = patient_for(console, who, patient_id)
    if row.archived:
        raise HTTPException(status.HTTP_409_CONFLICT, f"patient {patient_id} is archived")
    if console.storage.patients.code_taken(who.clinic_id, body.code, patient_id):
        raise unprocessable(["body", "code"], f"patient code {body.code!r} is already used "
                            "in this clinic")
    old = row.profile
    profile = body.model_dump(mode="json")
    version = console.storage.patients.update(patient_id, body.code, body.name, profile,
                                              who.user_id, clinic_id=who.clinic_id)
    changed = sorted(k for k in profile if profile[k] != old.get(k))
    console.storage.accounts.audit(who.user_id, "update", "patient", patient_id,
                                   {"version": version, "changed": changed,
                                    "limits_changed": "torque_caps" in changed or "rom" in changed})
    return patient_out(patient_for(console, who, patient_id))


@router.post("/{patient_id}/archive", responses=answers(404))
def archive_patient(patient_id: PatientId, who: UserDep, console: ConsoleDep) -> PatientOut:
    patient_for(console, who, patient_id)
    console.storage.patients.archive(patient_id, clinic_id=who.clinic_id)
    console.storage.accounts.audit(who.user_id, "archive", "patient", patient_id)
    return patient_out(patient_for(console, who, patient_id))


@router.get("/{patient_id}/versions", responses=answers(404))
def patient_versions(patient_id: PatientId, who: UserDep, console: ConsoleDep
                     ) -> list[PatientVersion]:
    patient_for(console, who, patient_id)
    console.storage.accounts.audit(who.user_id, "read_versions", "patient", patient_id)
    return [PatientVersion(**asdict(v)) for v in
            console.storage.patients.versions(patient_id, clinic_id=who.clinic_id)]


@router.get("/{patient_id}/progress", responses=answers(404))
def patient_progress(patient_id: PatientId, who: UserDep, console: ConsoleDep) -> dict[str, Any]:
    """Per session, oldest first: its number among the patient's sessions (``number``, 1 for
    the first), date, routine, status, whether it ran to its end (``completed``: status
    ``finished``; a stopped, e-stopped, faulted, interrupted or failed session is not, and
    a trend is drawn through the completed ones only), length, pain and comfort scores, and
    per joint (``left_knee``/``right_knee`` … for both legs) its tracking RMS (degrees),
    peak torque, and ROM: reached (the measured angle's min and max over the session's
    active part before any E-STOP, fault or stop sequence), the patient's measured one, the
    effective one (device ∩ measured) the session was planned with and the usable one (the
    effective ROM less the braking margin ``rom_margin_rad`` at each end, what the routine
    is fitted into) — clinical angles in radians, ``[min, max]``. The reached ROM is stored
    with the session's metrics when it ends; a session recorded before it was (or one
    without metrics), and a session that did not complete whose stored figure was taken
    over its stop's swing too (stored before the reached ROM stopped at the first stop),
    have ``rom_reached_rad = null``."""
    patient_for(console, who, patient_id)
    rows, _ = console.storage.sessions.page(who.clinic_id, patient_id, None, 0, 10000)
    sessions = [_progress_entry(number, s)
                for number, s in enumerate(reversed(rows), start=1)]
    console.storage.accounts.audit(who.user_id, "read_progress", "patient", patient_id)
    return {"patient_id": patient_id, "sessions": sessions, "count": len(sessions),
            "units": {"rom_reached_rad": "rad", "rom_measured_rad": "rad",
                      "rom_effective_rad": "rad", "rom_usable_rad": "rad",
                      "rom_margin_rad": "rad", "duration_s": "s",
                      "tracking_rmse_deg": "°", "torque_peak_nm": "N·m"}}


def _progress_entry(number: int, s: SessionRow) -> dict[str, Any]:
    metrics = s.metrics or {}
    joints = metrics.get("joints") or {}
    completed = s.status == "finished"
    # A stopped session's figure stored over its whole recording includes the leg's swing
    # after the stop (an E-STOP's fall can pass the effective ROM): not shown as reached.
    trusted = completed or metrics.get("rom_reached_part") == ROM_REACHED_PART
    reached = (metrics.get("rom_reached") or {}) if trusted else {}
    planned = _planned_rom(s.config or {})
    margin = _rom_margin(s.config or {})
    legs = s.legs_run
    entries = {}
    for name, m in joints.items():
        leg, _, joint = name.rpartition("_") if legs == "both" else (legs, "", name)
        got = reached.get(name)
        measured, effective = planned.get(joint, (None, None))
        entries[name] = {
            "joint": joint, "leg": leg,
            "tracking_rmse_deg": (math.degrees(m["rmse"])
                                  if m.get("rmse") is not None else None),
            "torque_peak_nm": m.get("torque_peak"),
            "rom_reached_rad": [got["min"], got["max"]] if got else None,
            "rom_measured_rad": measured, "rom_effective_rad": effective,
            "rom_usable_rad": (None if effective is None or margin is None
                               else [effective[0] + margin, effective[1] - margin]),
            "rom_margin_rad": margin}
    return {
        "session_id": s.id, "number": number, "created_at": s.created_at,
        "routine": s.routine, "legs_run": legs, "status": s.status, "completed": completed,
        "fault": s.fault, "pain_score": s.pain_score, "comfort_score": s.comfort_score,
        "duration_s": (s.ended_at - s.started_at if s.ended_at and s.started_at else None),
        "joints": entries,
    }


def _rom_margin(config: dict[str, Any]) -> float | None:
    """[rad] the braking margin a stored session configuration kept free at each end of the
    effective ROM (none under the paper's conditions), or None when it does not say."""
    session = config.get("session") or {}
    if session.get("paper_conditions"):
        return 0.0
    margin = session.get("rom_margin")
    return None if margin is None else float(margin)


def _planned_rom(config: dict[str, Any]
                 ) -> dict[str, tuple[list[float] | None, list[float] | None]]:
    """Per joint of a stored session configuration: the patient's measured ROM (None when
    the profile had none) and the effective ROM, the device's ROM ∩ the measured one (the
    core's planning also keeps a braking margin free inside it), clinical radians."""
    session = config.get("session") or {}
    device = ROUTINE_DEVICES.get(session.get("routine", ""))
    if device is None:
        return {}
    patient = session.get("patient") or {}
    lows, highs = patient.get("rom_min"), patient.get("rom_max")
    measured = ([[float(lo), float(hi)] for lo, hi in zip(lows, highs, strict=True)]
                if lows and highs else [None] * len(device.joints))
    effective = effective_rom(device, lows, highs)
    return {j.name: (measured[i], list(effective[i])) for i, j in enumerate(device.joints)}
