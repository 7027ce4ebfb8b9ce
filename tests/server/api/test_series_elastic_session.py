"""A script runs paper 001's series elastic gait exoskeleton through the REST API, as it runs
the rigid one: the session's options carry ``plant = "sea"``, its record and samples say so."""

from __future__ import annotations

from pathlib import Path

from exocore.emulators.gait_rig import GAIT_RIG_PERIODS
from server.app.services.exports import fetch_records
from tests.support.server import PATIENT, console_with_patient, wait_ended


def test_a_scripted_gait_session_on_series_elastic_joints_runs_and_records(tmp_path: Path
                                                                          ) -> None:
    with console_with_patient(tmp_path) as console:
        c, h = console.client, console.headers
        r = c.post("/api/v1/patients", json={**PATIENT, "code": "SEA-1",
                                             "affected_side": "both"}, headers=h)
        assert r.status_code == 201, r.text
        body = {"patient_id": r.json()["id"], "routine": "gait", "legs": "both",
                "pace": "fast", "duration_s": 8.0, "options": {"plant": "sea"}}
        r = c.post("/api/v1/sessions", json=body, headers=h)
        assert r.status_code == 201, r.text
        sid = int(r.json()["id"])
        s = wait_ended(c, h, sid, 300.0)
        assert s["status"] == "finished", s
        legs = fetch_records(c, sid)
        assert set(legs) == {"left", "right"}
        for rec in legs.values():
            # The torque read is the spring's: it differs from the torque sent, and is there.
            on = rec["torque_on"] == 1
            assert (rec["tau_meas"][on] != rec["tau"][on]).any()
        # On the ACL device the runtime refuses the springs, naming the field.
        refused = c.post("/api/v1/sessions", json={"patient_id": console.patient_id,
                                                   "pace": "fast",
                                                   "options": {"plant": "sea"}}, headers=h)
        assert refused.status_code == 422, refused.text
        assert "plant" in refused.text
        # A spring the simulator cannot run is refused before any loop starts, named.
        soft = c.post("/api/v1/sessions", json={**body, "options": {
            "plant": "sea", "sea": {"stiffness": [20.0, 1719.0]}}}, headers=h)
        assert soft.status_code == 422, soft.text
        assert "sea.stiffness[0]" in soft.text


def test_the_preview_rehearses_at_the_period_the_sessions_bridge_runs_at(tmp_path: Path
                                                                        ) -> None:
    # The gait rig runs both legs at 6 ms (its bus and encoders), not the session's 1 ms:
    # the preview simulates that period, says so, and shows what it does to the tracking.
    with console_with_patient(tmp_path) as console:
        c, h = console.client, console.headers
        r = c.post("/api/v1/patients", json={**PATIENT, "code": "SEA-2",
                                             "affected_side": "both"}, headers=h)
        assert r.status_code == 201, r.text
        body = {"patient_id": r.json()["id"], "routine": "gait", "legs": "both",
                "duration_s": 12.0, "options": {"plant": "sea"}}
        sim = c.post("/api/v1/sessions/preview", json=body, headers=h)
        rig = c.post("/api/v1/sessions/preview", json={**body, "device": "emulated_gait_rig"},
                     headers=h)
        assert sim.status_code == 200 and rig.status_code == 200, (sim.text, rig.text)
        assert sim.json()["period_s"] == 0.001
        assert rig.json()["period_s"] == GAIT_RIG_PERIODS[2]
        worst = {name: (j["tracking_max_deg"], rig.json()["joints"][name]["tracking_max_deg"])
                 for name, j in sim.json()["joints"].items()}
        assert all(at_rig > at_1ms for at_1ms, at_rig in worst.values()), worst
        assert rig.json()["passed"], rig.json()["violations"]
