"""``/api/v1/sessions/{id}/report``: a session's clinical report (what the therapist prints
and signs), computed by :mod:`server.app.services.clinical_report`. Same access as every
session read (per clinic, 404 for another clinic's), audited as ``read_report``."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.app.access import ConsoleDep, UserDep, patient_for, session_for
from server.app.core.errors import answers
from server.app.core.ids import SessionId
from server.app.services import clinical_report, recordings

router = APIRouter(prefix="/api/v1/sessions", tags=["sessions"], responses=answers(401))


@router.get("/{session_id}/report", responses=answers(404))
def session_report(session_id: SessionId, who: UserDep, console: ConsoleDep) -> dict[str, Any]:
    """Patient code, date, therapist, device, routine and its settings; the dose
    (repetitions or gait cycles done of planned, active and paused time, cycle duration or
    gait period, amplitude); per leg and joint the ROM reached over the routine (before any
    stop) against the routine's target and the patient's previous finished session of the
    same routine, the tracking RMS and worst error, the peak applied torque (after the cap)
    against the cap; the pauses, stops and faults in words with their time into the
    session; pain, comfort and notes; the technical figures under ``details``. SI, except
    fields ending ``_deg`` (clinical degrees)."""
    row = recordings.with_loop_health(console.storage, session_for(console, who, session_id))
    patient = patient_for(console, who, row.patient_id)
    report = clinical_report.session_report(console.storage, row, patient, console.catalogue)
    console.storage.accounts.audit(who.user_id, "read_report", "session", session_id)
    return report
