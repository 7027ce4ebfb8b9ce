"""A therapist at station B watches, in the browser, a session station A runs: two real
``exoconsole serve`` on one real PostgreSQL, Chromium signed in on B. The live page says
where the session runs, shows none of its controls or its E-STOP (they are on A), and
paints the samples A's loop records, relayed through B; when A ends the session, B's page
says it has ended."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import httpx
from playwright.sync_api import Page

from tests.support.console import shot, sign_in
from tests.support.postgres import PostgresServer, postgres_server, postgres_url  # noqa: F401
from tests.support.server import PASSWORD, PATIENT, end_session, recording, station_server

SESSION: dict[str, Any] = {"routine": "acl", "legs": "right", "pace": "realtime",
                           "duration_s": 120.0, "limits": {"heartbeat_timeout": 120.0}}


def test_a_session_of_another_station_is_watched_through_it(
        tmp_path: Path, postgres_url: str, page: Page) -> None:  # noqa: F811
    a, a_url = station_server(tmp_path, postgres_url, "ward-a")
    servers = [a]
    try:
        b, b_url = station_server(tmp_path, postgres_url, "ward-b")
        servers.append(b)
        auth = {"Authorization": f"Bearer {a.admin_token()}"}
        with httpx.Client(base_url=a_url, headers=auth, timeout=60) as on_a:
            pid = on_a.post("/api/v1/patients", json=PATIENT).raise_for_status().json()["id"]
            sid = on_a.post("/api/v1/sessions", json={"patient_id": pid, **SESSION}
                            ).raise_for_status().json()["id"]
            assert recording(on_a, sid)["live"] is not None

            sign_in(page, b_url, "admin", PASSWORD)
            page.goto(f"{b_url}/#/sessions/{sid}/live")
            note = page.wait_for_selector("#relayed", state="visible")
            assert note.text_content() == (
                f"Watching from here — this session runs on station ward-a ({a_url}). "
                "Its controls, its E-STOP and its 3D view are on that station.")
            for control in ("#estop", "#start", "#pause", "#stop", "#view3d", ".view"):
                assert page.is_hidden(control), control
            assert page.is_hidden("#watching")  # not "another page controls it": another station
            # A's samples, relayed, are painted on B's charts.
            page.wait_for_function(
                "() => window.exoStats.samples > 50 && window.exoStats.paints > 3",
                timeout=30_000)
            assert page.text_content("#state") != "finished"
            shot(page, "live-relayed-from-another-station", full_page=False)

            end_session(on_a, sid)
            page.wait_for_function(
                "() => document.querySelector('#start').title === 'the session has ended'",
                timeout=30_000)
    finally:
        for server in servers:
            server.stop()
