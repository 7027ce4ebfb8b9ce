"""Two stations, one database: two real ``exoconsole serve`` processes (stations ``ward-a``
and ``ward-b``, each with its own simulated exoskeleton loop) on one database of a real
PostgreSQL server (tests/support/postgres.py).

What one station writes the other reads (the first administrator set up on A signs in on B;
a patient made and edited on one is the same patient, version by version, on the other); a
session records the station that runs it; only that station commands it (B answers A's
session 409, naming A and its URL); both stations run a session at once; and B's restart
(its process killed, then started again) interrupts B's own session left running and never
A's, whose loop keeps recording. The station settings refuse a bad id by name.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import httpx
import pytest
from pydantic import ValidationError

from server.app.core.settings import Settings, hostname_station_id
from server.bench.server_process import free_port
from tests.support.postgres import PostgresServer, postgres_server, postgres_url  # noqa: F401
from tests.support.server import CHEAP_ARGON2, PATIENT, LiveServer

#: A real-time session long enough to outlive B's restart; no client heartbeat needed (the
#: test's subject is which station commands it, not the page's heartbeat).
SESSION: dict[str, Any] = {"routine": "acl", "legs": "right", "pace": "realtime",
                           "duration_s": 120.0,
                           "limits": {"heartbeat_timeout": 120.0}}


def _station(tmp_path: Path, database_url: str, station: str, port: int | None = None
             ) -> tuple[LiveServer, str]:
    """``exoconsole serve`` as ``station`` on ``database_url`` (``port``: a restart's)."""
    port = port or free_port()
    url = f"http://127.0.0.1:{port}"
    env = {"EXO_DATABASE_URL": database_url, "EXO_STATION_ID": station,
           "EXO_STATION_URL": url, "EXO_MAX_RUNNING_SESSIONS": "2",
           **{f"EXO_{k.upper()}": str(v) for k, v in CHEAP_ARGON2.items()}}
    return LiveServer(tmp_path / station, port=port, env=env), url


def _running(api: httpx.Client, sid: int, timeout: float = 30.0) -> dict[str, Any]:
    """The session once its loop has recorded samples (it runs)."""
    deadline = time.monotonic() + timeout
    while True:
        s = api.get(f"/api/v1/sessions/{sid}").raise_for_status().json()
        if (s["live"] or {}).get("samples_recorded", 0) > 0 or time.monotonic() > deadline:
            return dict(s)
        time.sleep(0.2)


def test_two_stations_share_one_database_and_command_only_their_own(
        tmp_path: Path, postgres_url: str) -> None:  # noqa: F811
    a, a_url = _station(tmp_path, postgres_url, "ward-a")
    servers = [a]
    try:
        auth = {"Authorization": f"Bearer {a.admin_token()}"}
        b, b_url = _station(tmp_path, postgres_url, "ward-b")  # after setup: no setup link
        servers.append(b)
        with httpx.Client(base_url=a_url, headers=auth, timeout=60) as on_a, \
                httpx.Client(base_url=b_url, headers=auth, timeout=60) as on_b:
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
            running_a = _running(on_a, sid_a)
            assert running_a["station"] == "ward-a" and running_a["live"] is not None
            assert on_b.get(f"/api/v1/sessions/{sid_a}").json()["station"] == "ward-a"
            for command in ("pause", "stop", "estop", "heartbeat"):
                refused = on_b.post(f"/api/v1/sessions/{sid_a}/{command}")
                assert refused.status_code == 409, (command, refused.text)
                assert refused.json()["detail"] == (
                    f"session {sid_a} runs on station ward-a ({a_url}): command it there")

            # B runs a session of its own at the same time.
            sid_b = on_b.post("/api/v1/sessions", json={"patient_id": pid, **SESSION}
                              ).raise_for_status().json()["id"]
            running_b = _running(on_b, sid_b)
            assert running_b["station"] == "ward-b" and running_b["live"] is not None
            assert on_a.post(f"/api/v1/sessions/{sid_b}/pause").status_code == 409
            both = {s["id"]: s for s in on_a.get("/api/v1/sessions").json()["items"]}
            assert both[sid_a]["ended_at"] is None and both[sid_b]["ended_at"] is None

            # B's server dies and starts again: its own session is interrupted, A's runs on.
            before = on_a.get(f"/api/v1/sessions/{sid_a}").json()["live"]["samples_recorded"]
            b.kill()
            servers.remove(b)
            b, _ = _station(tmp_path, postgres_url, "ward-b", port=b.port)
            servers.append(b)
            assert on_b.get(f"/api/v1/sessions/{sid_b}").json()["status"] == "interrupted"
            after = on_a.get(f"/api/v1/sessions/{sid_a}").raise_for_status().json()
            assert after["status"] != "interrupted" and after["ended_at"] is None
            assert after["live"]["samples_recorded"] > before
            kinds = [e["kind"] for e in on_a.get(f"/api/v1/sessions/{sid_a}/events").json()]
            assert "interrupted" not in kinds
            assert on_b.post(f"/api/v1/sessions/{sid_a}/stop").status_code == 409

            # A still commands its own session.
            assert on_a.post(f"/api/v1/sessions/{sid_a}/stop").status_code == 200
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
