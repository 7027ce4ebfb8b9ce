"""The FHIR export (``GET /api/v1/sessions/{id}/export/fhir``): a demo session's Bundle parses
back with fhir.resources' R4B models and carries the figures the patient's progress reports
(ROM reached per joint and leg, tracking RMS, pain, comfort), with LOINC where a standard code
exists, UCUM units and the patient as their code only; an e-stopped and a faulted session say
so in the Procedure; access is checked and audited as every export's."""

from __future__ import annotations

import json
import math
import sqlite3
from typing import Any

import pytest
from fastapi.testclient import TestClient
from fhir.resources.R4B.bundle import Bundle

from server.app.services import fhir_export
from server.app.services.demo import DEMO_PASSWORD, DEMO_USER, PATIENTS
from tests.support.server import PASSWORD, Console, build_app, login, wait_ended, wait_live_state

#: One read blocks 60 ms of simulated time, 1 s in: the stall limit latches a fault.
STALL = {"kind": "stalled_loop", "start": 1.0, "magnitude": 0.06}


def _fhir(c: TestClient, sid: int, h: dict[str, str] | None = None) -> tuple[Bundle, Any]:
    r = c.get(f"/api/v1/sessions/{sid}/export/fhir", headers=h or {})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/fhir+json"
    assert r.headers["content-disposition"] == f'attachment; filename="session-{sid}.fhir.json"'
    assert r.headers["Cache-Control"] == "no-store"  # patient data, as every export
    Bundle.model_validate_json(r.content)  # fhir.resources' own R4B models
    return fhir_export.read_bundle(r.content), json.loads(r.content)  # and required codes


def _resources(doc: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    return [e["resource"] for e in doc["entry"] if e["resource"]["resourceType"] == kind]


def _coded(resources: list[dict[str, Any]], system: str, code: str) -> list[dict[str, Any]]:
    return [r for r in resources
            if any(c.get("system") == system and c.get("code") == code
                   for c in r["code"].get("coding", []))]


def _component(obs: dict[str, Any], code: str) -> dict[str, Any]:
    return next(c for c in obs["component"]
                if any(x["code"] == code for x in c["code"]["coding"]))


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """One demo console for the module's read-only tests (seeding simulates six sessions)."""
    data = tmp_path_factory.mktemp("demo")
    app = build_app(data, demo=True)
    with TestClient(app) as c:
        login(c, DEMO_USER, DEMO_PASSWORD)
        yield app, c, data / "exoconsole.sqlite3"


def test_a_demo_gait_session_exports_a_bundle_that_parses_back_with_the_progress_figures(
        demo: Any) -> None:
    _, c, _ = demo
    sessions = c.get("/api/v1/sessions").json()["items"]
    s = next(x for x in sessions if x["legs_run"] == "both")
    bundle, doc = _fhir(c, s["id"])
    # Round trip: the parsed models serialise to the same document.
    again = Bundle.model_validate(json.loads(bundle.model_dump_json()))
    assert json.loads(again.model_dump_json()) == doc
    assert doc["resourceType"] == "Bundle" and doc["type"] == "collection"
    # The validation refuses what breaks R4B: an unknown element, a code outside its
    # required value set (which fhir.resources' models alone let through).
    for entry, key, value in ((0, "performer_name", "x"), (0, "status", "done")):
        broken = json.loads(json.dumps(doc))
        broken["entry"][entry]["resource"][key] = value
        with pytest.raises(ValueError, match=key):
            fhir_export.read_bundle(json.dumps(broken))

    (procedure,) = _resources(doc, "Procedure")
    (device,) = _resources(doc, "Device")
    observations = _resources(doc, "Observation")
    assert procedure["status"] == "completed" and "statusReason" not in procedure
    assert procedure["performedPeriod"]["start"] < procedure["performedPeriod"]["end"]
    assert device["type"]["coding"][0]["code"] == "exoskeleton-hip-knee"
    urls = {e["resource"]["resourceType"]: e["fullUrl"] for e in doc["entry"]}
    assert procedure["usedReference"] == [{"reference": urls["Device"]}]
    for obs in observations:
        assert obs["partOf"] == [{"reference": urls["Procedure"]}]
        assert obs["subject"] == procedure["subject"]
        assert obs["status"] == "final"

    # The figures are those the patient's progress (the report) shows, in degrees here.
    progress = c.get(f"/api/v1/patients/{s['patient_id']}/progress").json()
    entry = next(p for p in progress["sessions"] if p["session_id"] == s["id"])
    rom = _coded(observations, fhir_export.CODE_SYSTEM, "rom-reached")
    rms = _coded(observations, fhir_export.CODE_SYSTEM, "tracking-error-rms")
    assert len(rom) == len(rms) == len(entry["joints"]) == 4  # left/right × hip/knee
    for name, joint in entry["joints"].items():
        where = f"{joint['leg']} {joint['joint']}"
        (r,) = [o for o in rom if o["bodySite"]["text"] == where]
        lo, hi = joint["rom_reached_rad"]
        top, low = _component(r, "rom-reached-max"), _component(r, "rom-reached-min")
        assert top["valueQuantity"]["value"] == pytest.approx(math.degrees(hi), abs=1e-3)
        assert low["valueQuantity"]["value"] == pytest.approx(math.degrees(lo), abs=1e-3)
        for q in (top["valueQuantity"], low["valueQuantity"]):
            assert (q["system"], q["code"]) == (fhir_export.UCUM, "deg"), name
        (e,) = [o for o in rms if o["bodySite"]["text"] == where]
        assert e["valueQuantity"]["value"] == pytest.approx(joint["tracking_rmse_deg"],
                                                            abs=1e-3)
        if joint["joint"] == "knee":  # LOINC's lateral knee flexion ROM, beside ours
            loinc = {x["code"] for x in top["code"]["coding"]
                     if x["system"] == fhir_export.LOINC}
            assert loinc == {fhir_export.LOINC_KNEE_FLEXION[joint["leg"]][0]}
    torque = _coded(observations, fhir_export.CODE_SYSTEM, "torque-commanded-peak")
    assert {(o["valueQuantity"]["system"], o["valueQuantity"]["code"]) for o in torque} == {
        (fhir_export.UCUM, "N.m")}
    (pain,) = _coded(observations, fhir_export.LOINC, "72514-3")
    (comfort,) = _coded(observations, fhir_export.CODE_SYSTEM, "comfort-score")
    assert (pain["valueInteger"], comfort["valueInteger"]) == (entry["pain_score"],
                                                               entry["comfort_score"])


def test_the_patient_is_their_code_only(demo: Any) -> None:
    _, c, _ = demo
    s = c.get("/api/v1/sessions").json()["items"][-1]
    patient = c.get(f"/api/v1/patients/{s['patient_id']}").json()
    _, doc = _fhir(c, s["id"])
    text = json.dumps(doc)
    assert "Patient" not in {e["resource"]["resourceType"] for e in doc["entry"]}
    (procedure,) = _resources(doc, "Procedure")
    assert procedure["subject"]["type"] == "Patient"
    assert procedure["subject"]["identifier"]["value"] == patient["code"]
    assert set(procedure["subject"]) == {"type", "identifier"}
    demo_patient = next(p for p in PATIENTS if p["code"] == patient["code"])
    for private in (demo_patient["diagnosis"], str(demo_patient["birth_year"]),
                    "demo: an offline simulation"):  # diagnosis, birth year, therapist notes
        assert private not in text
    # A second export names the same resources: a receiver can tell a repeat.
    _, again = _fhir(c, s["id"])
    assert [e["fullUrl"] for e in again["entry"]] == [e["fullUrl"] for e in doc["entry"]]


def test_an_acl_session_has_the_knee_ankle_device_and_one_legs_observations(demo: Any) -> None:
    _, c, _ = demo
    s = next(x for x in c.get("/api/v1/sessions").json()["items"] if x["routine"] == "acl")
    _, doc = _fhir(c, s["id"])
    (device,) = _resources(doc, "Device")
    assert device["type"]["coding"][0]["code"] == "exoskeleton-knee-ankle"
    limits = {p["type"]["coding"][0]["code"]: p["valueQuantity"][0] for p in device["property"]
              if "valueQuantity" in p}
    assert limits["torque-limit-knee"]["code"] == "N.m"
    assert limits["torque-limit-knee"]["value"] == 20.0
    assert any("simulated leg" in n["text"] for n in device["note"])
    rom = _coded(_resources(doc, "Observation"), fhir_export.CODE_SYSTEM, "rom-reached")
    assert {o["bodySite"]["text"] for o in rom} == {f"{s['legs_run']} knee",
                                                  f"{s['legs_run']} ankle"}


def _run(console: Console, **body: Any) -> dict[str, Any]:
    c, h = console.client, console.headers
    r = c.post("/api/v1/sessions", json={"patient_id": console.patient_id, "pace": "fast",
                                         "duration_s": 2.0, **body}, headers=h)
    assert r.status_code == 201, r.text
    return wait_ended(c, h, r.json()["id"])


def test_a_faulted_session_exports_a_stopped_procedure_that_names_the_fault(
        console: Console) -> None:
    s = _run(console, simulator={"faults": [STALL]})
    assert s["status"] == "faulted" and s["fault"], s
    _, doc = _fhir(console.client, s["id"], console.headers)
    (procedure,) = _resources(doc, "Procedure")
    assert procedure["status"] == "stopped"
    assert procedure["statusReason"]["coding"][0]["code"] == "fault"
    assert s["fault"] in procedure["outcome"]["text"]
    assert procedure["outcome"]["coding"][0]["code"] == "fault"
    measured = [o for o in _resources(doc, "Observation") if "device" in o]
    assert measured, "what ran before the fault is reported"
    assert all("ended early" in o["note"][0]["text"] for o in measured)


def test_an_estopped_session_exports_a_stopped_procedure_with_its_stop_category(
        console: Console) -> None:
    c, h = console.client, console.headers
    r = c.post("/api/v1/sessions", json={"patient_id": console.patient_id, "pace": "fast",
                                         "duration_s": 2.0, "start": False}, headers=h)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    wait_live_state(c, h, sid, "idle")
    assert c.post(f"/api/v1/sessions/{sid}/estop", headers=h).status_code == 200
    wait_live_state(c, h, sid, "estopped")
    assert c.post(f"/api/v1/sessions/{sid}/stop", headers=h).status_code == 200
    s = wait_ended(c, h, sid)
    assert s["status"] == "estopped", s
    _, doc = _fhir(c, sid, h)
    (procedure,) = _resources(doc, "Procedure")
    assert procedure["status"] == "stopped"
    assert procedure["statusReason"]["coding"][0]["code"] == "emergency-stop"
    assert "emergency stop" in procedure["outcome"]["text"]
    if s["stop_category"]:
        assert f"stop category {s['stop_category']}" in procedure["outcome"]["text"]


def _stored_session(console: Console, status: str, *, started_at: float | None = None,
                    ended_at: float | None = None, fault_message: str | None = None,
                    pain_score: int | None = None) -> int:
    """A session row as the recorder leaves it, with no samples (an ACL session, right leg)."""
    conn = sqlite3.connect(console.db)
    conn.execute(
        "INSERT INTO sessions (patient_id, clinic_id, patient_version, status, routine, "
        "device, pace, legs_requested, legs_run, config, config_hash, software_version, "
        "created_at, started_at, ended_at, fault_message, pain_score) VALUES (?, (SELECT "
        "clinic_id FROM patients WHERE id = ?), 1, ?, 'acl', 'sim', 'fast', 'right', 'right', "
        "'{\"session\": {\"routine\": \"acl\", \"rom_margin\": 0.08}}', 'x', '0', 0, ?, ?, "
        "?, ?)", (console.patient_id, console.patient_id, status, started_at, ended_at,
                  fault_message, pain_score))
    conn.commit()
    sid = int(conn.execute("SELECT MAX(id) FROM sessions").fetchone()[0])
    conn.close()
    return sid


def test_a_session_that_never_started_is_not_done_and_unscored_ones_have_no_score(
        console: Console) -> None:
    sid = _stored_session(console, "failed", ended_at=1.0,
                          fault_message="the loop could not open its device")
    _, doc = _fhir(console.client, sid, console.headers)
    (procedure,) = _resources(doc, "Procedure")
    assert procedure["status"] == "not-done"
    assert procedure["statusReason"]["coding"][0]["code"] == "start-failed"
    assert "performedPeriod" not in procedure
    assert "could not open its device" in procedure["outcome"]["text"]
    assert _resources(doc, "Observation") == []


def test_a_running_session_is_in_progress_without_an_outcome_and_its_scores_preliminary(
        console: Console) -> None:
    sid = _stored_session(console, "running", started_at=1.0, pain_score=3)
    _, doc = _fhir(console.client, sid, console.headers)
    (procedure,) = _resources(doc, "Procedure")
    assert procedure["status"] == "in-progress"
    assert "outcome" not in procedure and "statusReason" not in procedure
    assert procedure["performedPeriod"] == {"start": "1970-01-01T00:00:01Z"}
    (pain,) = _resources(doc, "Observation")
    assert (pain["status"], pain["valueInteger"]) == ("preliminary", 3)


def test_the_export_is_audited_and_refused_without_access(console: Console) -> None:
    c, h = console.client, console.headers
    s = _run(console)
    sid = s["id"]
    assert c.get("/api/v1/sessions/999999/export/fhir", headers=h).status_code == 404
    _fhir(c, sid, h)
    audit = c.get("/api/v1/audit", params={"object_type": "session"}, headers=h).json()
    assert any(a["action"] == "export_fhir" and a["object_id"] == sid
               for a in audit["items"]), audit
    # Signed out: 401. Another clinic's administrator: 404, as for a missing session.
    # (Clients without ``with``: a second lifespan would close the app's database.)
    anonymous = TestClient(console.app)
    assert anonymous.get(f"/api/v1/sessions/{sid}/export/fhir").status_code == 401
    # The first administrator is the system account: it makes a second clinic.
    r = c.post("/api/v1/clinics", json={"name": "Clinic B"}, headers=h)
    assert r.status_code == 201, r.text
    r = c.post("/api/v1/users", headers=h, json={
        "username": "admin_b", "password": PASSWORD, "role": "admin",
        "clinic_id": r.json()["id"]})
    assert r.status_code == 201, r.text
    other = TestClient(console.app)
    other_h = login(other, "admin_b")
    assert other.get(f"/api/v1/sessions/{sid}/export/fhir", headers=other_h).status_code == 404
    other.close()
    anonymous.close()
