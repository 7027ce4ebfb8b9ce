"""The 3D view's viser server and its WebSocket proxy, through a real uvicorn on loopback."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
import uvicorn
import viser
import websockets
import zstandard
from fastapi import FastAPI
from starlette.requests import HTTPConnection
from websockets.asyncio.client import connect

from exocore.session import SessionConfig
from exocore.validation import ConfigError
from server.viewer.proxy import ViewerRegistry, viewer_router
from server.viewer.scene import SessionScene
from server.viewer.urdf import session_urdfs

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
    app = FastAPI()
    app.include_router(viewer_router(registry, _access))
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10.0
    while not server.started:
        assert time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.02)
    yield f"127.0.0.1:{sock.getsockname()[1]}"
    server.should_exit = True
    thread.join(5.0)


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
