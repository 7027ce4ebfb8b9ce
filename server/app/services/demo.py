"""``exoconsole serve --demo``: a clinic with synthetic patients and recorded sessions.

The recordings are offline simulations of each patient's session (the core's simulator, as
a preview runs it) written as the runtime's sample records, so every page — history,
progress, replay, export — has something real to show at once. The demo login is printed.
Seeding happens once per database (it is skipped when the demo user exists).
"""

from __future__ import annotations

import logging
import time
from importlib.metadata import version
from typing import Any

import numpy as np

from exocore.catalogue import Catalogue
from exocore.runtime.samples import LEG_CODES, N_INTERNALS, empty_samples
from exocore.runtime.states import STATES, SessionState
from exocore.service import leg_names
from exocore.session import ROUTINE_DEVICES, SessionResult, run_session
from server.app.core.schemas import PatientIn
from server.app.core.security import Passwords
from server.app.services import recordings
from server.app.services.session_configs import plan_session
from server.storage import SAMPLE_CODEC, Storage, encode_chunk

logger = logging.getLogger(__name__)

DEMO_USER = "demo"
DEMO_PASSWORD = "demo-password"
DEMO_CLINIC = "Demo clinic"

PATIENTS: tuple[dict[str, Any], ...] = (
    {"code": "ACL-001", "sex": "female", "height_m": 1.66, "mass_kg": 61.0, "birth_year": 1994,
     "affected_side": "right", "diagnosis": "ACL reconstruction", "acl_grade": 3,
     "shank_m": 0.43, "foot_m": 0.24,
     "rom": {"knee": {"min_deg": 5.0, "max_deg": 95.0}, "ankle": {"min_deg": 5.0,
                                                                   "max_deg": 60.0}}},
    {"code": "ACL-002", "sex": "male", "height_m": 1.82, "mass_kg": 84.0, "birth_year": 1988,
     "affected_side": "left", "diagnosis": "ACL sprain", "acl_grade": 2},
    {"code": "GAIT-001", "sex": "male", "height_m": 1.75, "mass_kg": 72.0, "birth_year": 1961,
     "affected_side": "both", "diagnosis": "incomplete spinal cord injury",
     "thigh_m": 0.40, "shank_m": 0.45, "gait_amplitude": 0.5},
)
_RUNNING = next(i for i, s in enumerate(STATES) if s is SessionState.RUNNING)


def result_records(result: SessionResult, leg: str) -> np.ndarray:
    """An offline simulation as the runtime's sample records (what a replay reads)."""
    r = result.results[leg]
    n = max(r.completed, 2)
    s = empty_samples(n)
    dt = result.plan.config.dt
    s["t"] = r.t[:n]
    s["wall"] = r.t[:n]
    s["period"] = np.round(r.t[:n] / dt).astype(np.int64)
    s["state"] = _RUNNING
    s["torque_on"] = 1
    s["leg"] = LEG_CODES[leg]
    s["q"] = r.x[:n, 0:2]
    s["qd"] = r.x[:n, 2:4]
    s["q_ref"] = r.ref[:n, 0:2]
    s["qd_ref"] = r.ref[:n, 2:4]
    s["tau_cmd"] = r.tau_cmd[:n]
    s["tau"] = r.tau[:n]
    s["tau_meas"] = np.nan
    k = min(N_INTERNALS, r.internals.shape[1])
    s["internals"][:, :k] = r.internals[:n, :k]
    return s


def seed_demo(storage: Storage, passwords: Passwords, catalogue: Catalogue) -> None:
    accounts = storage.accounts
    if accounts.user_by_name(DEMO_USER) is not None:
        return
    admin = accounts.user_by_name("demo-admin")
    clinic_id = admin.clinic_id if admin else accounts.create_clinic(DEMO_CLINIC).id
    hashed = passwords.hash(DEMO_PASSWORD)
    if admin is None:
        accounts.create_user(clinic_id, "demo-admin", hashed, "admin")
    uid = accounts.create_user(clinic_id, DEMO_USER, hashed, "therapist")
    for doc in PATIENTS:
        profile = PatientIn(**doc).model_dump(mode="json")
        pid = storage.patients.create(clinic_id, doc["code"], None, profile, uid)
        routine = "gait" if doc["code"].startswith("GAIT") else "acl"
        for k in range(2):
            request = {"routine": routine, "pace": "fast", "device": "sim",
                       "duration_s": 20.0, "options": {"seed": k}}
            planned = plan_session(profile, request, catalogue)
            result = run_session(planned.runtime.session)
            legs = leg_names(planned.legs_run)
            records = {leg: result_records(result, leg) for leg in legs}
            metrics = dict(result.metrics)
            metrics["rom_reached"] = {
                key: value for leg in legs for key, value in recordings.rom_reached(
                    ROUTINE_DEVICES[routine], records[leg]["q"],
                    f"{leg}_" if len(legs) > 1 else "").items()}
            now = time.time() - (2 - k) * 86400.0
            sid = storage.sessions.create(
                patient_id=pid, clinic_id=clinic_id, patient_version=1, created_by=uid,
                status="finished", routine=routine, device="sim", pace="fast",
                legs_requested=planned.legs_requested, legs_run=planned.legs_run,
                config=planned.runtime.to_dict(), config_hash=planned.config_hash,
                software_version=version("exoconsole"), rate_hz=1000.0, created_at=now,
                # as long as the recording: the session's length on the patient's page
                started_at=now, ended_at=now + float(np.ptp(records[legs[0]]["t"])),
                metrics=metrics, skipped_periods=0, pain_score=2 - k,
                loop_health=recordings.loop_health_document(
                    # An offline simulation keeps every period: none missed or skipped.
                    {"periods": int(records[legs[0]].size), "missed_deadlines": 0,
                     "skipped_periods": 0, "skips": []}, records),
                comfort_score=7 + k, notes="demo: an offline simulation of this session",
                internal_names=list(result.results[legs[0]].internal_names))
            for leg in legs:
                for seq, start in enumerate(range(0, records[leg].size, 1000)):
                    chunk = records[leg][start:start + 1000]
                    storage.samples.add_chunk(sid, leg, seq, float(chunk["t"][0]),
                                              float(chunk["t"][-1]), int(chunk.size),
                                              SAMPLE_CODEC, encode_chunk(chunk)).result(30.0)
            storage.events.add(sid, "ended", {"status": "finished", "demo": True}, t=20.0)
    logger.warning("demo: log in as %r with password %r (therapist) or 'demo-admin' "
                   "(administrator)", DEMO_USER, DEMO_PASSWORD)
