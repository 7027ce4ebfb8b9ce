"""The console end to end in headless Chromium: the server as a user runs it, the
browser, and the steps both test modules share."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NoReturn

import httpx
import pytest
from playwright.sync_api import Browser, Page, sync_playwright

from server.bench.live import CHROMIUM_ARGS
from server.bench.server_process import free_port
from tests.support.browser import (
    SCREENSHOTS,
    changed_fraction,
    child_processes,
    children_at_priority,
    non_background_fraction,
    pixels,
    raise_priority,
    require_chromium,
)
from tests.support.paths import REPO

AXE = REPO / "web" / "node_modules" / "axe-core" / "axe.min.js"
ADMIN = ("admin", "correct horse battery")
#: How soon after E-STOP the page must show it (the issue's figure).
ESTOP_DEADLINE_S = 1.0


class Served:
    def __init__(self, base: str, log: Path) -> None:
        self.base = base
        self.log = log

    @property
    def setup_token(self) -> str | None:
        """The one-time setup link's token, as `exoconsole serve` printed it."""
        found = re.findall(r"/setup\?token=([A-Za-z0-9_-]+)", self.log.read_text())
        return found[-1] if found else None


def serve_console(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    """`exoconsole serve` in its own process (as a user runs it), ahead of the browser in
    the scheduler: it and the 1 kHz loops it spawns are what is under test (raise_priority)."""
    data = tmp_path_factory.mktemp("console")
    port = free_port()
    log = data / "serve.log"
    exe = Path(sys.executable).with_name("exoconsole")
    with log.open("w") as out:
        proc = subprocess.Popen([str(exe), "serve", "--port", str(port), "--data-dir",
                                 str(data)], stdout=out, stderr=subprocess.STDOUT,
                                preexec_fn=raise_priority)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60.0
    while True:
        assert proc.poll() is None, log.read_text()
        assert time.monotonic() < deadline, "the console did not start"
        try:
            if httpx.get(f"{base}/api/v1/health", timeout=2.0).status_code == 200:
                break
        except httpx.TransportError:
            time.sleep(0.2)
    yield Served(base, log)
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(30.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10.0)


#: The console server and the loops it spawned: started before the browser, they keep
#: their own priority when the browser's processes are reniced (browser_at_priority).
_NOT_BROWSER: set[int] = set()


def browser_at_priority() -> int:
    """Every thread of the browser's processes (Playwright's driver, Chromium's, the
    renderers it has forked so far) at niceness −5: the page sends the heartbeat, so it
    runs ahead of unrelated work, behind the server. Called again once a page is open:
    Chromium sets a renderer's niceness itself when it makes one."""
    return children_at_priority(-5, leave=_NOT_BROWSER)


def launch_browser() -> Iterator[Browser]:
    _NOT_BROWSER.update(child_processes())
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=require_chromium(), args=CHROMIUM_ARGS)
        assert browser_at_priority() >= 2  # Playwright's driver and the browser
        yield b
        b.close()


def open_page(browser: Browser) -> Iterator[Page]:
    SCREENSHOTS.mkdir(exist_ok=True)
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    pg = context.new_page()
    pg.goto("about:blank")
    browser_at_priority()  # the renderer now exists
    pg.set_default_timeout(30_000)
    yield pg
    context.close()


def shot(page: Page, name: str, full_page: bool = True) -> None:
    """A PNG of the screen. ``full_page=False`` for a live page: a full-page picture
    resizes the view, which makes the 3D view's software WebGL redraw at the new size
    while the session runs (it took over 30 s on the loaded 2-core machine)."""
    page.screenshot(path=str(SCREENSHOTS / f"{name}.png"), full_page=full_page)


def serious_violations(page: Page) -> list[dict[str, Any]]:
    """axe-core's WCAG 2.1 A/AA checks; the viser iframe is its own (third-party) page."""
    # From the console's own origin (web/node_modules, which the console serves): an inline
    # copy is refused by the console's Content-Security-Policy (script-src 'self').
    assert AXE.is_file(), f"{AXE} missing: run make install"
    page.add_script_tag(url="/node_modules/axe-core/axe.min.js")
    result = page.evaluate("""async () => {
        const r = await axe.run({exclude: [['iframe']]},
                                {runOnly: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa']});
        return r.violations.map(v => ({id: v.id, impact: v.impact, help: v.help,
                                       nodes: v.nodes.slice(0, 3).map(n => n.target)}));
    }""")
    return [v for v in result if v["impact"] in ("serious", "critical")]


def api(page: Page, method: str, path: str, body: Any = None) -> Any:
    """The API with the page's own cookie and CSRF token (what a script in the page does)."""
    return page.evaluate("""async ([method, path, body]) => {
        const headers = {'Content-Type': 'application/json',
                         'X-CSRF-Token': sessionStorage.getItem('exo_csrf') || ''};
        const r = await fetch('/api/v1' + path, {method, headers,
            body: body === null ? undefined : JSON.stringify(body)});
        return {status: r.status, body: await r.text()};
    }""", [method, path, body])


class ViewShot:
    """Pictures of the 3D view's area of the page (a clip, not an element screenshot: the
    latter waits for the canvas to be 'stable', which a live WebGL canvas may never be)."""

    def __init__(self, page: Page) -> None:
        self.page = page
        frame = page.frame_locator("#view3d")
        frame.locator("canvas").first.wait_for(state="visible", timeout=60_000)
        box = page.locator("#view3d").bounding_box()
        assert box is not None
        self.clip = {k: box[k] for k in ("x", "y", "width", "height")}

    def screenshot(self) -> bytes:
        return self.page.screenshot(clip=self.clip)  # type: ignore[arg-type]


def viewer_canvas(page: Page) -> ViewShot:
    page.evaluate("() => window.scrollTo(0, 0)")
    return ViewShot(page)


def wait_drawn(canvas: ViewShot, timeout: float = 30.0) -> Any:
    deadline = time.monotonic() + timeout
    img = pixels(canvas.screenshot())
    while non_background_fraction(img) < 0.02 and time.monotonic() < deadline:
        time.sleep(0.25)
        img = pixels(canvas.screenshot())
    assert non_background_fraction(img) > 0.02, "the 3D view draws nothing"
    return img


def wait_changed(canvas: ViewShot, before: Any, timeout: float = 15.0) -> Any:
    deadline = time.monotonic() + timeout
    img = pixels(canvas.screenshot())
    while changed_fraction(before, img) < 0.002 and time.monotonic() < deadline:
        time.sleep(0.25)
        img = pixels(canvas.screenshot())
    if changed_fraction(before, img) <= 0.002:
        shot(canvas.page, "failed-3d-unchanged")
    assert changed_fraction(before, img) > 0.002, "the 3D view did not change"
    return img


def wait_state(page: Page, states: tuple[str, ...], timeout: float) -> float:
    """Seconds until the page's state reads one of ``states`` (fails with what it shows)."""
    t0 = time.monotonic()
    try:
        page.wait_for_function("(states) => { const e = document.querySelector('#state');"
                               " return e !== null && states.includes(e.textContent); }",
                               arg=list(states), timeout=timeout * 1000)
    except Exception as err:
        shown = page.text_content("#state")
        alarms = page.text_content("#alarms")
        shot(page, "failed-state")
        raise AssertionError(f"state {shown!r}, not {states} after {timeout} s; "
                             f"alarms: {alarms!r}") from err
    return time.monotonic() - t0


#: Faults that say the machine could not keep the 1 kHz loop (or the page's heartbeat) on
#: time, not that the console misbehaved: on a shared 2-core machine running a software
#: WebGL renderer they happen; the test then starts a fresh session (at most
#: START_ATTEMPTS) and says so. Any other fault fails the test at once.
#: ``overrun`` is more than 5 periods in a row that ended after their deadline: CI saw one
#: 70 ms into ``running`` with the live page still loading (a loop held off its CPU for
#: several milliseconds, the same cause as a stall, spread out).
TIMING_FAULTS = ("stall", "heartbeat", "overrun")
#: [s] the live tests' sessions: still running when E-STOP is pressed (a 60 s one had
#: finished before the 3D view's check on the loaded machine).
LIVE_SESSION_S = 600.0
START_ATTEMPTS = 4
#: [s] a start counts once the session has run this long: the first real-time session of a
#: fresh clone can stall a period by 100 ms or more just after it reaches "running" — the
#: start's timing, not what the test checks.
START_SETTLE_S = 1.5
#: [s] before a fresh session after a timing fault: on this shared machine the load comes
#: in bursts of tens of seconds (CI, 22 Dec: three fresh sessions faulted within 23 s, the
#: next ones ran), so a retry at once mostly meets the same burst.
RETRY_PAUSE_S = 10.0
#: Every session a test started from the form (start_running), so that end_started can
#: end whatever a failed test left running: one left behind keeps its 1 kHz loop on one of
#: the two CPUs, and in CI each later test then failed on timing (two loops, then three).
STARTED: list[int] = []


def session_form(page: Page, legs: str, preview: bool, duration_s: float = 60.0) -> None:
    """Fill the new-session form (the live tests ask for a long session: it must still run
    when their checks are done, however slowly the machine lets them go)."""
    page.click("a:has-text('New session')")
    page.wait_for_selector("#session-form")
    page.select_option("#f-routine", "gait")
    page.select_option("#f-legs", legs)
    page.fill("#f-duration_s", f"{duration_s:g}")
    if preview:
        page.click("#preview-button")
        page.wait_for_selector("#preview-result", timeout=120_000)


def start_running(page: Page, patient_id: int, legs: str) -> int:
    """Start a simulated gait session from the form and return its id once it runs."""
    for attempt in range(START_ATTEMPTS):
        if attempt:
            time.sleep(RETRY_PAUSE_S)
            page.goto(page.url.split("#")[0] + f"#/patients/{patient_id}")
            page.wait_for_selector("a:has-text('New session')")
            session_form(page, legs, preview=False, duration_s=LIVE_SESSION_S)
        page.click("#start-button")
        page.wait_for_url("**/#/sessions/*/live", timeout=60_000)
        browser_at_priority()  # and any renderer made since (the 3D view's frame)
        wait_state(page, ("running", "faulted"), 60.0)
        sid = int(page.url.split("/sessions/")[1].split("/")[0])
        STARTED.append(sid)
        if page.text_content("#state") == "running" and _runs_on(page, START_SETTLE_S):
            return sid
        row = json.loads(api(page, "GET", f"/sessions/{sid}")["body"])
        fault = (row.get("live") or {}).get("fault") or row.get("fault")
        assert fault in TIMING_FAULTS, f"session {sid} faulted: {fault} {row.get('fault_message')}"
        end_session(page, sid)
        warnings.warn(f"session {sid} faulted on timing ({fault}); "
                      f"attempt {attempt + 1} of {START_ATTEMPTS}", stacklevel=2)
    machine_cannot_keep_time(f"no session kept its timing in {START_ATTEMPTS} attempts")


def _runs_on(page: Page, seconds: float) -> bool:
    """Whether the page's state stays "running" for ``seconds`` (False once it reads
    anything else: the caller then asks the server why)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if page.text_content("#state") != "running":
            return False
        time.sleep(0.1)
    return page.text_content("#state") == "running"


def machine_cannot_keep_time(what: str) -> NoReturn:
    """Skip, loudly, when every attempt's session was stopped by its own timing protection.

    Decision: such a run says the machine could not give a 1 kHz loop its period while a
    software-rendering browser shared its two CPUs (the runtime then stops the leg, as it
    must); it says nothing about the console. Every other outcome — a check that fails on
    a session that ran, any other fault, E-STOP shown late — still fails the test. The
    skip's reason names the faults, and pytest reports it in every run (``-ra``)."""
    pytest.skip(f"the machine could not keep the loop's time: {what} (each stopped by "
                f"{'/'.join(TIMING_FAULTS)}); see the warnings")


def end_session(page: Page, sid: int, by_button: bool = False) -> None:
    """End a session that no longer moves (idle, faulted, e-stopped) with Stop — the page's
    button, or ``POST …/stop`` — and wait until its loop has exited. Why the tests do it
    before starting the next session: a latched session's 1 kHz loop keeps running (and
    keeps its CPU at real-time priority) until it is acknowledged or ended, so a faulted
    session left behind took one of the machine's two CPUs from the next one's checks."""
    if by_button:
        page.click("#stop")
    else:
        answer = api(page, "POST", f"/sessions/{sid}/stop")
        assert answer["status"] in (200, 409), answer  # 409: it had ended already
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        row = json.loads(api(page, "GET", f"/sessions/{sid}")["body"])
        if not row.get("live"):
            return
        time.sleep(0.2)
    raise AssertionError(f"session {sid} still runs 30 s after Stop: {row.get('live')}")


def end_started(page: Page, keep_shown_running: bool = False) -> None:
    """End every session in STARTED whose loop still runs, but (``keep_shown_running``) the
    one the page shows when it is running: no test leaves a session behind that the next
    one does not watch."""
    shown = (int(page.url.split("/sessions/")[1].split("/")[0])
             if "/sessions/" in page.url else None)
    kept = []
    while STARTED:
        sid = STARTED.pop()
        row = json.loads(api(page, "GET", f"/sessions/{sid}")["body"])
        live = row.get("live")
        if not live:
            continue
        if keep_shown_running and sid == shown and live.get("state") == "running":
            kept.append(sid)
        else:
            end_session(page, sid)
    STARTED.extend(kept)


def timing_fault(page: Page, sid: int) -> str | None:
    """The session's fault when it is one of TIMING_FAULTS (else None)."""
    row = json.loads(api(page, "GET", f"/sessions/{sid}")["body"])
    fault = (row.get("live") or {}).get("fault") or row.get("fault")
    return fault if fault in TIMING_FAULTS else None


def estop_shown_after(page: Page) -> float:
    """[s] from the press (the page's own click/key handler) to 'estopped' on the page."""
    wait_state(page, ("estopped",), 10.0)
    ms = page.evaluate("() => window.exoStats.estopShownAfterMs")
    assert ms is not None
    return float(ms) / 1000.0


def patient_of_page(page: Page) -> int:
    sid = int(page.url.split("/sessions/")[1].split("/")[0])
    return int(json.loads(api(page, "GET", f"/sessions/{sid}")["body"])["patient_id"])


def sign_in(page: Page, base: str, username: str = ADMIN[0], password: str = ADMIN[1]
            ) -> None:
    """Sign in on the console's own login screen, and wait for the patients' list."""
    page.goto(base)
    page.wait_for_selector("#login-title")
    page.fill("#f-username", username)
    page.fill("#f-password", password)
    page.click("button[type=submit]")
    page.wait_for_selector("h1:has-text('Patients')")


def set_up_and_sign_in(served: Served, page: Page, clinic: str) -> None:
    """The first administrator (:data:`ADMIN`, of ``clinic``) through the setup link, then
    signed in on the page."""
    r = httpx.post(f"{served.base}/api/v1/setup", json={
        "token": served.setup_token, "clinic": clinic, "username": ADMIN[0],
        "password": ADMIN[1]}, timeout=30.0)
    assert r.status_code == 201, r.text
    sign_in(page, served.base)
