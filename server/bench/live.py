"""``exoconsole bench live``: the browser console watching a 1 kHz real-time session.

Starts ``exoconsole serve`` in its own process (loopback port, fresh data folder), starts a
real-time simulated bilateral gait session, and runs it first with no viewer (the bench's
own REST heartbeat keeps it going), then with one browser on its live page — Debian's
headless Chromium driven by Playwright through ``executable_path``, WebGL by SwiftShader —
and two extra WebSocket viewers of the live stream. It reports, for the watched window:

* the rate of chart repaints the browser made (``window.exoStats.paints``; the page paints
  at most 30 Hz, web/charts.js);
* the 3D view's pose update rate (pose updates the server sent to the view,
  ``GET /viewer/{view}/stats``, at most 30 Hz, server/app/routers/views.py);
* sample-to-paint latency: the paint's wall time minus the newest painted sample's loop
  time (the loop's ``perf_counter``, CLOCK_MONOTONIC on Linux, mapped to wall time by this
  process's offset between ``time.time()`` and ``time.perf_counter()``: same machine, same
  clocks);
* the page's heartbeat timer (worst gap between beats on its worker thread);
* the two extra viewers' sample messages per second;
* E-STOP on the page, pressed ``ESTOP_TRIALS`` times with the 3D view loaded: press → the
  first painted frame showing it sent, press → the first painted frame showing the server's
  confirmation (p50 / p99 / max [ms]), and where the latter's time goes (press → the
  heartbeat worker's answer saying the loop stopped, → the page's thread having it); each
  stop acknowledged and started again from the page;
  a fault the loop latched by itself meanwhile (a stall, a late heartbeat on a loaded
  machine) is listed, acknowledged and started again from the page, and the presses go on;
* the loop's lateness (p50, p99, p99.9, max [µs]) and periods over 1 ms late in the
  watched window beside the window of the same session without viewers;
* the browser's figures again for 10 s with the 3D view unloaded (the 3D view renders in a
  process of its own, on its own origin: server/viewer/origin.py; its WebGL still shares the
  CPU without a GPU).

Without a GPU the 3D view renders on the CPU (SwiftShader) on the same cores as the loop
and the server: these figures are a worst case for a clinic's machine. The report gives the
load average before and after (``load_average``) and every fault the session latched but
its E-STOPs (``session.faults``): figures from a loaded machine say so.

The bench's waits on the page poll it on a timer (``POLL_MS``), never on its animation frames
(Playwright's default), and its clicks are real mouse clicks without Playwright's wait for
the button to be "stable" over two frames (``force``): on a loaded machine the page's frames
wait behind the 3D view's software WebGL, and a click then waited over 30 s before it was
sent (a press's figures start at the click event's own time stamp either way). A wait that
times out says what the page showed.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from exocore.lifecycle import Fault
from server.bench.api import PASSWORD, _pct, _wait_end, admin_token
from server.bench.server_process import ServerProcess

CHROMIUM = "/usr/bin/chromium"
#: The browser's switches, for this benchmark and the browser tests (tests/support/browser.py)
#: alike. Playwright adds the anti-throttling switches itself; named here too, since the live
#: test and this benchmark rely on them (a throttled page's timers would starve the
#: heartbeat; its heartbeat runs on a worker, web/heartbeat-worker.js).
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader",
                 "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
                 "--disable-backgrounding-occluded-windows",
                 # Without a GPU, 2D canvas (the charts) and page tiles raster faster on the
                 # CPU than through SwiftShader, which is left to WebGL (the 3D view).
                 "--disable-accelerated-2d-canvas", "--disable-gpu-rasterization",
                 # And the page's frames are composited on the CPU, as Chromium does by itself
                 # on a machine without a GPU (SwiftShader then draws WebGL only): composited
                 # through SwiftShader, every frame of the console page waited behind the 3D
                 # view's WebGL in the GPU process (frames up to 27 s apart under load).
                 "--disable-gpu-compositing",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
EXTRA_VIEWERS = 2
#: E-STOP presses on the live page (each acknowledged and started again from the page).
ESTOP_TRIALS = 10
#: [s] for a press's confirmation, and for an acknowledged session to run again (a loaded
#: machine's page took over 30 s to take a click).
ESTOP_TIMEOUT = 60.0
#: [s] the last window: the same page with its 3D view unloaded.
NO_3D_WINDOW = 10.0
#: The fault an E-STOP latches, as the session's events name it.
ESTOP_FAULT = Fault.ESTOP_COMMAND.name.lower()
#: Faults the loop latches by itself during the presses (each acknowledged and started again)
#: before the presses give up: a machine that faults this often gives no E-STOP figures.
MAX_FAULTS = 5
#: Sessions the bench starts in all, each one replacing one that ended by itself (a stall).
MAX_SESSIONS = 3
#: [s] for the page to show that a press of Acknowledge or Start took effect, before the
#: button is pressed again (the loop refused it).
PRESS_SETTLE_S = 3.0
#: [ms] how often a wait looks at the page: a timer, not the page's frames (see above).
POLL_MS = 100
#: [s] for the page's first chart paints and its 3D view's canvas (a fresh page, three.js and
#: a software WebGL context on a loaded machine).
PAGE_TIMEOUT = 120.0
#: [s] between looks, while the page's first paints are awaited, at whether its session
#: has ended by itself (then they never come).
PAGE_SLICE_S = 5.0
#: What the page shows, for a wait that timed out and a fault's reason.
PAGE_SHOWS = """() => ({state: document.querySelector('#state')?.textContent ?? null,
    estop: document.querySelector('#estop')?.textContent ?? null,
    alarm: document.querySelector('#latest-alarm')?.textContent ?? null,
    command_error: document.querySelector('#command-error')?.textContent || null,
    withheld: Object.fromEntries([...document.querySelectorAll('.controls button:disabled')]
        .map((b) => [b.id, b.title])),
    paints: window.exoStats ? window.exoStats.paints : null,
    samples: window.exoStats ? window.exoStats.samples : null})"""
STATE = "document.querySelector('#state')?.textContent"


class SessionsEndedError(RuntimeError):
    """Every session the bench may start (MAX_SESSIONS) ended by itself."""


class PageWaitError(RuntimeError):
    """The page did not come to show what the bench waited for (the message says what it
    showed instead)."""


def _lateness(late_us: np.ndarray) -> dict[str, float]:
    return {"p50": _pct(late_us, 50), "p99": _pct(late_us, 99), "p99_9": _pct(late_us, 99.9),
            "max": float(late_us.max(initial=0.0)), "periods": int(late_us.size),
            "over_1ms": int(np.sum(late_us > 1000.0))}


def _watch(port: int, token: str, sid: int, until: threading.Event, counts: list[int],
           k: int) -> None:
    from websockets.sync.client import connect

    url = f"ws://127.0.0.1:{port}/api/v1/sessions/{sid}/live"
    with connect(url, additional_headers={"Authorization": f"Bearer {token}"},
                 max_size=None, proxy=None) as ws:
        while not until.is_set():
            try:
                msg = json.loads(ws.recv(timeout=1.0))
            except TimeoutError:
                continue
            if msg.get("type") == "samples":
                counts[k] += 1
            elif msg.get("type") == "end":
                return


def _page_shows(page: Any) -> dict[str, Any]:
    return dict(page.evaluate(PAGE_SHOWS))


def wait_page(page: Any, predicate: str, timeout_s: float, what: str) -> None:
    """Wait until ``predicate`` holds in the page, polled on a timer; :class:`PageWaitError`
    naming ``what`` and what the page shows when it does not within ``timeout_s``."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeoutError

    try:
        page.wait_for_function(predicate, polling=POLL_MS, timeout=timeout_s * 1e3)
    except PlaywrightTimeoutError:
        raise PageWaitError(f"{what}: not within {timeout_s:.0f} s; the page shows "
                            f"{json.dumps(_page_shows(page))}") from None


def _press_until(page: Any, button: str, done: str, what: str) -> None:
    """Press the page's ``button`` until ``done`` holds, as a therapist would: the loop may
    refuse a press the page offered (Start while the released leg still moves: the page
    says why), so the button is pressed again once offered, for ESTOP_TIMEOUT at most."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeoutError

    offered = f"() => !document.querySelector('{button}').disabled || ({done})()"
    deadline = time.monotonic() + ESTOP_TIMEOUT
    presses = 0
    while True:
        wait_page(page, offered, max(deadline - time.monotonic(), 1.0), f"{button} offered")
        if page.evaluate(done):
            return
        try:
            # Offered a moment ago, it may be withdrawn again (the loop's newest refusal):
            # pressed then, it does nothing, and it is pressed again once offered again.
            page.click(button, force=True, timeout=max(deadline - time.monotonic(), 1.0) * 1e3)
            presses += 1
            wait_page(page, done, PRESS_SETTLE_S, what)
            return
        except (PageWaitError, PlaywrightTimeoutError):
            if time.monotonic() > deadline:
                raise PageWaitError(f"{what}: not within {ESTOP_TIMEOUT:.0f} s ({button} "
                                    f"pressed {presses} times); the page shows "
                                    f"{json.dumps(_page_shows(page))}") from None


def _start_again(page: Any) -> None:
    """Acknowledge the stop or fault (offered once the leg is released) and start the
    session again, with the page's own buttons."""
    _press_until(page, "#acknowledge", f"() => {STATE} === 'idle'", "idle once acknowledged")
    _press_until(page, "#start", f"() => {STATE} !== 'idle'", "the session started again")


def _press(page: Any) -> tuple[float, float, float | None, float | None] | str:
    """One press of E-STOP on the running session: press → the frame showing it sent,
    press → the frame showing the confirmation, press → the heartbeat worker's first answer
    saying the loop has stopped, press → the page's thread having that answer [ms] (the last
    two None when the live socket's state came first), as the page measures them from the
    click event's timestamp (``window.exoStats``, web/screens/live.js); or, when the loop
    latched a fault by itself before the press took effect, what the page says of it."""
    wait_page(page, f"() => ['running', 'faulted'].includes({STATE})", ESTOP_TIMEOUT,
              "the session running")
    if page.evaluate(f"() => {STATE}") == "faulted":
        return str(_page_shows(page)["alarm"])
    before = page.evaluate("() => window.exoStats.estopPressedAt")
    page.click("#estop", force=True)
    # This press's figures: the page stamps each press (the click event's own time).
    pressed = f"window.exoStats.estopPressedAt !== {json.dumps(before)}"
    wait_page(page, f"() => ({pressed} && window.exoStats.estopConfirmedFrameMs !== null) "
                    f"|| {STATE} === 'faulted'", ESTOP_TIMEOUT, "the E-STOP confirmed")
    sent, confirmed, answered, seen = page.evaluate(
        "() => [window.exoStats.estopSentFrameMs, window.exoStats.estopConfirmedFrameMs, "
        "window.exoStats.estopAnsweredMs, window.exoStats.estopAnswerSeenMs]")
    if sent is None or confirmed is None:
        return str(_page_shows(page)["alarm"])
    return (float(sent), float(confirmed), None if answered is None else float(answered),
            None if seen is None else float(seen))


def _figures(ms: list[float]) -> dict[str, float]:
    values = np.asarray(ms, dtype=float)
    return {"p50": _pct(values, 50), "p99": _pct(values, 99),
            "max": float(values.max(initial=0.0))}


def _replaced(page: Any, sessions: BenchSessions, url: str, faults: list[str]) -> bool:
    """If the session has ended by itself, open the page on the one replacing it (True)."""
    if not sessions.replace_if_ended():
        return False
    ended = sessions.ended_by_themselves[-1]
    faults.append(f"session {ended['id']} ended {ended['status']} ({ended['fault']}): "
                  f"session {sessions.sid} replaced it")
    open_running_page(page, sessions, url)
    return True


def estop_trials(page: Any, trials: int, sessions: BenchSessions, url: str) -> dict[str, Any]:
    """Press the live page's E-STOP ``trials`` times, the 3D view loaded (:func:`_press`);
    each stop is acknowledged and the session started again from the page's own buttons. A
    fault the loop latched by itself is listed (``faults_between_presses``) and recovered
    from the same way, MAX_FAULTS at most; a session that a fault ended (a stall) is
    replaced by a new one (``sessions``), whose live page the page then opens. A press that
    cannot finish ends the presses (``failures``)."""
    sent: list[float] = []
    confirmed: list[float] = []
    answered: list[float] = []
    answer_seen: list[float] = []
    faults: list[str] = []
    failures: list[str] = []
    while len(sent) < trials and len(faults) <= MAX_FAULTS:
        try:
            got = _press(page)
            if isinstance(got, str):
                faults.append(got)
            else:
                sent.append(got[0])
                confirmed.append(got[1])
                if got[2] is not None and got[3] is not None:
                    answered.append(got[2])
                    answer_seen.append(got[3])
            if not _replaced(page, sessions, url, faults):
                _start_again(page)
        except SessionsEndedError as exc:
            failures.append(f"{type(exc).__name__}: {exc}")
            break
        except Exception as exc:  # a press that cannot finish is reported, not fatal
            problem: Exception = exc
            try:
                if _replaced(page, sessions, url, faults):
                    continue  # the session ended meanwhile: the page now has its successor
            except Exception as also:  # replacing it failed too (SessionsEndedError)
                problem = also
            failures.append(f"{type(problem).__name__}: {str(problem).splitlines()[0][:1200]}")
            break
    return {"trials": len(sent), "press_to_sent_frame_ms": _figures(sent),
            "press_to_confirmed_frame_ms": _figures(confirmed),
            # where the confirmation's time goes: the server and the loop (the worker's
            # answer), the page's thread (the answer handed over), then the frame
            "press_to_loop_answer_ms": _figures(answered),
            "press_to_answer_on_page_ms": _figures(answer_seen),
            "faults_between_presses": faults, "failures": failures}


def bench_live(quiet: float = 10.0, watched: float = 20.0) -> dict[str, Any]:
    """Run the measurement (about quiet + watched + 40 s); figures as the module says."""
    if shutil.which(CHROMIUM) is None:
        raise RuntimeError(f"{CHROMIUM} not found: apt-get install -y chromium")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as err:  # pragma: no cover - the test extra installs it
        raise RuntimeError("bench live needs Playwright: pip install -e '.[test]'") from err
    with tempfile.TemporaryDirectory(prefix="exo-bench-live-") as tmp:
        data = Path(tmp) / "data"
        load_before = os.getloadavg()
        server = ServerProcess(data, data / "server.log")
        try:
            report = _run(server, quiet, watched, sync_playwright)
        finally:
            server.stop()
    # The 1, 5 and 15 min load averages: the machine's own before, and with the bench's
    # processes (browser, server, loop) in them after.
    report["load_average"] = {"before": list(load_before), "after": list(os.getloadavg())}
    return report


def _faults(api: httpx.Client, sid: int) -> list[dict[str, Any]]:
    """Every fault the session latched but its E-STOPs (its events): session time [s] and
    the fault."""
    events = api.get(f"/api/v1/sessions/{sid}/events").raise_for_status().json()
    return [{"t": e["t"], "fault": e["detail"].get("fault")} for e in events
            if e["kind"] == "fault" and e["detail"].get("fault") != ESTOP_FAULT]


def live_session(api: httpx.Client, patient_id: int, duration_s: float) -> int:
    """A real-time bilateral gait session of ``duration_s`` for the patient, started (the
    session's id)."""
    s = api.post("/api/v1/sessions", json={"patient_id": patient_id, "routine": "gait",
                                           "legs": "both", "pace": "realtime",
                                           "duration_s": duration_s}).raise_for_status().json()
    return int(s["id"])


def log_in(page: Any, url: str) -> None:
    """Log the page in as the bench's administrator (once: a second login is a new login
    session, whose CSRF token the page already loaded does not have)."""
    page.goto(url + "/")
    page.wait_for_selector("#login-title, #setup-title, h1")
    login = page.evaluate("""async ([u, pw]) => {
        const r = await fetch('/api/v1/auth/login', {method: 'POST',
            headers: {'Content-Type': 'application/json'},
            body: JSON.stringify({username: u, password: pw})});
        const j = await r.json(); sessionStorage.setItem('exo_csrf', j.csrf_token);
        return r.status; }""", ["bench", PASSWORD])
    if login != 200:
        raise RuntimeError(f"the browser could not log in (HTTP {login})")


def open_live_page(page: Any, url: str, sid: int,
                   ended: Callable[[], bool] | None = None) -> bool:
    """Open session ``sid``'s live page on the logged-in page (:func:`log_in`); True once
    its charts have painted and its 3D view shows its canvas, False if ``ended()`` says the
    session ended by itself first (its page then paints nothing)."""
    # The paints so far: the page's statistics outlive a move to another session's page.
    before = page.evaluate("() => window.exoStats ? window.exoStats.paints : 0")
    page.goto(url + f"/#/sessions/{sid}/live")
    painted = f"() => window.exoStats && window.exoStats.paints > {before + 3}"
    deadline = time.monotonic() + PAGE_TIMEOUT
    while True:
        try:
            wait_page(page, painted, min(PAGE_SLICE_S, max(deadline - time.monotonic(), 1.0)),
                      "the live page's first chart paints")
            break
        except PageWaitError:
            if ended is not None and ended():
                return False
            if time.monotonic() >= deadline:
                raise PageWaitError(f"the live page's first chart paints: not within "
                                    f"{PAGE_TIMEOUT:.0f} s (from {before} paints); the page "
                                    f"shows {json.dumps(_page_shows(page))}") from None
    page.frame_locator("#view3d").locator("canvas").first.wait_for(
        state="visible", timeout=PAGE_TIMEOUT * 1e3)
    return True


def open_running_page(page: Any, sessions: BenchSessions, url: str) -> None:
    """Open the live page of the bench's session; one that ends by itself meanwhile (a
    stall) is replaced (:meth:`BenchSessions.replace_if_ended`) and the page opens on the
    new one."""
    while not open_live_page(page, url, sessions.sid, sessions.has_ended):
        sessions.replace_if_ended()


class BenchSessions:
    """The bench's real-time session, one at a time, and its replacements: a loop that
    stalls is ended by its watchdog (the session ends ``faulted``, ``stall``), and a page of
    an ended session paints nothing, so the bench starts a new session in its place
    (MAX_SESSIONS in all) and reports the one that ended (``ended_by_themselves``)."""

    def __init__(self, api: httpx.Client, duration_s: float) -> None:
        self.api = api
        self.duration_s = duration_s
        self.patient_id = int(api.post("/api/v1/patients", json={
            "code": "BENCH-LIVE", "height_m": 1.72, "mass_kg": 70.0, "affected_side": "both"}
                                       ).raise_for_status().json()["id"])
        self.ids = [live_session(api, self.patient_id, duration_s)]
        self.ended_by_themselves: list[dict[str, Any]] = []

    @property
    def sid(self) -> int:
        """The session the bench runs now."""
        return self.ids[-1]

    def row(self, sid: int) -> dict[str, Any]:
        return dict(self.api.get(f"/api/v1/sessions/{sid}").raise_for_status().json())

    def has_ended(self) -> bool:
        """Whether the present session's loop has ended."""
        return self.row(self.sid)["ended_at"] is not None

    def replace_if_ended(self) -> bool:
        """Start a new session if the present one's loop has ended by itself (True then)."""
        row = self.row(self.sid)
        if row["ended_at"] is None:
            return False
        self.ended_by_themselves.append({"id": self.sid, "status": row["status"],
                                         "fault": row["fault"],
                                         "faults": _faults(self.api, self.sid)})
        if len(self.ids) >= MAX_SESSIONS:
            raise SessionsEndedError(f"{len(self.ids)} sessions ended by themselves (the machine "
                               f"cannot keep the loop's time): {self.ended_by_themselves}")
        self.ids.append(live_session(self.api, self.patient_id, self.duration_s))
        return True


def _run(server: ServerProcess, quiet: float, watched: float, sync_playwright: Any
         ) -> dict[str, Any]:
    token = admin_token(server)
    api = httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {token}"},
                       timeout=30.0)
    sessions = BenchSessions(api, quiet + watched + 240.0)
    with script_heartbeat(server.url, token, lambda: sessions.sid):
        return _windows(server, token, sessions, quiet, watched, sync_playwright)


@contextlib.contextmanager
def script_heartbeat(url: str, token: str, sid: Callable[[], int]) -> Iterator[None]:
    """A script's heartbeat of session ``sid()`` (POST every 0.2 s, on a thread) while the
    block runs: the session runs before a page beats, and while one does too."""
    done = threading.Event()

    def beat() -> None:
        with httpx.Client(base_url=url, timeout=5.0,
                          headers={"Authorization": f"Bearer {token}"}) as c:
            while not done.is_set():
                with contextlib.suppress(httpx.HTTPError):
                    c.post(f"/api/v1/sessions/{sid()}/heartbeat")
                done.wait(0.2)

    beater = threading.Thread(target=beat, daemon=True)
    beater.start()
    try:
        yield
    finally:
        done.set()
        beater.join(10.0)


def _windows(server: ServerProcess, token: str, sessions: BenchSessions, quiet: float,
             watched: float, sync_playwright: Any) -> dict[str, Any]:
    api = sessions.api
    quiet_from = time.monotonic()
    time.sleep(quiet)
    quiet_to = time.monotonic()
    sessions.replace_if_ended()  # the page of an ended session would paint nothing
    offset = time.time() - time.perf_counter()  # the loop's clock (perf_counter) → wall
    viewers_done = threading.Event()
    counts = [0] * EXTRA_VIEWERS
    page_stats: dict[str, Any] = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_context(viewport={"width": 1280, "height": 800}).new_page()
        log_in(page, server.url)
        open_running_page(page, sessions, server.url)
        sid = sessions.sid  # the session watched
        threads = [threading.Thread(target=_watch, args=(server.port, token, sid,
                                                        viewers_done, counts, k),
                                    daemon=True) for k in range(EXTRA_VIEWERS)]
        for th in threads:
            th.start()
        time.sleep(2.0)  # all connected and painting
        view = f"live-{sid}"

        def view_stats() -> dict[str, Any]:
            return dict(api.get(f"/viewer/{view}/stats").raise_for_status().json())

        def page_now() -> dict[str, Any]:
            return dict(page.evaluate("""() => ({paints: window.exoStats.paints,
                samplePaint: window.exoStats.samplePaint.slice(),
                heartbeat: window.exoStats.heartbeat || null,
                state: document.querySelector('#state')?.textContent})"""))

        counts0 = list(counts)
        v0, pg0 = view_stats(), page_now()
        watched_from = time.monotonic()
        time.sleep(watched)
        watched_to = time.monotonic()
        v1, pg1 = view_stats(), page_now()
        counts1 = list(counts)
        estops = estop_trials(page, ESTOP_TRIALS, sessions, server.url)
        # The same page with its 3D view unloaded: how much of the figures above is the
        # software-rendered WebGL sharing the machine's CPUs.
        page.evaluate("() => { document.querySelector('#view3d').src = 'about:blank'; }")
        time.sleep(2.0)
        pg2 = page_now()
        no3d_from = time.monotonic()
        time.sleep(NO_3D_WINDOW)
        no3d_span = time.monotonic() - no3d_from
        pg3 = page_now()
        viewers_done.set()
        page_stats = {"state_at_end": pg1["state"], "heartbeat": pg1["heartbeat"]}
        browser.close()
    for th in threads:
        th.join(5.0)
    span = watched_to - watched_from

    def latencies(before: dict[str, Any], after: dict[str, Any]) -> np.ndarray:
        first = before["samplePaint"][-1][1] if before["samplePaint"] else 0.0
        return np.asarray([painted - (wall + offset) * 1e3
                           for wall, painted in after["samplePaint"] if painted > first])

    latency_ms = latencies(pg0, pg1)
    latency_no3d = latencies(pg2, pg3)
    for _ in range(3):
        api.post(f"/api/v1/sessions/{sessions.sid}/stop")
        if _wait_end(api, sessions.sid, timeout=30.0)["ended_at"] is not None:
            break
    wall, late = _lateness_of(api, sessions.ids)
    # Windows from 1 s after each began (the browser's first paints are its start-up).
    without = late[(wall >= quiet_from + 1.0) & (wall < quiet_to)]
    with_viewers = late[(wall >= watched_from) & (wall <= watched_to)]
    final = sessions.row(sessions.sid)
    faults = _faults(api, sessions.sid)
    api.close()
    return {
        "session": {"id": sessions.sid, "routine": "gait", "legs": "both", "rate_hz": 1000,
                    "status": final["status"], "fault": final["fault"], "faults": faults,
                    "watched_id": sid,
                    "ended_by_themselves": sessions.ended_by_themselves},
        "windows_s": {"without_viewers": quiet_to - quiet_from, "with_viewers": span},
        "browser": {
            "chart_paints_per_s": (pg1["paints"] - pg0["paints"]) / span,
            "sample_to_paint_ms": {"p50": _pct(latency_ms, 50), "p99": _pct(latency_ms, 99),
                                   "max": float(latency_ms.max(initial=0.0)),
                                   "paints": int(latency_ms.size)},
            "heartbeat_worst_gap_ms": (page_stats["heartbeat"] or {}).get("worstGapMs"),
            "state_at_end": page_stats["state_at_end"],
        },
        "browser_3d_view_unloaded": {
            "window_s": no3d_span,
            "chart_paints_per_s": (pg3["paints"] - pg2["paints"]) / no3d_span,
            "sample_to_paint_ms": {"p50": _pct(latency_no3d, 50),
                                   "p99": _pct(latency_no3d, 99),
                                   "max": float(latency_no3d.max(initial=0.0)),
                                   "paints": int(latency_no3d.size)},
        },
        "estop": estops,
        "view3d": {"pose_updates_per_s": (v1["pose_updates"] - v0["pose_updates"]) / span,
                   "clients": v1["clients"]},
        "extra_viewers": {"count": EXTRA_VIEWERS,
                          "sample_messages_per_s": [
                              (b - a) / span for a, b in zip(counts0, counts1, strict=True)]},
        "loop_lateness_us_without_viewers": _lateness(without),
        "loop_lateness_us_with_viewers": _lateness(with_viewers),
    }


def _lateness_of(api: httpx.Client, sids: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The first leg's recorded loop times and lateness [µs] of the sessions, one after the
    other (a session that ended by itself, then the one that replaced it)."""
    walls, lates = [], []
    for sid in sids:
        got = api.get(f"/api/v1/sessions/{sid}/samples", params={"channels": "wall,lateness"}
                      ).raise_for_status().json()["legs"]
        leg = next(iter(got.values()))
        walls.append(np.asarray(leg["wall"], dtype=float))
        lates.append(np.asarray(leg["lateness"], dtype=float) * 1e6)
    return np.concatenate(walls), np.concatenate(lates)


__all__ = ["BenchSessions", "PageWaitError", "SessionsEndedError", "bench_live", "estop_trials",
           "live_session", "log_in", "open_live_page", "open_running_page", "script_heartbeat",
           "wait_page"]
