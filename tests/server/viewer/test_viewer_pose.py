"""``GET /viewer/{view}/pose``: what a view draws, read back from its scene, behind the login
and the clinic check, audited; for a replay it is the recording at the time asked for."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from server.app.services.demo import DEMO_PASSWORD, DEMO_USER
from tests.support.server import build_app, login


@pytest.fixture(scope="module")
def replay(tmp_path_factory: pytest.TempPathFactory
           ) -> Iterator[tuple[TestClient, FastAPI, dict[str, str], int, dict]]:
    """The demo console with a replay view of its first session open."""
    app = build_app(tmp_path_factory.mktemp("viewer-pose"), demo=True)
    with TestClient(app) as client:
        csrf = login(client, DEMO_USER, DEMO_PASSWORD)
        sid = client.get("/api/v1/sessions").json()["items"][0]["id"]
        r = client.post(f"/viewer/replay/{sid}", headers=csrf)
        assert r.status_code == 201, r.text
        yield client, app, csrf, sid, r.json()


def _recorded(client: TestClient, sid: int, leg: str, t: float) -> dict:
    r = client.get(f"/api/v1/sessions/{sid}/samples",
                   params={"channels": "t,q,q_ref", "t0": t - 0.002, "t1": t + 0.002})
    assert r.status_code == 200, r.text
    columns = r.json()["legs"][leg]
    i = next(i for i, ti in enumerate(columns["t"]) if math.isclose(ti, t, abs_tol=1e-9))
    return {k: v[i] for k, v in columns.items()}


def test_the_pose_is_the_recorded_sample_at_the_time_sought(replay) -> None:
    client, _, csrf, sid, view = replay
    rng = np.random.default_rng(5)
    for t in rng.uniform(view["t0"], view["t1"], 3):
        r = client.post(f"/viewer/{view['view']}/seek", json={"t": float(t)}, headers=csrf)
        assert r.status_code == 200, r.text
        pose = client.get(f"/viewer/{view['view']}/pose")
        assert pose.status_code == 200, pose.text
        body = pose.json()
        assert body["session_id"] == sid and sorted(body["legs"]) == view["legs"]
        for leg, drawn in body["legs"].items():
            assert len(drawn["joints"]) == len(drawn["q"]) == len(drawn["q_ref"]) == 2
            assert abs(drawn["t"] - t) < 0.05  # the replay's 100 Hz sample at or after t
            sample = _recorded(client, sid, leg, drawn["t"])
            np.testing.assert_allclose(drawn["q"], sample["q"], atol=1e-9)
            np.testing.assert_allclose(drawn["q_ref"], sample["q_ref"], atol=1e-9)


def test_a_pose_read_is_audited_as_a_read_of_the_session(replay) -> None:
    client, app, _, sid, view = replay
    accounts = app.state.console.storage.accounts
    before, _ = accounts.audit_entries(None, 0, 1000, "session")
    assert client.get(f"/viewer/{view['view']}/pose").status_code == 200
    after, _ = accounts.audit_entries(None, 0, 1000, "session")
    new = [e for e in after if e.id not in {b.id for b in before}]
    assert [(e.action, e.object_id) for e in new] == [("read_view_pose", sid)]


def test_a_pose_needs_a_login_and_a_view_of_ones_own(replay) -> None:
    client, app, _, sid, view = replay
    anonymous = TestClient(app)
    assert anonymous.get(f"/viewer/{view['view']}/pose").status_code == 401
    for missing in ("replay-nope", "live-999999", f"live-{sid}", "live-x"):
        assert client.get(f"/viewer/{missing}/pose").status_code == 404, missing
    console = app.state.console
    clinic_b = console.storage.accounts.create_clinic("Clinic B")
    console.storage.accounts.create_user(clinic_b.id, "bea",
                                         console.passwords.hash(DEMO_PASSWORD), "therapist")
    bea = TestClient(app)
    login(bea, "bea", DEMO_PASSWORD)
    assert bea.get(f"/viewer/{view['view']}/pose").status_code == 404
