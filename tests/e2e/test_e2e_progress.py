"""The patient page's progress and the new-session form, end to end in headless Chromium
against `exoconsole serve` with a real SQLite file and sessions run by the real runtime on
the simulator (the fast pace; the E-STOP and the fault are the simulator's injections, as
the fault campaign makes them):

* progress: sessions on the x axis by number, whole-number ticks only, each labelled
  "Session n, date"; one quantity per chart (no axis mixing units); the e-stopped and faulted
  sessions drawn as hollow red markers and left out of the trend line; the ROM reached of a
  stopped session from its active part (the API's figures, drawn);
* the effective ROM in the same words on the patient page and in the preview, with the
  usable ROM inside it; repetitions defaulted from the profile; one-leg devices offered one
  leg; a refused preview leaves no earlier "Passed" on screen; the profile's groups under
  their titles with units; the profile versions say what changed, old → new.

The tests run in file order and share one server, browser and page.
"""

from __future__ import annotations

import json
import math
import re
import time
from collections.abc import Callable
from datetime import datetime
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import Page

from tests.support.browser import SCREENSHOTS, pixels
from tests.support.console import ADMIN, Served, api, serious_violations, shot

CODE = "P-PROGRESS"
PROFILE: dict[str, Any] = {
    "code": CODE, "sex": "female", "height_m": 1.68, "mass_kg": 64.0, "affected_side": "right",
    "shank_m": 0.43, "foot_m": 0.24, "acl_repetitions": 4,
    "rom": {"knee": {"min_deg": 2.0, "max_deg": 120.0}, "ankle": {"min_deg": 5.0, "max_deg": 60.0}}}
#: The sessions, oldest first: how each ends, and the simulator's injection that ends it.
RUNS: list[tuple[str, dict[str, Any]]] = [
    ("finished", {}),
    ("estopped", {"simulator": {"faults": [{"kind": "estop_button", "start": 7.0}]}}),
    ("finished", {"simulator": {"seed": 1}}),
    ("faulted", {"simulator": {"faults": [{"kind": "nan", "start": 8.0}]}}),
]
#: The pain score given each session (comfort: 10 less it).
PAIN = [3, 7, 2, 8]
STOPPED_RGB = (0xB4, 0x23, 0x18)  # charts.js STOPPED_COLOUR
SHOTS = SCREENSHOTS
STATE: dict[str, Any] = {}


def _colour_share(png: bytes, rgb: tuple[int, int, int]) -> float:
    img = pixels(png)
    return float(np.all(np.abs(img - np.array(rgb)) < 24, axis=2).mean())


def _shots(page: Page, name: str, ready: Callable[[], None]) -> None:
    """The screen at 1366×900 and at 1024×768 (a 10" tablet), each loaded afresh at its size
    (``ready`` waits for it; the charts take their container's width when they are made), to
    screenshots/."""
    SHOTS.mkdir(exist_ok=True)
    for width, height in ((1024, 768), (1366, 900)):
        page.set_viewport_size({"width": width, "height": height})
        page.reload()
        ready()
        page.wait_for_timeout(300)
        page.screenshot(path=str(SHOTS / f"{name}-{width}x{height}.png"), full_page=True)
    shot(page, name)


def test_sign_in_and_record_sessions(served: Served, page: Page) -> None:
    token = served.setup_token
    assert token
    page.set_viewport_size({"width": 1366, "height": 900})
    page.goto(f"{served.base}/setup?token={token}")
    page.wait_for_selector("#setup-title")
    page.fill("#f-clinic", "Clinic A")
    page.fill("#f-username", ADMIN[0])
    page.fill("#f-password", ADMIN[1])
    page.click("button[type=submit]")
    page.wait_for_selector("h1:has-text('Patients')")
    made = api(page, "POST", "/patients", PROFILE)
    assert made["status"] == 201, made
    pid = json.loads(made["body"])["id"]
    for number, (status, extra) in enumerate(RUNS):
        r = api(page, "POST", "/sessions", {"patient_id": pid, "routine": "acl", "pace": "fast",
                                            "repetitions": 2, **extra})
        assert r["status"] == 201, r
        sid = json.loads(r["body"])["id"]
        deadline = time.monotonic() + 180.0
        while (row := json.loads(api(page, "GET", f"/sessions/{sid}")["body"]))["ended_at"] is None:
            assert time.monotonic() < deadline, f"session {sid} did not end"
            time.sleep(0.3)
        assert row["status"] == status, (row["fault"], row.get("fault_message"))
        scored = api(page, "PATCH", f"/sessions/{sid}", {"pain_score": PAIN[number],
                                                         "comfort_score": 10 - PAIN[number]})
        assert scored["status"] == 200, scored
    # A new profile version: the knee's measured ROM and the shank changed.
    changed = {**PROFILE, "shank_m": 0.45,
               "rom": {**PROFILE["rom"], "knee": {"min_deg": 2.0, "max_deg": 100.0}}}
    r = api(page, "PUT", f"/patients/{pid}", changed)
    assert r["status"] == 200, r
    STATE["pid"] = pid
    STATE["progress"] = json.loads(api(page, "GET", f"/patients/{pid}/progress")["body"])


def _open_patient(page: Page) -> None:
    page.reload()  # the list as it is now (the patient was made through the API)
    page.wait_for_selector("h1:has-text('Patients')")
    page.fill("#patient-search", CODE)
    page.click(f"a:has-text('{CODE}')")
    _charts_made(page)


def _charts_made(page: Page) -> None:
    page.wait_for_selector("#progress-rms canvas")
    page.wait_for_function("() => window.exoProgressTrend && window.exoProgressTrend.scores"
                           " && window.exoProgressCharts && window.exoProgressCharts.knee")


def test_progress_sessions_by_number_with_whole_ticks_and_dated_labels(page: Page) -> None:
    _open_patient(page)
    sessions = STATE["progress"]["sessions"]
    assert [s["number"] for s in sessions] == [1, 2, 3, 4]
    # each session's day in the browser's time zone (the server's machine's, here)
    days = {s["number"]: datetime.fromtimestamp(s["created_at"]).strftime("%Y-%m-%d")
            for s in sessions}
    for key in ("rms", "length", "scores"):
        axis = page.evaluate(f"""() => {{ const u = window.exoProgressTrend.{key};
            return {{ x: u.data[0], splits: u.axes[0]._splits, values: u.axes[0]._values,
                      y: u.axes[1].label }}; }}""")
        assert axis["x"] == [1, 2, 3, 4]
        assert axis["splits"], key
        assert all(float(v).is_integer() for v in axis["splits"]), axis  # never 1.2, 1.4
        # at a session's whole number its number over its day (MM-DD), none between
        ticks = dict(zip(axis["splits"], axis["values"], strict=True))
        shown = {v: text for v, text in ticks.items() if text}
        assert shown, axis
        for v, text in shown.items():
            assert re.fullmatch(r"\d+\n\d{2}-\d{2}", text), axis
            assert text == f"{int(v)}\n{days[int(v)][5:]}", (v, text, days)
        assert axis["y"] in ("°", "min", "score 0–10")  # one quantity per axis
    # the hover legend names a point "Session n, date" (uPlot's x value formatter), the
    # date as the console writes every date
    label = page.evaluate("() => { const u = window.exoProgressTrend.rms;"
                          " return u.series[0].value(u, 2); }")
    assert re.fullmatch(r"Session 2, \d{4}-\d{2}-\d{2}", label), label
    assert label == f"Session 2, {days[2]}", (label, days)
    rows = page.eval_on_selector_all(
        "#progress-table tbody tr",
        "els => els.map((tr) => [...tr.cells].map((c) => c.textContent))")
    assert [r[0].split(",")[0] for r in rows] == ["Session 1", "Session 2", "Session 3",
                                                  "Session 4"]
    assert [r[2] for r in rows] == ["yes", "no (stopped)", "yes", "no (stopped)"]


def test_stopped_sessions_are_marked_and_left_out_of_the_trend(page: Page) -> None:
    sessions = STATE["progress"]["sessions"]
    data = page.evaluate("() => window.exoProgressTrend.rms.data")
    # one series pair (trend, stopped) per joint, in the API's order: never their mean
    names = list(sessions[0]["joints"])
    assert len(data) == 1 + 2 * len(names)
    for k, name in enumerate(names):
        rms = [s["joints"][name]["tracking_rmse_deg"] for s in sessions]
        trend, stopped = data[1 + 2 * k], data[2 + 2 * k]
        for i, s in enumerate(sessions):
            if s["completed"]:
                assert trend[i] == _approx(rms[i]) and stopped[i] is None
            else:
                assert trend[i] is None
        assert stopped[1] == _approx(rms[1])  # the e-stopped one, apart
    scores = page.evaluate("() => window.exoProgressTrend.scores.data")
    assert scores[1] == [PAIN[0], None, PAIN[2], None]  # pain, completed: the trend
    assert scores[2] == [None, PAIN[1], None, PAIN[3]]  # pain, stopped: marked apart
    assert scores[3] == [10 - PAIN[0], None, 10 - PAIN[2], None]  # comfort
    styles = page.evaluate("""() => { const u = window.exoProgressTrend.rms;
        const read = (v, i) => (typeof v === "function" ? v(u, i) : v);
        return u.series.slice(1, 3).map((s, k) => ({ label: s.label,
            fill: read(s.points.fill, k + 1), stroke: read(s.points.stroke, k + 1),
            spanGaps: s.spanGaps })); }""")
    assert styles[0]["spanGaps"] is True  # the trend joins the completed sessions only
    assert "stopped" in styles[1]["label"] and styles[1]["fill"] == "#fff"  # hollow …
    assert styles[1]["stroke"] == "#b42318"  # … red
    page.eval_on_selector("#progress-rms", "(el) => el.scrollIntoView()")
    png = page.locator("#progress-rms canvas").screenshot()
    assert _colour_share(png, STOPPED_RGB) > 1e-4, "no stopped-session marker drawn"  # 2 rings
    legend = page.text_content(".progress-legend") or ""
    assert "stopped" in legend and "left out of the trend" in legend
    # The ROM reached: the API's figures (the stopped ones from their active part), drawn;
    # the stopped sessions' bars hollow red.
    rom = page.evaluate("() => window.exoProgressCharts.knee.data")
    for i, s in enumerate(sessions):
        lo, hi = s["joints"]["knee"]["rom_reached_rad"]
        assert [rom[5][i], rom[6][i]] == [_approx(math.degrees(lo)), _approx(math.degrees(hi))]
        assert math.degrees(hi) <= 110.0 + 1.0  # never the E-STOP's swing past the ROM
    page.eval_on_selector("#rom-progress-knee", "(el) => el.scrollIntoView()")
    png = page.locator("#rom-progress-knee canvas").screenshot()
    assert _colour_share(png, STOPPED_RGB) > 0.0005, "no hollow bar of a stopped session"
    assert _colour_share(png, (0xB3, 0x54, 0x1E)) > 0.002, "no right-leg bar"
    assert serious_violations(page) == []


def _approx(v: float) -> Any:
    return pytest.approx(v, abs=1e-9)


def test_profile_versions_say_what_changed(page: Page) -> None:
    item = page.text_content("li[data-version='2']") or ""
    assert "Knee ROM max: 120° → 100°" in item
    assert "Shank: 43 cm → 45 cm" in item
    assert "Ankle" not in item  # unchanged fields are not listed
    assert "as created" in (page.text_content("li[data-version='1']") or "")
    STATE["rom_words"] = page.eval_on_selector_all(
        ".rom-row", "els => els.map((r) => [r.querySelector('.rom-label').textContent,"
                    " r.querySelector('.rom-values').textContent])")
    _shots(page, "progress-patient", lambda: _charts_made(page))


def test_the_preview_shows_the_patient_pages_rom_words(page: Page) -> None:
    words = dict(STATE["rom_words"])
    knee = words["knee–ankle knee"]
    assert knee.startswith("effective ROM 2…100°, usable 7…95°"), knee
    page.click("a:has-text('New session')")
    page.wait_for_selector("#session-form")
    assert page.input_value("#f-repetitions") == "4"  # the profile's, not a fixed 2
    _previewed(page)
    cells = dict(page.evaluate("""() => [...document.querySelectorAll('#preview tbody tr')]
        .map((tr) => [tr.querySelector('th').textContent,
                      tr.querySelectorAll('td')[3].textContent])"""))
    assert cells["knee"] == knee
    assert cells["ankle"] == words["knee–ankle ankle"]
    _shots(page, "progress-new-session", lambda: _previewed(page))


def _previewed(page: Page) -> None:
    page.wait_for_selector("#session-form")
    page.click("#preview-button")
    page.wait_for_selector("#preview-result", timeout=120_000)
    assert "Passed" in (page.text_content("#preview-result") or "")


def test_one_leg_devices_offer_one_leg(page: Page) -> None:
    options = "() => [...document.querySelectorAll('#f-legs option')].map((o) => o.value)"
    assert sorted(page.evaluate(options)) == ["both", "left", "right"]  # the simulator
    page.select_option("#f-device", "knee_ankle")
    assert sorted(page.evaluate(options)) == ["left", "right"]
    assert page.input_value("#f-legs") == "right"  # the affected side
    page.select_option("#f-device", "sim")
    assert "both" in page.evaluate(options)
    # a choice of both legs is given back with the simulator
    page.select_option("#f-legs", "both")
    page.select_option("#f-device", "emulated_rig")
    assert page.input_value("#f-legs") == "right"
    page.select_option("#f-device", "sim")
    assert page.input_value("#f-legs") == "both"
    page.select_option("#f-legs", "right")


def test_a_device_change_clears_the_verdict_and_the_hardware_start_waits(page: Page) -> None:
    """The device changes of the test before cleared the preview's verdict: a new passing
    preview, then a change to the hardware bridge clears it again, and its start waits for
    a passing preview of this configuration."""
    assert "Passed" not in (page.text_content("#preview") or "")
    assert page.is_visible("#preview-stale")
    _previewed(page)
    page.select_option("#f-device", "knee_ankle")
    assert page.locator("#preview-result").count() == 0
    assert "Passed" not in (page.text_content("#preview") or "")
    assert page.is_visible("#preview-stale")
    assert page.text_content("#start-button") == "Start on hardware"
    assert page.is_disabled("#start-button")
    _previewed(page)
    assert page.is_enabled("#start-button")


def test_a_refused_preview_leaves_no_earlier_pass(page: Page) -> None:
    assert "Passed" in (page.text_content("#preview") or "")  # from the test before
    page.select_option("#f-pace", "fast")  # refused by the server: hardware runs in real time
    # the change cleared the pass at once, before any new preview
    assert "Passed" not in (page.text_content("#preview") or "")
    assert page.is_disabled("#start-button")
    page.click("#preview-button")
    page.wait_for_selector("#preview-result.error", timeout=60_000)
    text = page.text_content("#preview") or ""
    assert "Refused" in text and "Passed" not in text
    assert page.locator("#preview .ok").count() == 0
    assert page.is_disabled("#start-button")
    page.select_option("#f-pace", "realtime")
    page.select_option("#f-device", "sim")


def test_profile_form_groups_read_as_words_with_units(page: Page) -> None:
    page.goto(page.url.split("#")[0] + f"#/patients/{STATE['pid']}/edit")
    page.wait_for_selector("#patient-form")
    legends = page.eval_on_selector_all("#patient-form legend",
                                        "els => els.map((e) => e.textContent)")
    assert "Measured range of motion" in legends
    assert "Torque caps [N·m]" in legends
    assert "Knee" in legends
    assert not {"RomSet", "TorqueCaps", "JointRom"} & set(legends)
