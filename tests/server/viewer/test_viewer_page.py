"""The 3D view's page is viser's own client page with the view's additions (a style sheet
that hides viser's panels and notifications, a script that has it reconnect without the
focus) first in its head, and nothing else changed."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import httpx
from starlette.requests import HTTPConnection

from exocore.session import SessionConfig
from server.viewer.page import (
    FRAME_RATE_SCRIPT,
    FRAME_SCRIPT,
    FRAME_STYLE,
    VIEW_MAX_FPS,
    VISER_CLIENT_INDEX,
    viewer_page_html,
)
from server.viewer.proxy import ViewerRegistry
from server.viewer.scene import SessionScene
from server.viewer.urdf import session_urdfs
from tests.support.viewer import serve_viewer

ADDITIONS = re.compile(rb'<style id="exo-view-style">.*?</style>'
                       rb'<script id="exo-view-script">.*?</script>', re.DOTALL)


def test_the_page_is_visers_own_but_for_the_additions_first_in_its_head() -> None:
    page = viewer_page_html()
    original = VISER_CLIENT_INDEX.read_bytes()
    found = ADDITIONS.search(page)
    assert found is not None
    assert page[:found.start()] + page[found.end():] == original
    head = re.search(rb"<head[^>]*>", page)
    assert head is not None and head.end() == found.start()
    # before any of viser's scripts: the script runs before the client reads the focus
    assert found.end() < page.index(b"<script", found.end())
    assert FRAME_STYLE.encode() in found.group() and FRAME_SCRIPT.encode() in found.group()
    assert b"hasFocus" in found.group() and b".mantine-Notifications-root" in found.group()


async def _anyone(conn: HTTPConnection, view_id: str) -> bool:
    return True


def test_the_viewer_route_serves_that_page_uncached() -> None:
    scene = SessionScene(session_urdfs(SessionConfig(routine="acl", controller="thosmc",
                                                     legs="right")))
    registry = ViewerRegistry()
    registry.add("live-3", scene)
    try:
        with serve_viewer(registry, _anyone) as viewer:
            r = httpx.get(f"{viewer.url}/viewer/live-3/")
    finally:
        registry.close_all()
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    assert r.headers["cache-control"] == "no-store"
    assert r.content == viewer_page_html()


#: The frame-rate script run in Node against a display of 60 frames a second: a render loop
#: that asks for the next frame from each frame (as viser's does), a second callback asked
#: in a drawn frame, and one cancelled while it waits. Prints what ran, as JSON.
FRAME_RATE_HARNESS = """
const queue = new Map(); let nativeId = 0;
const window = {
  requestAnimationFrame: (cb) => { queue.set(++nativeId, cb); return nativeId; },
  cancelAnimationFrame: (id) => { queue.delete(id); },
};
globalThis.window = window;
%s
let draws = 0, extra = 0, cancelledRan = false, cancelled = null;
const loop = (t) => {
  draws += 1;
  if (draws === 5) window.requestAnimationFrame(() => { extra += 1; });
  // asked in the first drawn frame: it waits through the next (skipped) frame
  if (draws === 1) cancelled = window.requestAnimationFrame(() => { cancelledRan = true; });
  window.requestAnimationFrame(loop);
};
window.requestAnimationFrame(loop);
let frames = 0;
for (let k = 0; k < 120; k++) {  // 2 s of display frames, 16.7 ms apart
  const t = k * 1000 / 60;
  if (k === 2) window.cancelAnimationFrame(cancelled);  // after a skipped frame
  const due = [...queue.values()]; queue.clear(); frames += 1;
  for (const cb of due) cb(t);
}
console.log(JSON.stringify({ draws, extra, cancelledRan, frames }));
"""


def test_the_view_draws_at_most_its_frame_rate_and_every_callback_runs_in_a_drawn_frame(
        tmp_path: Path) -> None:
    """Each of the view's animation frames is drawn on the CPU without a GPU: the script
    halves a 60 Hz display's frames to VIEW_MAX_FPS, runs every waiting callback in the
    next drawn frame, and a cancelled one never."""
    harness = tmp_path / "frame_rate.js"
    harness.write_text(FRAME_RATE_HARNESS % FRAME_RATE_SCRIPT)
    out = subprocess.run(["node", str(harness)], capture_output=True, text=True, check=True)
    ran = json.loads(out.stdout)
    assert ran["frames"] == 120
    assert ran["draws"] == 2 * VIEW_MAX_FPS  # every other frame of 60 Hz, for 2 s
    assert ran["extra"] == 1 and ran["cancelledRan"] is False


def test_the_frame_rate_script_is_served_in_the_views_page() -> None:
    found = ADDITIONS.search(viewer_page_html())
    assert found is not None and FRAME_RATE_SCRIPT.encode() in found.group()
