"""``exoconsole serve --demo``: a working console at once — demo login, synthetic patients
with recorded sessions whose samples replay and export."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from server.app.demo import DEMO_PASSWORD, DEMO_USER, PATIENTS
from tests._server import build_app, login


def test_demo_seeds_patients_sessions_and_a_login_once(tmp_path: Path) -> None:
    app = build_app(tmp_path, demo=True)
    with TestClient(app) as c:
        assert app.state.console.needs_setup is False  # the demo has its administrator
        login(c, DEMO_USER, DEMO_PASSWORD)
        patients = c.get("/api/v1/patients").json()
        assert patients["total"] == len(PATIENTS)
        sessions = c.get("/api/v1/sessions").json()
        assert sessions["total"] == 2 * len(PATIENTS)
        s = sessions["items"][0]
        assert s["status"] == "finished" and s["metrics"]["joints"]
        got = c.get(f"/api/v1/sessions/{s['id']}/samples",
                    params={"every": 10, "channels": "t,q_deg"}).json()["legs"]
        (leg, cols), = got.items()
        assert len(cols["t"]) > 1000 and len(cols["q_deg"][0]) == 2
        csv = c.get(f"/api/v1/sessions/{s['id']}/export/csv").text.splitlines()
        n = len(cols["t"])  # every 10th period of the full-rate rows
        assert 10 * (n - 1) < len(csv) - 1 <= 10 * n
        assert leg in csv[0]
        progress = c.get(f"/api/v1/patients/{s['patient_id']}/progress").json()
        assert progress["count"] == 2
        assert all(p["pain_score"] is not None for p in progress["sessions"])
    # A second start with --demo adds nothing.
    app2 = build_app(tmp_path, demo=True)
    with TestClient(app2) as c:
        login(c, DEMO_USER, DEMO_PASSWORD)
        assert c.get("/api/v1/patients").json()["total"] == len(PATIENTS)
