"""Watching another station's session when that station cannot relay it (unreachable, no
address, this station's own, or plain http off this machine): the live socket says so in
words and closes with 4410, naming the station (the relay itself, between two
real servers on one PostgreSQL, is in tests/server/test_two_stations.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from starlette.websockets import WebSocketDisconnect

from server.bench.server_process import free_port
from server.storage.sessions import Sessions
from tests.support.server import console_with_patient

SESSION = {"status": "running", "routine": "acl", "device": "sim", "pace": "realtime",
           "legs_requested": "right", "legs_run": "right", "config": {},
           "config_hash": "h", "software_version": "test"}


def _other_stations_session(console: object, patient_id: int, station_url: str | None
                            ) -> int:
    storage = console.app.state.console.storage  # type: ignore[attr-defined]
    other = Sessions(storage.db)
    other.run_as_station("ward-z", station_url)
    clinic = storage.patients.get(patient_id, clinic_id=None).clinic_id
    return other.create(patient_id=patient_id, clinic_id=clinic, patient_version=1,
                        created_by=None, **SESSION)  # type: ignore[arg-type]


@pytest.mark.parametrize("where", ["unreachable", "unknown", "this station", "plain http"])
def test_a_session_another_station_runs_that_cannot_be_relayed_is_said(
        tmp_path: Path, where: str) -> None:
    own = f"http://127.0.0.1:{free_port()}"
    with console_with_patient(tmp_path, station_id="ward-b", station_url=own) as c:
        url = {"unreachable": f"http://127.0.0.1:{free_port()}", "unknown": None,
               "this station": own, "plain http": "http://ward-z.clinic.example:8000"}[where]
        sid = _other_stations_session(c, c.patient_id, url)
        with c.client.websocket_connect(f"/api/v1/sessions/{sid}/live") as ws:
            first = ws.receive_json()
            with pytest.raises(WebSocketDisconnect) as closed:
                ws.receive_json()
        assert first["type"] == "elsewhere" and first["station"] == "ward-z"
        assert closed.value.code == 4410
        if where == "unreachable":
            assert first["message"] == (f"session {sid} runs on station ward-z ({url}), "
                                        "which cannot be reached from here: watch it there")
        elif where == "plain http":  # never sent: the login would cross the network in clear
            assert first["message"] == (
                f"session {sid} runs on station ward-z ({url}), whose address is not https, "
                "so it is not relayed (the login would cross the network unencrypted): "
                "watch it there")
        else:  # not relayed (no address, or its address is this station's own)
            assert first["message"].startswith(f"session {sid} runs on station ward-z")
            assert first["message"].endswith("command it there")
