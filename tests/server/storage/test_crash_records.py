"""What a ``kill -9`` of a real ``exoconsole serve`` leaves behind, and what it costs.

One crash scenario (module fixture ``crash``) on a real server process: session A faults
(a stall injected into its simulated bridge) and waits, latched, for an acknowledgement;
session B runs its routine; both get the client's heartbeats. The server is SIGKILLed
while B moves, the loops are watched until they leave, and a new server is started on the
same folder. Each test reads one property of that run:

* A keeps its fault, fault message and stop category (they are written as they happen,
  not when the session ends — it never ended);
* an interrupted session ends at its last stored sample, not at the restart;
* the samples lost (the loop's period when it saw its host gone against the last stored
  one) are at most the flush interval and one period;
* the loop sees its host gone within its heartbeat timeout, and switches torque off by its
  category-1 stop's bound after that.

Stopping a session that never started is ``stopped`` (an in-process app; real loop).
"""

from __future__ import annotations

import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from exocore.runtime.loop import StopConfig
from exocore.runtime.process import CLOSE_MARGIN
from server.bench.crash import Heartbeats, kill_server, last_words
from tests.support.server import PATIENT, Console, LiveServer

#: [s] samples reach the database at least this often in these tests (the setting's
#: default is the server's; see README, "When the server is killed").
FLUSH_S = 0.25
#: The stall: one read of A's simulated bridge blocks 60 ms, past a 30 ms stall limit and
#: short of the watchdog's 100 ms (which would end the loop, not latch it).
STALL = {"kind": "stalled_loop", "start": 1.0, "magnitude": 0.06}
STALL_LIMITS = {"stall_time": 0.03}
HEARTBEAT_TIMEOUT = 1.0  # [s] the sessions' (LimitOverrides' default)
PERIOD = 0.001  # [s]
#: [s] the most of a session's samples a killed server may lose (the README states it).
MAX_LOSS_S = 0.25


def _wait_row(api: httpx.Client, sid: int, ok: Any, seconds: float,
              must: bool = True) -> dict[str, Any]:
    """The session's row once ``ok(row)``; after ``seconds``, an assertion (``must``) or
    the row as it is (for a test to judge)."""
    deadline = time.monotonic() + seconds
    while True:
        row = dict(api.get(f"/api/v1/sessions/{sid}").json())
        if ok(row):
            return row
        if time.monotonic() > deadline:
            assert not must, row
            return row
        time.sleep(0.05)


@dataclass(frozen=True, slots=True)
class CrashRun:
    """The crash scenario's observations, for each test to judge one property of."""

    a: int  # the session that faulted before the kill
    b: int  # the session that was moving at the kill
    before_a: dict[str, Any]  # A's row while it waited, latched
    after: dict[int, dict[str, Any]]  # each session's row after the restart
    walls: dict[int, dict[str, Any]]  # each session's stored (t, wall) per leg
    killed_at: float  # time.perf_counter at the SIGKILL
    gone_at: dict[int, float]  # time.perf_counter at which each loop was seen gone
    words: list[dict[str, Any]]  # the loops' last words
    last_t: dict[int, float]  # each session's newest stored sample time
    restarted_at: float  # Unix time after the restarted server was read
    log: Path


@pytest.fixture(scope="module")
def crash(tmp_path_factory: pytest.TempPathFactory) -> CrashRun:
    data = tmp_path_factory.mktemp("crash") / "data"
    server = LiveServer(data, env={"EXO_FLUSH_SECONDS": str(FLUSH_S)})
    heartbeats = Heartbeats(server.url)
    try:
        token = server.admin_token()
        api = httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {token}"},
                           timeout=60.0)
        pid = api.post("/api/v1/patients", json={**PATIENT, "code": "CRASH-1"}
                       ).raise_for_status().json()["id"]
        heartbeats.start({"Authorization": f"Bearer {token}"})
        a = api.post("/api/v1/sessions", json={
            "patient_id": pid, "routine": "acl", "pace": "realtime", "duration_s": 60.0,
            "limits": STALL_LIMITS, "simulator": {"faults": [STALL]}}).raise_for_status().json()
        heartbeats.sessions.append(a["id"])
        b = api.post("/api/v1/sessions", json={
            "patient_id": pid, "routine": "acl", "pace": "realtime", "duration_s": 60.0,
            }).raise_for_status().json()
        heartbeats.sessions.append(b["id"])
        _wait_row(api, a["id"], lambda r: r["status"] == "faulted", 20.0)
        # What the row says of A's fault while its loop waits, latched (judged in a test).
        before_a = _wait_row(api, a["id"], lambda r: r["stop_category"] is not None, 2.0,
                             must=False)
        _wait_row(api, b["id"], lambda r: r["status"] == "running", 20.0)
        time.sleep(0.5)  # B moves, A waits latched: both loops record
        loops = {a["id"]: a["live"]["loop_pid"], b["id"]: b["live"]["loop_pid"]}
        killed_at, gone_at = kill_server(server, heartbeats, loops)
        api.close()
    finally:
        heartbeats.stop()
        if server.proc.poll() is None:
            server.kill()
    words = last_words(server.log)
    restarted = LiveServer(data, env={"EXO_FLUSH_SECONDS": str(FLUSH_S)})
    try:
        with httpx.Client(base_url=restarted.url, headers={"Authorization": f"Bearer {token}"},
                          timeout=60.0) as api:
            after = {sid: api.get(f"/api/v1/sessions/{sid}").json() for sid in loops}
            walls = {sid: api.get(f"/api/v1/sessions/{sid}/samples",
                                  params={"channels": "t,wall"}).json()["legs"]
                     for sid in loops}
            restarted_at = time.time()
    finally:
        restarted.stop()
    conn = sqlite3.connect(data / "exoconsole.sqlite3")
    last_t = dict(conn.execute("SELECT session_id, MAX(t1) FROM sample_chunks GROUP BY "
                               "session_id").fetchall())
    conn.close()
    return CrashRun(a=a["id"], b=b["id"], before_a=before_a, after=after, walls=walls,
                    killed_at=killed_at, gone_at=gone_at, words=words, last_t=last_t,
                    restarted_at=restarted_at, log=server.log)


def _words_of(crash: CrashRun, sid: int) -> dict[str, Any]:
    """The loop's last words (its outcome, logged since nobody could receive it): the one
    that saw its host gone last of each session; sessions are told apart by their periods."""
    words = [w for w in crash.words if w["fault"] in ("host_lost", "stall")]
    # A faulted before the kill: its outcome keeps its own fault (host_lost came later).
    picked = [w for w in words if (w["fault"] == "stall") == (sid == crash.a)]
    assert len(picked) == 1, (sid, crash.words)
    return picked[0]


def test_a_session_that_faulted_before_a_kill_keeps_fault_message_and_category(
        crash: CrashRun) -> None:
    before = crash.before_a
    assert (before["fault"], before["stop_category"]) == ("stall", "1"), before
    assert before["fault_message"] == "the control loop stalled", before
    row = crash.after[crash.a]
    assert row["status"] == "interrupted"
    assert (row["fault"], row["fault_message"], row["stop_category"]) == (
        "stall", "the control loop stalled", "1"), row


def test_an_interrupted_session_ends_at_its_last_stored_sample(crash: CrashRun) -> None:
    # The samples' wall is the loop's perf_counter (CLOCK_MONOTONIC); this process maps it
    # to Unix time with its own offset (same machine, same clocks).
    offset = time.time() - time.perf_counter()
    for sid in (crash.a, crash.b):
        row = crash.after[sid]
        leg = next(iter(crash.walls[sid].values()))
        last_sample = offset + leg["wall"][-1]
        assert row["status"] == "interrupted"
        assert row["ended_at"] == pytest.approx(last_sample, abs=0.005), (
            row["ended_at"] - last_sample, crash.restarted_at - row["ended_at"])


def test_samples_lost_at_a_server_kill_are_at_most_the_flush_interval_and_a_period(
        crash: CrashRun) -> None:
    for sid in (crash.a, crash.b):
        seen = _words_of(crash, sid)["host_lost_at"]["period"]
        assert seen is not None
        lost = seen * PERIOD - crash.last_t[sid]
        assert 0.0 <= lost <= MAX_LOSS_S + PERIOD, (sid, lost)


def test_the_loop_sees_a_killed_server_within_its_heartbeat_timeout_and_stops(
        crash: CrashRun) -> None:
    b = _words_of(crash, crash.b)
    assert b["state"] == "faulted" and b["stop_phases"] == ["hold", "release", "off"], b
    noticed = b["host_lost_at"]["clock"] - crash.killed_at
    assert 0.0 <= noticed <= HEARTBEAT_TIMEOUT, noticed
    # Torque off by the end of its category-1 stop (braked and still, then released).
    stop = StopConfig()
    off = b["torque_off_at"]["clock"] - b["host_lost_at"]["clock"]
    assert 0.0 < off <= stop.hold_timeout + stop.release_time, off
    assert crash.gone_at[crash.b] - crash.killed_at <= (
        HEARTBEAT_TIMEOUT + stop.hold_timeout + stop.release_time + CLOSE_MARGIN)
    # A was latched, torque already off: its loop leaves as soon as it sees the host gone.
    a = _words_of(crash, crash.a)
    assert a["host_lost_at"]["clock"] - crash.killed_at <= HEARTBEAT_TIMEOUT, a


def test_stopping_a_session_that_never_started_records_stopped(console: Console) -> None:
    c, h, pid = console.client, console.headers, console.patient_id
    r = c.post("/api/v1/sessions", json={"patient_id": pid, "pace": "realtime",
                                         "duration_s": 30.0, "start": False}, headers=h)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    r = c.post(f"/api/v1/sessions/{sid}/stop", headers=h)
    assert r.status_code == 200, r.text
    assert r.json()["status"] == "stopped", r.json()
    row = c.get(f"/api/v1/sessions/{sid}", headers=h).json()
    assert (row["status"], row["fault"], row["fault_message"], row["stop_category"]) == (
        "stopped", None, None, None), row
    assert row["outcome"]["state"] == "stopped" and row["outcome"]["fault"] == "none"
    kinds = [(e["kind"], e["detail"]) for e in
             c.get(f"/api/v1/sessions/{sid}/events", headers=h).json()]
    assert not [k for k in kinds if k[0] == "fault"], kinds
