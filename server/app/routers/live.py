"""``WS /api/v1/sessions/{id}/live``: state, decimated samples, alarms and events as they come.

Messages (JSON text): ``{"type": "state", ...}`` on connect and on every change,
``{"type": "samples", "leg", "t", "wall", "state", "q_deg", "q_ref_deg", "tau",
"lateness"}`` per leg at most every 20 ms (``LIVE_BATCH``) with the samples decimated
to ``live_rate_hz``,
``{"type": "alarm", "fault", "t"}``, ``{"type": "end", "status", "outcome"}``. The client
may send ``{"type": "heartbeat"}``, forwarded to the loop like ``POST …/heartbeat``.

Refusal: the socket is accepted and closed at once with 1008 (policy violation) when the
credentials are missing or wrong, the Origin is not ours, or the session is another
clinic's — so a client sees the code, not an opaque handshake failure.

Besides the samples' angles and torque, each ``samples`` message has the periods' stop
phase and torque (``stop_phase``, ``torque_on``) and the routine's ``progress`` (repetition
or cycle *i* of *n*, seconds done and left; SI); the ``state`` message is the session's
snapshot (:meth:`LiveSession.snapshot`: the fault with the session time it latched at and
its joint, the loop's message, why each command would be refused now), sent again when the
stop's phase or the loop's message changes. ``{"type": "refused", "command", "reason", "t"}``
says a command was refused, as it happens; ``{"type": "adjusted", "from_cycle", "unit",
"settings", "routine_s", "t", "progress"}`` that the routine's settings changed from a cycle
on (``POST …/adjust``).

One page controls a running session: its heartbeat and its commands carry the page's own id
(``page_id``, one per loaded page). The first page heard of has control; another one's
commands are refused with 409 until it takes over (``POST …/control`` with ``take_over``),
except E-STOP, which any page may send. ``POST …/commands`` is the page's way to send a
command (the same as ``POST …/{command}``, with the page checked); a script without a page
id sends them as before.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect, status
from pydantic import BaseModel, ConfigDict, Field

from exocore.runtime.states import Command
from exocore.validation import ConfigError
from server.app.access import (
    POLICY_VIOLATION,
    SESSION_COOKIE,
    ConsoleDep,
    UserDep,
    accept_session_socket,
    other_station_refusal,
    require_this_station,
    session_for,
)
from server.app.console import Console
from server.app.core.errors import answers, unprocessable
from server.app.core.ids import MAX_ROWID, SessionId
from server.app.core.schemas import CommandOut
from server.app.routers.sessions import _command
from server.app.services import station_relay
from server.app.services.live_sessions import LiveSession, NotControllerError, SessionEndedError
from server.app.services.station_relay import OTHER_STATION

router = APIRouter(tags=["live"])


async def refused_id(ws: WebSocket, session_id: int) -> bool:
    """True (and the socket accepted and closed with 1008, as any other refusal) when
    ``session_id`` cannot name a stored session: outside 1 to 2^63 - 1 it would overflow
    SQLite's integer before the session could be looked up."""
    if 1 <= session_id <= MAX_ROWID:
        return False
    await ws.accept()
    await ws.close(POLICY_VIOLATION, f"no session {session_id} (ids are 1 to 2^63 - 1)")
    return True


def _json(message: dict[str, object]) -> str:
    """JSON has no NaN/inf (a missing torque reading is NaN): they go as null. Besides state
    and fault names, the strings here are the loop's messages and refusal reasons, in words
    that do not spell NaN or Infinity; one that did would read "null" there, still JSON."""
    text = json.dumps(message, default=str)
    return text.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null")


@router.websocket("/api/v1/sessions/{session_id}/live")
async def live(ws: WebSocket, session_id: int) -> None:
    if await refused_id(ws, session_id):
        return
    accepted = await accept_session_socket(ws, session_id)
    if accepted is None:
        return
    console, who, row = accepted
    console.storage.accounts.audit(who.user_id, "watch", "session", session_id)
    elsewhere = other_station_refusal(console, row)
    if elsewhere is not None:
        # Its samples are in that station's loop: relayed from there, to watch.
        if row.station_url and row.station_url.rstrip("/") != (
                console.settings.station_address or "").rstrip("/"):
            await station_relay.relay_live(ws, row, station_relay.credentials(
                ws, SESSION_COOKIE))
            return
        await ws.send_text(json.dumps({"type": "elsewhere", "station": row.station,
                                       "station_url": row.station_url,
                                       "message": elsewhere}))
        await ws.close(OTHER_STATION, elsewhere[:120])
        return
    session = console.sessions.get(session_id)
    if session is None:
        await ws.send_text(json.dumps({"type": "end", "status": row.status,
                                       "outcome": row.outcome}))
        await ws.close(1000)
        return
    viewer = session.add_viewer(asyncio.get_running_loop())

    async def receive() -> None:
        with contextlib.suppress(WebSocketDisconnect):
            while True:
                text = await ws.receive_text()
                # A heartbeat after the loop ended is dropped: the "end" message follows.
                with contextlib.suppress(ValueError, TypeError, AttributeError,
                                         SessionEndedError):
                    if json.loads(text).get("type") == "heartbeat":
                        session.heartbeat()

    receiver = asyncio.create_task(receive())
    try:
        while True:
            getter = asyncio.create_task(viewer.get())
            done, _ = await asyncio.wait({getter, receiver},
                                         return_when=asyncio.FIRST_COMPLETED)
            if getter not in done:
                getter.cancel()
                break  # the client went away
            message = getter.result()
            await ws.send_text(_json(message))
            if message.get("type") == "end":
                await ws.close(1000)
                break
    except (WebSocketDisconnect, RuntimeError, ValueError):
        pass
    finally:
        session.remove_viewer(viewer)
        receiver.cancel()


#: A page's own id: made by the page when it loads (a UUID), never stored.
PageId = Annotated[str, Field(min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_-]+$",
                              description="the page's own id (one per loaded page)")]


class ControlIn(BaseModel):
    page_id: PageId
    take_over: bool = Field(False, description="take control from another page that has it")


class ControlOut(BaseModel):
    controlling: bool = Field(description="this page controls the session now")
    taken_over: bool = Field(description="it took control from another page that had it")


class AdjustIn(BaseModel):
    """The routine's settings to change from the next cycle on; those left out stay."""

    model_config = ConfigDict(extra="forbid")

    cycle_duration: float | None = Field(
        None, description="[s] one ACL repetition (8–120 s) or the gait period (1–60 s)")
    amplitude: float | None = Field(None, description="the gait amplitude A (0–1)")
    rom_scale: tuple[float, float] | None = Field(
        None, description="the ACL knee's and ankle's excursion about rest (knee 0.1–1, "
                          "ankle 0–1)")
    page_id: PageId | None = Field(None, description="the controlling page's id (a "
                                                     "script sends none)")


class AdjustOut(BaseModel):
    id: int
    from_cycle: int = Field(description="the first repetition or cycle (1-based) the new "
                                        "settings run in")
    unit: str
    settings: dict[str, list[Any]] = Field(description="{setting: [before, after]} (SI)")
    routine_s: float = Field(description="[s] the routine's length with the change")
    state: str


class PageCommandIn(BaseModel):
    command: Literal["start", "pause", "resume", "stop", "estop", "acknowledge"]
    page_id: PageId


def _running(console: Console, session_id: int, status_: str) -> LiveSession:
    live = console.sessions.get(session_id)
    if live is None:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"session {session_id} is not running (status {status_})")
    return live


@router.post("/api/v1/sessions/{session_id}/control",
             responses=answers(404, 409, _409="another page controls the session"))
def control(session_id: SessionId, body: ControlIn, who: UserDep,
            console: ConsoleDep) -> ControlOut:
    """Take control of a running session on this page: granted when no page has it, this
    one has, the one that had it has gone quiet, or ``take_over``; else 409."""
    row = session_for(console, who, session_id)
    require_this_station(console, row)
    live = _running(console, session_id, row.status)
    try:
        taken = live.claim(body.page_id, body.take_over)
    except SessionEndedError as exc:  # another page controls it, or the loop has ended
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    if taken:
        console.storage.events.add(session_id, "take_over", {}, t=live.last_t,
                                   user_id=who.user_id)
        console.storage.accounts.audit(who.user_id, "take_over", "session", session_id)
    return ControlOut(controlling=True, taken_over=taken)


@router.post("/api/v1/sessions/{session_id}/control/release", status_code=204,
             responses=answers(404))
def release(session_id: SessionId, body: ControlIn, who: UserDep,
            console: ConsoleDep) -> None:
    """This page lets go of the session (it is being closed or left)."""
    session_for(console, who, session_id)
    live = console.sessions.get(session_id)
    if live is not None:
        live.release_control(body.page_id)


@router.post("/api/v1/sessions/{session_id}/commands",
             responses=answers(404, 409, _409="refused: not running, another page controls "
                                              "it, or the loop refuses it now (the reason)"))
def page_command(session_id: SessionId, body: PageCommandIn, who: UserDep,
                 console: ConsoleDep) -> CommandOut:
    """A command from the page that controls the session (E-STOP from any page)."""
    row = session_for(console, who, session_id)
    require_this_station(console, row)
    command = Command(body.command)
    if command is not Command.ESTOP:
        try:
            _running(console, session_id, row.status).check_control(body.page_id)
        except NotControllerError as exc:
            raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    return _command(session_id, command, who, console)


@router.post("/api/v1/sessions/{session_id}/adjust",
             responses=answers(404, 409, _409="not running, another page controls it, or "
                                              "the loop's state takes no change now"))
def adjust_session(session_id: SessionId, body: AdjustIn, who: UserDep,
                   console: ConsoleDep) -> AdjustOut:
    """Change the routine between cycles: the gait period and amplitude, or the ACL
    repetition's duration and excursion. Checked by name and range, then previewed as a new
    session with them would be (422 naming the setting when either refuses), then sent: the
    loop runs them from the next cycle on, blended in at its start. Recorded as an
    ``adjusted`` event; the report lists it."""
    row = session_for(console, who, session_id)
    require_this_station(console, row)
    live = _running(console, session_id, row.status)
    changes = body.model_dump(exclude_none=True, exclude={"page_id"})
    try:
        detail = live.adjust(changes, body.page_id)
    except ConfigError as err:
        raise unprocessable(["body", err.field.split(".")[-1].split("[")[0]], str(err),
                            "config_error") from None
    except SessionEndedError as exc:  # NotControllerError and CommandRefusedError too
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    console.storage.accounts.audit(who.user_id, "adjust", "session", session_id,
                                   {"settings": detail["settings"],
                                    "from_cycle": detail["from_cycle"]})
    return AdjustOut(id=session_id, **detail, state=live.state.value)
