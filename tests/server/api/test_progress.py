"""The patient's progress (GET /patients/{id}/progress) through the real app on a real SQLite
file, with sessions run by the real runtime on the simulator at the fast pace: a completed
session, one ended by the device's E-STOP button and one by a sensor fault (the simulator's
fault injections). Each session has its number; only the completed one is in the trend; the
ROM reached is the measured angle's range over the active part before the stop (read back
from the recording here); the effective ROM (device ∩ measured) is the preview's too, and
the usable ROM is it less the braking margin; another clinic's user gets a 404."""

from __future__ import annotations

import math
import sqlite3
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from exocore.lifecycle import ACTIVE
from exocore.runtime.states import STATES
from tests.support.server import PASSWORD, PATIENT, Console, console_with_patient, login

#: The patient's measured knee ROM is wider than the device's 0…110° at the top: the
#: effective ROM is their intersection.
ROM = {"knee": {"min_deg": 2.0, "max_deg": 120.0}, "ankle": {"min_deg": 5.0, "max_deg": 60.0}}
#: [s] of plant time: the stops happen during the routine's first cycle (after the lead-in).
STOPS: dict[str, dict[str, Any]] = {
    "finished": {},
    "estopped": {"simulator": {"faults": [{"kind": "estop_button", "start": 7.0}]}},
    "faulted": {"simulator": {"faults": [{"kind": "nan", "start": 8.0}]}},
}


@pytest.fixture(scope="module")
def progressed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """A patient with three ACL sessions (finished, e-stopped, faulted), oldest first."""
    with console_with_patient(tmp_path_factory.mktemp("progress")) as console:
        c, h = console.client, console.headers
        r = c.put(f"/api/v1/patients/{console.patient_id}", json={**PATIENT, "rom": ROM},
                  headers=h)
        assert r.status_code == 200, r.text
        ids = {}
        for status, extra in STOPS.items():
            r = c.post("/api/v1/sessions", json={
                "patient_id": console.patient_id, "routine": "acl", "pace": "fast",
                "repetitions": 2, **extra}, headers=h)
            assert r.status_code == 201, r.text
            ids[status] = r.json()["id"]
            deadline = time.monotonic() + 180.0
            while (s := c.get(f"/api/v1/sessions/{ids[status]}").json())["ended_at"] is None:
                assert time.monotonic() < deadline, s["status"]
                time.sleep(0.2)
            assert s["status"] == status, s
        yield {"console": console, "ids": ids}


def _progress(console: Console) -> dict[str, Any]:
    r = console.client.get(f"/api/v1/patients/{console.patient_id}/progress")
    assert r.status_code == 200, r.text
    out: dict[str, Any] = r.json()
    return out


def _recording(console: Console, sid: int) -> dict[str, np.ndarray]:
    legs = console.client.get(f"/api/v1/sessions/{sid}/samples", params={
        "channels": "t,state,fault,stop_phase,q_deg", "every": 1}).json()["legs"]
    (leg,) = legs.values()
    return {k: np.asarray(v, dtype=float) for k, v in leg.items()}


def test_sessions_are_numbered_and_only_completed_ones_are_in_the_trend(
        progressed: dict[str, Any]) -> None:
    progress = _progress(progressed["console"])
    got = [(s["number"], s["session_id"], s["status"], s["completed"])
           for s in progress["sessions"]]
    ids = progressed["ids"]
    assert got == [(1, ids["finished"], "finished", True),
                   (2, ids["estopped"], "estopped", False),
                   (3, ids["faulted"], "faulted", False)]
    faults = [s["fault"] for s in progress["sessions"]]
    assert faults[0] is None and faults[1] and faults[2] == "sensor_nan"


@pytest.mark.parametrize("status", list(STOPS))
def test_the_rom_reached_is_the_active_part_before_any_stop(
        progressed: dict[str, Any], status: str) -> None:
    console = progressed["console"]
    sid = progressed["ids"][status]
    rec = _recording(console, sid)
    driven = np.isin(rec["state"], [STATES.index(s) for s in ACTIVE])
    stopped = ~driven | (rec["fault"] != 0) | (rec["stop_phase"] != 0)
    started = int(np.flatnonzero(driven)[0])  # the idle part before the start is not motion
    ends = np.flatnonzero(stopped[started:])
    end = started + int(ends[0]) if ends.size else rec["t"].size
    active = rec["q_deg"][started:end]
    after = rec["q_deg"][end:]
    (entry,) = [s for s in _progress(console)["sessions"] if s["session_id"] == sid]
    for k, joint in enumerate(("knee", "ankle")):
        got = np.degrees(entry["joints"][joint]["rom_reached_rad"])
        np.testing.assert_allclose(got, [np.nanmin(active[:, k]), np.nanmax(active[:, k])],
                                   atol=1e-9)
    if status == "finished":
        assert after.shape[0] <= 2  # the end's own sample, at rest
    else:
        assert after.shape[0] >= 1  # the stop itself is recorded, and cut off
    if status == "estopped":
        # The E-STOP's hold and release ran on (the fast pace ends a fault at once): the leg
        # moved on after the press, a range the whole recording would have counted.
        assert after.shape[0] > 100
        beyond = (after.min(axis=0) < active.min(axis=0)) | (after.max(axis=0) > active.max(axis=0))
        assert beyond.any()


def test_effective_and_usable_rom_agree_with_the_preview(progressed: dict[str, Any]) -> None:
    """The effective ROM is the device's (knee 0…110°, ankle 0…65°) ∩ the measured one, on
    the progress and in the preview alike; the usable one is it less the 5° braking margin
    at each end, and the preview's routine stays inside the usable one."""
    console = progressed["console"]
    entry = _progress(console)["sessions"][0]
    expect = {"knee": (2.0, 110.0), "ankle": (5.0, 60.0)}
    r = console.client.post("/api/v1/sessions/preview", json={
        "patient_id": console.patient_id, "routine": "acl", "repetitions": 1},
        headers=console.headers)
    assert r.status_code == 200, r.text
    preview = r.json()["joints"]
    for joint, (lo, hi) in expect.items():
        j = entry["joints"][joint]
        assert np.degrees(j["rom_effective_rad"]) == pytest.approx([lo, hi])
        assert j["rom_margin_rad"] == pytest.approx(math.radians(5.0))
        assert np.degrees(j["rom_usable_rad"]) == pytest.approx([lo + 5.0, hi - 5.0])
        p = preview[joint]
        assert p["effective_rom_deg"] == pytest.approx([lo, hi])
        assert p["rom_margin_deg"] == pytest.approx(5.0)
        assert p["usable_rom_deg"] == pytest.approx([lo + 5.0, hi - 5.0])
        assert p["usable_rom_deg"][0] - 0.5 <= p["reached_deg"][0]


def test_a_stopped_session_stored_over_its_stop_reads_no_rom_reached(
        progressed: dict[str, Any]) -> None:
    """Metrics stored before the reached ROM stopped at the first stop: a completed
    session's figure stands (nothing followed its end), a stopped one's is not shown."""
    console = progressed["console"]
    before = _progress(console)["sessions"]
    conn = sqlite3.connect(console.db)
    try:
        with conn:
            conn.execute("UPDATE sessions SET metrics = json_remove(metrics, '$.rom_reached_part')")
        after = _progress(console)["sessions"]
    finally:
        with conn:
            conn.execute("UPDATE sessions SET metrics = json_set(metrics, '$.rom_reached_part', "
                         "'active part before any stop')")
        conn.close()
    assert after[0]["joints"]["knee"]["rom_reached_rad"] == before[0]["joints"]["knee"][
        "rom_reached_rad"] is not None
    for s in after[1:]:
        assert all(j["rom_reached_rad"] is None for j in s["joints"].values())
        assert all(j["rom_effective_rad"] is not None for j in s["joints"].values())


def test_progress_needs_a_login_and_the_patients_clinic(progressed: dict[str, Any]) -> None:
    console = progressed["console"]
    c, h = console.client, console.headers
    r = c.post("/api/v1/clinics", json={"name": "Clinic B"}, headers=h)
    assert r.status_code == 201, r.text
    r = c.post("/api/v1/users", json={"username": "bob", "password": PASSWORD,
                                      "role": "therapist", "clinic_id": r.json()["id"]},
               headers=h)
    assert r.status_code == 201, r.text
    with TestClient(console.app) as bob:
        path = f"/api/v1/patients/{console.patient_id}/progress"
        assert bob.get(path).status_code == 401
        login(bob, "bob")
        assert bob.get(path).status_code == 404
    conn = sqlite3.connect(console.db)
    try:
        reads = conn.execute("SELECT COUNT(*) FROM audit WHERE action = 'read_progress' AND "
                             "object_id = ?", (console.patient_id,)).fetchone()[0]
    finally:
        conn.close()
    assert reads >= 1
