"""``WS /api/v1/sessions/{id}/heartbeat``: the page's heartbeat on a socket of its own.

The browser console sends it from a worker thread (``web/heartbeat-worker.js``), one text
message per beat, alongside ``POST …/heartbeat``: each beat is forwarded to the loop like the
REST one. Why a socket of its own and not the live socket: the live socket carries about
200 sample messages a second to the page's main thread, which a software-rendered 3D view can
hold for long stretches; a heartbeat behind that traffic, or sent from that thread, arrives
late and a late heartbeat stops the leg. This socket carries nothing else, costs the server
no HTTP parsing, login lookup or database read per beat, and the worker's timer does not
wait for the page.

E-STOP: the text ``estop`` e-stops the session at once (then records the command and audits
it like ``POST …/estop``). The page sends its E-STOP both here, from the worker, and as
``POST …/estop`` from its own thread: the press must not wait for a busy main thread or a
request queued behind others in the server's thread pool.

Replies: to ``estop`` only, one text message, the loop's own state (its status block) as
soon as it is ``estopped`` (a fault latched before is superseded by the e-stop), or as it is
``ESTOP_CONFIRM_S`` later: the page confirms the stop on its button from it, with no request
of its own to wait for (the client learns that the session ended from the close, code
1000).
Refusal as for the live socket: accepted and closed at once with 1008.

The controlling page: the socket's ``?page=`` is the page's own id (see routers/live.py). A
beat from a page that does not control the session (another page took over, and its own
heartbeat has arrived) closes the socket with ``NOT_CONTROLLER`` (4409) and the reason: that
page then only watches. E-STOP is taken from any page.
"""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool

from exocore.runtime.states import Command
from server.app.access import accept_session_socket, other_station_refusal
from server.app.console import Console
from server.app.routers.live import OTHER_STATION, refused_id
from server.app.services.live_sessions import LiveSession, NotControllerError, SessionEndedError

router = APIRouter(tags=["live"])
#: The one message besides a beat: the page's E-STOP, sent here too (see the module doc).
ESTOP = "estop"
#: [s] how often an idle socket checks that its session still runs.
ENDED_CHECK = 0.5
#: [s] how long the answer to ``estop`` waits for the loop to latch it, and how often it
#: looks (the loop takes it within a period or two).
ESTOP_CONFIRM_S = 1.0
ESTOP_CONFIRM_POLL_S = 0.002
#: The close code for a beat from a page that does not control the session (4000-4999 are
#: the application's; 409 as the REST answer).
NOT_CONTROLLER = 4409


@router.websocket("/api/v1/sessions/{session_id}/heartbeat")
async def heartbeat(ws: WebSocket, session_id: int) -> None:
    if await refused_id(ws, session_id):
        return
    accepted = await accept_session_socket(ws, session_id)
    if accepted is None:
        return
    console, who, row = accepted
    elsewhere = other_station_refusal(console, row)
    if elsewhere is not None:
        await ws.close(OTHER_STATION, elsewhere[:120])
        return
    page = ws.query_params.get("page") or None
    confirming: set[asyncio.Task[None]] = set()  # the answers to ``estop`` under way
    with contextlib.suppress(WebSocketDisconnect, RuntimeError):
        while True:
            session = console.sessions.get(session_id)
            if session is None:
                await ws.close(1000, "the session is not running")
                return
            try:
                text = await asyncio.wait_for(ws.receive_text(), ENDED_CHECK)
            except TimeoutError:
                continue
            if text == ESTOP:
                # Straight to the loop, before anything is written: the record and the
                # audit follow (the page's POST …/estop records it too; a second e-stop
                # of a latched session changes nothing).
                with contextlib.suppress(BrokenPipeError, OSError):
                    session.command(Command.ESTOP)
                # One answer under way at a time: a burst of presses gets one answer.
                confirming = {task for task in confirming if not task.done()}
                if not confirming:
                    confirming.add(asyncio.create_task(_confirm_estop(ws, session)))
                assert who is not None
                await run_in_threadpool(_record_estop, console, session_id, who.user_id,
                                        session.last_t)
            else:
                try:
                    session.heartbeat(page)
                except NotControllerError as exc:
                    await ws.close(NOT_CONTROLLER, str(exc)[:120])
                    return
                except SessionEndedError:
                    continue  # the loop has ended: the next turn closes with 1000


async def _confirm_estop(ws: WebSocket, session: LiveSession) -> None:
    """Answer an ``estop`` with the loop's state once it has latched the stop (or as it is
    after ESTOP_CONFIRM_S); a socket closed meanwhile gets nothing."""
    loop = asyncio.get_running_loop()
    until = loop.time() + ESTOP_CONFIRM_S
    state = session.loop_state.value
    while state != "estopped" and loop.time() < until:
        await asyncio.sleep(ESTOP_CONFIRM_POLL_S)
        state = session.loop_state.value
    with contextlib.suppress(WebSocketDisconnect, RuntimeError, OSError):
        await ws.send_text(state)


def _record_estop(console: Console, session_id: int, user_id: int, t: float) -> None:
    console.storage.events.add(session_id, "command", {"command": "estop", "via": "socket"},
                               t=t, user_id=user_id, wait=False)
    console.storage.accounts.audit(user_id, "estop", "session", session_id, {"via": "socket"})
