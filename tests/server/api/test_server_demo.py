"""``exoconsole serve --demo``: a working console at once — demo login, synthetic patients
with recorded sessions whose samples replay and export."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from server.app.services.demo import DEMO_PASSWORD, DEMO_USER, PATIENTS
from tests.support.server import build_app, login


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
        # A gait patient affected on both sides has both legs recorded, an ACL patient one.
        assert set(got) in ({"left"}, {"right"}, {"left", "right"})
        counts = {len(cols["t"]) for cols in got.values()}
        assert len(counts) == 1  # both legs carry the same periods
        for cols in got.values():
            assert len(cols["t"]) > 1000 and len(cols["q_deg"][0]) == 2
        csv = c.get(f"/api/v1/sessions/{s['id']}/export/csv").text.splitlines()
        n = counts.pop()  # every 10th period of the full-rate rows (one row per period)
        assert 10 * (n - 1) < len(csv) - 1 <= 10 * n
        assert all(leg in csv[0] for leg in got)
        both = [x for x in sessions["items"] if x["legs_run"] == "both"]
        assert both, "the demo's gait patient affected on both sides runs both legs"
        legs = c.get(f"/api/v1/sessions/{both[0]['id']}/samples",
                     params={"every": 100, "channels": "t"}).json()["legs"]
        assert set(legs) == {"left", "right"}
        progress = c.get(f"/api/v1/patients/{s['patient_id']}/progress").json()
        assert progress["count"] == 2
        assert all(p["pain_score"] is not None for p in progress["sessions"])
        # a session's length is its recording's, as the report's active time says
        last = got[next(iter(got))]["t"]
        assert progress["sessions"][-1]["duration_s"] == pytest.approx(
            last[-1] - last[0], abs=0.02)
    # A second start with --demo adds nothing.
    app2 = build_app(tmp_path, demo=True)
    with TestClient(app2) as c:
        login(c, DEMO_USER, DEMO_PASSWORD)
        assert c.get("/api/v1/patients").json()["total"] == len(PATIENTS)
