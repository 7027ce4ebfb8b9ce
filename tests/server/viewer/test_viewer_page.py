"""The 3D view's page is viser's own client page with the view's additions (a style sheet
that hides viser's panels and notifications, a script that has it reconnect without the
focus) first in its head, and nothing else changed."""

from __future__ import annotations

import re

import httpx
from starlette.requests import HTTPConnection

from exocore.session import SessionConfig
from server.viewer.page import FRAME_SCRIPT, FRAME_STYLE, VISER_CLIENT_INDEX, viewer_page_html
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
