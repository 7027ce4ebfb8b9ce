"""A session whose loop kept poor time is flagged in the browser: its report shows the
plain-words flag above its results, the patient's sessions list marks it, and a session
that kept time shows neither. Fast-pace sessions (a stall injected into the simulated
bridge's manual clock): nothing here depends on the machine keeping a 1 kHz loop on time."""

from __future__ import annotations

import json
import time
from typing import Any

from playwright.sync_api import Page

from tests.support.console import Served, api, serious_violations, set_up_and_sign_in, shot
from tests.support.server import PATIENT

STALL = {"kind": "stalled_loop", "start": 1.0, "magnitude": 0.06}


def _ended(page: Page, sid: int, seconds: float = 120.0) -> dict[str, object]:
    deadline = time.monotonic() + seconds
    while True:
        s = json.loads(api(page, "GET", f"/sessions/{sid}")["body"])
        if s["ended_at"] is not None:
            return dict(s)
        assert time.monotonic() < deadline, s["status"]
        time.sleep(0.2)


def test_a_poor_session_is_flagged_on_its_report_and_in_the_list(served: Served,
                                                                  page: Page) -> None:
    set_up_and_sign_in(served, page, "Clinic A")
    made = api(page, "POST", "/patients", PATIENT)
    assert made["status"] == 201, made["body"]
    pid = json.loads(made["body"])["id"]
    ids = {}
    for name, simulator in (("poor", {"faults": [STALL]}), ("good", {})):
        r2 = api(page, "POST", "/sessions", {"patient_id": pid, "pace": "fast",
                                             "duration_s": 2.0, "simulator": simulator})
        assert r2["status"] == 201, r2["body"]
        ids[name] = json.loads(r2["body"])["id"]
    for name, sid in ids.items():
        health = _ended(page, sid)["loop_health"]
        assert isinstance(health, dict) and health["verdict"] == name

    page.goto(f"{served.base}/#/sessions/{ids['poor']}")
    page.wait_for_selector("h1:has-text('Session report')")
    flag = page.text_content("#loop-health-flag") or ""
    assert flag.startswith("Loop timing was poor: ")
    assert "results may be affected" in flag and "late" in flag
    shot(page, "loop-health-poor-report")
    assert serious_violations(page) == []

    page.goto(f"{served.base}/#/sessions/{ids['good']}")
    page.wait_for_selector("h1:has-text('Session report')")
    page.wait_for_selector("dt:has-text('Loop timing')")
    assert page.query_selector("#loop-health-flag") is None

    page.goto(f"{served.base}/#/patients/{pid}")
    page.wait_for_selector("#history-h")
    # Each row names the patient's session ("Session n") and opens it by its id (the URL).
    rows = {row.query_selector("a:has-text('Open')").get_attribute("href"): row  # type: ignore[union-attr]
            for row in page.query_selector_all("section:has(#history-h) tbody tr")}
    def row_of(sid: int) -> Any:
        return next(r for href, r in rows.items() if (href or "").endswith(f"/{sid}"))

    poor, good = row_of(ids["poor"]), row_of(ids["good"])
    assert poor.query_selector(".loop-health-marker") is not None
    assert good.query_selector(".loop-health-marker") is None
    assert (poor.query_selector("td").text_content(),  # type: ignore[union-attr]
            good.query_selector("td").text_content()) == ("Session 1", "Session 2")  # type: ignore[union-attr]
    assert serious_violations(page) == []
