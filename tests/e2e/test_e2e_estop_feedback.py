"""E-STOP answers on its own button, and the heartbeat ends with the session, in headless
Chromium on a real-time (1 kHz) simulated gait session with the 3D view loaded.

E-STOP, pressed by mouse, by Esc and by Space on the focused button:

* the press's handler posts the stop before it does anything else (then the heartbeat
  worker's socket, then the button), and posts it once;
* the next animation frame after the press shows "E-STOP sent" (measured in the page with
  requestAnimationFrame from the input event's own time stamp, not with a wall clock);
* when the page shows the loop's ``estopped`` the button says what the loop does with the
  leg: "Stopped — holding the leg" for a category-1 stop (the server's own recording of the
  stop's first period says it held), "Stopped — torque off" for one that cut the torque;
  and "Stopped — torque off" once the recording says the torque is off.

The heartbeat: once the session has ended (finished, stopped, or e-stopped and then ended
with Stop) the page's heartbeat worker posts nothing more to the heartbeat endpoint
(Playwright's request events, which include the worker's requests, counted over a few
seconds after the page has learnt of the end: zero), though it did post while the session
ran.

Speed is not asserted (the figures are printed; ``exoconsole bench live`` measures them):
what is asserted is the order of what happens and what each frame shows.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from playwright.sync_api import Page, Request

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

READY = "E-STOP (Esc)"
SENT = "E-STOP sent"
HELD = "Stopped — holding the leg"
TORQUE_OFF = "Stopped — torque off"
#: The loop's ``stop_phase`` per sample (exocore.runtime.stop_sequence).
STOP_HOLD, STOP_OFF, STOP_CUT = 1, 3, 4
#: [s] the heartbeat's requests are counted this long after the page has learnt of the end
#: (the worker posts every 0.2 s while it runs: 15 beats).
QUIET_WINDOW_S = 3.0
#: [s] a session that finishes by itself while the checks watch it.
SHORT_SESSION_S = 4.0

#: Installed in the live page before the press: what the page does in the press's handler
#: (its POST, its message to the heartbeat worker, the button's text at each), every text the
#: button shows in order, the button at the first animation frame after the press, and the
#: button when the state line first reads ``estopped``.
PROBE = """() => {
    const button = document.querySelector('#estop');
    const state = document.querySelector('#state');
    const probe = {pressAt: null, before: null, frame: null, texts: [], calls: [],
                   confirmed: null};
    window.exoProbe = probe;
    new MutationObserver((records) => {
        for (const r of records) for (const n of r.addedNodes) probe.texts.push(n.textContent);
    }).observe(button, {childList: true});
    const fetch0 = window.fetch;
    window.fetch = function (url, ...rest) {
        if (String(url).endsWith('/estop'))
            probe.calls.push({what: 'post', button: button.textContent});
        return fetch0.call(this, url, ...rest);
    };
    const post0 = Worker.prototype.postMessage;
    Worker.prototype.postMessage = function (message, ...rest) {
        if (message && message.estop)
            probe.calls.push({what: 'worker', button: button.textContent});
        return post0.call(this, message, ...rest);
    };
    const onPress = (ev) => {
        const pressed = ev.type === 'keydown'
            ? ev.key === 'Escape' || (ev.key === ' ' && ev.target === button)
            : ev.target === button;
        if (!pressed || probe.pressAt !== null) return;
        probe.pressAt = ev.timeStamp;
        probe.before = button.textContent;
        requestAnimationFrame(() => {
            probe.frame = {text: button.textContent, afterMs: performance.now() - ev.timeStamp};
        });
    };
    // Capture on the window: before any of the page's own handlers of the same event.
    window.addEventListener('keydown', onPress, {capture: true});
    window.addEventListener('click', onPress, {capture: true});
    new MutationObserver(() => {
        if (state.textContent === 'estopped' && probe.confirmed === null)
            probe.confirmed = button.textContent;
    }).observe(state, {childList: true, characterData: true, subtree: true});
}"""


class HeartbeatRequests:
    """Every request the page (its worker included) makes to a session's heartbeat endpoint."""

    def __init__(self, page: Page) -> None:
        self.seen: list[str] = []
        self.page = page
        page.on("request", self._note)

    def _note(self, request: Request) -> None:
        if request.url.split("?")[0].endswith("/heartbeat"):
            self.seen.append(request.url)

    def of(self, sid: int) -> int:
        return sum(1 for url in self.seen if f"/sessions/{sid}/heartbeat" in url)

    def close(self) -> None:
        self.page.remove_listener("request", self._note)


@pytest.fixture
def heartbeats(page: Page) -> Iterator[HeartbeatRequests]:
    counter = HeartbeatRequests(page)
    yield counter
    counter.close()


@pytest.fixture(autouse=True)
def each_session_ended(page: Page) -> Iterator[None]:
    """After each test, passed or failed, every session it started has ended."""
    yield
    end_started(page)


def row(page: Page, sid: int) -> dict[str, Any]:
    return dict(json.loads(api(page, "GET", f"/sessions/{sid}")["body"]))


def ended(page: Page, sid: int, seconds: float = 60.0) -> dict[str, Any]:
    deadline = time.monotonic() + seconds
    while True:
        s = row(page, sid)
        if s["ended_at"] is not None:
            return s
        assert time.monotonic() < deadline, f"session {sid} has not ended: {s['status']}"
        time.sleep(0.2)


def no_heartbeat_after_the_end(page: Page, sid: int, heartbeats: HeartbeatRequests) -> None:
    """The session has ended: once the page has learnt it, its worker posts no more beats."""
    assert heartbeats.of(sid) > 0, "the counter saw no heartbeat while the session ran"
    ended(page, sid)
    page.wait_for_function("() => window.exoStats.heartbeatSession === null", timeout=30_000)
    before = heartbeats.of(sid)
    time.sleep(QUIET_WINDOW_S)
    after = heartbeats.of(sid)
    assert after == before, f"{after - before} heartbeats posted after session {sid} ended"
    assert f"/sessions/{sid}/live" in page.url  # the page stayed on the session's live page


def recorded(page: Page, sid: int, channels: str) -> dict[str, list[Any]]:
    """The first leg's recorded samples (the server's own record of the loop)."""
    got = api(page, "GET", f"/sessions/{sid}/samples?channels={channels}")
    assert got["status"] == 200, got["body"]
    legs = json.loads(got["body"])["legs"]
    return dict(next(iter(legs.values())))


def first_stop_phase(page: Page, sid: int, seconds: float = 30.0) -> int:
    """The loop's stop phase in the first recorded period after the stop began."""
    deadline = time.monotonic() + seconds
    while True:
        phases = recorded(page, sid, "stop_phase")["stop_phase"]
        begun = [p for p in phases if p != 0]
        if begun:
            return int(begun[0])
        assert time.monotonic() < deadline, "no stopped sample recorded"
        time.sleep(0.5)


def test_a_clinic_and_a_patient(served: Served, page: Page) -> None:
    set_up_and_sign_in(served, page, "Clinic E")
    made = api(page, "POST", "/patients", {"code": "E-001", "height_m": 1.72,
                                           "mass_kg": 70.0, "affected_side": "both"})
    assert made["status"] == 201, made["body"]
    page.goto(served.base + f"/#/patients/{json.loads(made['body'])['id']}")
    page.wait_for_selector("h1:has-text('Patient E-001')")


def open_patient(page: Page, served: Served) -> int:
    """The patient's page (where a new session starts); the patient's id."""
    found = json.loads(api(page, "GET", "/patients")["body"])
    pid = int(next(p["id"] for p in found["items"] if p["code"] == "E-001"))
    page.goto(served.base + f"/#/patients/{pid}")
    page.wait_for_selector("h1:has-text('Patient E-001')")
    return pid


def running_session(page: Page, served: Served, legs: str = "left") -> int:
    pid = open_patient(page, served)
    session_form(page, legs, preview=False, duration_s=600.0)
    sid = start_running(page, pid, legs)
    page.frame_locator("#view3d").locator("canvas").first.wait_for(state="visible",
                                                                   timeout=60_000)
    return sid


def press_and_watch(page: Page, served: Served, press: Callable[[], None]
                    ) -> tuple[int, dict[str, Any]]:
    """Press E-STOP on a running session and wait for ``estopped``: the session and what
    the probe saw. A session that stopped itself on timing before the press took effect is
    started afresh (as in test_e2e_live), at most START_ATTEMPTS times."""
    for attempt in range(START_ATTEMPTS):
        if attempt:
            time.sleep(RETRY_PAUSE_S)
        sid = running_session(page, served)
        assert page.text_content("#estop") == READY
        page.evaluate(PROBE)
        press()
        wait_state(page, ("estopped", "faulted"), 10.0)
        if page.text_content("#state") == "estopped":
            return sid, dict(page.evaluate("() => window.exoProbe"))
        fault = timing_fault(page, sid)
        if fault is None:
            wait_state(page, ("estopped",), 0.1)  # fails with what the page shows
        end_session(page, sid)
        warnings.warn(f"session {sid} faulted on timing ({fault}) before the E-STOP; "
                      f"attempt {attempt + 1} of {START_ATTEMPTS}", stacklevel=2)
    machine_cannot_keep_time(f"no session kept its timing until the E-STOP in "
                             f"{START_ATTEMPTS} attempts")


def check_feedback(page: Page, sid: int, seen: dict[str, Any], how: str) -> None:
    # The handler posted the stop first, once, and only then told the worker and the button.
    assert seen["before"] == READY, seen
    assert [c["what"] for c in seen["calls"]] == ["post", "worker"], seen["calls"]
    assert all(c["button"] == READY for c in seen["calls"]), seen["calls"]
    # The first frame after the press shows it: the button's first new text was "E-STOP
    # sent", written in the press's handler; that frame shows it, or the loop's
    # confirmation when the heartbeat's answer already had it (the texts say it came after).
    frame = seen["frame"]
    assert frame is not None, "no animation frame after the press"
    assert seen["texts"][0] == SENT, seen["texts"]
    assert frame["text"] == SENT or (frame["text"] in (HELD, TORQUE_OFF)
                                     and frame["text"] in seen["texts"][1:]), (frame, seen)
    # The confirmation says what the loop did with the leg, by its own record.
    phase = first_stop_phase(page, sid)
    assert seen["confirmed"] == (HELD if phase == STOP_HOLD else TORQUE_OFF), (phase, seen)
    stats = page.evaluate("() => window.exoStats")
    print(f"E-STOP by {how}: next frame {frame['afterMs']:.0f} ms after the press "
          f"({frame['text']!r}); estopped shown after {stats['estopShownAfterMs']:.0f} ms")
    shot(page, f"estop-feedback-{how}", full_page=False)


def torque_off_said_when_recorded(page: Page, sid: int) -> None:
    """Once the loop has released the leg (or cut the torque), the button says so, and the
    server's recording agrees that the torque is off."""
    page.wait_for_function("(text) => document.querySelector('#estop').textContent === text",
                           arg=TORQUE_OFF, timeout=30_000)
    got = recorded(page, sid, "torque_on,stop_phase")
    deadline = time.monotonic() + 30.0
    while got["torque_on"][-1] != 0 and time.monotonic() < deadline:
        time.sleep(0.5)
        got = recorded(page, sid, "torque_on,stop_phase")
    assert got["torque_on"][-1] == 0 and got["stop_phase"][-1] in (STOP_OFF, STOP_CUT), got


def test_estop_by_mouse_says_sent_at_once_then_what_the_loop_does(
        served: Served, page: Page, heartbeats: HeartbeatRequests) -> None:
    sid, seen = press_and_watch(page, served, lambda: page.click("#estop"))
    check_feedback(page, sid, seen, "mouse")
    torque_off_said_when_recorded(page, sid)
    # Ended with Stop, e-stopped: the heartbeat ends with it.
    end_session(page, sid, by_button=True)
    no_heartbeat_after_the_end(page, sid, heartbeats)


def test_estop_by_escape_says_sent_at_once_then_what_the_loop_does(
        served: Served, page: Page) -> None:
    sid, seen = press_and_watch(page, served, lambda: page.keyboard.press("Escape"))
    check_feedback(page, sid, seen, "escape")


def test_estop_by_space_on_the_focused_button_says_sent_at_once(served: Served,
                                                                  page: Page) -> None:
    def space_on_the_button() -> None:
        page.focus("#estop")
        page.keyboard.press("Space")

    sid, seen = press_and_watch(page, served, space_on_the_button)
    # On the key's way down, once: the button's own click on the way up does not press again.
    check_feedback(page, sid, seen, "space")


def test_the_heartbeat_stops_when_the_session_is_stopped(
        served: Served, page: Page, heartbeats: HeartbeatRequests) -> None:
    sid = running_session(page, served)
    page.click("#stop")
    wait_state(page, ("stopped",), 60.0)
    no_heartbeat_after_the_end(page, sid, heartbeats)


def test_the_heartbeat_stops_when_the_session_finishes(
        served: Served, page: Page, heartbeats: HeartbeatRequests) -> None:
    for attempt in range(START_ATTEMPTS):
        if attempt:
            time.sleep(RETRY_PAUSE_S)
        open_patient(page, served)
        session_form(page, "left", preview=False, duration_s=SHORT_SESSION_S)
        page.click("#start-button")
        page.wait_for_url("**/#/sessions/*/live", timeout=60_000)
        sid = int(page.url.split("/sessions/")[1].split("/")[0])
        STARTED.append(sid)
        wait_state(page, ("finished", "faulted"), 120.0)
        if page.text_content("#state") == "finished":
            break
        fault = timing_fault(page, sid)
        assert fault is not None, f"session {sid} faulted: {row(page, sid).get('fault')}"
        end_session(page, sid)
        warnings.warn(f"session {sid} faulted on timing ({fault}); attempt {attempt + 1} "
                      f"of {START_ATTEMPTS}", stacklevel=2)
    else:
        machine_cannot_keep_time(f"no session kept its timing in {START_ATTEMPTS} attempts")
    no_heartbeat_after_the_end(page, sid, heartbeats)
    assert ended(page, sid)["status"] == "finished"
