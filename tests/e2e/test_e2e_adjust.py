"""Adjusting the routine from the live page, in headless Chromium on a real-time (1 kHz)
simulated gait session: the panel shows the gait period and amplitude as they run, refuses
a value out of range next to its field (nothing sent), applies a change from the next
cycle and says from which, shows the new settings once the loop runs them, and the change
is an ``adjusted`` event. Screenshot: screenshots/live-adjust-*.png at both sizes."""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from itertools import pairwise
from typing import Any

import pytest
from playwright.sync_api import Page

from tests.support.browser import SCREENSHOTS
from tests.support.console import (
    Served,
    api,
    end_started,
    session_form,
    set_up_and_sign_in,
    start_running,
)


@pytest.fixture(autouse=True)
def each_session_ended(page: Page) -> Iterator[None]:
    yield
    end_started(page)


def _events(page: Page, sid: int) -> list[dict[str, Any]]:
    return list(json.loads(api(page, "GET", f"/sessions/{sid}/events")["body"]))


def _seconds_left(words: str) -> float:
    """The head's "Time left" ("9 min 7 s", "42 s") in seconds."""
    m = re.fullmatch(r"(?:(\d+) min )?(\d+) s", words)
    assert m, words
    return 60.0 * int(m.group(1) or 0) + int(m.group(2))


def _done_s(page: Page, sid: int) -> float:
    return float(json.loads(api(page, "GET", f"/sessions/{sid}")["body"])["live"]["progress"]
                 ["done_s"])


def test_a_clinic_and_a_patient(served: Served, page: Page) -> None:
    set_up_and_sign_in(served, page, "Clinic J")
    made = api(page, "POST", "/patients", {"code": "J-001", "sex": "female", "height_m": 1.68,
                                           "mass_kg": 62.0, "affected_side": "left"})
    assert made["status"] == 201, made["body"]


def test_the_gait_period_and_amplitude_change_from_the_live_page(served: Served,
                                                                  page: Page) -> None:
    found = json.loads(api(page, "GET", "/patients")["body"])
    pid = int(next(p["id"] for p in found["items"] if p["code"] == "J-001"))
    page.goto(served.base + f"/#/patients/{pid}")
    page.wait_for_selector("a:has-text('New session')")
    session_form(page, "left", preview=False, duration_s=600.0)
    sid = start_running(page, pid, "left")
    page.wait_for_selector("#adjust-cycle_duration")
    assert page.input_value("#adjust-cycle_duration") == "6"
    assert page.input_value("#adjust-amplitude") == "60"
    page.wait_for_function("() => !document.querySelector('#adjust-apply').disabled")
    # Out of range: said next to the field, nothing sent.
    page.fill("#adjust-amplitude", "150")
    page.click("#adjust-apply")
    assert page.text_content("#adjust-amplitude-error") == "between 0 and 100 %"
    assert not [e for e in _events(page, sid) if e["kind"] == "adjusted"]
    # The change, from the next cycle on.
    page.fill("#adjust-cycle_duration", "5")
    page.fill("#adjust-amplitude", "50")
    page.click("#adjust-apply")
    page.wait_for_function("() => document.querySelector('#adjust-said').textContent"
                           ".startsWith('From cycle')", timeout=30_000)
    said = str(page.text_content("#adjust-said"))
    assert said.endswith("on: period 6.0 s → 5.0 s, amplitude 60 % → 50 %"), said
    (adjusted,) = [e for e in _events(page, sid) if e["kind"] == "adjusted"]
    assert adjusted["detail"]["settings"] == {"cycle_duration": [6.0, 5.0],
                                              "amplitude": [0.6, 0.5]}
    assert f"From cycle {adjusted['detail']['from_cycle']} on" in said
    # The change (its check and preview) did not stop the session: no fault, still running.
    faults = [e for e in _events(page, sid) if e["kind"] == "fault"]
    assert not faults, json.dumps(faults)
    assert page.text_content("#state") == "running"
    # Among the alarms and events, at the session time the page counts from (the Start).
    page.wait_for_function("() => [...document.querySelectorAll('#alarms li')]"
                           ".some((li) => li.textContent.includes('From cycle'))")
    # The time left is the routine's as adjusted, and it counts down (never up).
    routine_s = float(adjusted["detail"]["routine_s"])
    lefts = []
    for _ in range(5):
        faults = [e for e in _events(page, sid) if e["kind"] == "fault"]
        assert not faults, json.dumps(faults)
        lefts.append((_seconds_left(str(page.text_content("#time-left"))), _done_s(page, sid)))
        time.sleep(0.5)
    assert all(b[0] <= a[0] for a, b in pairwise(lefts)), lefts
    for left, done in lefts:
        assert abs(left - (routine_s - done)) <= 3.0, (left, routine_s, done)
    # A second tab builds its list from the recorded history: every line in words, the
    # newest first, and the head's line the newest by time.
    second = page.context.new_page()
    try:
        second.goto(page.url)
        second.wait_for_function("() => [...document.querySelectorAll('#alarms li')]"
                                 ".some((li) => li.textContent.includes('From cycle'))",
                                 timeout=30_000)
        time.sleep(1.0)
        seen = second.evaluate("() => ({lines: [...document.querySelectorAll('#alarms li')]"
                               ".map((li) => li.textContent), latest: document.querySelector("
                               "'#latest-alarm').textContent})")
        lines = [str(x) for x in seen["lines"]]
        assert not [x for x in lines if re.search(r"[{}\[\]\"]", x)], lines
        assert any(x.endswith(f"From cycle {adjusted['detail']['from_cycle']} on: period "
                              "6.0 s → 5.0 s, amplitude 60 % → 50 %") for x in lines), lines
        stamps = [float(m.group(1)) for x in lines if (m := re.match(r"(\d+\.\d+) s · ", x))]
        assert stamps == sorted(stamps, reverse=True), lines
        assert seen["latest"] == lines[0], seen
    finally:
        second.close()
    # The panel shows the settings the loop now runs (once its field is not being edited).
    page.click("#state")
    page.wait_for_function("() => document.querySelector('#adjust-amplitude').value === '50'",
                           timeout=30_000)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    for width, height in ((1366, 900), (1024, 768)):
        page.set_viewport_size({"width": width, "height": height})
        time.sleep(0.3)
        page.screenshot(path=str(SCREENSHOTS / f"live-adjust-{width}x{height}.png"),
                        full_page=True)
    page.set_viewport_size({"width": 1280, "height": 800})
