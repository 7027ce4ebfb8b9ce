"""The live session's controlling page, its refusals and its stop, against a real
``exoconsole serve`` (server/app/routers/live.py, heartbeat.py, services/live_sessions.py):

* one page controls a running session: the first page whose heartbeat arrives has it; another
  page's commands and its claim are refused with 409 and a message that says so, until it
  takes over; the page that had control then has its heartbeat socket closed (4409), and
  its E-STOP is still taken;
* a command the loop refuses in its state is answered 409 with the loop's reason, recorded
  as a ``command_refused`` event and told to the live socket's viewers as it happens;
* a fault is stamped with the session time it latched at and its joint, in the event, the
  live socket's alarm and the session's snapshot; once the torque is off the snapshot says
  Acknowledge would be taken, and acknowledging then starting again runs the routine from
  its first repetition (the samples' ``progress``).
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from tests.support.server import LiveServer, live_server

PATIENT = {"code": "CTL-1", "sex": "female", "height_m": 1.70, "mass_kg": 65.0,
           "affected_side": "right"}
PAGE_A, PAGE_B = "page-a-0123456789", "page-b-0123456789"
#: [s] plant time the injected encoder freeze begins.
FREEZE_AT = 4.0
FREEZE_FOR = 2.0  # [s]


class Beating:
    """A page's heartbeat socket, beating every 0.1 s on a thread of its own (as the
    page's worker does) until it is closed by either side."""

    def __init__(self, server: LiveServer, auth: dict[str, str], sid: int, page: str) -> None:
        url = f"ws://127.0.0.1:{server.port}/api/v1/sessions/{sid}/heartbeat?page={page}"
        self.ws: ClientConnection = connect(url, additional_headers=auth, origin=server.url)
        self.closed_with: tuple[int, str] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.ws.send("beat")
                self.ws.recv(timeout=0.1)
            except TimeoutError:
                continue
            except ConnectionClosed as closed:
                rcvd = closed.rcvd
                self.closed_with = (rcvd.code, rcvd.reason) if rcvd else (0, "")
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.ws.close()


@contextmanager
def session(server: LiveServer, api: httpx.Client, auth: dict[str, str],
            **extra: Any) -> Iterator[tuple[int, Beating]]:
    """A real-time ACL session not yet started, page A's heartbeat beating for it."""
    found = api.get("/api/v1/patients").raise_for_status().json()["items"]
    pid = found[0]["id"] if found else \
        api.post("/api/v1/patients", json=PATIENT).raise_for_status().json()["id"]
    sid = api.post("/api/v1/sessions", json={
        "patient_id": pid, "routine": "acl", "pace": "realtime", "start": False,
        **extra}).raise_for_status().json()["id"]
    beat = Beating(server, auth, sid, PAGE_A)
    try:
        yield sid, beat
    finally:
        beat.close()
        api.post(f"/api/v1/sessions/{sid}/stop")


def live(api: httpx.Client, sid: int) -> dict[str, Any]:
    return dict(api.get(f"/api/v1/sessions/{sid}").raise_for_status().json()["live"] or {})


def wait_live(api: httpx.Client, sid: int, what: str, ok: Any, seconds: float = 30.0
              ) -> dict[str, Any]:
    deadline = time.monotonic() + seconds
    while True:
        now = live(api, sid)
        if ok(now):
            return now
        assert time.monotonic() < deadline, f"not {what} after {seconds} s: {now}"
        time.sleep(0.1)


def command(api: httpx.Client, sid: int, name: str, page: str) -> httpx.Response:
    return api.post(f"/api/v1/sessions/{sid}/commands", json={"command": name, "page_id": page})


def messages(server: LiveServer, auth: dict[str, str], sid: int, until: Any,
             seconds: float = 20.0) -> list[dict[str, Any]]:
    """The live socket's messages until ``until(message)`` (or the time runs out)."""
    url = f"ws://127.0.0.1:{server.port}/api/v1/sessions/{sid}/live"
    got: list[dict[str, Any]] = []
    with connect(url, additional_headers=auth, origin=server.url) as ws:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                msg = json.loads(ws.recv(timeout=1.0))
            except TimeoutError:
                continue
            got.append(msg)
            if until(msg):
                break
    return got


def test_one_page_controls_others_are_refused_until_they_take_over(tmp_path: Path) -> None:
    with live_server(tmp_path / "data") as server:
        auth = {"Authorization": f"Bearer {server.admin_token()}"}
        with httpx.Client(base_url=server.url, headers=auth, timeout=120.0) as api, \
                session(server, api, auth) as (sid, beat_a):
            # Page A's beats gave it control; page B's claim and commands are refused.
            wait_live(api, sid, "controlled", lambda s: s["controlled"])
            claim = api.post(f"/api/v1/sessions/{sid}/control", json={"page_id": PAGE_B})
            assert claim.status_code == 409, claim.text
            assert "controlled from another page" in claim.json()["detail"]
            refused = command(api, sid, "start", PAGE_B)
            assert refused.status_code == 409
            assert "only watches" in refused.json()["detail"], refused.text
            assert live(api, sid)["state"] == "idle"
            # Page A's command is taken; one the loop refuses says why, as it happens.
            assert command(api, sid, "start", PAGE_A).status_code == 200
            wait_live(api, sid, "running", lambda s: s["state"] in ("lead_in", "running"))
            time.sleep(0.3)  # past the settle time of the start just sent
            seen: list[dict[str, Any]] = []

            def watch() -> None:
                seen.extend(messages(server, auth, sid, lambda m: m["type"] == "refused"))

            watcher = threading.Thread(target=watch)
            watcher.start()
            time.sleep(1.0)  # the viewer is connected
            ack = command(api, sid, "acknowledge", PAGE_A)
            watcher.join(30.0)
            assert ack.status_code == 409 and "nothing to acknowledge" in ack.json()["detail"]
            told = [m for m in seen if m["type"] == "refused"]
            assert told and told[0]["command"] == "acknowledge", seen[-3:]
            assert "nothing to acknowledge" in told[0]["reason"]
            events = api.get(f"/api/v1/sessions/{sid}/events").raise_for_status().json()
            assert any(e["kind"] == "command_refused"
                       and e["detail"]["command"] == "acknowledge" for e in events)
            # Page B takes over: granted, recorded; page A's heartbeat socket is closed.
            took = api.post(f"/api/v1/sessions/{sid}/control",
                            json={"page_id": PAGE_B, "take_over": True})
            assert took.status_code == 200 and took.json()["taken_over"] is True, took.text
            beat_b = Beating(server, auth, sid, PAGE_B)
            try:
                deadline = time.monotonic() + 10.0
                while beat_a.closed_with is None and time.monotonic() < deadline:
                    time.sleep(0.1)
                assert beat_a.closed_with is not None, "page A's heartbeat still taken"
                assert beat_a.closed_with[0] == 4409, beat_a.closed_with
                assert command(api, sid, "pause", PAGE_A).status_code == 409
                assert command(api, sid, "pause", PAGE_B).status_code == 200
                wait_live(api, sid, "paused", lambda s: s["state"] == "paused")
                # Any page's E-STOP is taken: page A's, which only watches now.
                assert command(api, sid, "estop", PAGE_A).status_code == 200
                wait_live(api, sid, "estopped", lambda s: s["state"] == "estopped")
            finally:
                beat_b.close()
            kinds = [e["kind"] for e in
                     api.get(f"/api/v1/sessions/{sid}/events").raise_for_status().json()]
            assert "take_over" in kinds


def test_a_fault_is_stamped_when_it_latched_and_a_restart_counts_afresh(
        tmp_path: Path) -> None:
    freeze = {"kind": "encoder_freeze", "start": FREEZE_AT, "duration": FREEZE_FOR}
    with live_server(tmp_path / "data") as server:
        auth = {"Authorization": f"Bearer {server.admin_token()}"}
        with httpx.Client(base_url=server.url, headers=auth, timeout=120.0) as api, \
                session(server, api, auth, repetitions=3,
                        simulator={"faults": [freeze]}) as (sid, _):
            wait_live(api, sid, "controlled", lambda s: s["controlled"])
            # Before a start: the routine's count, nothing done, Acknowledge refused.
            first = live(api, sid)
            assert first["progress"]["unit"] == "repetition"
            assert first["progress"]["count"] == 3 and first["progress"]["index"] == 1
            assert "nothing to acknowledge" in first["refusals"]["acknowledge"]
            assert first["refusals"]["start"] == ""
            assert command(api, sid, "start", PAGE_A).status_code == 200
            stopped = wait_live(api, sid, "faulted", lambda s: s["state"] == "faulted",
                                60.0)
            assert stopped["fault"] == "sensor_stuck", stopped
            # Stamped when it latched (the freeze plus the check's own window),
            # not when it was read.
            assert FREEZE_AT <= stopped["fault_t"] <= FREEZE_AT + FREEZE_FOR, stopped
            assert stopped["fault_joint"] in ("knee", "ankle"), stopped
            time.sleep(1.0)
            later = live(api, sid)
            assert later["fault_t"] == stopped["fault_t"] < later["t"]
            events = api.get(f"/api/v1/sessions/{sid}/events").raise_for_status().json()
            fault = next(e for e in events if e["kind"] == "fault")
            assert fault["t"] == pytest.approx(stopped["fault_t"], abs=1e-9)
            assert fault["detail"]["joint"] == stopped["fault_joint"]
            # The routine's time stood still from the stop on.
            done = later["progress"]["done_s"]
            assert 0 < done <= stopped["fault_t"], later["progress"]
            time.sleep(0.5)
            assert live(api, sid)["progress"]["done_s"] == done
            # A category-0 stop: torque off at once; Acknowledge is taken.
            ready = wait_live(api, sid, "acknowledgeable",
                              lambda s: s["refusals"]["acknowledge"] == "")
            assert not any(ready["torque_on"].values()), ready
            refused = command(api, sid, "start", PAGE_A)
            assert refused.status_code == 409
            assert "acknowledge it first" in refused.json()["detail"]
            assert command(api, sid, "acknowledge", PAGE_A).status_code == 200
            wait_live(api, sid, "idle", lambda s: s["state"] == "idle")
            # Started again once the freeze is over: a start just before its end met the
            # reading's jump back to the true angle (an overspeed stop, rightly).
            wait_live(api, sid, "past the freeze",
                      lambda s: s["t"] > FREEZE_AT + FREEZE_FOR + 0.5, 30.0)
            # The routine runs from its start.
            # The loop may refuse the start while the unpowered leg still swings or
            # rests out of range: that refusal is recorded in words, and a later
            # start is taken.
            again = restart(api, sid)
            assert again["progress"]["done_s"] < done, again["progress"]
            assert again["progress"]["index"] == 1


def restart(api: httpx.Client, sid: int, tries: int = 5) -> dict[str, Any]:
    """Start an idle session until the loop takes it; every refusal it gave said why."""
    for _ in range(tries):
        seen = len(api.get(f"/api/v1/sessions/{sid}/events").json())
        assert command(api, sid, "start", PAGE_A).status_code == 200
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            now = live(api, sid)
            if now["state"] in ("lead_in", "running"):
                return now
            new = api.get(f"/api/v1/sessions/{sid}/events").json()[seen:]
            refusals = [e for e in new if e["kind"] == "command_refused"]
            if refusals:
                reason = refusals[0]["detail"]["reason"]
                assert refusals[0]["detail"]["command"] == "start"
                assert "moving" in reason or "range of motion" in reason, reason
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f"start neither taken nor refused: {live(api, sid)}; "
                                 f"{api.get(f'/api/v1/sessions/{sid}/events').json()[seen:]}")
        time.sleep(2.0)
    raise AssertionError(f"the loop refused {tries} starts")
