"""``WS /api/v1/sessions/{id}/heartbeat`` (server/app/routers/heartbeat.py): the browser
console's heartbeat socket keeps a real-time session running on its own, and its silence
stops it; refused (1008) without credentials or from a foreign Origin."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.support.server import live_server

PATIENT = {"code": "HB-1", "sex": "female", "height_m": 1.70, "mass_kg": 65.0,
           "affected_side": "right"}


def test_the_heartbeat_socket_alone_keeps_a_session_running_and_its_silence_stops_it(
        tmp_path: Path) -> None:
    with live_server(tmp_path / "data") as server:
        token = server.admin_token()
        auth = {"Authorization": f"Bearer {token}"}
        with httpx.Client(base_url=server.url, headers=auth, timeout=120.0) as api:
            pid = api.post("/api/v1/patients", json=PATIENT).raise_for_status().json()["id"]
            s = api.post("/api/v1/sessions", json={
                "patient_id": pid, "routine": "acl", "pace": "realtime", "duration_s": 60,
                "start": False}).raise_for_status().json()
            sid = s["id"]
            url = f"ws://127.0.0.1:{server.port}/api/v1/sessions/{sid}/heartbeat"
            for headers, origin in (({}, None), (auth, "http://evil.example")):
                with connect(url, additional_headers=headers,
                             origin=origin) as ws:  # type: ignore[arg-type]
                    with pytest.raises(ConnectionClosed) as closed:
                        ws.recv(timeout=5)
                    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
            ws = connect(url, additional_headers=auth, origin=server.url)
            ws.send("beat")
            api.post(f"/api/v1/sessions/{sid}/start").raise_for_status()
            end = time.monotonic() + 4.0  # four times the loop's heartbeat limit
            while time.monotonic() < end:
                ws.send("beat")
                time.sleep(0.1)
            row = api.get(f"/api/v1/sessions/{sid}").raise_for_status().json()
            with ws:
                assert row["live"]["state"] in ("lead_in", "running"), row
                # silence on an open socket: the loop stops the leg on its heartbeat limit
                deadline = time.monotonic() + 20.0
                while True:
                    row = api.get(f"/api/v1/sessions/{sid}").raise_for_status().json()
                    live = row.get("live") or {}
                    if live.get("state") == "faulted" or row["status"] == "faulted":
                        break
                    assert time.monotonic() < deadline, row
                    time.sleep(0.2)
                assert (live.get("fault") or row.get("fault")) == "heartbeat"
                # the page's E-STOP on the same socket: straight to the loop, then recorded;
                # the socket answers with the loop's state once the loop has it
                ws.send("estop")
                assert ws.recv(timeout=10) == "estopped"
                deadline = time.monotonic() + 20.0
                while (api.get(f"/api/v1/sessions/{sid}").json().get("live") or {}).get(
                        "state") != "estopped":
                    assert time.monotonic() < deadline, "the socket's estop did not land"
                    time.sleep(0.1)
            events = api.get(f"/api/v1/sessions/{sid}/events").raise_for_status().json()
            assert {"command": "estop", "via": "socket"} in [e["detail"] for e in events]
