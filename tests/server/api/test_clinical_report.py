"""The clinical report (``GET /api/v1/sessions/{id}/report``): per joint and leg the ROM
reached in degrees over the routine itself (the recording's own samples, read back through
the samples endpoint: no lead-in, lead-out or stop) against the routine's target and the
patient's previous finished session of the same routine; the dose; the applied torque
against the cap (a command above a patient's cap is saturation, not a fault); pauses and
an E-STOP in words at their time into the session; a session without a recording; access
checked per clinic and the read audited."""

from __future__ import annotations

import json
import math
import sqlite3
import time
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from exocore.lifecycle import STATE_CODES
from server.app.services.demo import DEMO_PASSWORD, DEMO_USER
from tests.support.server import (
    PASSWORD,
    PATIENT,
    Console,
    build_app,
    login,
    wait_ended,
    wait_live_state,
)

#: The routine itself: running, or paused in it (not the lead-in or lead-out).
ROUTINE_CODES = [STATE_CODES["running"], STATE_CODES["paused"]]  # type: ignore[index]
IDLE = STATE_CODES["idle"]  # type: ignore[index]
ESTOPPED = STATE_CODES["estopped"]  # type: ignore[index]


def _report(c: TestClient, sid: int, h: dict[str, str] | None = None) -> dict[str, Any]:
    r = c.get(f"/api/v1/sessions/{sid}/report", headers=h or {})
    assert r.status_code == 200, r.text
    return dict(r.json())


def _samples(c: TestClient, sid: int, h: dict[str, str] | None = None
             ) -> dict[str, dict[str, np.ndarray]]:
    r = c.get(f"/api/v1/sessions/{sid}/samples", params={"channels": "t,state,fault,q_deg,tau"},
              headers=h or {})
    assert r.status_code == 200, r.text
    return {leg: {k: np.asarray(v, dtype=float) for k, v in cols.items()}
            for leg, cols in r.json()["legs"].items()}


def _routine_range(cols: dict[str, np.ndarray], j: int) -> tuple[float, float]:
    keep = np.isin(cols["state"], ROUTINE_CODES) & (cols["fault"] == 0)
    q = cols["q_deg"][keep, j]
    return float(q.min()), float(q.max())


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """One demo console (two recorded sessions per patient) for the read-only tests."""
    app = build_app(tmp_path_factory.mktemp("demo"), demo=True)
    with TestClient(app) as c:
        login(c, DEMO_USER, DEMO_PASSWORD)
        yield c


def test_a_bilateral_gait_report_has_rom_in_degrees_against_target_and_last_session(
        demo: TestClient) -> None:
    c = demo
    sessions = [s for s in c.get("/api/v1/sessions").json()["items"] if s["legs_run"] == "both"]
    older, newer = sorted(sessions, key=lambda s: s["created_at"])
    rep = _report(c, newer["id"])
    assert rep["patient"]["code"] == "GAIT-001" and rep["therapist"] == DEMO_USER
    assert rep["device"]["name"] == "gait_hip_knee" and rep["device"]["simulated"] is True
    assert rep["routine"]["name"] == "gait" and rep["routine"]["amplitude"] == 0.5
    assert rep["previous_session"]["id"] == older["id"]
    assert _report(c, older["id"])["previous_session"] is None  # the patient's first
    mine, theirs = _samples(c, newer["id"]), _samples(c, older["id"])
    assert [(j["leg"], j["joint"]) for j in rep["joints"]] == [
        ("left", "hip"), ("left", "knee"), ("right", "hip"), ("right", "knee")]
    for j in rep["joints"]:
        k = ("hip", "knee").index(j["joint"])
        lo, hi = _routine_range(mine[j["leg"]], k)
        assert (j["rom_reached_deg"]["min"], j["rom_reached_deg"]["max"]) == pytest.approx(
            (lo, hi), abs=1e-9)
        plo, phi = _routine_range(theirs[j["leg"]], k)
        assert (j["rom_previous_deg"]["min"], j["rom_previous_deg"]["max"]) == pytest.approx(
            (plo, phi), abs=1e-9)
        assert j["rom_span_change_deg"] == pytest.approx((hi - lo) - (phi - plo), abs=1e-9)
        # The target is the planned routine's range, which the gait tracks to within degrees.
        target = j["rom_target_deg"]
        assert target["max"] - target["min"] > 10.0
        assert abs(lo - target["min"]) < 3.0 and abs(hi - target["max"]) < 3.0
        covered = min(hi, target["max"]) - max(lo, target["min"])
        assert j["rom_of_target"] == pytest.approx(covered / (target["max"] - target["min"]))
        assert 0.9 < j["rom_of_target"] <= 1.0
        assert 0.0 < j["tracking_rms_deg"] <= j["tracking_worst_deg"] < 5.0
        peak = float(np.abs(mine[j["leg"]]["tau"][:, k]).max())
        assert j["torque_applied_peak"] == pytest.approx(peak)
        assert j["torque_cap"] == 20.0 and j["torque_within_cap"] is True
    dose = rep["dose"]
    assert dose["unit"] == "gait cycle" and dose["cycle_duration"] == 6.0
    assert dose["routine_time_planned"] == pytest.approx(20.0)
    # Whole cycles: three of 6 s in the 20-s routine, then a partial one of 2 s, run.
    assert dose["cycles_planned"] == 3 and dose["cycles_done"] == 3
    assert dose["partial_cycle"] == pytest.approx(2.0) and dose["partial_cycle_done"] is True
    assert rep["previous_session"]["legs_compared"] == ["left", "right"]
    assert rep["events"] == []  # nothing paused or stopped the demo's sessions
    assert (rep["pain_score"], rep["comfort_score"]) == (newer["pain_score"],
                                                         newer["comfort_score"])
    assert rep["details"]["schema_version"] == 1
    assert "chattering" in rep["details"]["joints"]["left_knee"]


def test_the_report_is_audited_and_refused_without_access(console: Console) -> None:
    c, h = console.client, console.headers
    r = c.post("/api/v1/sessions", json={"patient_id": console.patient_id, "pace": "fast",
                                         "duration_s": 2.0}, headers=h)
    assert r.status_code == 201, r.text
    sid = wait_ended(c, h, r.json()["id"])["id"]
    rep = _report(c, sid, h)
    assert rep["therapist"] == "admin" and rep["routine"]["name"] == "acl"
    audit = c.get("/api/v1/audit", params={"object_type": "session"}, headers=h).json()
    assert any(a["action"] == "read_report" and a["object_id"] == sid for a in audit["items"])
    assert c.get("/api/v1/sessions/999999/report", headers=h).status_code == 404
    anonymous = TestClient(console.app)
    assert anonymous.get(f"/api/v1/sessions/{sid}/report").status_code == 401
    r = c.post("/api/v1/clinics", json={"name": "Clinic B"}, headers=h)
    assert r.status_code == 201, r.text
    r = c.post("/api/v1/users", headers=h, json={
        "username": "admin_b", "password": PASSWORD, "role": "admin",
        "clinic_id": r.json()["id"]})
    assert r.status_code == 201, r.text
    other = TestClient(console.app)
    other_h = login(other, "admin_b")
    assert other.get(f"/api/v1/sessions/{sid}/report", headers=other_h).status_code == 404
    other.close()
    anonymous.close()


def test_a_command_above_the_patients_cap_is_applied_at_the_cap_and_is_no_fault(
        console: Console) -> None:
    """A knee cap of 14 N·m under the hybrid (whose command reaches the actuator's 20 N·m
    at full extension): the session finishes, the applied peak is the cap, not above it."""
    c, h = console.client, console.headers
    r = c.post("/api/v1/patients", json={**PATIENT, "code": "CAP-1",
                                         "torque_caps": {"knee": 14.0}}, headers=h)
    assert r.status_code == 201, r.text
    r = c.post("/api/v1/sessions", json={"patient_id": r.json()["id"], "routine": "acl",
                                         "pace": "fast", "duration_s": 20.0}, headers=h)
    assert r.status_code == 201, r.text
    s = wait_ended(c, h, r.json()["id"])
    assert s["status"] == "finished" and s["fault"] is None, s
    rep = _report(c, s["id"], h)
    knee = next(j for j in rep["joints"] if j["joint"] == "knee")
    assert knee["torque_cap"] == 14.0
    assert knee["torque_commanded_peak"] > 14.5 and knee["commanded_above_cap"] is True
    assert knee["torque_applied_peak"] == pytest.approx(14.0, abs=1e-6)
    assert knee["torque_within_cap"] is True
    assert [e["kind"] for e in rep["events"]] == ["finished"]
    ankle = next(j for j in rep["joints"] if j["joint"] == "ankle")
    assert ankle["torque_cap"] == pytest.approx(5.6) and ankle["commanded_above_cap"] is False


def test_a_session_that_faulted_before_its_routine_reports_no_rom(console: Console) -> None:
    """A stall 1 s in, during the lead-in: no sample of the routine itself, so no ROM or
    tracking figures (not a server error), and the fault in words."""
    c, h = console.client, console.headers
    stall = {"kind": "stalled_loop", "start": 1.0, "magnitude": 0.06}
    r = c.post("/api/v1/sessions", json={"patient_id": console.patient_id, "pace": "fast",
                                         "duration_s": 2.0, "simulator": {"faults": [stall]}},
               headers=h)
    assert r.status_code == 201, r.text
    s = wait_ended(c, h, r.json()["id"])
    assert s["status"] == "faulted", s
    rep = _report(c, s["id"], h)
    assert rep["joints"] and all(j["rom_reached_deg"] is None and j["tracking_rms_deg"] is None
                                 for j in rep["joints"]), rep["joints"]


def test_a_paused_then_estopped_session_reads_in_words_and_its_rom_stops_at_the_stop(
        console: Console) -> None:
    """A real-time ACL session paused, resumed and e-stopped: its events in words at their
    time into the session, and the ROM reached from the routine before the stop only."""
    c, h = console.client, console.headers
    r = c.post("/api/v1/sessions", json={
        "patient_id": console.patient_id, "routine": "acl", "pace": "realtime",
        "duration_s": 60.0, "limits": {"heartbeat_timeout": 120.0}}, headers=h)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    wait_live_state(c, h, sid, "running")
    assert c.post(f"/api/v1/sessions/{sid}/pause", headers=h).status_code == 200
    wait_live_state(c, h, sid, "paused")
    time.sleep(0.5)
    assert c.post(f"/api/v1/sessions/{sid}/resume", headers=h).status_code == 200
    wait_live_state(c, h, sid, "running")
    time.sleep(1.0)
    assert c.post(f"/api/v1/sessions/{sid}/estop", headers=h).status_code == 200
    wait_live_state(c, h, sid, "estopped")
    time.sleep(1.0)  # the hold after the stop is recorded
    assert c.post(f"/api/v1/sessions/{sid}/stop", headers=h).status_code == 200
    assert wait_ended(c, h, sid)["status"] == "estopped"
    rep = _report(c, sid, h)
    cols = _samples(c, sid, h)["right"]
    origin = float(cols["t"][cols["state"] != IDLE][0])
    events = c.get(f"/api/v1/sessions/{sid}/events", headers=h).json()
    at = {e["detail"]["state"]: e["t"] - origin for e in reversed(events)
          if e["kind"] == "state"}  # the first time each state was entered
    kinds = [e["kind"] for e in rep["events"]]
    assert kinds[:2] == ["pause", "estop"], rep["events"]
    pause, estop = rep["events"][0], rep["events"][1]
    assert pause["t"] == pytest.approx(at["paused"])
    assert pause["text"] == f"Paused at {at['paused']:.1f} s, resumed at {pause['resumed_t']:.1f} s"
    assert at["paused"] + 0.4 < pause["resumed_t"] < estop["t"]
    assert estop["text"] == (f"E-STOP at {at['estopped']:.1f} s (emergency stop commanded "
                             "from the console)")
    assert kinds[2:] == ["stop"] and rep["events"][2]["text"].startswith("Session ended with Stop")
    # The stop's samples are recorded, and left out of the ROM reached.
    assert np.count_nonzero(cols["state"] == ESTOPPED) > 500
    for k, joint in enumerate(("knee", "ankle")):
        j = next(x for x in rep["joints"] if x["joint"] == joint)
        lo, hi = _routine_range(cols, k)
        assert (j["rom_reached_deg"]["min"], j["rom_reached_deg"]["max"]) == pytest.approx(
            (lo, hi), abs=1e-9)
    assert rep["dose"]["paused_time"] >= 0.4
    assert rep["dose"]["cycles_done"] == 0 and rep["dose"]["routine_time_done"] > 0.5
    assert rep["details"]["stop_category"] is not None


def test_a_session_without_a_recording_reports_its_stored_figures(console: Console) -> None:
    """A session row whose recording is gone (or never written): the report stands on the
    metrics it stored when it ended, and says so; what needs the recording is null."""
    metrics = {"schema_version": 1, "rom_reached": {"knee": {"min": 0.2, "max": 1.2}},
               "joints": {"knee": {"rmse": 0.01, "max_abs": 0.05, "torque_peak": 21.6}}}
    conn = sqlite3.connect(console.db)
    conn.execute(
        "INSERT INTO sessions (patient_id, clinic_id, patient_version, status, routine, "
        "device, pace, legs_requested, legs_run, config, config_hash, software_version, "
        "created_at, started_at, ended_at, metrics) VALUES (?, (SELECT clinic_id FROM "
        "patients WHERE id = ?), 1, 'stopped', 'acl', 'sim', 'fast', 'right', 'right', "
        "'{\"session\": {\"routine\": \"acl\", \"rom_margin\": 0.08}}', 'x', '0', 5, 5, 9, ?)",
        (console.patient_id, console.patient_id, json.dumps(metrics)))
    conn.commit()
    sid = int(conn.execute("SELECT MAX(id) FROM sessions").fetchone()[0])
    conn.close()
    rep = _report(console.client, sid, console.headers)
    assert rep["rom_source"].startswith("stored metrics")
    knee = next(j for j in rep["joints"] if j["joint"] == "knee")
    assert knee["rom_reached_deg"] == pytest.approx({"min": math.degrees(0.2),
                                                     "max": math.degrees(1.2)})
    assert knee["tracking_rms_deg"] == pytest.approx(math.degrees(0.01))
    # The command is known, what was applied is not: no verdict against the cap.
    assert knee["torque_commanded_peak"] == 21.6 and knee["commanded_above_cap"] is True
    assert knee["torque_applied_peak"] is None and knee["torque_within_cap"] is None
    assert rep["dose"]["active_time"] is None and rep["events"] == []


def test_a_routine_planned_by_time_counts_whole_repetitions_and_its_partial_one(
        demo: TestClient) -> None:
    """ACL-001's 20-s routine of 17.95-s repetitions: one whole repetition planned and
    done, then a partial one of 2.05 s, never "1.1 planned"."""
    c = demo
    codes = {p["id"]: p["code"] for p in c.get("/api/v1/patients").json()["items"]}
    sid = next(s["id"] for s in c.get("/api/v1/sessions").json()["items"]
               if codes[s["patient_id"]] == "ACL-001")
    dose = _report(c, sid)["dose"]
    assert dose["unit"] == "repetition" and dose["planned_by"] == "duration"
    assert dose["cycles_planned"] == 1 and isinstance(dose["cycles_planned"], int)
    assert dose["cycles_done"] == 1
    assert dose["partial_cycle"] == pytest.approx(20.0 - dose["cycle_duration"])
    assert 1.0 < dose["partial_cycle"] < 3.0 and dose["partial_cycle_done"] is True
    assert dose["adjusted_from_cycle"] is None


def _add_event(console: Console, sid: int, kind: str, detail: dict[str, Any],
               t: float) -> None:
    console.app.state.console.storage.events.add(sid, kind, detail, t=t)


def test_the_dose_is_planned_as_adjusted_during_the_session(console: Console) -> None:
    """A 30-s gait routine of 6-s cycles changed to 5-s cycles from cycle 3 on (the
    ``adjusted`` event as the live session stores it: ``routine_s`` = the first two cycles'
    12 s + the 30-s routine at 5 s from its own cycle 3 on): 2 + 4 cycles planned in 32 s,
    one planned figure for the whole report."""
    c, h = console.client, console.headers
    r = c.post("/api/v1/sessions", json={"patient_id": console.patient_id, "routine": "gait",
                                         "legs": "right", "pace": "fast", "duration_s": 30.0},
               headers=h)  # the gait's own period: 6 s
    assert r.status_code == 201, r.text
    s = wait_ended(c, h, r.json()["id"])
    assert s["status"] == "finished", s
    before = _report(c, s["id"], h)["dose"]
    assert before["cycles_planned"] == 5 and before.get("partial_cycle") is None, before
    _add_event(console, s["id"], "adjusted", {
        "from_cycle": 3, "unit": "cycle", "settings": {"cycle_duration": [6.0, 5.0]},
        "routine_s": 12.0 + 30.0 - 2 * 5.0}, t=8.0)
    rep = _report(c, s["id"], h)
    dose = rep["dose"]
    assert dose["routine_time_planned"] == pytest.approx(32.0)
    assert dose["cycles_planned"] == 6 and dose["cycles_done"] == 6, dose
    assert dose["partial_cycle"] is None and dose["cycle_duration"] == 5.0
    assert dose["adjusted_from_cycle"] == 3
    assert [ch["text"] for ch in rep["routine"]["changes"]] == ["cycle 6.0 s → 5.0 s"]
    # A second change, from cycle 5 on, to 4-s cycles, leaving a partial one at the end.
    _add_event(console, s["id"], "adjusted", {
        "from_cycle": 5, "unit": "cycle", "settings": {"cycle_duration": [5.0, 4.0]},
        "routine_s": 32.0 - 4 * 1.0 + 1.0}, t=9.0)  # not whole: 1 s left over
    dose = _report(c, s["id"], h)["dose"]
    # 2 cycles of 6 s, 2 of 5 s (22 s), then 29 - 22 = 7 s of 4-s cycles: 1 and 3 s over.
    assert dose["routine_time_planned"] == pytest.approx(29.0)
    assert dose["cycles_planned"] == 5 and dose["partial_cycle"] == pytest.approx(3.0)
    assert dose["cycles_done"] == 5 and dose["partial_cycle_done"] is True
    assert dose["adjusted_from_cycle"] == 3 and dose["cycle_duration"] == 4.0


def _run(console: Console, legs: str) -> int:
    c, h = console.client, console.headers
    r = c.post("/api/v1/sessions", json={"patient_id": console.patient_id, "routine": "acl",
                                         "legs": legs, "pace": "fast", "duration_s": 2.0},
               headers=h)
    assert r.status_code == 201, r.text
    s = wait_ended(c, h, r.json()["id"])
    assert s["status"] == "finished" and s["legs_run"] == legs, s
    return int(s["id"])


def test_the_last_session_is_compared_leg_by_leg(console: Console) -> None:
    """A right-leg session, a left-leg one, a bilateral one: the left-leg session has no
    previous session (the right leg's is not its own), the bilateral one is compared
    with the left-leg one on its left leg only, and says so (``legs_compared``)."""
    c, h = console.client, console.headers
    right, left, both = _run(console, "right"), _run(console, "left"), _run(console, "both")
    assert _report(c, left, h)["previous_session"] is None
    rep = _report(c, both, h)
    prev = rep["previous_session"]
    assert prev["id"] == left and prev["legs_run"] == "left"
    assert prev["legs_compared"] == ["left"]
    theirs = _samples(c, left, h)["left"]
    for j in rep["joints"]:
        if j["leg"] == "right":
            assert j["rom_previous_deg"] is None and j["rom_span_change_deg"] is None
            continue
        lo, hi = _routine_range(theirs, ("knee", "ankle").index(j["joint"]))
        assert (j["rom_previous_deg"]["min"], j["rom_previous_deg"]["max"]) == pytest.approx(
            (lo, hi), abs=1e-9)
    # A right-leg session after them: the bilateral one's right leg is its last.
    again = _report(c, _run(console, "right"), h)
    assert again["previous_session"]["id"] == both
    assert again["previous_session"]["legs_compared"] == ["right"]
    assert all(j["rom_previous_deg"] is not None for j in again["joints"])
    assert right < left < both
