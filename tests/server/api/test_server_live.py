"""The console against a real ``exoconsole serve`` (uvicorn on loopback, its own process):
the scripted-session example, the live WebSocket with several viewers and an e-stop, and
the crash test (SIGKILL during a real-time session)."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from server.app.services.exports import read_lz4_stream
from tests.support.paths import REPO
from tests.support.server import LiveServer, live_server

PATIENT = {"code": "LIVE-1", "sex": "male", "height_m": 1.78, "mass_kg": 76.0,
           "affected_side": "right"}


def _api(server: LiveServer, token: str) -> httpx.Client:
    return httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {token}"},
                        timeout=120.0)


def _ws_url(server: LiveServer, sid: int) -> str:
    return f"ws://127.0.0.1:{server.port}/api/v1/sessions/{sid}/live"


def _realtime_session(api: httpx.Client, duration: float = 30.0) -> dict[str, Any]:
    pid = api.post("/api/v1/patients", json=PATIENT).raise_for_status().json()["id"]
    r = api.post("/api/v1/sessions", json={"patient_id": pid, "routine": "acl",
                                           "pace": "realtime", "duration_s": duration})
    assert r.status_code == 201, r.text
    return dict(r.json())


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_scripted_session_example_runs_against_a_live_server(tmp_path: Path) -> None:
    with live_server(tmp_path / "data") as server:
        token = server.admin_token()
        out = tmp_path / "out"
        # ``--token=…``: a token may begin with "-", which argparse takes for an option.
        proc = subprocess.run([sys.executable, str(REPO / "examples" / "scripted_session.py"),
                               "--url", server.url, f"--token={token}", "--out", str(out),
                               "--duration", "6"], capture_output=True, text=True,
                              timeout=300, cwd=REPO)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "preview: passed" in proc.stdout, proc.stdout
        csv = next(out.glob("session-*.csv")).read_text().splitlines()
        # Both legs ran in one loop: one row per period, each leg's columns side by side.
        assert csv[0].startswith("t [s],state,left_hip_angle [deg]")
        assert "right_knee_angle [deg]" in csv[0]
        assert len(csv) > 6000  # ≥ 6 s at 1 kHz, every sample
        metrics = json.loads(next(out.glob("*-metrics.json")).read_text())
        assert set(metrics["joints"]) == {"left_hip", "left_knee", "right_hip", "right_knee"}
        with _api(server, token) as api:
            s = api.get("/api/v1/sessions").json()["items"][0]
            assert s["legs_requested"] == s["legs_run"] == "both"
            assert s["bilateral_note"] is None
            assert s["live"] is None  # ended: no longer held by the server
            binary = api.get(f"/api/v1/sessions/{s['id']}/samples",
                             params={"format": "binary"})
            counts = dict(x.split(":") for x in binary.headers["X-Leg-Counts"].split(","))
            assert int(counts["left"]) == int(counts["right"]) == len(csv) - 1
            dtype = np.dtype([tuple(f) for f in json.loads(binary.headers["X-Sample-Dtype"])])
            records = np.frombuffer(binary.content, dtype=dtype)
            compact = api.get(f"/api/v1/sessions/{s['id']}/samples", params={"format": "lz4"})
            assert len(compact.content) < 0.75 * len(binary.content)  # ≈ 1.6× on this data
            legs = read_lz4_stream(compact.content)
            assert legs["left"].tobytes() + legs["right"].tobytes() == records.tobytes()


def test_live_websocket_viewers_estop_and_refusals(tmp_path: Path) -> None:
    with live_server(tmp_path / "data") as server:
        token = server.admin_token()
        with _api(server, token) as api:
            s = _realtime_session(api)
            sid = s["id"]
            auth = {"Authorization": f"Bearer {token}"}
            # Refused: no credentials, a foreign Origin — both closed with 1008.
            for headers, origin in (({}, None), (auth, "http://evil.example")):
                with connect(_ws_url(server, sid), additional_headers=headers,
                             origin=origin) as ws:  # type: ignore[arg-type]
                    with pytest.raises(ConnectionClosed) as closed:
                        ws.recv(timeout=5)
                    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1008
            received: list[list[dict[str, Any]]] = [[], [], []]

            def watch(k: int) -> None:
                with connect(_ws_url(server, sid), additional_headers=auth,
                             origin=server.url) as ws:
                    end = time.monotonic() + 20.0
                    while time.monotonic() < end:
                        try:
                            msg = json.loads(ws.recv(timeout=5))
                        except (TimeoutError, ConnectionClosed):
                            return
                        received[k].append(msg)
                        if k == 0 and msg["type"] == "samples":
                            ws.send(json.dumps({"type": "heartbeat"}))
                        if msg["type"] == "end" or (msg["type"] == "state"
                                                    and msg["state"] == "estopped"):
                            return

            threads = [threading.Thread(target=watch, args=(k,)) for k in range(3)]
            for th in threads:
                th.start()
            time.sleep(3.0)
            api.post(f"/api/v1/sessions/{sid}/heartbeat").raise_for_status()
            r = api.post(f"/api/v1/sessions/{sid}/estop")
            assert r.status_code == 200, r.text
            for th in threads:
                th.join(30)
            ended = [m for msgs in received for m in msgs if m["type"] == "end"]
            assert not ended or ended[0]["outcome"]["state"] == "estopped", (
                ended[0], api.get(f"/api/v1/sessions/{sid}/events").json())
            for msgs in received:
                samples = [m for m in msgs if m["type"] == "samples"]
                t = [x for m in samples for x in m["t"]]
                assert len(t) > 60, len(t)
                rate = (len(t) - 1) / (t[-1] - t[0])
                assert rate >= 30.0, rate
                assert msgs[-1]["type"] == "state" and msgs[-1]["state"] == "estopped"
            events = [e["kind"] for e in api.get(f"/api/v1/sessions/{sid}/events").json()]
            assert "command" in events and "state" in events
            assert api.post(f"/api/v1/sessions/{sid}/stop").status_code == 200
            deadline = time.monotonic() + 30
            while api.get(f"/api/v1/sessions/{sid}").json()["ended_at"] is None:
                assert time.monotonic() < deadline
                time.sleep(0.2)
            done = api.get(f"/api/v1/sessions/{sid}").json()
            assert done["status"] == "estopped" and done["stop_category"] in ("1", "1 then 0"), (
                done, api.get(f"/api/v1/sessions/{sid}/events").json())
            audit = api.get("/api/v1/audit", params={"object_type": "session"}).json()
            assert {"estop", "start"} <= {a["action"] for a in audit["items"]}


def test_crash_sigkill_during_a_realtime_session(tmp_path: Path) -> None:
    data = tmp_path / "data"
    server = LiveServer(data)
    try:
        token = server.admin_token()
        with _api(server, token) as api:
            s = _realtime_session(api, duration=60.0)
            sid, loop_pid = s["id"], s["live"]["loop_pid"]
            end = time.monotonic() + 3.0
            while time.monotonic() < end:  # the client's heartbeat keeps it running
                api.post(f"/api/v1/sessions/{sid}/heartbeat")
                time.sleep(0.2)
            recorded = api.get(f"/api/v1/sessions/{sid}").json()["live"]["samples_recorded"]
    finally:
        server.kill()
    # The runtime reaches its safe state on its own (host lost) and its loop exits.
    deadline = time.monotonic() + 15.0
    while _alive(loop_pid):
        assert time.monotonic() < deadline, "the loop process kept running"
        time.sleep(0.05)
    restarted = LiveServer(data)
    try:
        with _api(restarted, token) as api:
            s = api.get(f"/api/v1/sessions/{sid}").json()
            assert s["status"] == "interrupted"
            got = api.get(f"/api/v1/sessions/{sid}/samples", params={"channels": "t,period"}
                          ).json()["legs"]["right"]
            # Flushed at least every second: at most ~1 s (plus the drain's few ms) lost.
            assert len(got["t"]) >= recorded - 1100, (len(got["t"]), recorded)
            assert got["period"] == sorted(got["period"])
            kinds = [e["kind"] for e in api.get(f"/api/v1/sessions/{sid}/events").json()]
            assert kinds[-1] == "interrupted"
    finally:
        restarted.stop()
    conn = sqlite3.connect(data / "exoconsole.sqlite3")
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()



def _ended_within(api: httpx.Client, sid: int, seconds: float) -> dict[str, Any]:
    deadline = time.monotonic() + seconds
    while True:
        row = dict(api.get(f"/api/v1/sessions/{sid}").json())
        if row["ended_at"] is not None:
            return row
        assert time.monotonic() < deadline, f"session {sid} still runs after {seconds} s: {row}"
        time.sleep(0.2)


def test_a_session_left_latched_ends_by_itself_and_an_attended_one_does_not(
        tmp_path: Path) -> None:
    """A faulted real-time session nobody watches ends after ``unattended_end_s`` (its
    1 kHz loop would hold a CPU until the server stopped), with its status, fault and every
    recorded sample kept; one whose client keeps sending heartbeats stays, latched, until
    Stop."""
    limit = 10.0  # the setting's minimum
    with live_server(tmp_path / "data", env={"EXO_UNATTENDED_END_S": f"{limit:g}"}) as server:
        token = server.admin_token()
        with _api(server, token) as api:
            pid = api.post("/api/v1/patients", json=PATIENT).raise_for_status().json()["id"]
            body = {"patient_id": pid, "routine": "acl", "pace": "realtime", "duration_s": 60}
            # One session at a time, as a clinic runs them (two 1 kHz loops at real-time
            # priority on a 2-core machine is a timing test of its own).
            # Attended: heartbeats, an e-stop, and heartbeats on while it stays latched.
            aid = api.post("/api/v1/sessions", json=body).raise_for_status().json()["id"]
            t0 = time.monotonic()
            api.post(f"/api/v1/sessions/{aid}/heartbeat").raise_for_status()
            api.post(f"/api/v1/sessions/{aid}/estop").raise_for_status()
            while time.monotonic() - t0 < limit + 5.0:
                api.post(f"/api/v1/sessions/{aid}/heartbeat").raise_for_status()
                time.sleep(0.25)
            still = api.get(f"/api/v1/sessions/{aid}").json()
            assert still["ended_at"] is None and still["live"]["state"] == "estopped", still
            assert api.post(f"/api/v1/sessions/{aid}/stop").status_code == 200
            done = _ended_within(api, aid, 30.0)
            assert done["status"] == "estopped"
            assert "unattended" not in [e["kind"] for e in
                                        api.get(f"/api/v1/sessions/{aid}/events").json()]
            # Left alone: no heartbeat, so it faults within a second and stays latched.
            sid = api.post("/api/v1/sessions", json=body).raise_for_status().json()["id"]
            row = _ended_within(api, sid, limit + 30.0)
            assert row["status"] == "faulted" and row["fault"] == "heartbeat", row
            assert row["live"] is None
            events = api.get(f"/api/v1/sessions/{sid}/events").json()
            kinds = [e["kind"] for e in events]
            assert kinds.index("unattended") < kinds.index("ended"), kinds
            unattended = next(e for e in events if e["kind"] == "unattended")
            assert unattended["detail"]["state"] == "faulted"
            assert limit <= unattended["detail"]["unattended_s"] < limit + 5.0
            # every period the loop ran is in the recording, in order
            got = api.get(f"/api/v1/sessions/{sid}/samples",
                          params={"channels": "t,period"}).json()["legs"]["right"]
            periods = np.asarray(got["period"])
            assert periods.size == row["outcome"]["periods"] - row["skipped_periods"]
            assert np.all(np.diff(periods) > 0)


@pytest.mark.parametrize("value", ["9.9", "86401", "soon"])
def test_the_unattended_limit_is_checked_by_name(tmp_path: Path, value: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "server.cli", "serve", "--port", "0",
                           "--data-dir", str(tmp_path)], capture_output=True, text=True,
                          timeout=120, cwd=REPO, env={**os.environ,
                                                      "EXO_UNATTENDED_END_S": value})
    assert proc.returncode != 0
    assert "unattended_end_s" in proc.stdout + proc.stderr, proc.stdout + proc.stderr
