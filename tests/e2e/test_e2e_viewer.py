"""The 3D view in headless Chromium: viser's page behind the proxy renders the legs (WebGL
through SwiftShader), its control panel folded, and the pose follows the session's samples."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
from playwright.sync_api import sync_playwright
from starlette.requests import HTTPConnection

from exocore.session import SessionConfig
from server.bench.live import CHROMIUM_ARGS
from server.viewer.proxy import ViewerRegistry
from server.viewer.scene import SessionScene
from server.viewer.urdf import session_urdfs
from tests.support.browser import (
    SCREENSHOTS,
    changed_fraction,
    non_background_fraction,
    pixels,
    require_chromium,
)
from tests.support.viewer import serve_viewer


async def _access(conn: HTTPConnection, view_id: str) -> bool:
    return conn.cookies.get("session") == "e2e"


@pytest.fixture(scope="module")
def served() -> Iterator[tuple[str, SessionScene, SessionScene]]:
    scene = SessionScene(session_urdfs(SessionConfig(routine="gait", controller="antsmc",
                                                     legs="both")))
    registry = ViewerRegistry()
    registry.add("live-7", scene)
    # A second session's view, for two browsers watching different sessions at once.
    second = SessionScene(session_urdfs(SessionConfig(routine="gait", controller="antsmc",
                                                      legs="both")))
    registry.add("live-8", second)
    with serve_viewer(registry, _access) as viewer:
        yield viewer.url, scene, second
    registry.close_all()


def _pose(scene: SessionScene, k: int) -> None:
    a = 0.6 * math.sin(k / 4.0)
    scene.show({"left": np.array([a, -0.8]), "right": np.array([-a, -0.1])},
               {"left": np.array([a + 0.2, -0.6]), "right": np.array([-a - 0.2, -0.3])})


def test_the_3d_view_renders_and_follows_the_pose(
        served: tuple[str, SessionScene, SessionScene]) -> None:
    base, scene, _ = served
    SCREENSHOTS.mkdir(exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=require_chromium(), args=CHROMIUM_ARGS)
        context = browser.new_context(viewport={"width": 800, "height": 600})
        context.add_cookies([{"name": "session", "value": "e2e",
                              "url": base}])
        page = context.new_page()
        page.goto(f"{base}/viewer/live-7/")
        canvas = page.wait_for_selector("canvas", timeout=30_000)
        assert canvas is not None
        _pose(scene, 0)
        deadline = time.monotonic() + 20.0
        first = pixels(canvas.screenshot())
        while non_background_fraction(first) < 0.02 and time.monotonic() < deadline:
            time.sleep(0.2)
            first = pixels(canvas.screenshot())
        assert non_background_fraction(first) > 0.02, "the legs are not drawn"
        # viser's own panel is hidden by the view's page (server/viewer/page.py)
        assert not page.get_by_text("exoconsole", exact=True).first.is_visible()
        for label in ("Reset View", "Scene tree"):
            assert not page.get_by_text(label, exact=True).first.is_visible(), label
        page.screenshot(path=str(SCREENSHOTS / "viewer-live.png"))
        _pose(scene, 12)
        deadline = time.monotonic() + 10.0
        later = pixels(canvas.screenshot())
        while changed_fraction(first, later) < 0.002 and time.monotonic() < deadline:
            time.sleep(0.2)
            later = pixels(canvas.screenshot())
        assert changed_fraction(first, later) > 0.002, "the pose did not change the picture"
        page.screenshot(path=str(SCREENSHOTS / "viewer-live-moved.png"))
        browser.close()


def _drawn(canvas: object, deadline_s: float = 20.0) -> np.ndarray:
    deadline = time.monotonic() + deadline_s
    shot = pixels(canvas.screenshot())  # type: ignore[attr-defined]
    while non_background_fraction(shot) < 0.02 and time.monotonic() < deadline:
        time.sleep(0.2)
        shot = pixels(canvas.screenshot())  # type: ignore[attr-defined]
    assert non_background_fraction(shot) > 0.02, "the legs are not drawn"
    return shot


def test_two_browsers_watch_two_sessions_each_its_own(
        served: tuple[str, SessionScene, SessionScene]) -> None:
    """Two browsers (separate Chromium processes, separate logins) on two sessions' views
    at once: each draws its own session, and a pose of one session moves only its view."""
    base, first_scene, second_scene = served
    still = ({"left": np.array([0.3, -0.5]), "right": np.array([-0.3, -0.2])},
             {"left": np.array([0.3, -0.5]), "right": np.array([-0.3, -0.2])})
    with sync_playwright() as p:
        canvases = []
        browsers = []
        for view in ("live-7", "live-8"):
            browser = p.chromium.launch(executable_path=require_chromium(), args=CHROMIUM_ARGS)
            browsers.append(browser)
            context = browser.new_context(viewport={"width": 800, "height": 600})
            context.add_cookies([{"name": "session", "value": "e2e", "url": base}])
            page = context.new_page()
            page.goto(f"{base}/viewer/{view}/")
            canvases.append(page.wait_for_selector("canvas", timeout=30_000))
        first_scene.show(*still)
        second_scene.show(*still)
        time.sleep(1.0)
        before = [_drawn(c) for c in canvases]
        _pose(first_scene, 12)  # only the first session moves
        deadline = time.monotonic() + 10.0
        after = [pixels(c.screenshot()) for c in canvases]  # type: ignore[union-attr]
        while changed_fraction(before[0], after[0]) < 0.002 and time.monotonic() < deadline:
            time.sleep(0.2)
            after = [pixels(c.screenshot()) for c in canvases]  # type: ignore[union-attr]
        assert changed_fraction(before[0], after[0]) > 0.002, "the first view did not move"
        assert changed_fraction(before[1], after[1]) < 0.0005, "the second view moved too"
        for browser in browsers:
            browser.close()
