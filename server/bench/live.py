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
  confirmation (p50 / p99 / max [ms]), each stop acknowledged and started again from the page;
* the loop's lateness (p50, p99, p99.9, max [µs]) and periods over 1 ms late in the
  watched window beside the window of the same session without viewers;
* the browser's figures again for 10 s with the 3D view unloaded (the 3D view renders in a
  process of its own, on its own origin: server/viewer/origin.py; its WebGL still shares the
  CPU without a GPU).

Without a GPU the 3D view renders on the CPU (SwiftShader) on the same cores as the loop
and the server: these figures are a worst case for a clinic's machine.
"""

from __future__ import annotations

import contextlib
import json
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from server.bench.api import _pct, _wait_end, admin_token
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
#: [s] for a press's confirmation, and for an acknowledged session to run again.
ESTOP_TIMEOUT = 30.0
#: [s] the last window: the same page with its 3D view unloaded.
NO_3D_WINDOW = 10.0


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


def _estop_trials(page: Any, trials: int) -> dict[str, Any]:
    """Press the live page's E-STOP ``trials`` times, the 3D view loaded: press → the first
    painted frame showing "E-STOP sent", and press → the first painted frame showing the
    server's confirmation ("Stopped — …"), as the page measures them from the click event's
    timestamp (``window.exoStats``, web/screens/live.js); each stop is then acknowledged and
    the session started again from the page's own buttons, as a therapist would."""
    sent: list[float] = []
    confirmed: list[float] = []
    failures: list[str] = []
    running = "() => document.querySelector('#state')?.textContent === 'running'"
    for _ in range(trials):
        try:
            page.wait_for_function(running, timeout=ESTOP_TIMEOUT * 1e3)
            page.click("#estop")
            page.wait_for_function("() => window.exoStats.estopConfirmedFrameMs !== null",
                                   timeout=ESTOP_TIMEOUT * 1e3)
            got = page.evaluate("() => [window.exoStats.estopSentFrameMs, "
                                "window.exoStats.estopConfirmedFrameMs]")
            sent.append(float(got[0]))
            confirmed.append(float(got[1]))
            # The stop holds the leg, then releases; Acknowledge is offered once it has.
            page.wait_for_selector("#acknowledge:not([disabled])", timeout=ESTOP_TIMEOUT * 1e3)
            page.click("#acknowledge")
            page.wait_for_selector("#start:not([disabled])", timeout=ESTOP_TIMEOUT * 1e3)
            page.click("#start")
        except Exception as exc:  # a trial that cannot finish is reported, not fatal
            failures.append(f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}")
            break
    sent_ms, confirmed_ms = np.asarray(sent), np.asarray(confirmed)
    return {"trials": len(sent),
            "press_to_sent_frame_ms": {"p50": _pct(sent_ms, 50), "p99": _pct(sent_ms, 99),
                                       "max": float(sent_ms.max(initial=0.0))},
            "press_to_confirmed_frame_ms": {"p50": _pct(confirmed_ms, 50),
                                            "p99": _pct(confirmed_ms, 99),
                                            "max": float(confirmed_ms.max(initial=0.0))},
            "failures": failures}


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
        server = ServerProcess(data, data / "server.log")
        try:
            return _run(server, quiet, watched, sync_playwright)
        finally:
            server.stop()


def _run(server: ServerProcess, quiet: float, watched: float, sync_playwright: Any
         ) -> dict[str, Any]:
    token = admin_token(server)
    api = httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {token}"},
                       timeout=30.0)
    pid = api.post("/api/v1/patients", json={"code": "BENCH-LIVE", "height_m": 1.72,
                                             "mass_kg": 70.0, "affected_side": "both"}
                   ).raise_for_status().json()["id"]
    s = api.post("/api/v1/sessions", json={"patient_id": pid, "routine": "gait",
                                           "legs": "both", "pace": "realtime",
                                           "duration_s": quiet + watched + 240.0}
                 ).raise_for_status().json()
    sid = int(s["id"])
    stop_beat = threading.Event()

    def beat() -> None:  # the bench's own heartbeat, through both windows
        with httpx.Client(base_url=server.url, timeout=5.0,
                          headers={"Authorization": f"Bearer {token}"}) as c:
            while not stop_beat.is_set():
                with contextlib.suppress(httpx.HTTPError):
                    c.post(f"/api/v1/sessions/{sid}/heartbeat")
                stop_beat.wait(0.2)

    beater = threading.Thread(target=beat, daemon=True)
    beater.start()
    quiet_from = time.monotonic()
    time.sleep(quiet)
    quiet_to = time.monotonic()
    offset = time.time() - time.perf_counter()  # the loop's clock (perf_counter) → wall
    viewers_done = threading.Event()
    counts = [0] * EXTRA_VIEWERS
    page_stats: dict[str, Any] = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_context(viewport={"width": 1280, "height": 800}).new_page()
        page.goto(server.url + "/")
        page.wait_for_selector("#login-title, #setup-title, h1")
        login = page.evaluate("""async ([u, pw]) => {
            const r = await fetch('/api/v1/auth/login', {method: 'POST',
                headers: {'Content-Type': 'application/json'},
                body: JSON.stringify({username: u, password: pw})});
            const j = await r.json(); sessionStorage.setItem('exo_csrf', j.csrf_token);
            return r.status; }""", ["bench", "bench-password-1"])
        if login != 200:
            raise RuntimeError(f"the browser could not log in (HTTP {login})")
        page.goto(server.url + f"/#/sessions/{sid}/live")
        page.wait_for_function("() => window.exoStats && window.exoStats.paints > 3",
                               timeout=120_000)
        page.frame_locator("#view3d").locator("canvas").first.wait_for(state="visible",
                                                                       timeout=120_000)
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
        estops = _estop_trials(page, ESTOP_TRIALS)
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
        api.post(f"/api/v1/sessions/{sid}/stop")
        if _wait_end(api, sid, timeout=30.0)["ended_at"] is not None:
            break
    stop_beat.set()
    got = api.get(f"/api/v1/sessions/{sid}/samples",
                  params={"channels": "wall,lateness,state"}).raise_for_status().json()["legs"]
    leg = next(iter(got.values()))
    wall, late = np.asarray(leg["wall"]), np.asarray(leg["lateness"]) * 1e6
    # Windows from 1 s after each began (the browser's first paints are its start-up).
    without = late[(wall >= quiet_from + 1.0) & (wall < quiet_to)]
    with_viewers = late[(wall >= watched_from) & (wall <= watched_to)]
    final = api.get(f"/api/v1/sessions/{sid}").raise_for_status().json()
    api.close()
    return {
        "session": {"id": sid, "routine": "gait", "legs": "both", "rate_hz": 1000,
                    "status": final["status"], "fault": final["fault"]},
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


__all__ = ["bench_live"]
