"""GET /devices: each bridge with the ports it opens by default and its state."""

from __future__ import annotations

from pathlib import Path

from server.app.services.device_ports import bridge_ports, bridge_state
from tests.support.server import console_with_patient


def test_a_bridge_is_ready_when_its_ports_are_there_and_in_use_while_a_session_drives_it(
        tmp_path: Path) -> None:
    ports = bridge_ports("knee_ankle", root=tmp_path)
    assert [p["port"] for p in ports] == ["can0", "/dev/spidev0.0", "/dev/ttyUSB0"]
    assert bridge_state("knee_ankle", ports, set()) == "not connected"
    (tmp_path / "sys/class/net/can0").mkdir(parents=True)
    (tmp_path / "dev").mkdir()
    for node in ("spidev0.0", "ttyUSB0"):
        (tmp_path / "dev" / node).touch()
    ports = bridge_ports("knee_ankle", root=tmp_path)
    assert all(p["present"] for p in ports)
    assert bridge_state("knee_ankle", ports, set()) == "ready"
    assert bridge_state("knee_ankle", ports, {"knee_ankle"}) == "in use"
    assert bridge_state("simulator", [], {"simulator"}) == "ready"  # any number of sessions
    # the gait exoskeleton: its bus and its eight encoders' chip selects
    assert len(bridge_ports("gait_hip_knee", root=tmp_path)) == 9


def test_the_devices_endpoint_lists_ports_and_states(tmp_path: Path) -> None:
    with console_with_patient(tmp_path) as console:
        r = console.client.get("/api/v1/devices", headers=console.headers)
        assert r.status_code == 200, r.text
        bridges = {b["name"]: b for b in r.json()["bridges"]}
        assert bridges["sim"]["state"] == "ready" and bridges["sim"]["ports"] == []
        assert bridges["emulated_gait_rig"]["state"] == "ready"
        knee = bridges["knee_ankle"]
        assert {p["role"] for p in knee["ports"]} == {"knee drive", "knee link encoder", "ankle"}
        expected = "ready" if all(p["present"] for p in knee["ports"]) else "not connected"
        assert knee["state"] == expected
