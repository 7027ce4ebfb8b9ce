"""What a physiotherapist reads on the console, screen against screen, in headless Chromium on
a real server and a real SQLite file:

* a new patient's own measures start empty and are required, with their allowed range, and
  nothing is stored until they are entered;
* the new-session form's select boxes show their whole text at 1024×768, and any change of
  an input clears the preview's verdict (the hardware start then needs a new preview);
* one session has one number everywhere ("Session n", its place among the patient's
  sessions, never the database id) and the patient's code is on the live page and the
  report's head; dates read "2026-12-24 14:05";
* the live charts: measured solid in the leg's colour, desired (and torque) lighter and dashed, the
  legend's swatches saying which, each leg one colour on every chart;
* at the end the live page says how far the routine got ("2 of 2 cycles done", "stopped at
  cycle k of n"); after an E-STOP its button and the stop panel say the same at each moment;
  the alarm list's times are the report's (the session time the server recorded, counted
  from the Start); the head's alarm says "(cleared)" once the stop is acknowledged;
* the replay's tracking RMS is the report's figure.
"""

from __future__ import annotations

import json
import math
import re
import time
import warnings
from collections.abc import Iterator
from typing import Any

import pytest
from playwright.sync_api import Page

from tests.support.console import (
    RETRY_PAUSE_S,
    START_ATTEMPTS,
    STARTED,
    Served,
    api,
    end_session,
    end_started,
    machine_cannot_keep_time,
    session_form,
    set_up_and_sign_in,
    shot,
    start_running,
    timing_fault,
    wait_state,
)

#: The patient the sessions are for (both legs: the charts' two colours), and another one
#: whose session comes first, so that a session's id and its number differ.
CODE = "W-001"
OTHER = {"code": "W-000", "sex": "male", "height_m": 1.80, "mass_kg": 80.0,
         "affected_side": "right"}
#: [s] the routine of the session that runs to its end (two gait cycles).
SHORT_S = 12.0
DATE = re.compile(r"\d{4}-\d{2}-\d{2} \d{2}:\d{2}")
#: The stop's words: the E-STOP button's and the stop panel's, each pair said together.
STOP_PAIRS = {
    "Stopped — holding the leg": "The loop is holding the leg.",
    "Stopped — releasing the leg": "The loop is releasing the leg.",
    "Stopped — torque off": "The torque is off.",
}
MADE: dict[str, Any] = {}
TEXTS = "els => els.map(e => e.textContent)"


@pytest.fixture(autouse=True)
def each_session_ended(page: Page) -> Iterator[None]:
    """No session a test started is left running for the next one."""
    yield
    end_started(page)


def _get(page: Page, path: str) -> Any:
    answer = api(page, "GET", path)
    assert answer["status"] == 200, answer
    return json.loads(answer["body"])


def _text(page: Page, selector: str) -> str:
    return page.text_content(selector) or ""


def _wait_text(page: Page, selector: str, pattern: str, timeout_s: float = 30.0) -> str:
    """The element's text once it matches ``pattern`` (polled: the live page's frames come
    slowly with the 3D view in software)."""
    try:
        page.wait_for_function("([sel, pat]) => { const e = document.querySelector(sel);"
                               " return e !== null && new RegExp(pat).test(e.textContent); }",
                               arg=[selector, pattern], timeout=timeout_s * 1000, polling=200)
    except Exception as err:
        shot(page, "failed-clinician-words")
        shown = _text(page, selector)
        raise AssertionError(f"{selector} reads {shown!r}, not /{pattern}/") from err
    return _text(page, selector)


def _open(page: Page, served: Served, hash_: str, selector: str) -> None:
    page.goto(f"{served.base}/#{hash_}")
    page.wait_for_selector(selector)


def test_a_new_patient_starts_empty_and_its_measures_are_required(served: Served,
                                                                  page: Page) -> None:
    set_up_and_sign_in(served, page, "Clinic W")
    made = api(page, "POST", "/patients", OTHER)
    assert made["status"] == 201, made
    MADE["other"] = json.loads(made["body"])["id"]
    _open(page, served, "/patients/new", "#patient-form")
    for field in ("code", "sex", "height_m", "mass_kg", "affected_side"):
        assert page.input_value(f"#f-{field}") == "", field
        assert "required" in _text(page, f"#f-{field}-hint"), field
    assert "range 1 … 2.3 m" in _text(page, "#f-height_m-hint")
    assert "range 20 … 250 kg" in _text(page, "#f-mass_kg-hint")
    assert "male, female" in _text(page, "#f-sex-hint")
    page.fill("#f-code", CODE)
    page.click("#patient-form button[type=submit]")
    page.wait_for_selector("#f-height_m-error:not(:empty)")
    assert "required" in _text(page, "#f-height_m-error")
    assert "1 to 2.3 m" in _text(page, "#f-height_m-error")
    assert "required" in _text(page, "#f-mass_kg-error")
    assert "male or female" in _text(page, "#f-sex-error")
    assert "left or right or both" in _text(page, "#f-affected_side-error")
    assert page.get_attribute("#f-sex", "aria-invalid") == "true"
    shot(page, "clinician-patient-form-required")
    # nothing was stored
    assert [p["code"] for p in _get(page, "/patients?limit=100")["items"]] == [OTHER["code"]]
    page.select_option("#f-sex", "female")
    page.fill("#f-height_m", "1.64")
    page.fill("#f-mass_kg", "58")
    page.select_option("#f-affected_side", "both")
    page.click("#patient-form button[type=submit]")
    page.wait_for_selector(f"h1:has-text('Patient {CODE}')")
    MADE["patient"] = int(page.url.split("/patients/")[1].split("/")[0])
    profile = _get(page, f"/patients/{MADE['patient']}")["profile"]
    assert (profile["sex"], profile["height_m"], profile["mass_kg"], profile["affected_side"]) \
        == ("female", 1.64, 58.0, "both")
    # the other patient's session first: this patient's first session has id 2, number 1
    first = api(page, "POST", "/sessions", {"patient_id": MADE["other"], "routine": "acl",
                                            "pace": "fast", "repetitions": 1})
    assert first["status"] == 201, first


def test_new_session_selects_show_their_whole_text_at_1024(served: Served, page: Page) -> None:
    page.set_viewport_size({"width": 1024, "height": 768})
    try:
        _open(page, served, f"/patients/{MADE['patient']}/new-session", "#session-form")
        clipped = page.evaluate("""() => {
            const ctx = document.createElement('canvas').getContext('2d');
            return [...document.querySelectorAll('#session-form select, #upload-form select')]
              .filter((el) => el.offsetParent !== null).flatMap((el) => {
                const cs = getComputedStyle(el);
                ctx.font = `${cs.fontWeight} ${cs.fontSize} ${cs.fontFamily}`;
                // the text's room: the box less its padding, borders and the arrow (~20 px)
                const room = el.clientWidth - parseFloat(cs.paddingLeft)
                  - parseFloat(cs.paddingRight) - 20;
                return [...el.options].map((o) => ({id: el.id, text: o.text,
                                                     need: ctx.measureText(o.text).width, room}))
                  .filter((x) => x.need > x.room);
              });
        }""")
        shot(page, "clinician-new-session-1024")
        assert clipped == [], clipped
        assert page.evaluate("() => document.documentElement.scrollWidth <= innerWidth")
    finally:
        page.set_viewport_size({"width": 1280, "height": 800})


def test_any_change_clears_the_preview_verdict(served: Served, page: Page) -> None:
    _open(page, served, f"/patients/{MADE['patient']}/new-session", "#session-form")
    page.select_option("#f-routine", "acl")
    page.select_option("#f-legs", "right")
    page.click("#preview-button")
    page.wait_for_selector("#preview-result", timeout=120_000)
    assert _text(page, "#preview-result").startswith("Passed"), _text(page, "#preview")
    # switching the bridge to hardware: the verdict goes, the start waits for a new preview
    page.select_option("#f-device", "knee_ankle")
    assert page.locator("#preview-result").count() == 0
    assert page.is_visible("#preview-stale")
    assert page.is_disabled("#start-button")
    assert _text(page, "#start-button") == "Start on hardware"
    page.click("#preview-button")
    page.wait_for_selector("#preview-result", timeout=120_000)
    assert _text(page, "#preview-result").startswith("Passed"), _text(page, "#preview")
    assert page.is_enabled("#start-button")
    # any input: a number typed
    page.fill("#f-repetitions", "2")
    assert page.locator("#preview-result").count() == 0
    assert page.is_disabled("#start-button")
    # an input changed while a preview runs: its answer is not taken for the new one
    page.click("#preview-button")
    page.fill("#f-repetitions", "3")
    page.wait_for_selector("#preview-stale", timeout=120_000)
    page.wait_for_function("() => document.querySelector('#preview-button').textContent"
                           " === 'Preview'", timeout=120_000, polling=200)
    assert page.locator("#preview-result").count() == 0
    assert page.is_disabled("#start-button")
    shot(page, "clinician-preview-cleared")


def _start_short(page: Page, served: Served) -> int:
    """A real-time bilateral gait session of SHORT_S from the form, once it runs (a session
    stopped by the machine's timing is started afresh, as the live tests do)."""
    for attempt in range(START_ATTEMPTS):
        if attempt:
            time.sleep(RETRY_PAUSE_S)
        _open(page, served, f"/patients/{MADE['patient']}", "a:has-text('New session')")
        session_form(page, "both", preview=False, duration_s=SHORT_S)
        page.click("#start-button")
        page.wait_for_url("**/#/sessions/*/live", timeout=60_000)
        sid = int(page.url.split("/sessions/")[1].split("/")[0])
        STARTED.append(sid)
        wait_state(page, ("running", "faulted", "finished"), 60.0)
        fault = timing_fault(page, sid)
        if fault is None and _text(page, "#state") != "faulted":
            return sid
        assert fault is not None, _get(page, f"/sessions/{sid}")
        end_session(page, sid)
        warnings.warn(f"session {sid} faulted on timing ({fault}); attempt {attempt + 1}",
                      stacklevel=2)
    machine_cannot_keep_time(f"no session kept its timing in {START_ATTEMPTS} attempts")


def test_a_finished_session_says_its_whole_count_and_its_number(served: Served,
                                                                page: Page) -> None:
    sid = _start_short(page, served)
    MADE["finished"] = sid
    numbers = {s["session_id"]: s["number"]
               for s in _get(page, f"/patients/{MADE['patient']}/progress")["sessions"]}
    assert numbers[sid] == 1 and sid != 1  # the number is the patient's, not the id
    heading = _text(page, "h1")
    assert heading.startswith(f"{CODE} · Session 1 ·"), heading
    assert _text(page, "#live-patient") == CODE
    _check_live_chart_colours(page)
    # to its end: the whole count, never a count reset to the first cycle
    page.wait_for_function("() => document.querySelector('#stop-leg').textContent"
                           ".includes('ended')", timeout=90_000, polling=250)
    if timing_fault(page, sid):
        machine_cannot_keep_time(f"session {sid} faulted on timing before its end")
    done = _wait_text(page, "#progress", r"^\d+ of \d+ cycles? done$")
    report = _get(page, f"/sessions/{sid}/report")
    # the live count's n: the cycles the plan needs, a last partial one included
    count = math.ceil(report["dose"]["cycles_planned"] - 1e-9)
    assert report["status"] == "finished"
    assert done == f"{count} of {count} cycles done", (done, report["dose"])
    shot(page, "clinician-live-finished", full_page=False)


def _check_live_chart_colours(page: Page) -> None:
    """Measured solid in the leg's colour, desired lighter and dashed; the legend's swatches
    solid and dashed; each leg one colour on the angle and the error-and-torque charts."""
    page.wait_for_function("() => window.exoCharts && window.exoCharts.length >= 2", polling=200)
    charts = page.evaluate("""() => window.exoCharts.map((u) => ({
        title: u.root.querySelector('.u-title').textContent,
        series: u.series.slice(1).map((s, k) => ({label: s.label, stroke: s.stroke(u, k + 1),
                                                    dash: Boolean(s.dash)})),
        markers: Object.fromEntries([...u.root.querySelectorAll('.u-legend .u-series')]
          .filter((tr) => tr.querySelector('.u-marker')).map((tr) => {
            const m = tr.querySelector('.u-marker');
            return [tr.querySelector('.u-label').textContent,
                    {style: m.style.borderStyle || getComputedStyle(m).borderTopStyle,
                     fill: getComputedStyle(m).backgroundColor}];
        }))}))""")
    angle = next(c for c in charts if c["title"].endswith("angle"))
    by_label = {s["label"]: s for s in angle["series"]}
    colour: dict[str, str] = {}
    for leg in ("left", "right"):
        measured, desired = by_label[f"{leg} measured [°]"], by_label[f"{leg} desired [°]"]
        assert not measured["dash"] and desired["dash"], angle
        assert measured["stroke"] != desired["stroke"], angle
        colour[leg] = measured["stroke"]
    assert colour["left"] != colour["right"]
    for series in angle["series"]:
        marker = angle["markers"][series["label"]]
        assert marker["style"] == ("dashed" if series["dash"] else "solid"), (series, marker)
        assert (marker["fill"] == "rgba(0, 0, 0, 0)") == series["dash"], (series, marker)
    lighter = {leg: by_label[f"{leg} desired [°]"]["stroke"] for leg in colour}
    for chart in charts:
        for s in chart["series"]:
            leg = s["label"].split()[0]
            if leg not in colour:
                continue
            # the leg's colour, lighter for what is another quantity on the chart (the
            # desired angle; the torque beside the error), which is dashed too
            other = "desired" in s["label"] or "torque" in s["label"]
            assert s["stroke"] == (lighter if other else colour)[leg], (chart["title"], s)
            assert s["dash"] == other, (chart["title"], s)


def test_an_estopped_session_one_stop_state_report_times_and_its_stopped_count(
        served: Served, page: Page) -> None:
    _open(page, served, f"/patients/{MADE['patient']}", "a:has-text('New session')")
    session_form(page, "both", preview=False, duration_s=600.0)
    sid = start_running(page, MADE["patient"], "both")
    _wait_text(page, "#progress", r"^cycle \d+ of \d+$")
    page.click("#estop")
    wait_state(page, ("estopped",), 10.0)
    # the count stands still after a stop: the end must say this one, not a reset one
    before = _text(page, "#progress")
    assert re.fullmatch(r"cycle \d+ of \d+", before), before
    # the button and the stop panel say the same at each moment, until the torque is off
    pairs = set()
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        pair = page.evaluate("() => [document.querySelector('#estop').textContent,"
                             " document.querySelector('#stop-leg').textContent]")
        pairs.add(tuple(pair))
        if pair[0] == "Stopped — torque off":
            break
        time.sleep(0.05)
    for button, panel in pairs:
        if button in STOP_PAIRS:
            assert STOP_PAIRS[button] == panel, pairs
    assert ("Stopped — torque off", "The torque is off.") in pairs, pairs
    latest = _text(page, "#latest-alarm")
    assert "E-STOP pressed" in latest and "cleared" not in latest, latest
    # acknowledged: the head's alarm says it was cleared
    page.wait_for_function("() => !document.querySelector('#acknowledge').disabled",
                           timeout=30_000, polling=200)
    page.click("#acknowledge")
    wait_state(page, ("idle",), 15.0)
    cleared = _wait_text(page, "#latest-alarm", r"\(cleared\)$")
    assert cleared.startswith("Last alarm: ") and "E-STOP pressed" in cleared, cleared
    page.click("#stop")  # End session
    _wait_text(page, "#stop-leg", "ended")
    stopped = _wait_text(page, "#progress", r"^stopped at cycle \d+ of \d+$")
    assert stopped == f"stopped at {before}", (stopped, before)
    alarms = page.eval_on_selector_all("#alarms li", TEXTS)
    said = _text(page, "#stop-what")
    shot(page, "clinician-live-ended", full_page=False)
    # the report's times are the live page's: the session time the server recorded
    _open(page, served, f"/sessions/{sid}", "#report-events")
    events = page.eval_on_selector_all("#report-events li", TEXTS)
    estop_at = next(float(m.group(1)) for e in events
                    if (m := re.match(r"E-STOP at (\d+\.\d) s", e)))
    ack_at = next(float(m.group(1)) for e in events
                  if (m := re.match(r"Stop acknowledged at (\d+\.\d) s", e)))
    live_estop = next(float(m.group(1)) for a in alarms
                      if (m := re.match(r"(\d+\.\d+) s · state: estopped$", a)))
    live_ack = next(float(m.group(1)) for a in alarms
                    if (m := re.match(r"(\d+\.\d+) s · state: idle$", a)))
    # the same time, shown to 0.01 s here and 0.1 s there (the bug was 0.2 s apart)
    assert abs(live_estop - estop_at) <= 0.05 + 1e-9, (alarms, events)
    assert abs(live_ack - ack_at) <= 0.05 + 1e-9, (alarms, events)
    assert said == f"E-STOP pressed at {estop_at:.1f} s", (said, events)
    MADE["estopped"] = sid


def test_one_number_one_date_format_and_the_code_on_every_screen(served: Served,
                                                                  page: Page) -> None:
    _open(page, served, f"/sessions/{MADE['estopped']}", "#report-facts")
    facts = dict(zip(page.eval_on_selector_all("#report-facts dt", TEXTS),
                     page.eval_on_selector_all("#report-facts dd", TEXTS), strict=True))
    assert facts["Patient"] == CODE and facts["Session"] == "Session 2", facts
    assert DATE.fullmatch(facts["Date"]), facts["Date"]
    assert _text(page, "h1") == f"Session report · {CODE} · Session 2"
    _open(page, served, f"/patients/{MADE['patient']}", "h1:has-text('Patient')")
    rows = page.eval_on_selector_all(
        "#history-h ~ table tbody tr",
        "rows => rows.map((r) => [...r.children].map((c) => c.textContent))")
    assert [r[0] for r in rows] == ["Session 2", "Session 1"], rows
    assert all(DATE.fullmatch(r[1]) for r in rows), rows
    body = _text(page, "main")
    assert not re.search(r"\d{1,2}/\d{1,2}/\d{4}", body), "a US date on the patient page"
    shot(page, "clinician-patient-page")


def test_the_replay_shows_the_report_s_tracking_rms(served: Served, page: Page) -> None:
    sid, other = MADE["finished"], MADE["estopped"]
    _open(page, served, f"/sessions/{sid}", "#report-effort-table")
    report_rms = page.eval_on_selector_all("#report-effort-table tbody tr",
                                           "rows => rows.map((r) => r.children[1].textContent)")
    _open(page, served, f"/sessions/{sid}/replay", "#replay-figures")
    assert _text(page, "h1") == f"Replay · {CODE} · Session 1"
    replay_rms = page.eval_on_selector_all("#replay-figures dd", TEXTS)
    assert replay_rms == report_rms, (replay_rms, report_rms)
    assert len(report_rms) == 4  # both legs' hip and knee
    # compared with the other session: each column its own report's figure
    page.wait_for_selector(f"#compare option[value='{other}']", state="attached")
    assert _text(page, f"#compare option[value='{other}']").startswith("Session 2 (")
    page.eval_on_selector("#compare", f"""(el) => {{ el.value = '{other}';
        el.dispatchEvent(new Event('change')); }}""")
    page.wait_for_selector("#compare-table")
    headers = page.eval_on_selector_all("#compare-table thead th", TEXTS)
    assert headers == ["Figure", "Session 1", "Session 2"]
    other_report = _get(page, f"/sessions/{other}/report")
    cells = page.evaluate("""() => Object.fromEntries(
        [...document.querySelectorAll('#compare-table tbody tr')].map((tr) => [
            tr.querySelector('th').textContent,
            [...tr.querySelectorAll('td')].map((td) => td.textContent)]))""")
    for j in other_report["joints"]:
        row = cells[f"{j['leg']}_{j['joint']} tracking RMS [°]"]
        want = "—" if j["tracking_rms_deg"] is None else f"{j['tracking_rms_deg']:.2f}"
        assert row[1] == want, (row, j)
    assert [f"{v}°" for v in (cells[f"{k} tracking RMS [°]"][0] for k in
                              ("left_hip", "left_knee", "right_hip", "right_knee"))] == report_rms
    shot(page, "clinician-replay")
