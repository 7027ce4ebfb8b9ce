"""The live page's 3D view in headless Chromium: it draws every time — a one-leg ACL session,
a bilateral gait session, the same session in a second tab, and a view whose first socket
failed —, viser's own panels and notifications never show in it, and after an E-STOP its
ghost is what the loop holds.

How "draws" is told: a screenshot of the view's frame on the page (a clip of the iframe
element's box) has the legs in it — patches of colour many pixels across (the measured
links blue and orange, the ghost green), which nothing else in the view has: the floor grid
is grey, the background white, and what viser draws without a scene (its world axes, thin
lines, and its orientation gizmo in a corner left out) is not counted.

The ghost is read back from the scene (``GET /viewer/{view}/pose``: each drawn joint's
angle from its frame's orientation, the orientation viser sends its clients) and compared
with the server's own recording of the loop (``GET /sessions/{id}/samples``) at the session
time of the sample drawn.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
import warnings
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
from playwright.sync_api import Browser, Frame, Page
from playwright.sync_api import TimeoutError as PlaywrightTimeout
from starlette.requests import HTTPConnection

from exocore.session import SessionConfig
from server.viewer.page import VIEW_MAX_FPS
from server.viewer.proxy import ViewerRegistry
from server.viewer.scene import SessionScene
from server.viewer.urdf import session_urdfs
from tests.support.browser import SCREENSHOTS, pixels
from tests.support.console import (
    ADMIN,
    LIVE_SESSION_S,
    RETRY_PAUSE_S,
    START_ATTEMPTS,
    STARTED,
    Served,
    api,
    browser_at_priority,
    end_session,
    end_started,
    machine_cannot_keep_time,
    shot,
    timing_fault,
    wait_state,
)
from tests.support.viewer import serve_viewer

#: The loop's ``stop_phase`` per sample (exocore.runtime.stop_sequence).
STOP_NONE, STOP_HOLD, STOP_RELEASE, STOP_OFF, STOP_CUT = 0, 1, 2, 3, 4
#: A pixel "has colour" when its channels differ by more than this (grey and white: ~0).
CHROMA = 60
#: [px] a coloured pixel counts as part of a leg when the pixels this far from it (up,
#: down, left, right) have colour too: a link is a cylinder many pixels wide, viser's world
#: axes (shown before a scene arrives) are lines a pixel or two wide.
LEG_CORE_PX = 2
#: [px] viser's orientation gizmo sits in the view's bottom-left corner, this big.
GIZMO_PX = 90
#: Leg pixels for the view to count as drawing the legs (a link seen from the default
#: camera is hundreds; a view without the scene has none).
DRAWN_PX = 150
#: [s] how long a view may take to draw (the machine renders WebGL on its CPU, beside a
#: 1 kHz loop; a view that draws nothing for this long is stuck, not slow).
DRAW_WITHIN_S = 180.0
#: [ms] one screenshot of a live page may take this long (software WebGL beside it).
SHOT_TIMEOUT_MS = 90_000
#: What viser shows of its own, none of which may be visible in the view.
VISER_TEXTS = ("exoconsole", "Inactive", "Dev Settings", "Reset View",
               "Software WebGL rendering detected")


def leg_pixels(image: np.ndarray) -> int:
    """Pixels of the legs: coloured (not the grey floor or the white sky), amid coloured
    pixels, outside viser's orientation gizmo."""
    coloured = image.max(axis=2) - image.min(axis=2) > CHROMA
    coloured[-GIZMO_PX:, :GIZMO_PX] = False
    core = coloured.copy()
    for d in range(1, LEG_CORE_PX + 1):
        for axis in (0, 1):
            core &= np.roll(coloured, d, axis=axis) & np.roll(coloured, -d, axis=axis)
    return int(core.sum())


def wait_legs_drawn(take: Any, what: str, timeout: float = DRAW_WITHIN_S) -> np.ndarray:
    """A picture (``take()``: PNG bytes) with the legs in it, within ``timeout``."""
    deadline = time.monotonic() + timeout
    img = np.zeros((1, 1, 3), dtype=np.int16)
    while time.monotonic() < deadline:
        try:
            img = pixels(take())
        except PlaywrightTimeout:
            continue  # a screenshot of a page beside software WebGL, on a loaded machine
        if leg_pixels(img) >= DRAWN_PX:
            break
        time.sleep(0.5)
    assert leg_pixels(img) >= DRAWN_PX, (
        f"{what}: the 3D view draws no leg in {timeout:g} s ({leg_pixels(img)} leg pixels)")
    print(f"{what}: {leg_pixels(img)} leg pixels")
    return img


def viser_shows_nothing_of_its_own(frame: Frame) -> None:
    """viser's panels and notifications are in the frame's page (so hiding them is what is
    tested, not their absence) and none of them, nor their texts, is visible."""
    frame.locator(".mantine-Paper-root").first.wait_for(state="attached",
                                                        timeout=DRAW_WITHIN_S * 1000)
    for selector in (".mantine-Paper-root", ".mantine-Notifications-root",
                     ".mantine-Notification-root"):
        shown = frame.locator(selector).evaluate_all(
            "(els) => els.filter((e) => e.checkVisibility()).length")
        assert shown == 0, f"{shown} of viser's {selector} visible in the 3D view"
    for text in VISER_TEXTS:
        assert not frame.get_by_text(text).first.is_visible(), f"{text!r} visible"


# --- A view whose first socket failed (viser's page and the proxy, on their own) ----------


class RefuseFirstSocket:
    """The viewer's access check: every page load passes; the first socket is refused
    (as a handshake that failed or timed out would leave it), the later ones pass."""

    def __init__(self) -> None:
        self.sockets = 0

    async def __call__(self, conn: HTTPConnection, view_id: str) -> bool:
        if conn.scope["type"] != "websocket":
            return True
        self.sockets += 1
        return self.sockets > 1


@pytest.fixture(scope="module")
def lone_view() -> Iterator[tuple[str, RefuseFirstSocket]]:
    scene = SessionScene(session_urdfs(SessionConfig(routine="gait", controller="antsmc",
                                                     legs="both")))
    registry = ViewerRegistry()
    registry.add("live-5", scene)
    access = RefuseFirstSocket()
    with serve_viewer(registry, access) as viewer:
        yield viewer.url, access
    registry.close_all()


def test_a_view_whose_first_socket_failed_connects_and_draws_without_focus(
        browser: Browser, lone_view: tuple[str, RefuseFirstSocket]) -> None:
    """In a page that keeps the focus (as the console does, for its Esc key), a view whose
    first socket was refused tries again and draws: viser by itself retries only while its
    own frame has the focus, and stayed blank ("Inactive") for good."""
    url, access = lone_view
    context = browser.new_context(viewport={"width": 900, "height": 700})
    try:
        page = context.new_page()
        page.set_content(f'<button id="b">focus</button>'
                         f'<iframe id="view3d" src="{url}/viewer/live-5/" '
                         f'style="width:800px;height:560px;border:0"></iframe>')
        page.focus("#b")
        page.wait_for_function("() => document.hasFocus()", timeout=10_000)
        frame = page.frame_locator("#view3d")
        frame.locator("canvas").first.wait_for(state="attached",
                                               timeout=DRAW_WITHIN_S * 1000)
        view = next(f for f in page.frames if "/viewer/live-5/" in f.url)
        # the frame has no focus: viser's own test says so (the page's answer is ours)
        assert view.evaluate("() => Document.prototype.hasFocus.call(document)") is False
        box = page.locator("#view3d").bounding_box()
        assert box is not None
        wait_legs_drawn(lambda: page.screenshot(clip=box), "after a refused first socket")
        assert access.sockets >= 2
        viser_shows_nothing_of_its_own(view)
        page.screenshot(path=str(SCREENSHOTS / "view3d-after-a-refused-socket.png"))
    finally:
        context.close()


# --- The console's live page -------------------------------------------------------------


@pytest.fixture(autouse=True)
def each_session_ended(request: pytest.FixtureRequest) -> Iterator[None]:
    yield
    if "page" in request.fixturenames:
        end_started(request.getfixturevalue("page"))


def test_a_patient_to_treat(served: Served, page: Page) -> None:
    page.goto(served.base + "/")
    page.wait_for_selector("#setup-title, #login-title")
    body = {"token": served.setup_token, "clinic": "Clinic V", "username": ADMIN[0],
            "password": ADMIN[1]}
    assert api(page, "POST", "/setup", body)["status"] == 201
    login = api(page, "POST", "/auth/login", {"username": ADMIN[0], "password": ADMIN[1]})
    assert login["status"] == 200
    page.evaluate("(t) => sessionStorage.setItem('exo_csrf', t)",
                  json.loads(login["body"])["csrf_token"])
    made = api(page, "POST", "/patients", {"code": "V-001", "height_m": 1.72, "mass_kg": 70.0,
                                           "affected_side": "both"})
    assert made["status"] == 201, made


def start_session(page: Page, served: Served, routine: str, legs: str) -> int:
    """A simulated real-time session of ``routine`` on ``legs`` started from the form, once
    it runs (a session stopped by its own timing protection is started afresh, as in
    test_e2e_live)."""
    found = json.loads(api(page, "GET", "/patients")["body"])
    pid = int(next(p["id"] for p in found["items"] if p["code"] == "V-001"))
    for attempt in range(START_ATTEMPTS):
        if attempt:
            time.sleep(RETRY_PAUSE_S)
        page.goto(served.base + f"/#/patients/{pid}")
        page.click("a:has-text('New session')")
        page.wait_for_selector("#session-form")
        page.select_option("#f-routine", routine)
        page.select_option("#f-legs", legs)
        page.fill("#f-duration_s", f"{LIVE_SESSION_S:g}")
        page.click("#start-button")
        page.wait_for_url("**/#/sessions/*/live", timeout=60_000)
        browser_at_priority()
        wait_state(page, ("running", "faulted"), 60.0)
        sid = int(page.url.split("/sessions/")[1].split("/")[0])
        STARTED.append(sid)
        if page.text_content("#state") == "running":
            return sid
        fault = timing_fault(page, sid)
        assert fault is not None, f"session {sid} faulted: {page.text_content('#alarms')}"
        end_session(page, sid)
        warnings.warn(f"session {sid} faulted on timing ({fault}); attempt {attempt + 1} "
                      f"of {START_ATTEMPTS}", stacklevel=2)
    machine_cannot_keep_time(f"no session kept its timing in {START_ATTEMPTS} attempts")


def view_frame(page: Page) -> Frame:
    page.frame_locator("#view3d").locator("canvas").first.wait_for(
        state="attached", timeout=DRAW_WITHIN_S * 1000)
    return next(f for f in page.frames if "/viewer/live-" in f.url)


def the_view_draws_the_legs_alone(page: Page, what: str) -> None:
    view = view_frame(page)
    # Connected: the scene's label has come over the socket (into viser's hidden panel).
    # Asked of the frame itself, which runs in a process of its own: a screenshot waits for
    # the page's compositor, which on this machine can take tens of seconds per picture.
    view.wait_for_function("() => document.body.textContent.includes('exoconsole')",
                           timeout=DRAW_WITHIN_S * 1000)
    frame = page.locator("#view3d")
    try:
        # the iframe element's picture (scrolled into view: in one column it is below)
        wait_legs_drawn(lambda: frame.screenshot(timeout=SHOT_TIMEOUT_MS), what)
    except AssertionError:
        picture(page, f"failed-view3d-{what.replace(' ', '-').replace(',', '')}")
        raise
    viser_shows_nothing_of_its_own(view)
    # The view's frames are gated (server/viewer/page.py): a render loop in the frame gets
    # at most VIEW_MAX_FPS a second however fast the display runs.
    frames = view.evaluate("""() => new Promise((done) => {
        let n = 0; const t0 = performance.now();
        const frame = () => { n += 1;
            if (performance.now() - t0 < 2000) requestAnimationFrame(frame);
            else done([n, performance.now() - t0]); };
        requestAnimationFrame(frame); })""")
    assert frames[0] <= VIEW_MAX_FPS * frames[1] / 1000.0 + 2, frames
    print(f"{what}: the view's render loop ran {frames[0]} frames in {frames[1]:.0f} ms")


def picture(page: Page, name: str) -> None:
    """A screenshot for the record (screenshots/), not a check: one that takes too long on
    a loaded machine is left out."""
    with contextlib.suppress(PlaywrightTimeout):
        shot(page, name, full_page=False)


def session_cookies(page: Page) -> dict[str, str]:
    return {c["name"]: c["value"] for c in page.context.cookies()}


def drawn_pose(served: Served, cookies: dict[str, str], sid: int) -> dict[str, Any]:
    r = httpx.get(f"{served.base}/viewer/live-{sid}/pose", cookies=cookies, timeout=30.0)
    assert r.status_code == 200, r.text
    return dict(r.json())


def recorded_at(served: Served, cookies: dict[str, str], sid: int, leg: str, t: float
                ) -> dict[str, Any] | None:
    """The recorded sample of ``leg`` at session time ``t`` (None: not written yet)."""
    r = httpx.get(f"{served.base}/api/v1/sessions/{sid}/samples",
                  params={"channels": "t,q,q_ref,stop_phase", "t0": max(0.0, t - 0.002),
                          "t1": t + 0.002}, cookies=cookies, timeout=30.0)
    assert r.status_code == 200, r.text
    columns = r.json()["legs"].get(leg) or {"t": []}
    for i, ti in enumerate(columns["t"]):
        if math.isclose(ti, t, abs_tol=1e-9):
            return {k: v[i] for k, v in columns.items()}
    return None


def test_a_one_leg_acl_view_draws_and_after_an_estop_its_ghost_is_what_is_held(
        served: Served, page: Page) -> None:
    sid = start_session(page, served, "acl", "right")
    the_view_draws_the_legs_alone(page, "one-leg ACL")
    picture(page, "view3d-acl-running")
    cookies = session_cookies(page)
    page.click("#estop")
    wait_state(page, ("estopped", "faulted"), 10.0)
    if page.text_content("#state") != "estopped":
        fault = timing_fault(page, sid)
        assert fault is not None, page.text_content("#alarms")
        machine_cannot_keep_time(f"session {sid} stopped itself ({fault}) before the E-STOP")
    # What the view draws from now until the leg hangs with the torque off, each pose with
    # the recorded sample it was drawn from.
    seen: list[tuple[dict[str, Any], dict[str, Any]]] = []
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        pose = drawn_pose(served, cookies, sid)["legs"]["right"]
        if pose["t"] is not None and (not seen or pose["t"] != seen[-1][0]["t"]):
            sample = recorded_at(served, cookies, sid, "right", pose["t"])
            while sample is None and time.monotonic() < deadline:
                time.sleep(0.2)  # the recorder writes its chunks a little behind the stream
                sample = recorded_at(served, cookies, sid, "right", pose["t"])
            assert sample is not None, f"no recorded sample at t = {pose['t']}"
            seen.append((pose, sample))
            if sample["stop_phase"] in (STOP_OFF, STOP_CUT):
                break
        time.sleep(0.1)
    stopped = [(p, s) for p, s in seen if s["stop_phase"] != STOP_NONE]
    assert stopped, f"the view drew nothing after the stop: {seen}"
    for pose, sample in stopped:
        # the ghost is the recorded reference of the sample drawn, the solid leg its angles
        assert np.allclose(pose["q_ref"], sample["q_ref"], atol=1e-6), (pose, sample)
        assert np.allclose(pose["q"], sample["q"], atol=1e-6), (pose, sample)
    last_pose, last = stopped[-1]
    assert last["stop_phase"] in (STOP_OFF, STOP_CUT), f"torque never off: {stopped[-1]}"
    # torque off: nothing is held, the ghost is the leg itself
    assert np.allclose(last_pose["q_ref"], last_pose["q"], atol=1e-6), last_pose
    held = [(p, s) for p, s in stopped if s["stop_phase"] in (STOP_HOLD, STOP_RELEASE)]
    if held:
        # while the stop holds, the ghost stays at the pose the stop holds
        first = np.array(held[0][1]["q_ref"])
        for pose, _ in held:
            assert np.allclose(pose["q_ref"], first, atol=1e-6), (pose, first)
    print(f"3D view after the E-STOP: {len(stopped)} poses checked, {len(held)} while held")
    picture(page, "view3d-acl-estopped")
    end_session(page, sid, by_button=True)


def test_a_bilateral_gait_view_draws_in_this_tab_and_a_second_one(
        served: Served, page: Page) -> None:
    sid = start_session(page, served, "gait", "both")
    the_view_draws_the_legs_alone(page, "bilateral gait")
    picture(page, "view3d-gait-running")
    second = page.context.new_page()
    try:
        second.set_viewport_size({"width": 1024, "height": 768})
        second.set_default_timeout(60_000)
        second.goto(page.url)
        browser_at_priority()
        second.wait_for_selector("#view3d")
        the_view_draws_the_legs_alone(second, "bilateral gait, second tab")
        picture(second, "view3d-gait-second-tab")
        # and the first tab's view still draws
        the_view_draws_the_legs_alone(page, "bilateral gait, first tab beside a second")
    finally:
        second.close()
    end_session(page, sid)
