"""The 3D view behind the console's login: viser's page served by the console, its
WebSocket proxied to the session's viser server on loopback.

What works with viser 1.1.x (found by trying): the whole client is one self-contained
``viser/client/build/index.html``. Opened at ``/viewer/{view}/`` without a ``?websocket=``
parameter it connects to ``ws(s)://<host>/viewer/{view}`` (its page URL, trailing slash
dropped); a relative ``?websocket=`` fails because the socket is opened from a blob worker.
So the console serves that file itself and proxies only the WebSocket, which must

* accept the browser at once, with the ``viser-v<version>`` subprotocol it offers, and
  only then connect to viser offering the same (viser accepts any ``viser-v`` and closes
  with 1002 on a version mismatch; close codes are forwarded). Why not connect first:
  viser's client closes a handshake that has not finished in 5 s, and while it retries
  (every second, :mod:`server.viewer.page`) it drops the attempt still pending, so every
  moment the handshake waits for the upstream is a chance for it never to finish;
* lift the websockets client's 1 MB message limit (viser's scene messages exceed it);
* not pick up environment proxies (``proxy=None``): the upstream is on loopback;
* check the login cookie and the Origin on the handshake, because browsers send cookies
  on cross-site WebSocket connections (no CORS for WebSockets); refusals close with 1008.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections.abc import Awaitable, Callable
from urllib.parse import urlsplit

import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from starlette.requests import HTTPConnection
from starlette.websockets import WebSocketDisconnect
from websockets.asyncio.client import ClientConnection, connect
from websockets.typing import Subprotocol

from server.viewer.page import VISER_CLIENT_INDEX, viewer_page_html
from server.viewer.scene import SECRET_HEADER, SessionScene

log = logging.getLogger(__name__)

#: WebSocket close code for a refused connection (policy violation), as the live API uses.
CLOSE_POLICY = 1008
#: Close codes that may not be sent on the wire (RFC 6455 §7.4.1): forwarded as 1011.
_UNSENDABLE = {1005, 1006, 1015}

#: Decides whether the connection (its cookie, its user) may watch the view ``view_id``.
ViewerAccess = Callable[[HTTPConnection, str], Awaitable[bool]]


class ViewerRegistry:
    """The open 3D views by id (``live-<session>``, ``replay-<n>``): one viser server each."""

    def __init__(self) -> None:
        self._views: dict[str, SessionScene] = {}
        self._lock = threading.Lock()

    def add(self, view_id: str, scene: SessionScene) -> None:
        with self._lock:
            old = self._views.pop(view_id, None)
            self._views[view_id] = scene
        if old is not None:
            old.close()

    def get(self, view_id: str) -> SessionScene | None:
        with self._lock:
            return self._views.get(view_id)

    def remove(self, view_id: str) -> None:
        with self._lock:
            scene = self._views.pop(view_id, None)
        if scene is not None:
            scene.close()

    def ids(self) -> list[str]:
        with self._lock:
            return sorted(self._views)

    def close_all(self) -> None:
        with self._lock:
            scenes = list(self._views.values())
            self._views.clear()
        for scene in scenes:
            scene.close()


def same_origin(conn: HTTPConnection) -> bool:
    """The handshake's Origin is this console (scheme + the Host it was reached at). A
    missing Origin is refused: every browser sends one."""
    origin = conn.headers.get("origin")
    host = conn.headers.get("host")
    if origin is None or host is None:
        return False
    parts = urlsplit(origin)
    secure = conn.url.scheme in ("https", "wss")
    expected_scheme = "https" if secure else "http"
    return parts.scheme == expected_scheme and parts.netloc == host


def _upstream_url(scene: SessionScene) -> str:
    host = f"[{scene.host}]" if ":" in scene.host else scene.host
    return f"ws://{host}:{scene.port}"


async def _pump_to_upstream(browser: WebSocket, upstream: ClientConnection) -> None:
    while True:
        message = await browser.receive()
        if message["type"] == "websocket.disconnect":
            code = int(message.get("code", 1000))
            await upstream.close(code if code not in _UNSENDABLE else 1000)
            return
        data = message.get("bytes")
        await upstream.send(data if data is not None else message.get("text", ""))


async def _pump_to_browser(browser: WebSocket, upstream: ClientConnection) -> None:
    try:
        async for data in upstream:
            if isinstance(data, bytes):
                await browser.send_bytes(data)
            else:
                await browser.send_text(data)
    except websockets.ConnectionClosed:
        pass
    code = upstream.close_code if upstream.close_code is not None else 1011
    reason = upstream.close_reason or ""
    with contextlib.suppress(RuntimeError, WebSocketDisconnect):
        await browser.close(code if code not in _UNSENDABLE else 1011, reason)


async def refuse(websocket: WebSocket, reason: str) -> None:
    """Accept, then close with 1008 and the reason: a refusal before accepting reaches the
    page only as an anonymous HTTP 403 (close code 1006), which says nothing."""
    await websocket.accept()
    await websocket.close(CLOSE_POLICY, reason)


def viewer_page(scene: SessionScene | None, view_id: str) -> Response:
    """viser's client page for an open view, with the view's additions
    (:mod:`server.viewer.page`); 404 when there is none."""
    if scene is None:
        raise HTTPException(status_code=404, detail=f"no open 3D view {view_id!r}")
    return Response(viewer_page_html(), media_type="text/html; charset=utf-8",
                    headers={"Cache-Control": "no-store"})


async def proxy_socket(websocket: WebSocket, scene: SessionScene) -> None:
    """Carry one browser's viser connection to ``scene``'s server and back, until either
    side closes (its close code forwarded to the other)."""
    offered = [Subprotocol(p) for p in websocket.scope.get("subprotocols", [])
               if p.startswith("viser-v")][:1]
    await websocket.accept(subprotocol=offered[0] if offered else None)
    try:
        upstream = await connect(_upstream_url(scene), subprotocols=offered or None,
                                 additional_headers={SECRET_HEADER: scene.secret},
                                 max_size=None, proxy=None, compression=None,
                                 open_timeout=5.0)
    except (OSError, websockets.InvalidHandshake, TimeoutError) as err:
        log.warning("viewer on port %d unreachable: %s", scene.port, err)
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close(1011, "the 3D view's server is not reachable")
        return
    to_upstream = asyncio.ensure_future(_pump_to_upstream(websocket, upstream))
    to_browser = asyncio.ensure_future(_pump_to_browser(websocket, upstream))
    try:
        await asyncio.wait({to_upstream, to_browser}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in (to_upstream, to_browser):
            task.cancel()
        for task in (to_upstream, to_browser):
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        await upstream.close()


def viewer_router(registry: ViewerRegistry, access: ViewerAccess,
                  origin_ok: Callable[[HTTPConnection], bool] = same_origin) -> APIRouter:
    """Routes: ``GET /viewer/{view}/`` (viser's page) and ``WS /viewer/{view}`` (proxy)."""
    router = APIRouter(tags=["viewer"])

    @router.get("/viewer/{view_id}", include_in_schema=False)
    async def viewer_slash(view_id: str) -> RedirectResponse:
        # The client derives its socket URL from the page URL; keep one canonical page.
        return RedirectResponse(f"/viewer/{view_id}/", status_code=307)

    @router.get("/viewer/{view_id}/", include_in_schema=False)
    async def page(view_id: str, request: Request) -> Response:
        if not await access(request, view_id):
            raise HTTPException(status_code=401, detail="log in to watch this session")
        return viewer_page(registry.get(view_id), view_id)

    @router.websocket("/viewer/{view_id}")
    async def socket(websocket: WebSocket, view_id: str) -> None:
        if not origin_ok(websocket):
            log.warning("viewer %s: refused handshake from origin %r", view_id,
                        websocket.headers.get("origin"))
            await refuse(websocket, "origin not allowed")
            return
        if not await access(websocket, view_id):
            await refuse(websocket, "not logged in, or not allowed to watch this session")
            return
        scene = registry.get(view_id)
        if scene is None:
            await refuse(websocket, f"no open 3D view {view_id!r}")
            return
        await proxy_socket(websocket, scene)

    return router


__all__ = ["CLOSE_POLICY", "VISER_CLIENT_INDEX", "ViewerAccess", "ViewerRegistry",
           "proxy_socket", "refuse", "same_origin", "viewer_page", "viewer_router"]
