"""Two stations, one database: two real ``exoconsole serve`` processes (stations ``ward-a``
and ``ward-b``, each with its own simulated exoskeleton loop) on one database of a real
PostgreSQL server (tests/support/postgres.py).

What one station writes the other reads (the first administrator set up on A signs in on B;
a patient made and edited on one is the same patient, version by version, on the other); a
session records the station that runs it; only that station commands it (B answers A's
session 409, naming A and its URL) while B's live socket relays it from A to watch; both
stations run a session at once; and B's restart
(its process killed, then started again) interrupts B's own session left running and never
A's, whose loop keeps recording. The station settings refuse a bad id by name.
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import ValidationError
from websockets.exceptions import ConnectionClosedOK
from websockets.sync.client import connect

from server.app.core.settings import Settings, hostname_station_id
from tests.support.postgres import PostgresServer, postgres_server, postgres_url  # noqa: F401
from tests.support.server import PATIENT, end_session, recording, station_server

#: A real-time session long enough to outlive B's restart; no client heartbeat needed (the
#: test's subject is which station commands it, not the page's heartbeat).
SESSION: dict[str, Any] = {"routine": "acl", "legs": "right", "pace": "realtime",
                           "duration_s": 120.0,
                           "limits": {"heartbeat_timeout": 120.0}}


def _live_url(base_url: str, sid: int) -> str:
    return f"ws{base_url.removeprefix('http')}/api/v1/sessions/{sid}/live"


def _watch(base_url: str, sid: int, auth: dict[str, str], seconds: float = 3.0
           ) -> list[dict[str, Any]]:
    """The live socket's messages on ``base_url`` for ``seconds``."""
    out: list[dict[str, Any]] = []
    with connect(_live_url(base_url, sid), additional_headers=auth, proxy=None,
                 open_timeout=30) as ws:
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            with contextlib.suppress(TimeoutError):
                out.append(json.loads(ws.recv(timeout=left)))
    return out


def test_two_stations_share_one_database_and_command_only_their_own(
        tmp_path: Path, postgres_url: str) -> None:  # noqa: F811
    a, a_url = station_server(tmp_path, postgres_url, "ward-a")
    servers = [a]
    try:
        # B starts before anyone exists: it offers its own setup link, until A's is used.
        b, b_url = station_server(tmp_path, postgres_url, "ward-b")
        servers.append(b)
        assert httpx.get(f"{b_url}/api/v1/health").json()["setup_needed"] is True
        auth = {"Authorization": f"Bearer {a.admin_token()}"}
        with httpx.Client(base_url=a_url, headers=auth, timeout=60) as on_a, \
                httpx.Client(base_url=b_url, headers=auth, timeout=60) as on_b:
            # The first administrator, made on A, ends B's setup too (no 503 until B restarts).
            assert on_b.get("/api/v1/health").json()["setup_needed"] is False
            assert on_b.get("/api/v1/setup").json()["needed"] is False
            assert on_b.get("/api/v1/patients").status_code == 200
            assert on_b.post("/api/v1/setup", json={
                "token": "x" * 32, "clinic": "Other", "username": "other",
                "password": "another-long-password"}).status_code == 409
            # One clinic's data: A's patient, edited on A then on B, is one patient.
            pid = on_a.post("/api/v1/patients", json=PATIENT).raise_for_status().json()["id"]
            on_a.put(f"/api/v1/patients/{pid}", json={**PATIENT, "mass_kg": 66.5}
                     ).raise_for_status()
            seen = on_b.get(f"/api/v1/patients/{pid}").raise_for_status().json()
            assert (seen["version"], seen["profile"]["mass_kg"]) == (2, 66.5)
            on_b.put(f"/api/v1/patients/{pid}", json={**PATIENT, "mass_kg": 67.0}
                     ).raise_for_status()
            assert on_a.get(f"/api/v1/patients/{pid}").json()["version"] == 3

            # A session on A records A and runs; B refuses to command it, naming A.
            sid_a = on_a.post("/api/v1/sessions", json={"patient_id": pid, **SESSION}
                              ).raise_for_status().json()["id"]
            running_a = recording(on_a, sid_a)
            assert running_a["station"] == "ward-a" and running_a["live"] is not None
            assert on_b.get(f"/api/v1/sessions/{sid_a}").json()["station"] == "ward-a"
            for command in ("pause", "stop", "estop", "heartbeat"):
                refused = on_b.post(f"/api/v1/sessions/{sid_a}/{command}")
                assert refused.status_code == 409, (command, refused.text)
                assert refused.json()["detail"] == (
                    f"session {sid_a} runs on station ward-a ({a_url}): command it there")
            # Watched from B, A's session is relayed from A: its loop's own samples.
            relayed = _watch(b_url, sid_a, auth)
            assert relayed[0] == {"type": "relayed", "station": "ward-a", "station_url": a_url}
            kinds = {m["type"] for m in relayed[1:]}
            assert {"state", "samples"} <= kinds, kinds
            times = [m["t"][-1] for m in relayed if m["type"] == "samples"]
            assert times == sorted(times) and times[-1] > times[0]

            # B runs a session of its own at the same time.
            sid_b = on_b.post("/api/v1/sessions", json={"patient_id": pid, **SESSION}
                              ).raise_for_status().json()["id"]
            running_b = recording(on_b, sid_b)
            assert running_b["station"] == "ward-b" and running_b["live"] is not None
            assert on_a.post(f"/api/v1/sessions/{sid_b}/pause").status_code == 409
            both = {s["id"]: s for s in on_a.get("/api/v1/sessions").json()["items"]}
            assert both[sid_a]["ended_at"] is None and both[sid_b]["ended_at"] is None

            # B's server dies and starts again: its own session is interrupted, A's runs on.
            before = on_a.get(f"/api/v1/sessions/{sid_a}").json()["live"]["samples_recorded"]
            b.kill()
            servers.remove(b)
            b, _ = station_server(tmp_path, postgres_url, "ward-b", port=b.port)
            servers.append(b)
            assert on_b.get(f"/api/v1/sessions/{sid_b}").json()["status"] == "interrupted"
            after = on_a.get(f"/api/v1/sessions/{sid_a}").raise_for_status().json()
            assert after["status"] != "interrupted" and after["ended_at"] is None
            assert after["live"]["samples_recorded"] > before
            kinds = [e["kind"] for e in on_a.get(f"/api/v1/sessions/{sid_a}/events").json()]
            assert "interrupted" not in kinds
            assert on_b.post(f"/api/v1/sessions/{sid_a}/stop").status_code == 409

            # A still commands its own session; B's watcher sees it end, relayed.
            with connect(_live_url(b_url, sid_a), additional_headers=auth, proxy=None,
                         open_timeout=30) as watcher:
                assert json.loads(watcher.recv(timeout=30))["type"] == "relayed"
                end_session(on_a, sid_a)
                seen = []
                with pytest.raises(ConnectionClosedOK):
                    while True:
                        seen.append(json.loads(watcher.recv(timeout=60))["type"])
                assert seen[-1] == "end" and watcher.close_code == 1000
    finally:
        for server in servers:
            server.stop()


def test_the_station_id_is_checked_and_defaults_to_the_host_name() -> None:
    assert Settings(station_id="ward-2.north_1").station == "ward-2.north_1"
    assert Settings().station == hostname_station_id()
    assert hostname_station_id("ward 2/ü") == "ward-2--" and len(
        hostname_station_id("x" * 80)) == 64
    for bad in ("", "ward 2", "x" * 65, "wärd"):
        with pytest.raises(ValidationError, match="EXO_STATION_ID must be 1 to 64"):
            Settings(station_id=bad)
    with pytest.raises(ValidationError, match="EXO_STATION_URL must be an http"):
        Settings(station_url="ward-2:8000")
    assert Settings(public_url="https://exo.example").station_address == "https://exo.example"
    assert Settings(station_url="http://ward-2:8000").station_address == "http://ward-2:8000"
