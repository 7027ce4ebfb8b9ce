"""A live 3D view closes its viser server a while after its session ended
(``EXO_LIVE_VIEW_LINGER_S``), against a real ``exoconsole serve``: the view answers while the
session runs and for the linger after, then 404, and nothing listens on its port any more."""

from __future__ import annotations

import os
import time
from pathlib import Path

import httpx

from tests.support.server import end_session, live_server, recording

PATIENT = {"code": "V-END", "sex": "male", "height_m": 1.80, "mass_kg": 80.0,
           "affected_side": "right"}


def _listening_ports(pid: int) -> set[int]:
    """The TCP ports process ``pid`` listens on (its sockets' inodes in /proc/net/tcp*)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # LISTEN
                ports.add(int(cols[1].rsplit(":", 1)[1], 16))
    return ports


def test_a_live_view_closes_after_its_session_ended(tmp_path: Path) -> None:
    linger = 2.0
    with live_server(tmp_path / "data", env={"EXO_LIVE_VIEW_LINGER_S": str(linger)}) as server:
        auth = {"Authorization": f"Bearer {server.admin_token()}"}
        with httpx.Client(base_url=server.url, headers=auth, timeout=60.0) as api:
            pid = api.post("/api/v1/patients", json=PATIENT).raise_for_status().json()["id"]
            sid = api.post("/api/v1/sessions", json={
                "patient_id": pid, "routine": "acl", "pace": "realtime", "start": False,
            }).raise_for_status().json()["id"]
            recording(api, sid)
            before = _listening_ports(server.proc.pid)
            # The page opens the view (through the console's redirect to the viewer origin).
            moved = api.get(f"/viewer/live-{sid}/")
            assert moved.status_code == 307, moved.text
            page = httpx.get(moved.headers["location"], headers=auth, timeout=60.0)
            assert page.status_code == 200, page.text
            pose = api.get(f"/viewer/live-{sid}/pose")
            assert pose.status_code == 200, pose.text
            viser = _listening_ports(server.proc.pid) - before
            assert len(viser) == 1, viser  # the view's own viser server
            end_session(api, sid)
            ended = time.monotonic()
            # Still there right after the end (the page shows the leg's last pose) ...
            assert api.get(f"/viewer/live-{sid}/pose").status_code == 200
            # ... then closed.
            deadline = ended + linger + 20.0
            while api.get(f"/viewer/live-{sid}/pose").status_code == 200:
                assert time.monotonic() < deadline, "the ended session's view stays open"
                time.sleep(0.2)
            assert time.monotonic() - ended >= linger - 0.5
            assert api.get(f"/viewer/live-{sid}/pose").status_code == 404
            assert not viser & _listening_ports(server.proc.pid)
