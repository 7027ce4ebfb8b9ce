"""The live page after a stop, as a therapist uses it, in headless Chromium on real-time
(1 kHz) simulated gait sessions with the 3D view loaded:

* progress as a therapist counts it ("cycle i of n") and the routine's time left, which
  stands still while paused and after an E-STOP (and says so);
* after an E-STOP the page says what happened in words with the session time of the stop —
  the time the server recorded for it, counted from the session's Start as the report counts
  it — and what the loop does with the leg; Acknowledge is
  disabled with the loop's reason in its title until the stop has released the leg, then
  acknowledges; Start again restarts the routine from its first cycle (a start the loop
  refuses is said in words, as it happens); after E-STOP and End session the page says the
  session has ended and every control is disabled with the reason;
* a reload of a running session's page asks first (beforeunload), then stops the session by
  heartbeat, and the reloaded page says so in words ("… because this page was closed or
  reloaded (no heartbeat) at 1.2 s"), with the session's whole alarm history, each line at
  the session time the server recorded it;
* a second tab on the session watches: labelled, no controls, no heartbeats; "Take over"
  (confirmed) moves the control to it, and the first page then watches (its heartbeat
  stopped, its commands refused with 409).

Screenshots: screenshots/live-*.png at 1366×900 and 1024×768 (after an E-STOP, after a
reload, watching).
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from typing import Any

import pytest
from playwright.sync_api import Page, Request

from tests.support.browser import SCREENSHOTS
from tests.support.console import (
    Served,
    api,
    end_started,
    machine_cannot_keep_time,
    serious_violations,
    session_form,
    set_up_and_sign_in,
    start_running,
    timing_fault,
    wait_state,
)

SHOTS = SCREENSHOTS
SIZES = ((1366, 900), (1024, 768))
#: [s] a time left read this far apart must not have moved while nothing runs.
STILL_FOR_S = 1.5


@pytest.fixture(autouse=True)
def each_session_ended(page: Page) -> Iterator[None]:
    yield
    end_started(page)


def events(page: Page, sid: int) -> list[dict[str, Any]]:
    got = api(page, "GET", f"/sessions/{sid}/events")
    assert got["status"] == 200, got["body"]
    return list(json.loads(got["body"]))


def live_snapshot(page: Page, sid: int) -> dict[str, Any]:
    return dict(json.loads(api(page, "GET", f"/sessions/{sid}")["body"]).get("live") or {})


def text(page: Page, selector: str) -> str:
    return str(page.text_content(selector) or "")


def shots(page: Page, name: str) -> None:
    """The page at each size (the view, not the full page: see tests.support.console.shot)."""
    SHOTS.mkdir(parents=True, exist_ok=True)
    for width, height in SIZES:
        page.set_viewport_size({"width": width, "height": height})
        page.evaluate("() => window.scrollTo(0, 0)")
        time.sleep(0.5)
        page.screenshot(path=str(SHOTS / f"live-{name}-{width}x{height}.png"))
    page.set_viewport_size({"width": 1280, "height": 800})


def still_running(page: Page, sid: int) -> None:
    """Skip (loudly) when the loop stopped itself on timing: the machine, not the page."""
    if text(page, "#state") != "faulted" and live_snapshot(page, sid).get("state") != "faulted":
        return
    fault = timing_fault(page, sid)
    if fault is not None:
        machine_cannot_keep_time(f"session {sid} faulted on {fault} during the test")
    raise AssertionError(f"session {sid} faulted: {live_snapshot(page, sid)}")


def open_patient(page: Page, served: Served) -> int:
    found = json.loads(api(page, "GET", "/patients")["body"])
    pid = int(next(p["id"] for p in found["items"] if p["code"] == "R-001"))
    page.goto(served.base + f"/#/patients/{pid}")
    page.wait_for_selector("h1:has-text('Patient R-001')")
    return pid


def running_session(page: Page, served: Served) -> int:
    pid = open_patient(page, served)
    session_form(page, "left", preview=False, duration_s=600.0)
    sid = start_running(page, pid, "left")
    page.frame_locator("#view3d").locator("canvas").first.wait_for(state="visible",
                                                                   timeout=60_000)
    try:
        page.wait_for_function("() => !document.querySelector('#pause').disabled"
                               " || document.querySelector('#state').textContent === 'faulted'")
    except Exception as err:
        raise AssertionError(f"Pause not offered on a running session: "
                             f"{page.get_attribute('#pause', 'title')!r}, "
                             f"{text(page, '#state')}, {live_snapshot(page, sid)}") from err
    still_running(page, sid)
    return sid


def estop_and_wait_released(page: Page, sid: int) -> str:
    """Press E-STOP; once the page reads estopped, Acknowledge stays disabled, saying why,
    until the loop has released the leg; the stop as the page says it."""
    page.click("#estop")
    wait_state(page, ("estopped", "faulted"), 10.0)
    still_running(page, sid)
    said = text(page, "#stop-what")
    held = page.evaluate("() => { const b = document.querySelector('#acknowledge');"
                         " return {disabled: b.disabled, title: b.title}; }")
    if held["disabled"]:
        assert "torque is off" in held["title"] or "still" in held["title"], held
    page.wait_for_function("() => !document.querySelector('#acknowledge').disabled",
                           timeout=30_000)
    assert "The torque is off." in text(page, "#stop-leg")
    assert "Acknowledge the stop, then Start again" in text(page, "#stop-next")
    return said


def session_origin(recorded: list[dict[str, Any]]) -> float:
    """[s] the loop time the session's own time counts from, as the report counts it: the
    Start, the first state the server recorded out of idle."""
    starts = [e["t"] for e in recorded if e["kind"] == "state" and e["t"] is not None
              and (e["detail"] or {}).get("state") not in (None, "idle")]
    assert starts, f"no start recorded: {recorded}"
    return float(starts[0])


def session_stamp(t: float, origin: float) -> str:
    """An event's stamp on the live page: its session time, or before the Start."""
    return "before the start · " if t < origin - 1e-9 else f"{t - origin:.2f} s · "


def stop_time_recorded(page: Page, sid: int, fault: str) -> float:
    """[s] the session time (from the Start) the server recorded the latest ``fault`` at."""
    recorded = events(page, sid)
    found = [e for e in recorded if e["kind"] == "fault" and e["detail"]["fault"] == fault]
    assert found, f"no {fault} event recorded"
    at = float(found[-1]["t"]) - session_origin(recorded)
    assert at >= 0.0, (at, found[-1])
    return at


def start_again(page: Page) -> None:
    """Start again until the loop takes it: a start it refuses (the unpowered leg still
    swinging, or resting out of range) is said in words on the page, as it happens."""
    for _ in range(6):
        assert text(page, "#start") == "Start again"
        refused_before = page.locator("#alarms li", has_text="start refused").count()
        page.click("#start")
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            if text(page, "#state") in ("lead_in", "running"):
                return
            refusals = page.locator("#alarms li", has_text="start refused")
            if refusals.count() > refused_before:
                said = str(refusals.first.text_content())
                assert "moving" in said or "range of motion" in said, said
                break
            time.sleep(0.1)
        else:
            raise AssertionError(f"Start again neither taken nor refused: "
                                 f"{text(page, '#state')}; {text(page, '#alarms')[:400]}")
        time.sleep(2.0)
    raise AssertionError("the loop refused every start")


def test_a_clinic_and_a_patient(served: Served, page: Page) -> None:
    set_up_and_sign_in(served, page, "Clinic R")
    made = api(page, "POST", "/patients", {"code": "R-001", "height_m": 1.72,
                                           "mass_kg": 70.0, "affected_side": "both"})
    assert made["status"] == 201, made["body"]


def test_after_an_estop_the_page_says_what_happened_and_leads_back(
        served: Served, page: Page) -> None:
    sid = running_session(page, served)
    # Progress as a therapist counts it, and the routine's time left.
    page.wait_for_function("() => /^cycle \\d+ of \\d+$/.test("
                           "document.querySelector('#progress').textContent)"
                           " || document.querySelector('#state').textContent === 'faulted'",
                           timeout=30_000)
    still_running(page, sid)
    assert re.fullmatch(r"(\d+ min )?\d+ s", text(page, "#time-left")), text(page, "#time-left")
    # Paused: the time left stands still, and says why.
    page.click("#pause")
    wait_state(page, ("paused", "faulted"), 10.0)
    still_running(page, sid)
    time.sleep(1.0)  # past the pause ramp (the reference eases to rest)
    paused = text(page, "#time-left")
    time.sleep(STILL_FOR_S)
    assert text(page, "#time-left") == paused and paused.endswith("(paused)"), paused
    assert page.is_disabled("#pause") and "cannot pause while paused" in str(
        page.get_attribute("#pause", "title"))
    page.click("#resume")
    wait_state(page, ("running", "faulted"), 10.0)
    still_running(page, sid)
    page.wait_for_function(f"() => document.querySelector('#time-left').textContent !== "
                           f"{json.dumps(paused)}", timeout=10_000)
    # E-STOP: said in words, at the session time the server recorded.
    said = estop_and_wait_released(page, sid)
    at = stop_time_recorded(page, sid, "estop_command")
    assert said == f"E-STOP pressed at {at:.1f} s", (said, at)
    stopped = text(page, "#time-left")
    assert stopped.endswith("(stopped)"), stopped
    shots(page, "estopped")
    assert serious_violations(page) == []
    assert text(page, "#time-left") == stopped
    # The alarm list has it, stamped with its own time.
    assert page.locator("#alarms li", has_text=f"{at:.2f} s · E-STOP pressed").count() >= 1
    # Acknowledge, then Start again: the routine from its first cycle.
    page.click("#acknowledge")
    wait_state(page, ("idle",), 10.0)
    assert "Start again" in text(page, "#stop-next")
    assert not page.is_disabled("#start")
    assert page.is_disabled("#acknowledge")
    assert "nothing to acknowledge" in str(page.get_attribute("#acknowledge", "title"))
    start_again(page)
    page.wait_for_function("() => /(^|then )cycle 1 of/.test("
                           "document.querySelector('#progress').textContent)", timeout=15_000)
    # E-STOP again, then End session: ended, and every control says why it cannot act.
    estop_and_wait_released(page, sid)
    assert text(page, "#stop") == "End session"
    page.click("#stop")
    page.wait_for_function("() => document.querySelector('#stop-leg').textContent"
                           ".startsWith('The session has ended')", timeout=30_000)
    for button in ("#start", "#pause", "#resume", "#acknowledge", "#stop"):
        assert page.is_disabled(button), button
        assert page.get_attribute(button, "title") == "the session has ended", button
    # Ended: no time is left to run (never a remaining time).
    assert text(page, "#time-left") == "none: the session has ended", text(page, "#time-left")


def test_a_reload_asks_first_then_says_why_the_session_stopped(served: Served,
                                                                page: Page) -> None:
    sid = running_session(page, served)
    # Leaving a running session's page is asked about first.
    prevented = page.evaluate("() => { const e = new Event('beforeunload', {cancelable: true});"
                              " window.dispatchEvent(e); return e.defaultPrevented; }")
    assert prevented is True
    dialogs: list[str] = []

    def accept(dialog: Any) -> None:
        dialogs.append(dialog.type)
        dialog.accept()

    page.on("dialog", accept)
    try:
        page.reload()
    finally:
        page.remove_listener("dialog", accept)
    assert dialogs == ["beforeunload"], dialogs
    # The reload stopped it by heartbeat (the safe outcome), and the page says so.
    wait_state(page, ("faulted",), 30.0)
    page.wait_for_function("() => document.querySelector('#stop-what').textContent"
                           ".includes('this page was closed or reloaded')", timeout=30_000)
    at = stop_time_recorded(page, sid, "heartbeat")
    assert text(page, "#stop-what") == ("The session stopped because this page was closed or "
                                        f"reloaded (no heartbeat) at {at:.1f} s")
    # The whole alarm history, each line at its own recorded time (the fault at its own,
    # not re-stamped with the time the page connected), counted from the Start as the
    # report counts it (not the loop's own time).
    recorded = events(page, sid)
    origin = session_origin(recorded)
    page.wait_for_function("(n) => document.querySelectorAll('#alarms li').length >= n",
                           arg=len(recorded), timeout=15_000)
    lines = [str(x) for x in page.locator("#alarms li").all_text_contents()]
    heartbeat_lines = [x for x in lines if "no heartbeat" in x or "(heartbeat)" in x]
    assert heartbeat_lines and all(x.startswith(f"{at:.2f} s · ") for x in heartbeat_lines), \
        (at, heartbeat_lines)
    for e in recorded:
        if e["kind"] == "state" and e["t"] is not None:
            stamp = session_stamp(float(e["t"]), origin)
            assert any(x.startswith(f"{stamp}state: ") for x in lines), (e, stamp, lines)
    shots(page, "reloaded")
    # The reloaded page controls the session: it acknowledges and ends it.
    page.wait_for_function("() => !document.querySelector('#acknowledge').disabled",
                           timeout=30_000)
    page.click("#acknowledge")
    wait_state(page, ("idle",), 10.0)
    page.click("#stop")
    page.wait_for_function("() => document.querySelector('#stop-leg').textContent"
                           ".startsWith('The session has ended')", timeout=30_000)


def beats_sent(page: Page, sid: int, seconds: float) -> int:
    """The heartbeats a page's worker sent for session ``sid`` over ``seconds`` (its own
    count, reported with each answer; 0 when the page's heartbeat is not for ``sid``)."""
    read = "(sid) => window.exoStats.heartbeatSession === sid ? " \
           "(window.exoStats.heartbeat || {sent: 0}).sent : null"
    before = page.evaluate(read, sid)
    time.sleep(seconds)
    after = page.evaluate(read, sid)
    return 0 if before is None or after is None else int(after) - int(before)


class Beats:
    """The heartbeat requests one page (its worker included) makes for a session, counted
    from before the page opens it."""

    def __init__(self, page: Page, sid: int) -> None:
        self.sid, self.count = sid, 0
        page.on("request", self._note)

    def _note(self, request: Request) -> None:
        if f"/sessions/{self.sid}/heartbeat" in request.url:
            self.count += 1

    def over(self, seconds: float) -> int:
        before = self.count
        time.sleep(seconds)
        return self.count - before


def test_a_second_tab_watches_until_it_takes_over(served: Served, page: Page) -> None:
    sid = running_session(page, served)
    second = page.context.new_page()
    try:
        second.set_default_timeout(30_000)
        watching = Beats(second, sid)
        second.goto(page.url)
        second.wait_for_selector("#watching:not([hidden])")
        assert "Watching — controlled from another page" in str(
            second.text_content("#watching"))
        for button in ("#start", "#pause", "#resume", "#acknowledge", "#stop"):
            assert second.is_hidden(button), button
        assert second.is_visible("#estop")  # stopping the leg is never refused
        assert watching.over(3.0) == 0, "a watching page sent heartbeats"
        assert second.evaluate("() => window.exoStats.heartbeatSession") is None
        assert beats_sent(page, sid, 1.0) > 0
        # Its commands are refused by the server, with a message that says so.
        refused = second.evaluate("""async (sid) => {
            const {PAGE_ID} = await import('/heartbeat.js');
            const r = await fetch(`/api/v1/sessions/${sid}/commands`, {method: 'POST',
                headers: {'Content-Type': 'application/json',
                          'X-CSRF-Token': sessionStorage.getItem('exo_csrf')},
                body: JSON.stringify({command: 'pause', page_id: PAGE_ID})});
            return {status: r.status, body: await r.json()};
        }""", sid)
        assert refused["status"] == 409 and "controlled from another page" in \
            refused["body"]["detail"], refused
        still_running(page, sid)
        assert live_snapshot(page, sid)["state"] == "running"
        shots(second, "watching")
        assert serious_violations(second) == []
        # Take over, confirmed: this tab controls it, the first one watches.
        second.once("dialog", lambda d: d.accept())
        second.click("#take-over")
        second.wait_for_selector("#watching", state="hidden")
        try:
            second.wait_for_function("() => !document.querySelector('#pause').disabled")
        except Exception as err:
            still_running(second, sid)
            raise AssertionError(f"Pause not offered after the take-over: "
                                 f"{second.get_attribute('#pause', 'title')!r}, "
                                 f"{live_snapshot(page, sid)}") from err
        page.wait_for_selector("#watching:not([hidden])", timeout=15_000)
        # Said in the page's own words: one sentence, no database id, no nested brackets.
        taken = text(page, "#watching")
        assert "Another page took control of this session. This page now only watches; " \
            "take over to control it here." in taken, taken
        assert f"session {sid}" not in taken.lower() and "(" not in taken, taken
        assert page.is_hidden("#pause")
        time.sleep(0.5)
        assert beats_sent(page, sid, 2.0) == 0, "the first page still sends heartbeats"
        assert beats_sent(second, sid, 1.0) > 0
        events_now = [e["kind"] for e in events(page, sid)]
        assert "take_over" in events_now
        second.click("#pause")
        wait_state(second, ("paused", "faulted"), 10.0)
        still_running(second, sid)
        wait_state(page, ("paused",), 10.0)  # the watching page follows
        second.click("#estop")
        wait_state(second, ("estopped",), 10.0)
        second.wait_for_function("() => !document.querySelector('#acknowledge').disabled",
                                 timeout=30_000)
        second.click("#stop")
        second.wait_for_function("() => document.querySelector('#stop-leg').textContent"
                                 ".startsWith('The session has ended')", timeout=30_000)
    finally:
        second.close()


def _in_view(page: Page, selector: str) -> dict[str, Any]:
    return dict(page.evaluate("""(sel) => { const r = document.querySelector(sel)
        .getBoundingClientRect(); return {top: r.top, bottom: r.bottom, left: r.left,
        right: r.right, width: r.width, vw: innerWidth, vh: innerHeight}; }""", selector))


def test_on_a_tablet_estop_state_progress_and_the_newest_alarm_stay_in_view(
        served: Served, page: Page) -> None:
    """At 1024×768 (landscape) and 768×1024 (upright), scrolled to the bottom of the live
    page: E-STOP, the state, the progress and the newest alarm are all in the viewport, and
    nothing overflows sideways."""
    running_session(page, served)
    page.click("#estop")
    wait_state(page, ("estopped",), 10.0)
    assert "E-STOP" in text(page, "#latest-alarm"), text(page, "#latest-alarm")
    try:
        for width, height in ((1024, 768), (768, 1024)):
            page.set_viewport_size({"width": width, "height": height})
            page.evaluate("() => window.scrollTo(0, document.documentElement.scrollHeight)")
            time.sleep(0.5)
            assert page.evaluate("() => window.scrollY") > 0, "nothing to scroll: no test"
            sideways = page.evaluate("() => document.documentElement.scrollWidth - innerWidth")
            assert sideways <= 0, f"{width}×{height}: {sideways} px wider than the viewport"
            for selector in ("#estop", "#state", "#progress", "#latest-alarm"):
                box = _in_view(page, selector)
                assert box["width"] > 0 and box["top"] >= 0 and box["bottom"] <= box["vh"] \
                    and box["left"] >= 0 and box["right"] <= box["vw"], (width, selector, box)
            page.screenshot(path=str(SHOTS / f"live-tablet-{width}x{height}.png"))
        # Landscape, at the top of the page: the charts are beside the 3D view, the first
        # one starting on the first screen (not below the view, past the fold).
        page.set_viewport_size({"width": 1024, "height": 768})
        page.evaluate("() => window.scrollTo(0, 0)")
        time.sleep(0.5)
        view, chart = _in_view(page, "#view3d"), _in_view(page, "#live-charts .chart")
        assert chart["left"] >= view["right"] - 1 and chart["top"] < view["bottom"], (view, chart)
        assert chart["top"] < chart["vh"], chart
    finally:
        page.set_viewport_size({"width": 1280, "height": 800})
