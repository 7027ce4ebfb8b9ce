"""``exoconsole bench live``'s E-STOP presses, on the console's real live page in headless
Chromium (3D view loaded) and a real-time (1 kHz) bilateral session of a real server process.

What is asserted is what the bench relies on, not speed (``exoconsole bench live`` measures
that): each press yields its own two figures, the frame showing "E-STOP sent" no later than
the frame showing the confirmation; the server recorded each press as an E-STOP that the
loop took (the session's state events); each stop was acknowledged and the session started
again from the page's buttons, so that it runs once the presses are done; a session that a
real stall ended (its loop stopped for longer than the watchdog allows, SIGSTOP) is replaced
by a new one whose live page the presses go on in; and a wait that times out says what the
page showed, not only that it timed out.
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from playwright.sync_api import Browser, Page

from server.bench.api import admin_token
from server.bench.live import (
    MAX_FAULTS,
    BenchSessions,
    PageWaitError,
    estop_trials,
    log_in,
    open_running_page,
    script_heartbeat,
    wait_page,
)
from server.bench.server_process import ServerProcess
from tests.support.console import (
    TIMING_FAULTS,
    launch_browser,
    machine_cannot_keep_time,
    open_page,
)

PRESSES = 3
#: [s] the loop held stopped: twice the watchdog's stall limit (0.1 s at the real-time pace).
STALL_S = 0.25
RUNNING = "() => ['lead_in', 'running'].includes(document.querySelector('#state').textContent)"


def presses(live: Live, page: Page, n: int) -> dict[str, Any]:
    """``estop_trials``; a loud skip when every session the bench may start ended by itself
    on timing (the machine could not keep the loop's time: tests/support/console.py)."""
    got: dict[str, Any] = estop_trials(page, n, live.sessions, live.url)
    ended = live.sessions.ended_by_themselves
    if any(f.startswith("SessionsEndedError") for f in got["failures"]) \
            and all(e["fault"] in TIMING_FAULTS for e in ended):
        machine_cannot_keep_time(f"{len(ended)} sessions ended: {ended}")
    return got


class Live:
    def __init__(self, url: str, sessions: BenchSessions) -> None:
        self.url, self.sessions = url, sessions

    def states(self, sid: int) -> list[str]:
        """Session ``sid``'s state changes, in order, as the server recorded them."""
        got = self.sessions.api.get(f"/api/v1/sessions/{sid}/events").raise_for_status()
        return [e["detail"]["state"] for e in got.json() if e["kind"] == "state"]


def ahead_of_the_browser(pid: int) -> None:
    """Every thread of the server process at niceness −10, as the browser tests run theirs
    (tests/support/console.py serve_console): the loops it spawns inherit it, and the
    browser (launched after it, at −5) does not starve the heartbeat it relays. What this
    module checks is the bench's steps, not speed."""
    for tid in os.listdir(f"/proc/{pid}/task"):
        os.setpriority(os.PRIO_PROCESS, int(tid), -10)


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    data = tmp_path_factory.mktemp("bench-live")
    server = ServerProcess(data / "data", data / "server.log")
    ahead_of_the_browser(server.proc.pid)
    try:
        token = admin_token(server)
        with httpx.Client(base_url=server.url, timeout=30.0,
                          headers={"Authorization": f"Bearer {token}"}) as api:
            sessions = BenchSessions(api, 600.0)
            with script_heartbeat(server.url, token, lambda: sessions.sid):
                yield Live(server.url, sessions)
            api.post(f"/api/v1/sessions/{sessions.sid}/stop")
    finally:
        server.stop()


@pytest.fixture(scope="module")
def browser(live: Live) -> Iterator[Browser]:
    """Launched after the server, which it then leaves at its own priority."""
    yield from launch_browser()


@pytest.fixture(scope="module")
def live_page(live: Live, browser: Browser) -> Iterator[Page]:
    for pg in open_page(browser):
        log_in(pg, live.url)
        open_running_page(pg, live.sessions, live.url)
        yield pg


def test_a_wait_that_times_out_says_what_the_page_shows(live_page: Page) -> None:
    with pytest.raises(PageWaitError) as caught:
        wait_page(live_page, "() => false", 0.5, "something the page never shows")
    said = str(caught.value)
    assert said.startswith("something the page never shows: not within 0 s; the page shows ")
    # What the page showed: its state line and E-STOP button, read from the page itself.
    assert '"estop": "E-STOP (Esc)"' in said, said
    assert '"state": "' in said and '"state": null' not in said, said


def test_each_press_is_measured_and_the_session_started_again_from_the_page(
        live: Live, live_page: Page) -> None:
    sid = live.sessions.sid
    before = live.states(sid).count("estopped")
    got = presses(live, live_page, PRESSES)
    assert got["failures"] == [], got
    assert len(got["faults_between_presses"]) <= MAX_FAULTS, got
    assert got["trials"] == PRESSES, got
    sent, confirmed = got["press_to_sent_frame_ms"], got["press_to_confirmed_frame_ms"]
    # Each press's confirmation is painted in the frame that shows "E-STOP sent" or a later
    # one, so every order statistic of the confirmations is at least the sent frames'.
    for q in ("p50", "p99", "max"):
        assert 0.0 < sent[q] <= confirmed[q], got
    # The server's own record: each press stopped the loop (one more "estopped" per press,
    # faults aside), and the page started it again after the last one.
    if live.sessions.sid == sid:  # no stall on a loaded machine replaced the session
        assert live.states(sid).count("estopped") - before == PRESSES, live.states(sid)
    wait_page(live_page, RUNNING, 30.0, "the session running after the presses")


def test_a_session_a_stall_ended_is_replaced_and_the_presses_go_on(
        live: Live, live_page: Page) -> None:
    stalled = live.sessions.sid
    wait_page(live_page, RUNNING, 30.0, "the session running")
    loop = live.sessions.row(stalled)["live"]["loop_pid"]
    os.kill(loop, signal.SIGSTOP)
    time.sleep(STALL_S)
    os.kill(loop, signal.SIGCONT)
    deadline = time.monotonic() + 30.0
    while live.sessions.row(stalled)["ended_at"] is None:
        assert time.monotonic() < deadline, live.sessions.row(stalled)
        time.sleep(0.2)
    got = presses(live, live_page, 1)
    assert got["failures"] == [] and got["trials"] == 1, got
    assert live.sessions.sid != stalled
    ended = live.sessions.ended_by_themselves[-1]
    assert (ended["id"], ended["status"], ended["fault"]) == (stalled, "faulted", "stall"), ended
    assert any(f"session {stalled} ended faulted (stall)" in f
               for f in got["faults_between_presses"]), got
    # The press was on the new session's page: the server recorded its E-STOP there.
    assert "estopped" in live.states(live.sessions.sid)
    assert f"/sessions/{live.sessions.sid}/live" in live_page.url
