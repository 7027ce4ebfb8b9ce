"""``/api/v1/patients/{id}/routines``: a patient's custom routines (uploaded CSV or .mot).

An upload is accepted only once it passes the core's checks for that patient (sample rate,
uniform steps, smoothness, and fitting the patient's effective ROM as recorded: the core
plans a session of it); a refusal names the file's line and column and stores nothing.
Accepted routines are listed, read (with their angles) and run as ``routine = "custom"``
with ``custom_routine_id`` in ``POST /sessions`` and ``/sessions/preview``. ``side=both``
uploads a two-leg table (each leg's own columns), validated as a session of both legs: each
leg against the patient's effective ROM (the profile's ROM is one per joint, the same for
both legs).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, Request, status
from fastapi.concurrency import run_in_threadpool

from exocore.routines.table import check_table
from exocore.session import ROUTINE_DEVICES
from exocore.session.patient import PatientProfile
from exocore.validation import ConfigError
from server.app.access import ConsoleDep, Principal, UserDep, patient_for
from server.app.console import Console
from server.app.core.errors import answers, unprocessable
from server.app.core.ids import PatientId, RoutineId
from server.app.services import custom_routines as cr
from server.app.services.session_configs import plan_session
from server.storage.custom_routines import CustomRoutine
from server.storage.patients import Patient

router = APIRouter(prefix="/api/v1/patients", tags=["routines"], responses=answers(401))

_UPLOAD_BODY: dict[str, Any] = {
    "requestBody": {"required": True, "content": {
        "text/csv": {"schema": {"type": "string"}},
        "text/plain": {"schema": {"type": "string"},
                       "description": "an OpenSim .mot (format=mot) or a CSV"}}}}


def _validate(console: Console, patient: Patient, body: bytes,
              source_format: Literal["csv", "mot"], device: str,
              side: cr.Side | None) -> tuple[cr.ParsedRoutine, str]:
    profile = patient.profile
    leg_side: cr.Side = side or (
        "l" if PatientProfile.from_document(profile).one_leg() == "left" else "r")
    try:
        parsed = cr.parse_upload(body, source_format, device, leg_side)
    except cr.UploadError as err:
        raise unprocessable(err.loc(), str(err), "upload_error") from None
    routine = cr.DEVICE_ROUTINES[device]
    try:
        check_table(parsed.rows, ROUTINE_DEVICES[routine].joint_names)
        # The patient's effective ROM, unscaled: the core plans a session of it (the same
        # planning a session of it will get; the ROM or the profile may change later, and
        # a session is then refused naming custom_routine_id).
        # A two-leg table is planned as a session of both legs: each leg's columns against
        # its effective ROM.
        plan_session(profile, {"routine": "custom", "custom_routine": {
            "routine": routine, "angle_table": parsed.rows},
            **({"legs": "both"} if parsed.two_legs else {})}, console.catalogue)
    except ConfigError as err:
        located = parsed.locate(err) if err.field.startswith("routine_table") else None
        if located is None:
            raise unprocessable(["body"], f"the routine cannot run for this patient: {err}",
                                "config_error") from None
        raise unprocessable(located.loc(), str(located), "config_error") from None
    return parsed, routine


def _routine_for(console: Console, who: Principal, patient_id: int, routine_id: int
                 ) -> CustomRoutine:
    patient_for(console, who, patient_id)
    row = console.storage.custom_routines.get(routine_id, clinic_id=who.clinic_id)
    if row is None or row.patient_id != patient_id:
        raise HTTPException(status.HTTP_404_NOT_FOUND,
                            f"no custom routine {routine_id} for patient {patient_id}")
    return row


@router.post("/{patient_id}/routines", status_code=201, openapi_extra=_UPLOAD_BODY,
             responses={**answers(404, 413),
                        422: {"description": "refused: the line, column and allowed range"}})
async def upload_routine(
        patient_id: PatientId, request: Request, who: UserDep, console: ConsoleDep,
        name: Annotated[str | None, Query(min_length=1, max_length=120,
                                          description="required")] = None,
        device: Annotated[Literal["knee_ankle", "gait_hip_knee"] | None, Query(
            description="required: the device whose two joints the file gives")] = None,
        format_: Annotated[Literal["csv", "mot"], Query(alias="format")] = "csv",
        side: Annotated[cr.Side | None, Query(
            description="the side's columns (r, l; default: the affected side), or both: "
                        "each leg's own (a two-leg table: .mot _l and _r columns, CSV "
                        "hip_left [deg] … hip_right [deg])")] = None
        ) -> dict[str, Any]:
    """Upload a custom routine (the body is the file): validated for this patient before
    it is stored."""
    # The patient first (another clinic's is a 404 whatever else is wrong), then the rest.
    patient = await run_in_threadpool(patient_for, console, who, patient_id)
    if patient.archived:
        raise unprocessable(["path", "patient_id"], f"patient {patient_id} is archived")
    if name is None:
        raise unprocessable(["query", "name"], "name is required (1 to 120 characters)")
    if device is None:
        raise unprocessable(["query", "device"], "device is required: one of "
                            f"{', '.join(cr.DEVICE_ROUTINES)}")
    body = await request.body()
    parsed, routine = await run_in_threadpool(_validate, console, patient, body, format_,
                                              device, side)
    t = [r[0] for r in parsed.rows]
    duration = t[-1] - t[0]
    rid = console.storage.custom_routines.add(
        clinic_id=who.clinic_id, patient_id=patient_id, name=name, device=device,
        routine=routine, source_format=format_, source_columns=parsed.columns,
        rate_hz=(len(t) - 1) / duration, n_samples=len(t), duration_s=duration,
        angle_table=[[r[0] - t[0], *r[1:]] for r in parsed.rows], user_id=who.user_id)
    console.storage.accounts.audit(who.user_id, "create", "custom_routine", rid,
                                   {"patient_id": patient_id, "n_samples": len(t),
                                    "legs": "both" if parsed.two_legs else "one"})
    row = console.storage.custom_routines.get(rid, clinic_id=who.clinic_id)
    assert row is not None
    return cr.describe(row)


@router.get("/{patient_id}/routines", responses=answers(404))
def list_routines(patient_id: PatientId, who: UserDep, console: ConsoleDep) -> dict[str, Any]:
    patient_for(console, who, patient_id)
    rows = console.storage.custom_routines.for_patient(patient_id, clinic_id=who.clinic_id)
    console.storage.accounts.audit(who.user_id, "list", "custom_routine", None,
                                   {"patient_id": patient_id, "ids": [r.id for r in rows]})
    return {"items": [cr.describe(r) for r in rows]}


@router.get("/{patient_id}/routines/{routine_id}", responses=answers(404))
def read_routine(patient_id: PatientId, routine_id: RoutineId, who: UserDep, console: ConsoleDep
                 ) -> dict[str, Any]:
    row = _routine_for(console, who, patient_id, routine_id)
    console.storage.accounts.audit(who.user_id, "read", "custom_routine", routine_id)
    return cr.describe(row, with_table=True)


def custom_routine_for(console: Console, who: Principal, patient_id: int,
                       routine_id: int | None) -> CustomRoutine | None:
    """The stored routine a session request names (None without one); 422 at
    ``custom_routine_id`` when it is not this patient's."""
    if routine_id is None:
        return None
    row = console.storage.custom_routines.get(routine_id, clinic_id=who.clinic_id)
    if row is None or row.patient_id != patient_id:
        raise unprocessable(["body", "custom_routine_id"],
                            f"no custom routine {routine_id} for patient {patient_id}")
    return row
