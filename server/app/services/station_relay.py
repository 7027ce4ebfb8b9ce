"""Watching another station's session from this one: its live socket, relayed.

On a database several stations share, a session's samples live in the loop of the station
that runs it (``sessions.station``); this station has only its record. A page here that opens
such a session's live socket is relayed to that station's own live socket
(``sessions.station_url``), with the page's own credentials (the login cookie or the bearer
token: both are rows of the shared database, so that station knows them and checks the
session's clinic itself). The relay is one way: the page watches. Its heartbeats are not
passed on and its commands are refused here (only the station whose loop drives the
exoskeleton commands it), so the first message the page gets says it is relayed, and from
where, before that station's own ``state``, ``samples``, ``alarm`` and ``end`` messages, as
they come.

The watcher's credentials cross the network only encrypted: a station whose address is
plain ``http://`` is relayed only when it is this machine (loopback); give stations
``https://`` addresses (``EXO_STATION_URL``) to watch across the clinic's network.

A station that cannot be reached, refuses, or goes away while relaying is said in words
(``{"type": "elsewhere", ...}``) and the socket is closed with 4410, as before relaying
existed: the page then points the therapist to that station.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from urllib.parse import urlsplit, urlunsplit

from fastapi import WebSocket, WebSocketDisconnect
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI

from server.app.core.hosts import is_loopback
from server.storage.sessions import SessionRow

logger = logging.getLogger(__name__)

#: The close code for a session another station runs (4000-4999 are the application's).
OTHER_STATION = 4410
#: [s] to reach the other station and have its socket open.
OPEN_TIMEOUT = 5.0
#: The largest message relayed [bytes] (a samples message is a few kB).
MAX_MESSAGE = 1 << 20


def live_socket_url(station_url: str, session_id: int) -> str:
    """The other station's live socket for ``session_id`` (``ws://`` for ``http://``,
    ``wss://`` for ``https://``), under the path its URL names."""
    parts = urlsplit(station_url)
    scheme = {"http": "ws", "https": "wss"}[parts.scheme]
    path = f"{parts.path.rstrip('/')}/api/v1/sessions/{session_id}/live"
    return urlunsplit((scheme, parts.netloc, path, "", ""))


def credentials(ws: WebSocket, cookie_name: str) -> dict[str, str]:
    """The page's own credentials, to be shown to the other station: its login cookie and
    its ``Authorization`` header (only these: none of its other cookies or headers)."""
    out: dict[str, str] = {}
    cookie = ws.cookies.get(cookie_name)
    if cookie:
        out["Cookie"] = f"{cookie_name}={cookie}"
    auth = ws.headers.get("authorization")
    if auth:
        out["Authorization"] = auth
    return out


async def _elsewhere(ws: WebSocket, row: SessionRow, message: str) -> None:
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        await ws.send_text(json.dumps({"type": "elsewhere", "station": row.station,
                                       "station_url": row.station_url,
                                       "message": message}))
        await ws.close(OTHER_STATION, message[:120])


async def _drain(ws: WebSocket) -> None:
    """Read (and drop) what the page sends until it goes: a watcher's heartbeats are not
    passed on."""
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            await ws.receive_text()


async def relay_live(ws: WebSocket, row: SessionRow, headers: dict[str, str]) -> None:
    """Relay ``row``'s live socket from the station that runs it to the accepted ``ws``
    (module docstring); returns when either side has gone."""
    station, url = row.station, row.station_url
    assert station is not None and url is not None
    where = f"station {station} ({url})"
    parts = urlsplit(url)
    if parts.scheme != "https" and not is_loopback(parts.hostname or ""):
        await _elsewhere(ws, row, f"session {row.id} runs on {where}, whose address is not "
                                  "https, so it is not relayed (the login would cross the "
                                  "network unencrypted): watch it there")
        return
    try:
        # proxy=None: the stations talk directly on the clinic's network, never through a
        # proxy named in this server's environment.
        upstream = await asyncio.wait_for(connect(
            live_socket_url(url, row.id), additional_headers=headers, proxy=None,
            open_timeout=OPEN_TIMEOUT, max_size=MAX_MESSAGE, compression=None),
            OPEN_TIMEOUT + 1.0)
    except (OSError, TimeoutError, InvalidHandshake, InvalidURI, KeyError) as exc:
        logger.warning("session %d: %s cannot be reached: %s", row.id, where, exc)
        await _elsewhere(ws, row, f"session {row.id} runs on {where}, which cannot be "
                                  "reached from here: watch it there")
        return
    page = asyncio.create_task(_drain(ws))
    ended = False
    try:
        await ws.send_text(json.dumps({"type": "relayed", "station": station,
                                       "station_url": url}))
        while True:
            getter = asyncio.create_task(upstream.recv())
            done, _ = await asyncio.wait({getter, page}, return_when=asyncio.FIRST_COMPLETED)
            if getter not in done:
                getter.cancel()
                return  # the page went away
            try:
                message = getter.result()
            except ConnectionClosed:
                break
            text = message if isinstance(message, str) else message.decode()
            await ws.send_text(text)
            ended = ended or '"type": "end"' in text or '"type":"end"' in text
    except (WebSocketDisconnect, RuntimeError):
        return
    finally:
        page.cancel()
        await upstream.close()
    code, reason = upstream.close_code, upstream.close_reason or ""
    if ended or code == 1000:
        with contextlib.suppress(WebSocketDisconnect, RuntimeError):
            await ws.close(1000)
        return
    said = f" ({reason})" if reason else ""
    await _elsewhere(ws, row, f"{where} closed the live view{said}: watch it there")
