"""The 3D view's viser server and its WebSocket proxy, through a real uvicorn on loopback;
the console's views on their own origin (a second port of the console's server)."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
import viser
import websockets
import zstandard
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.requests import HTTPConnection
from websockets.asyncio.client import connect
from websockets.typing import Origin, Subprotocol

from exocore.session import SessionConfig
from exocore.validation import ConfigError
from server.app.access import SESSION_COOKIE
from server.app.routers.views import viewer_origins
from server.app.services.demo import DEMO_PASSWORD, DEMO_USER
from server.viewer.origin import ORIGIN_AGENT_CLUSTER, with_port
from server.viewer.proxy import ViewerRegistry
from server.viewer.scene import SessionScene
from server.viewer.urdf import session_urdfs
from tests.support.server import build_app, login
from tests.support.viewer import serve_viewer

COOKIE = "viewer-test-cookie"
PROTOCOL = f"viser-v{viser.__version__}"


async def _access(conn: HTTPConnection, view_id: str) -> bool:
    return conn.cookies.get("session") == COOKIE and view_id.startswith("live-")


@pytest.fixture(scope="module")
def scene() -> Iterator[SessionScene]:
    config = SessionConfig(routine="gait", controller="antsmc", legs="both")
    s = SessionScene(session_urdfs(config))
    yield s
    s.close()


@pytest.fixture(scope="module")
def console(scene: SessionScene) -> Iterator[str]:
    registry = ViewerRegistry()
    registry.add("live-1", scene)
    with serve_viewer(registry, _access) as served:
        yield served.netloc


def _decode(frame: bytes) -> bytes:
    """A viser frame: 16-byte header, then a zstd-compressed msgpack body."""
    return zstandard.ZstdDecompressor().decompress(frame[16:], max_output_size=1 << 28)


async def _messages_until(ws: websockets.ClientConnection, needle: bytes,
                          timeout: float = 5.0) -> bytes:
    deadline = asyncio.get_running_loop().time() + timeout
    while True:
        left = deadline - asyncio.get_running_loop().time()
        frame = await asyncio.wait_for(ws.recv(), left)
        assert isinstance(frame, bytes)
        body = _decode(frame)
        if needle in body:
            return body


def test_viser_listens_on_loopback_at_the_port_it_reports(scene: SessionScene) -> None:
    assert scene.port > 0
    with socket.create_connection(("127.0.0.1", scene.port), timeout=2.0):
        pass
    with pytest.raises(ConfigError, match="viewer_host"):
        SessionScene({"right": "<robot name='x'/>"}, host="0.0.0.0")


def test_a_taken_port_is_refused_not_silently_moved(scene: SessionScene) -> None:
    config = SessionConfig(routine="acl", controller="thosmc")
    with pytest.raises(OSError, match=f"instead of the {scene.port}"):
        SessionScene(session_urdfs(config), port=scene.port)


def test_the_page_is_vivers_client_behind_the_login(console: str) -> None:
    url = f"http://{console}/viewer/live-1/"
    assert httpx.get(url).status_code == 401
    page = httpx.get(url, cookies={"session": COOKIE})
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert len(page.content) > 100_000  # the self-contained client
    assert httpx.get(f"http://{console}/viewer/replay-2/", cookies={"session": COOKIE}
                     ).status_code == 401
    assert httpx.get(f"http://{console}/viewer/live-9/", cookies={"session": COOKIE}
                     ).status_code == 404


def _open(console: str, protocol: str = PROTOCOL, origin: str | None = None,
          cookie: str | None = COOKIE, view: str = "live-1"
          ) -> websockets.asyncio.client.connect:
    headers = {}
    if cookie is not None:
        headers["Cookie"] = f"session={cookie}"
    return connect(f"ws://{console}/viewer/{view}", subprotocols=[protocol],
                   origin=origin or f"http://{console}", additional_headers=headers,
                   max_size=None, proxy=None)


def test_proxy_accepts_with_visers_subprotocol_and_carries_poses(
        console: str, scene: SessionScene, monkeypatch: pytest.MonkeyPatch) -> None:
    # An environment proxy must not be picked up for the loopback upstream.
    monkeypatch.setenv("ALL_PROXY", "socks5h://127.0.0.1:9")
    monkeypatch.setenv("HTTP_PROXY", "http://127.0.0.1:9")

    async def run() -> None:
        async with _open(console) as ws:
            assert ws.subprotocol == PROTOCOL
            await _messages_until(ws, b"/right/measured")
            scene.show({"left": np.array([0.3, -0.4]), "right": np.array([0.2, -0.9])},
                       {"left": np.array([0.3, -0.4]), "right": np.array([0.25, -0.8])})
            body = await _messages_until(ws, b"SetOrientationMessage")
            assert b"/right/desired" in body

    asyncio.run(run())


def test_messages_over_one_megabyte_pass(console: str, scene: SessionScene) -> None:
    rng = np.random.default_rng(3)
    points = rng.uniform(-1.0, 1.0, (300_000, 3)).astype(np.float32)

    async def run() -> None:
        async with _open(console) as ws:
            await _messages_until(ws, b"/right/measured")
            scene.server.scene.add_point_cloud("/big", points=points, colors=(255, 0, 0),
                                               point_size=0.001)
            frame = await asyncio.wait_for(ws.recv(), 10.0)
            while b"/big" not in _decode(frame):  # type: ignore[arg-type]
                frame = await asyncio.wait_for(ws.recv(), 10.0)
            assert len(frame) > 1_000_000
        scene.server.scene.remove_by_name("/big")

    asyncio.run(run())


def _close_code(console: str, **kwargs: str | None) -> tuple[int | None, str | None]:
    async def run() -> tuple[int | None, str | None]:
        async with _open(console, **kwargs) as ws:  # type: ignore[arg-type]
            with pytest.raises(websockets.ConnectionClosed):
                while True:
                    await asyncio.wait_for(ws.recv(), 5.0)
            return ws.close_code, ws.close_reason

    return asyncio.run(run())


def test_a_version_mismatch_closes_with_visers_1002(console: str) -> None:
    code, reason = _close_code(console, protocol="viser-v0.0.1")
    assert code == 1002
    assert reason is not None and "Version mismatch" in reason


@pytest.mark.parametrize(("kwargs", "why"), [
    ({"origin": "http://evil.example"}, "origin"),
    ({"cookie": None}, "not logged in"),
    ({"cookie": "forged"}, "not logged in"),
    ({"view": "live-9"}, "no open 3D view"),
])
def test_handshakes_without_login_or_from_another_origin_close_with_1008(
        console: str, kwargs: dict[str, str | None], why: str) -> None:
    code, reason = _close_code(console, **kwargs)  # type: ignore[arg-type]
    assert code == 1008
    assert reason is not None and why in reason


# --- The console's 3D views on their own origin (server/viewer/origin.py) -------------------


@pytest.fixture(scope="module")
def demo_console(tmp_path_factory: pytest.TempPathFactory
                 ) -> Iterator[tuple[TestClient, FastAPI, str, str]]:
    """The console app (demo data) with a replay view open: client, app, view, cookie."""
    app = build_app(tmp_path_factory.mktemp("viewer-origin"), demo=True)
    with TestClient(app) as client:
        csrf = login(client, DEMO_USER, DEMO_PASSWORD)
        sid = client.get("/api/v1/sessions").json()["items"][0]["id"]
        r = client.post(f"/viewer/replay/{sid}", headers=csrf)
        assert r.status_code == 201, r.text
        cookie = client.cookies.get(SESSION_COOKIE)
        assert cookie
        yield client, app, r.json()["view"], cookie


def test_the_console_sends_the_view_to_its_own_port_keeping_the_host_name(
        demo_console: tuple[TestClient, FastAPI, str, str]) -> None:
    client, app, view, _ = demo_console
    port = app.state.viewer_port
    assert port > 0 and port != client.base_url.port
    r = client.get(f"/viewer/{view}/", follow_redirects=False)
    assert r.status_code == 307
    assert r.headers["location"] == f"http://testserver:{port}/viewer/{view}/"
    # --host other than loopback: the browser's own host name, the viewer's port
    r = client.get(f"/viewer/{view}/", follow_redirects=False,
                   headers={"Host": "10.0.0.5:8000"})
    assert r.headers["location"] == f"http://10.0.0.5:{port}/viewer/{view}/"
    anonymous = TestClient(app)
    assert anonymous.get(f"/viewer/{view}/", follow_redirects=False).status_code == 401


def test_the_viewer_port_serves_the_page_origin_keyed_behind_the_login_and_nothing_else(
        demo_console: tuple[TestClient, FastAPI, str, str]) -> None:
    _, app, view, cookie = demo_console
    base = f"http://127.0.0.1:{app.state.viewer_port}"
    page = httpx.get(f"{base}/viewer/{view}/", cookies={SESSION_COOKIE: cookie})
    assert page.status_code == 200
    assert page.headers[ORIGIN_AGENT_CLUSTER] == "?1"  # its own renderer process
    assert len(page.content) > 100_000  # viser's self-contained client
    assert httpx.get(f"{base}/viewer/{view}/").status_code == 401
    assert httpx.get(f"{base}/viewer/{view}/", cookies={SESSION_COOKIE: "forged"}
                     ).status_code == 401
    for path in ("/", "/api/v1/health", "/index.html", f"/viewer/{view}/stats"):
        assert httpx.get(base + path, cookies={SESSION_COOKIE: cookie}).status_code == 404


def test_a_logged_in_user_asking_for_a_view_not_theirs_is_told_404_not_to_log_in(
        demo_console: tuple[TestClient, FastAPI, str, str]) -> None:
    """401 means "log in"; a logged-in therapist asking for a missing view, or another
    clinic's, gets the API's answer for both: 404 (one is not told from the other)."""
    client, app, view, cookie = demo_console
    # Another clinic (made by the system administrator, whom the demo has not: directly).
    console = app.state.console
    accounts = console.storage.accounts
    clinic_b = accounts.create_clinic("Clinic B")
    accounts.create_user(clinic_b.id, "bob", console.passwords.hash(DEMO_PASSWORD), "therapist")
    bob = TestClient(app)
    login(bob, "bob", DEMO_PASSWORD)
    sid = client.get("/api/v1/sessions").json()["items"][0]["id"]
    base = f"http://127.0.0.1:{app.state.viewer_port}"
    missing = ["replay-nope", "live-999999", "live-x"]
    for who, views in ((client, missing), (bob, [*missing, view, f"live-{sid}"])):
        for asked in views:
            r = who.get(f"/viewer/{asked}/", follow_redirects=False)
            assert r.status_code == 404, (asked, r.status_code, r.text)
    bob_cookie = bob.cookies.get(SESSION_COOKIE)
    assert httpx.get(f"{base}/viewer/{view}/", cookies={SESSION_COOKIE: bob_cookie}
                     ).status_code == 404
    assert httpx.get(f"{base}/viewer/{view}/").status_code == 401
    assert httpx.get(f"{base}/viewer/{view}/", cookies={SESSION_COOKIE: cookie}
                     ).status_code == 200


def test_a_taken_viewer_port_stops_the_start(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        app = build_app(tmp_path, viewer_port=port)
        with pytest.raises(OSError), TestClient(app):
            pass


def _origin_close(url: str, origin: str, cookie: str) -> tuple[int | None, str | None, bool]:
    """(close code, reason, whether viser's scene arrived) for one handshake."""
    async def run() -> tuple[int | None, str | None, bool]:
        async with connect(url, subprotocols=[Subprotocol(PROTOCOL)], origin=Origin(origin),
                           additional_headers={"Cookie": f"{SESSION_COOKIE}={cookie}"},
                           max_size=None, proxy=None) as ws:
            try:
                await _messages_until(ws, b"/right/measured", timeout=10.0)
                return None, None, ws.subprotocol == PROTOCOL
            except websockets.ConnectionClosed:
                return ws.close_code, ws.close_reason, False

    return asyncio.run(run())


def test_the_views_socket_takes_the_viewer_origin_only(
        demo_console: tuple[TestClient, FastAPI, str, str]) -> None:
    _, app, view, cookie = demo_console
    port = app.state.viewer_port
    url = f"ws://127.0.0.1:{port}/viewer/{view}"
    assert _origin_close(url, f"http://127.0.0.1:{port}", cookie) == (None, None, True)
    console_origin = app.state.console.settings.base_url  # the console page itself
    for origin in (console_origin, "http://evil.example", f"http://evil.example:{port}"):
        code, reason, _ = _origin_close(url, origin, cookie)
        assert code == 1008 and reason is not None and "origin" in reason, origin
    code, reason, _ = _origin_close(url, f"http://127.0.0.1:{port}", "forged")
    assert code == 1008 and reason is not None and "not logged in" in reason


def test_the_viewer_origins_are_the_allowed_console_origins_on_the_viewer_port(
        demo_console: tuple[TestClient, FastAPI, str, str]) -> None:
    console = demo_console[1].state.console
    assert viewer_origins(console, "127.0.0.1:9001", 9001) == {"http://127.0.0.1:9001"}
    # A name that is not loopback (DNS rebinding) adds nothing: the public URL's host only.
    assert viewer_origins(console, "evil.example:9001", 9001) == {"http://127.0.0.1:9001"}
    assert with_port("https://[::1]", 9001) == "https://[::1]:9001"


def test_the_browser_is_accepted_before_viser_answers(console: str, scene: SessionScene
                                                      ) -> None:
    """viser's client gives a handshake 5 s, and while it retries it drops the attempt still
    pending every second: the proxy accepts the browser at once, with the subprotocol it
    offered, and only then reaches viser; a viser server that does not answer (here a
    socket that takes the connection and says nothing) closes it with 1011."""
    hung = socket.socket()
    hung.bind(("127.0.0.1", 0))
    hung.listen(8)
    port = scene.port
    scene.port = hung.getsockname()[1]  # the view's server, hung

    async def run() -> tuple[float, int | None, str | None]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        async with _open(console) as ws:
            accepted_after = loop.time() - t0
            assert ws.subprotocol == PROTOCOL
            with pytest.raises(websockets.ConnectionClosed):
                await asyncio.wait_for(ws.recv(), 20.0)
            return accepted_after, ws.close_code, ws.close_reason

    try:
        accepted_after, code, reason = asyncio.run(run())
    finally:
        scene.port = port
        hung.close()
    assert accepted_after < 2.0, f"the handshake waited {accepted_after:.1f} s for viser"
    assert code == 1011 and reason is not None and "not reachable" in reason
