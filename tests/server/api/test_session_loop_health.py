"""The loop's health travels with the session: a fast-pace session whose simulated bridge
stalls (its manual clock jumps 60 ms inside one read) is flagged poor in its record, the
sessions list and every export's metadata; one that keeps time is good and unflagged; a
loop that dies without its report gets a partial health from its samples; an interrupted
session (a restart) gets one from its recording when it is first read."""

from __future__ import annotations

import io
import json
import sqlite3
import time
import zipfile
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from server.app.services.demo import DEMO_PASSWORD, DEMO_USER
from tests.support.server import Console, build_app, login, wait_ended

#: One read blocks 60 ms of simulated time, 1 s in: missed, skipped periods, a 60 ms
#: lateness; the stall limit (50 ms) latches a fault, and the session ends with it.
STALL = {"kind": "stalled_loop", "start": 1.0, "magnitude": 0.06}


def _run(console: Console, **body: Any) -> dict[str, Any]:
    c, h = console.client, console.headers
    r = c.post("/api/v1/sessions", json={"patient_id": console.patient_id, "pace": "fast",
                                         "duration_s": 2.0, **body}, headers=h)
    assert r.status_code == 201, r.text
    return wait_ended(c, h, r.json()["id"])


def test_a_stalled_session_is_flagged_poor_in_its_record_list_and_exports(
        console: Console) -> None:
    c, h = console.client, console.headers
    poor = _run(console, simulator={"faults": [STALL]})
    health = poor["loop_health"]
    assert health is not None, poor["status"]
    assert health["verdict"] == "poor" and health["poor"] is True
    assert health["partial"] is False
    assert health["missed_deadlines"] >= 1 and health["skipped_periods"] >= 1
    assert health["lateness_max_us"] >= 50_000  # the 60 ms stall, in µs as named
    assert health["message"].startswith("Loop timing was poor: ")
    assert "results may be affected" in health["message"]
    sid = poor["id"]

    good = _run(console)
    assert good["loop_health"]["verdict"] == "good" and good["loop_health"]["poor"] is False
    assert good["loop_health"]["message"] is None
    assert good["loop_health"]["missed_deadlines"] == 0
    assert good["loop_health"]["periods_run"] > 2000

    listed = {s["id"]: s for s in c.get("/api/v1/sessions", headers=h).json()["items"]}
    assert listed[sid]["loop_health"]["poor"] is True
    assert listed[good["id"]]["loop_health"]["poor"] is False

    bundle = c.get(f"/api/v1/sessions/{sid}/export/bundle", headers=h)
    assert bundle.status_code == 200
    meta = json.loads(zipfile.ZipFile(io.BytesIO(bundle.content)).read("session.json"))
    assert meta["loop_health"]["verdict"] == "poor"
    assert meta["loop_health"]["missed_deadlines"] == health["missed_deadlines"]
    csv = c.get(f"/api/v1/sessions/{sid}/export/csv", headers=h)
    assert json.loads(csv.headers["X-Loop-Health"])["verdict"] == "poor"
    mot = c.get(f"/api/v1/sessions/{sid}/export/mot", headers=h).text
    header = mot.split("endheader", 1)[0]
    line = next(x for x in header.splitlines() if x.startswith("loop_health="))
    assert json.loads(line.removeprefix("loop_health="))["verdict"] == "poor"
    from mcap.reader import make_reader
    mcap = c.get(f"/api/v1/sessions/{sid}/export/mcap", headers=h).content
    records = {m.name: m.metadata for m in make_reader(io.BytesIO(mcap)).iter_metadata()}
    assert records["exoconsole.loop_health"]["verdict"] == "poor"
    samples = c.get(f"/api/v1/sessions/{sid}/samples", params={"every": 100}, headers=h)
    assert samples.json()["loop_health"]["verdict"] == "poor"

    good_csv = c.get(f"/api/v1/sessions/{good['id']}/export/csv", headers=h)
    assert json.loads(good_csv.headers["X-Loop-Health"])["verdict"] == "good"
    good_bundle = c.get(f"/api/v1/sessions/{good['id']}/export/bundle", headers=h).content
    good_meta = json.loads(zipfile.ZipFile(io.BytesIO(good_bundle)).read("session.json"))
    assert good_meta["loop_health"]["poor"] is False


def test_a_loop_that_dies_without_its_report_gets_a_partial_health(console: Console
                                                                  ) -> None:
    app, c, h = console.app, console.client, console.headers
    r = c.post("/api/v1/sessions", json={"patient_id": console.patient_id, "pace": "fast",
                                         "duration_s": 30.0}, headers=h)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    live = app.state.console.sessions.get(sid)
    assert live is not None
    deadline = time.monotonic() + 60.0
    while live.samples_recorded < 500:  # some samples recorded first
        assert time.monotonic() < deadline
        time.sleep(0.01)
    live.process.kill()
    s = wait_ended(c, h, sid)
    assert s["status"] == "failed"
    health = s["loop_health"]
    assert health["partial"] is True and health["missed_deadlines"] is None
    assert health["periods_run"] >= 500


def test_an_interrupted_session_gets_its_health_from_its_recording(tmp_path: Path) -> None:
    """The demo's recorded sessions, left unended as a killed server leaves them: after the
    restart each is ``interrupted`` and its health, computed from its samples, is partial."""
    app = build_app(tmp_path, demo=True)
    with TestClient(app):
        storage = app.state.console.storage
        rows = storage.sessions.page(1, None, None, 0, 10)[0]
        assert all(r.loop_health is not None and not r.loop_health["partial"] for r in rows)
        sid = rows[0].id

        def unend(c: sqlite3.Connection) -> None:
            c.execute("UPDATE sessions SET status = 'running', ended_at = NULL, "
                      "outcome = NULL, loop_health = NULL WHERE id = ?", (sid,))
        storage.db.write(unend)
    again = build_app(tmp_path)
    with TestClient(again) as t:
        th = login(t, DEMO_USER, DEMO_PASSWORD)
        listed = {s["id"]: s for s in t.get("/api/v1/sessions").json()["items"]}
        health = listed[sid]["loop_health"]
        assert listed[sid]["status"] == "interrupted"
        assert health is not None and health["partial"] is True
        assert health["missed_deadlines"] is None and health["periods_run"] > 1000
        stored = again.state.console.storage.sessions.get(sid, clinic_id=None)
        assert stored is not None and stored.loop_health == health  # computed once, kept
        assert t.get(f"/api/v1/sessions/{sid}", headers=th).json()["loop_health"] == health
