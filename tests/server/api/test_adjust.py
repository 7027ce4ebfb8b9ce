"""Changing the routine during a session, against a real ``exoconsole serve``
(``POST /api/v1/sessions/{id}/adjust``, server/app/services/live_sessions.py): the gait's
period and amplitude change from the next cycle on, the rest of the session runs with
them; a setting refused names itself and its range and changes nothing; only the page that
controls the session (or a script) may change it; the change is an event and an audit
entry."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from exocore.runtime.states import STATES, SessionState
from tests.server.api.test_live_control import (
    PAGE_A,
    PAGE_B,
    PATIENT,
    Beating,
    command,
    messages,
    wait_live,
)
from tests.support.server import live_server


def _events(api: httpx.Client, sid: int) -> list[dict[str, Any]]:
    return list(api.get(f"/api/v1/sessions/{sid}/events").raise_for_status().json())


def test_the_gait_period_and_amplitude_change_from_the_next_cycle(tmp_path: Path) -> None:
    with live_server(tmp_path / "data") as server:
        auth = {"Authorization": f"Bearer {server.admin_token()}"}
        with httpx.Client(base_url=server.url, headers=auth, timeout=120.0) as api:
            pid = api.post("/api/v1/patients", json={**PATIENT, "gait_period_s": 2.0}
                           ).raise_for_status().json()["id"]
            made = api.post("/api/v1/sessions", json={
                "patient_id": pid, "routine": "gait", "pace": "realtime", "start": False,
                "repetitions": 5, "options": {"ramp_time": 0.0}})
            assert made.status_code == 201, made.text
            sid = made.json()["id"]
            beat = Beating(server, auth, sid, PAGE_A)
            try:
                wait_live(api, sid, "controlled", lambda s: s["controlled"])
                # The simulated leg swings down to rest when its loop starts: a start is
                # refused ("the right leg is moving") until it is still.
                deadline = time.monotonic() + 20.0
                while wait_live(api, sid, "idle", lambda s: True)["state"] == "idle":
                    assert time.monotonic() < deadline, _events(api, sid)
                    command(api, sid, "start", PAGE_A)
                    time.sleep(0.5)
                now = wait_live(api, sid, "running", lambda s: s["state"] == "running")
                assert now["settings"] == {"cycle_duration": 2.0, "cycle_range": [1.0, 60.0],
                                           "amplitude": 0.6}
                url = f"/api/v1/sessions/{sid}/adjust"
                # Another page only watches; a setting refused names itself and its range.
                other = api.post(url, json={"amplitude": 0.4, "page_id": PAGE_B})
                assert other.status_code == 409 and "another page" in other.json()["detail"]
                for body, field, words in (
                        ({"amplitude": 1.5}, "amplitude", "0 to 1"),
                        ({"cycle_duration": 0.5}, "cycle_duration", "1 to 60 s"),
                        ({"rom_scale": [0.5, 0.5]}, "rom_scale", "cannot change during a "
                                                                 "gait session"),
                        ({}, "changes", "nothing to change")):
                    r = api.post(url, json={**body, "page_id": PAGE_A})
                    assert r.status_code == 422, (body, r.text)
                    (err,) = r.json()["detail"]
                    assert err["loc"][-1] == field and words in err["msg"], err
                assert api.post(url, json={"speed": 2}).status_code == 422  # unknown field
                assert wait_live(api, sid, "unchanged", lambda s: True)["settings"][
                    "amplitude"] == 0.6
                # The change: from the next cycle on.
                r = api.post(url, json={"cycle_duration": 3.0, "amplitude": 0.4,
                                        "page_id": PAGE_A})
                assert r.status_code == 200, r.text
                out = r.json()
                first = out["from_cycle"]
                assert 2 <= first <= 5 and out["unit"] == "cycle"
                assert out["settings"] == {"cycle_duration": [2.0, 3.0], "amplitude": [0.6, 0.4]}
                done_before = first - 1
                assert out["routine_s"] == pytest.approx(2.0 * done_before
                                                         + 3.0 * (5 - done_before))
                assert wait_live(api, sid, "changed", lambda s: True)["settings"][
                    "cycle_duration"] == 3.0
                got = messages(server, auth, sid, lambda m: m.get("type") == "end",
                               seconds=60.0)
            finally:
                beat.close()
            assert got[-1]["type"] == "end" and got[-1]["status"] == "finished", got[-1]
            events = _events(api, sid)
            (adjusted,) = [e for e in events if e["kind"] == "adjusted"]
            assert adjusted["detail"]["settings"] == out["settings"]
            assert adjusted["detail"]["from_cycle"] == first
            # The routine ran its first cycles at 2 s, the rest at 3 s: its length is the
            # recorded periods in the running state (the state events' times are those of
            # the drained samples that carried them, which a loaded machine batches).
            legs = api.get(f"/api/v1/sessions/{sid}/samples",
                           params={"channels": "t,state", "every": 1}).json()["legs"]
            for got in legs.values():
                t, state = np.asarray(got["t"]), np.asarray(got["state"])
                running = t[state == STATES.index(SessionState.RUNNING)]
                assert running[-1] - running[0] == pytest.approx(out["routine_s"], abs=0.01)
            assert not [e for e in events if e["kind"] == "command_refused"
                        and e["detail"]["command"] == "adjust"]
            # The report: the change in words among the events, the dose counted with it.
            report = api.get(f"/api/v1/sessions/{sid}/report").raise_for_status().json()
            (change,) = report["routine"]["changes"]
            assert change["text"] == "cycle 2.0 s → 3.0 s, amplitude 60 % → 40 %"
            texts = [e["text"] for e in report["events"]]
            assert any(t.startswith("Changed at ") and f"from cycle {first} on: cycle 2.0 s"
                       in t for t in texts), texts
            dose = report["dose"]
            assert dose["cycles_planned"] == 5 and dose["cycles_done"] == 5, dose
            assert dose["routine_time_planned"] == pytest.approx(out["routine_s"])
            assert dose["cycle_duration"] == 3.0
            audit = api.get("/api/v1/audit", params={"object_type": "session"}).json()
            assert any(a["action"] == "adjust" and a["object_id"] == sid
                       for a in audit["items"]), audit
