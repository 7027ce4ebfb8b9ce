"""The clinical session report in headless Chromium: who and what, the dose, per leg and
joint the ROM reached in degrees against its target and the patient's last session, the
applied torque against the cap, the events in words, the technical figures folded under
"Details"; printed on A4 with margins, the therapist's notes, pain and comfort printed as
text and the notes form's controls left out (Chrome's own PDF of the page, through
Playwright's ``page.pdf``: DevTools' ``Page.printToPDF``).

Two fast-pace ACL sessions of one patient (the second compared with the first) and one
real-time session paused, resumed and e-stopped (made through the API as a script would)."""

from __future__ import annotations

import json
import re
import time
from typing import Any

from playwright.sync_api import Page

from tests.support.console import (
    ADMIN,
    SCREENSHOTS,
    Served,
    api,
    serious_violations,
    set_up_and_sign_in,
    shot,
)
from tests.support.server import PATIENT

#: The sessions the first test makes, for the others (the module's tests run in order).
MADE: dict[str, Any] = {}


def _get(page: Page, path: str) -> Any:
    answer = api(page, "GET", path)
    assert answer["status"] == 200, answer
    return json.loads(answer["body"])


def _ended(page: Page, sid: int, seconds: float = 180.0) -> dict[str, Any]:
    deadline = time.monotonic() + seconds
    while (s := _get(page, f"/sessions/{sid}"))["ended_at"] is None:
        assert time.monotonic() < deadline, s["status"]
        time.sleep(0.2)
    return dict(s)


def _live_state(page: Page, sid: int, state: str, seconds: float = 60.0) -> None:
    deadline = time.monotonic() + seconds
    while (_get(page, f"/sessions/{sid}").get("live") or {}).get("state") != state:
        assert time.monotonic() < deadline, f"session {sid} never reached {state}"
        time.sleep(0.05)


def _command(page: Page, sid: int, command: str) -> None:
    answer = api(page, "POST", f"/sessions/{sid}/{command}")
    assert answer["status"] == 200, answer


def _session(page: Page, **body: Any) -> int:
    made = api(page, "POST", "/sessions", {"patient_id": MADE["patient"], "routine": "acl",
                                           **body})
    assert made["status"] == 201, made["body"]
    return int(json.loads(made["body"])["id"])


def _open_report(page: Page, served: Served, sid: int) -> dict[str, Any]:
    page.goto(f"{served.base}/#/sessions/{sid}")
    page.wait_for_selector("#report-rom-table")
    return dict(_get(page, f"/sessions/{sid}/report"))


def _cells(page: Page, table: str) -> list[list[str]]:
    return page.eval_on_selector_all(f"#{table} tbody tr", """rows => rows.map(
        (r) => [...r.children].map((c) => c.textContent))""")


def _deg(v: float) -> str:
    return f"{v:.1f}".replace("-", "−")


def test_sign_in_and_record_the_sessions(served: Served, page: Page) -> None:
    set_up_and_sign_in(served, page, "Clinic A")
    made = api(page, "POST", "/patients", PATIENT)
    assert made["status"] == 201, made["body"]
    MADE["patient"] = json.loads(made["body"])["id"]
    for name in ("first", "second"):
        MADE[name] = _session(page, pace="fast", duration_s=4.0)
        assert _ended(page, MADE[name])["status"] == "finished"
    # Real time: paused, resumed, then E-STOP (no heartbeat needed for this long).
    sid = _session(page, pace="realtime", duration_s=60.0,
                   limits={"heartbeat_timeout": 120.0})
    _live_state(page, sid, "running")
    _command(page, sid, "pause")
    _live_state(page, sid, "paused")
    time.sleep(0.5)
    _command(page, sid, "resume")
    _live_state(page, sid, "running")
    time.sleep(0.8)
    _command(page, sid, "estop")
    _live_state(page, sid, "estopped")
    _command(page, sid, "stop")
    assert _ended(page, sid)["status"] == "estopped"
    MADE["estopped"] = sid


def test_the_report_shows_rom_in_degrees_against_target_and_the_last_session(
        served: Served, page: Page) -> None:
    rep = _open_report(page, served, MADE["second"])
    texts = "els => els.map(e => e.textContent)"
    facts = dict(zip(page.eval_on_selector_all("#report-facts dt", texts),
                     page.eval_on_selector_all("#report-facts dd", texts), strict=True))
    assert facts["Patient"] == PATIENT["code"] and facts["Therapist"] == ADMIN[0]
    assert facts["Outcome"] == "completed as planned" and facts["Loop timing"] == "good"
    assert "Knee–ankle" in facts["Device"] and "simulated" in facts["Device"]
    rows = _cells(page, "report-rom-table")
    assert [r[0] for r in rows] == ["Right knee", "Right ankle"]
    for row, j in zip(rows, rep["joints"], strict=True):
        got, target, prev = j["rom_reached_deg"], j["rom_target_deg"], j["rom_previous_deg"]
        assert row[1] == f"{_deg(got['min'])}° to {_deg(got['max'])}°"
        assert row[2] == f"{_deg(target['min'])}° to {_deg(target['max'])}°"
        share = j["rom_of_target"]
        assert row[3] == ("—" if share is None else f"{round(100 * share)} %")
        assert row[4] == f"{_deg(prev['min'])}° to {_deg(prev['max'])}°"
        assert re.fullmatch(r"[+−±]\d+\.\d°", row[5]), row[5]
    assert rep["previous_session"]["id"] == MADE["first"]
    # each session named by its number among the patient's sessions (the database id is
    # for URLs only), the previous one with its day as the console writes dates
    numbers = {e["session_id"]: e["number"]
               for e in _get(page, f"/patients/{MADE['patient']}/progress")["sessions"]}
    assert facts["Session"] == f"Session {numbers[MADE['second']]}", facts
    rom_text = page.text_content("#report-rom") or ""
    assert re.search(rf"Compared with Session {numbers[MADE['first']]} \(\d{{4}}-\d{{2}}-\d{{2}}\)",
                     rom_text), rom_text
    effort = _cells(page, "report-effort-table")
    for row, j in zip(effort, rep["joints"], strict=True):
        assert row[1] == f"{j['tracking_rms_deg']:.2f}°"
        assert row[3] == f"{j['torque_applied_peak']:.1f} of {j['torque_cap']:.1f} N·m"
        assert row[4] in ("within the cap", "at the cap (command limited)")
    dose = page.text_content("#report-dose-facts") or ""
    assert "Repetitions done" in dose and "Routine time" in dose
    # A 4-s routine of ~18-s repetitions: whole counts only, the partial one in words.
    assert rep["dose"]["cycles_planned"] == 0 and abs(rep["dose"]["partial_cycle"] - 4.0) < 1e-9
    assert "no complete repetition: the routine is one partial repetition of 4.0 s" in dose, dose
    assert not re.search(r"\d\.\d+ planned", dose), dose
    assert rep["previous_session"]["legs_compared"] == ["right"]
    # Nothing paused or stopped it: the one event is its end.
    ended = page.eval_on_selector_all("#report-events li", "els => els.map(e => e.textContent)")
    assert len(ended) == 1 and re.fullmatch(r"Routine completed, leg at rest at \d+\.\d s",
                                            ended[0]), ended
    # The raw dump is gone from view; the technical figures are folded under Details.
    shown = page.inner_text("#report")
    for raw in ("schema_version", "rom_reached", "max 1.", "chattering", "Chattering",
                "Skipped periods", "Stop category", "{"):
        assert raw not in shown, raw
    assert not page.is_visible("#report-details table")
    page.click("#report-details summary")
    assert page.is_visible("text=Chattering")
    assert page.is_visible("dt:has-text('Skipped periods')")
    page.click("#report-details summary")
    assert serious_violations(page) == []
    for width, height in ((1366, 900), (1024, 768)):
        page.set_viewport_size({"width": width, "height": height})
        page.wait_for_timeout(200)
        assert page.evaluate("() => document.documentElement.scrollWidth <= "
                             "document.documentElement.clientWidth"), width
        shot(page, f"report-{width}x{height}")
    page.set_viewport_size({"width": 1280, "height": 800})


def test_pauses_and_the_estop_read_in_words_with_their_time_into_the_session(
        served: Served, page: Page) -> None:
    rep = _open_report(page, served, MADE["estopped"])
    items = page.eval_on_selector_all("#report-events li", "els => els.map(e => e.textContent)")
    assert items == [e["text"] for e in rep["events"]]
    assert re.fullmatch(r"Paused at \d+\.\d s, resumed at \d+\.\d s", items[0]), items
    assert re.fullmatch(r"E-STOP at \d+\.\d s \(emergency stop commanded from the console\)",
                        items[1]), items
    pause, estop = rep["events"][0], rep["events"][1]
    assert pause["t"] < pause["resumed_t"] < estop["t"]
    facts = page.text_content("#report-facts") or ""
    assert "ended by an emergency stop" in facts
    dose = page.text_content("#report-dose-facts") or ""
    assert re.search(r"Paused\d+\.\d s", dose) and rep["dose"]["paused_time"] >= 0.4
    shot(page, "report-estopped")
    assert serious_violations(page) == []


def test_the_report_prints_on_a4_with_margins_notes_pain_and_comfort(
        served: Served, page: Page) -> None:
    _open_report(page, served, MADE["second"])
    page.fill("#f-notes", "Knee extension improving; tolerated well.")
    page.fill("#f-pain", "3")
    page.fill("#f-comfort", "8")
    page.click("button:has-text('Save notes')")
    page.wait_for_selector("text=Saved.")
    page.emulate_media(media="print")
    try:
        assert page.is_visible("#print-notes")
        assert page.text_content("#print-notes") == "Knee extension improving; tolerated well."
        assert page.text_content("#print-pain") == "3 / 10"
        assert page.text_content("#print-comfort") == "8 / 10"
        for control in ("#f-notes", "#f-pain", "#f-comfort", "button:has-text('Save notes')",
                        "#print", ".exports", "#report-details"):
            assert not page.is_visible(control), control
        assert page.is_visible("#report-signature") and page.is_visible("#report-rom-table")
        page_rule = page.evaluate("""() => { for (const sheet of document.styleSheets) {
            for (const rule of sheet.cssRules) if (rule instanceof CSSPageRule)
                return {size: rule.style.getPropertyValue('size'),
                        top: rule.style.getPropertyValue('margin-top'),
                        left: rule.style.getPropertyValue('margin-left')}; } return null; }""")
        assert page_rule is not None and page_rule["size"].lower() == "a4", page_rule
        assert page_rule["top"].endswith("mm") and float(page_rule["top"][:-2]) >= 10
        assert page_rule["left"].endswith("mm") and float(page_rule["left"][:-2]) >= 10
        shot(page, "report-print")
        pdf = page.pdf(path=str(SCREENSHOTS / "clinical-report.pdf"), prefer_css_page_size=True)
    finally:
        page.emulate_media(media="screen")
    assert pdf[:4] == b"%PDF"
    # A4 is 595 × 842 pt; Chrome writes each page's MediaBox.
    boxes = re.findall(rb"/MediaBox\s*\[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", pdf)
    assert boxes and all(abs(float(w) - 595.3) < 1.0 and abs(float(h) - 841.9) < 1.0
                         for w, h in boxes), boxes
    assert len(boxes) == 1, f"the report printed on {len(boxes)} pages"
