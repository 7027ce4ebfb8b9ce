"""``/api/v1/sessions``: preview, create and start, control, notes, samples, events, export.

A session is created from a patient and a request (:class:`SessionIn`); the exact runtime
configuration is planned from both (:mod:`server.app.services.session_configs`) and stored with the
session before its loop starts. A hardware start needs a passing preview of that exact
configuration (same hash) for that patient; the simulator does not (it is the preview's own
machine).
"""

from __future__ import annotations

import time
from collections.abc import AsyncIterator
from dataclasses import asdict
from importlib.metadata import version
from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, Field

from exocore.runtime.states import Command
from exocore.service import leg_names, one_leg_note
from exocore.validation import ConfigError
from server.app.access import (
    ConsoleDep,
    Principal,
    UserDep,
    patient_for,
    require_this_station,
    session_for,
)
from server.app.console import Console
from server.app.core.errors import ErrorOut, answers, from_config_error, unprocessable
from server.app.core.ids import MAX_ROWID, SessionId
from server.app.core.schemas import (
    CommandOut,
    EventOut,
    MarkerIn,
    PreviewOut,
    SessionIn,
    SessionOut,
    SessionPage,
    SessionPatch,
)
from server.app.routers.routines import custom_routine_for
from server.app.services import exports, recordings
from server.app.services.live_sessions import SessionEndedError
from server.app.services.session_configs import PlannedSession, plan_session
from server.app.services.session_preview import preview
from server.storage.patients import Patient
from server.storage.sessions import KEEP, SessionRow

router = APIRouter(prefix="/api/v1/sessions", tags=["sessions"], responses=answers(401))

#: Commands the API forwards to the loop, and who is audited for them.
AUDITED_COMMANDS = frozenset({"start", "stop", "estop", "acknowledge"})


def _plan(console: Console, who: Principal, body: SessionIn
          ) -> tuple[Patient, PlannedSession]:
    patient = patient_for(console, who, body.patient_id)
    if patient.archived:
        raise unprocessable(["body", "patient_id"], f"patient {body.patient_id} is archived")
    if body.controller is not None and body.controller not in console.catalogue.specs:
        raise unprocessable(["body", "controller"], "controller must be one of "
                            f"{', '.join(console.catalogue.names)}; got {body.controller!r}")
    # Python mode, not JSON mode: JSON mode writes a NaN or inf inside the free-form
    # sections (options, limits, hardware, faults) as null, which the core would read as
    # "the default" or report as "got None"; the core refuses them by name and range.
    request = body.model_dump()
    routine = custom_routine_for(console, who, patient.id, body.custom_routine_id)
    request["custom_routine"] = None if routine is None else asdict(routine)
    try:
        return patient, plan_session(patient.profile, request, console.catalogue)
    except ConfigError as err:
        if err.field.startswith("routine_table"):
            # The stored routine no longer fits (the patient's ROM changed since the upload).
            raise unprocessable(["body", "custom_routine_id"], f"custom routine "
                                f"{body.custom_routine_id}: {err}", "config_error") from None
        raise from_config_error(err, {"options": body.options, "gains": body.gains}) from None


class LoopHealthOut(BaseModel):
    """How well the session's control loop kept its time (exocore.service.loop_health):
    lateness in µs as the fields say, the rest counts."""

    verdict: Literal["good", "poor"] = Field(
        description="poor: a deadline missed, a period skipped, or lateness p99 above the "
                    "bound — the session's results may be affected")
    poor: bool
    partial: bool = Field(description="from the recorded samples alone (the session was "
                                      "interrupted; its loop's own counts were lost)")
    reasons: list[str] = Field(description="plain words, one per broken rule")
    message: str | None = Field(description="the flag a report shows (null when good)")
    periods_run: int
    missed_deadlines: int | None = Field(description="null: not known (partial)")
    skipped_periods: int
    skip_gaps: list[list[int]] = Field(description="[first skipped period, how many] per "
                                                   "gap (the first 100)")
    lateness_p50_us: float | None
    lateness_p99_us: float | None
    lateness_max_us: float | None
    lateness_p99_bound_us: float


class SessionRecordOut(SessionOut):
    """A session with its loop's health (null while it runs)."""

    loop_health: LoopHealthOut | None = None


class SessionRecordPage(SessionPage):
    items: list[SessionRecordOut]  # type: ignore[assignment]


def session_out(row: SessionRow, console: Console, compute_health: bool = True
                ) -> SessionRecordOut:
    """The API's session. An ended session with no stored loop health (interrupted, or
    recorded before the health was stored) gets it from its recording here, once
    (``compute_health``; the list computes it only for interrupted sessions, so that a
    page of old sessions does not read every recording)."""
    if compute_health or row.status == "interrupted":
        row = recordings.with_loop_health(console.storage, row)
    live = console.sessions.get(row.id)
    note = None
    if row.legs_requested != row.legs_run:
        note = one_leg_note(row.device, row.legs_run)
    columns = asdict(row)
    return SessionRecordOut(**{k: columns[k] for k in SessionRecordOut.model_fields
                               if k in columns and k not in ("live", "bilateral_note")},
                            bilateral_note=note, live=live.snapshot() if live else None)


@router.post("/preview", responses=answers(404, 413))
async def preview_session(body: SessionIn, who: UserDep, console: ConsoleDep) -> PreviewOut:
    """Simulate the exact configuration on the patient's model; the result (and whether it
    passed) is stored: a hardware start needs a passing one."""
    patient, planned = await run_in_threadpool(_plan, console, who, body)
    try:
        result = await run_in_threadpool(preview, planned.runtime)
    except ConfigError as err:
        raise from_config_error(err, {"options": body.options, "gains": body.gains}) from None
    pid = console.storage.previews.add(patient.id, planned.config_hash, result["passed"],
                                       result, who.user_id)
    console.storage.accounts.audit(who.user_id, "preview", "patient", patient.id,
                                   {"preview_id": pid, "passed": result["passed"],
                                    "config_hash": planned.config_hash})
    legs = list(leg_names(planned.legs_run))
    return PreviewOut(id=pid, config_hash=planned.config_hash, legs_run=legs,
                      bilateral_note=planned.bilateral_note,
                      **result)


@router.post("", status_code=201,
             responses={**answers(404, 409, 413, _409="too many sessions running"),
                        503: {"model": ErrorOut, "description": "the loop could not start"}})
def create_session(body: SessionIn, who: UserDep, console: ConsoleDep) -> SessionRecordOut:
    patient, planned = _plan(console, who, body)
    preview_id = console.storage.previews.passing(patient.id, planned.config_hash,
                                                  clinic_id=who.clinic_id)
    if planned.device != "sim" and preview_id is None:
        raise unprocessable(["body", "device"], "a hardware start needs a passing preview of "
                            "this exact configuration (POST /api/v1/sessions/preview)",
                            "preview_required")
    if len(console.sessions) >= console.sessions.max_running:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"{console.sessions.max_running} sessions are already running")
    cfg = planned.runtime
    sid = console.storage.sessions.create(
        patient_id=patient.id, clinic_id=who.clinic_id,
        patient_version=patient.version, created_by=who.user_id, status="starting",
        routine="custom" if body.routine == "custom" else cfg.session.routine,
        device=planned.device, pace=cfg.pace,
        legs_requested=planned.legs_requested, legs_run=planned.legs_run,
        config=cfg.to_dict(), config_hash=planned.config_hash,
        software_version=version("exoconsole"), preview_id=preview_id,
        rate_hz=1.0 / cfg.session.dt)
    console.storage.accounts.audit(who.user_id, "create", "session", sid,
                                   {"patient_id": patient.id, "device": planned.device,
                                    "pace": cfg.pace, "preview_id": preview_id})
    try:
        live = console.sessions.launch(sid, cfg, planned.legs_run)
    except Exception as exc:
        console.storage.sessions.mark_failed(sid, str(exc))
        console.storage.events.add(sid, "failed", {"message": str(exc)}, user_id=who.user_id)
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                            f"the session's loop could not start: {exc}") from None
    console.storage.sessions.mark_ready(sid, list(live.process.internal_names))
    console.storage.events.add(sid, "ready", {"note": planned.bilateral_note} if
                               planned.bilateral_note else {}, user_id=who.user_id)
    if body.start:
        try:
            live.command(Command.START)
        except SessionEndedError as exc:  # the loop ended at once: the session says how
            console.storage.events.add(sid, "command_refused",
                                       {"command": "start", "reason": str(exc)},
                                       user_id=who.user_id)
        else:
            console.storage.events.add(sid, "command", {"command": "start"},
                                       user_id=who.user_id)
            console.storage.accounts.audit(who.user_id, "start", "session", sid)
    row = session_for(console, who, sid)
    return session_out(row, console)


@router.get("")
def list_sessions(who: UserDep, console: ConsoleDep,
                  patient_id: Annotated[int | None, Query(ge=1, le=MAX_ROWID)] = None,
                  status_: Annotated[str | None, Query(alias="status", max_length=20)] = None,
                  offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
                  limit: Annotated[int, Query(ge=1, le=500)] = 50) -> SessionRecordPage:
    rows, total = console.storage.sessions.page(who.clinic_id, patient_id, status_, offset,
                                                limit)
    console.storage.accounts.audit(who.user_id, "list", "session", None,
                                   {"patient_id": patient_id, "ids": [r.id for r in rows]})
    return SessionRecordPage(items=[session_out(r, console, compute_health=False)
                                    for r in rows], total=total, offset=offset, limit=limit)


@router.get("/{session_id}", responses=answers(404))
def read_session(session_id: SessionId, who: UserDep, console: ConsoleDep
                 ) -> SessionRecordOut:
    row = session_for(console, who, session_id)
    console.storage.accounts.audit(who.user_id, "read", "session", session_id)
    return session_out(row, console)


@router.patch("/{session_id}", responses=answers(404, 413))
def update_session(session_id: SessionId, body: SessionPatch, who: UserDep,
                   console: ConsoleDep) -> SessionRecordOut:
    session_for(console, who, session_id)
    values = body.model_dump(exclude_unset=True)
    if values:
        console.storage.sessions.set_therapist_notes(
            session_id, notes=values.get("notes", KEEP),
            pain_score=values.get("pain_score", KEEP),
            comfort_score=values.get("comfort_score", KEEP), clinic_id=who.clinic_id)
    console.storage.accounts.audit(who.user_id, "update", "session", session_id,
                                   {"fields": sorted(values)})
    return session_out(session_for(console, who, session_id), console)


def _command(session_id: int, command: Command, who: Principal, console: Console
             ) -> CommandOut:
    row = session_for(console, who, session_id)
    require_this_station(console, row)  # another station's loop drives it
    live = console.sessions.get(session_id)
    if live is None:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"session {session_id} is not running (status {row.status})")
    # Between the loop's exit and the session leaving the running set, every command
    # (heartbeat included) is the same 409: the loop takes no more.
    try:
        if command is Command.HEARTBEAT:
            live.heartbeat()
        elif command is Command.STOP and live.state.value in ("idle", "faulted", "estopped"):
            if live.has_ended():
                raise SessionEndedError(f"session {session_id} has ended; its loop takes no "
                                        "more commands")
            live.close()  # nothing moves: end the session (the loop makes itself safe)
        else:
            live.command(command)
    except SessionEndedError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from None
    if command is not Command.HEARTBEAT:
        console.storage.events.add(session_id, "command", {"command": command.value},
                                   t=live.last_t, user_id=who.user_id)
        if command.value in AUDITED_COMMANDS:
            console.storage.accounts.audit(who.user_id, command.value, "session", session_id)
    # The loop's own state (its status block), not the drained samples' behind it: the
    # answer to a heartbeat after an E-STOP is what confirms the stop on the page.
    return CommandOut(id=session_id, command=command.value, state=live.loop_state.value,
                      status=live.final_status or live.state.value)


def _command_route(command: Command) -> None:
    def handler(session_id: SessionId, who: UserDep, console: ConsoleDep) -> CommandOut:
        return _command(session_id, command, who, console)
    handler.__name__ = f"{command.value}_session"
    handler.__doc__ = f"Send '{command.value}' to the session's control loop."
    router.add_api_route(f"/{{session_id}}/{command.value}", handler, methods=["POST"],
                         responses=answers(404, 409, _409="the session is not running"))


for _cmd in (Command.START, Command.PAUSE, Command.RESUME, Command.STOP, Command.ESTOP,
             Command.ACKNOWLEDGE, Command.HEARTBEAT):
    _command_route(_cmd)


@router.post("/{session_id}/markers", status_code=201, responses=answers(404, 413))
def add_marker(session_id: SessionId, body: MarkerIn, who: UserDep, console: ConsoleDep
               ) -> EventOut:
    session_for(console, who, session_id)
    live = console.sessions.get(session_id)
    t = body.t if body.t is not None else (live.last_t if live else None)
    console.storage.events.add(session_id, "marker", {"label": body.label}, t=t,
                               user_id=who.user_id)
    console.storage.accounts.audit(who.user_id, "marker", "session", session_id)
    return EventOut(**asdict(console.storage.events.for_session(
        session_id, clinic_id=who.clinic_id)[-1]))


@router.get("/{session_id}/events", responses=answers(404))
def events(session_id: SessionId, who: UserDep, console: ConsoleDep,
           after_id: Annotated[int, Query(ge=0, le=MAX_ROWID)] = 0) -> list[EventOut]:
    session_for(console, who, session_id)
    console.storage.accounts.audit(who.user_id, "read_events", "session", session_id)
    return [EventOut(**asdict(e))
            for e in console.storage.events.for_session(session_id, after_id,
                                                        clinic_id=who.clinic_id)]


def _server_timing(began: float) -> str:
    """The ``Server-Timing`` header: the time spent reading and framing the recording in
    the server (what ``exoconsole bench api`` reports beside the client's whole time)."""
    return f"read;dur={1e3 * (time.perf_counter() - began):.2f}"


@router.get("/{session_id}/samples",
            responses={200: {"content": {"application/json": {},
                                         "application/octet-stream": {}},
                             "description": "JSON columns, or the raw sample records"},
                       **answers(404)})
def samples(session_id: SessionId, who: UserDep, console: ConsoleDep,
            t0: Annotated[float | None, Query(ge=0, le=1e6)] = None,
            t1: Annotated[float | None, Query(ge=0, le=1e6)] = None,
            every: Annotated[int, Query(ge=1, le=100000)] = 1,
            channels: Annotated[str | None, Query(max_length=400)] = None,
            format_: Annotated[Literal["json", "binary", "lz4", "blosc2"],
                              Query(alias="format")] = "json"
            ) -> Response:
    """Samples in ``[t0, t1]`` (session time, s), every ``every``-th period. JSON: the
    chosen ``channels`` (comma-separated sample fields, plus ``q_deg``/``q_ref_deg``
    clinical degrees) per leg. Binary: the core's sample records (numpy dtype in the
    ``X-Sample-Dtype`` header), legs one after another (``X-Leg-Counts``). ``lz4`` and
    ``blosc2``: the whole recording's compressed chunks, framed (see
    :func:`server.app.services.exports.chunk_frames`; ``blosc2`` is the smaller and faster)."""
    row = session_for(console, who, session_id)
    if t0 is not None and t1 is not None and t1 < t0:
        raise unprocessable(["query", "t1"], f"t1 ({t1:g} s) is before t0 ({t0:g} s)")
    chosen = [c.strip() for c in channels.split(",") if c.strip()] if channels else None
    console.storage.accounts.audit(who.user_id, "read_samples", "session", session_id)
    if format_ in exports.STREAM_CODECS:
        if t0 is not None or t1 is not None or every != 1:
            raise unprocessable(["query", "format"], f"format={format_} is the whole "
                                "recording as stored: no t0, t1 or every")
        began = time.perf_counter()
        rows = console.storage.samples.chunks(session_id, None, None, None,
                                              clinic_id=who.clinic_id)
        frames = exports.chunk_frames(rows, format_)

        async def send() -> AsyncIterator[bytes]:
            # The stored chunks as they are: nothing is decompressed or joined here.
            for piece in frames:
                yield piece
        return StreamingResponse(send(), media_type="application/octet-stream", headers={
            **exports.stream_headers(rows, format_),
            "Content-Length": str(sum(len(p) for p in frames)),
            "Server-Timing": _server_timing(began)})
    if format_ == "binary" and t0 is None and t1 is None and every == 1:
        began = time.perf_counter()
        body, headers = exports.binary_samples(recordings.read_raw(
            console.storage.samples, session_id, clinic_id=who.clinic_id))
        return Response(body, media_type="application/octet-stream",
                        headers={**headers, "Server-Timing": _server_timing(began)})
    legs = recordings.read_samples(console.storage.samples, session_id, None, t0, t1, every,
                                   clinic_id=who.clinic_id)
    if format_ == "binary":
        body, headers = exports.binary_samples(legs)
        return Response(body, media_type="application/octet-stream", headers=headers)
    device = recordings.device_for(row.config)
    try:
        doc = {leg: recordings.to_columns(arr, device, chosen) for leg, arr in legs.items()}
    except KeyError as err:
        raise unprocessable(["query", "channels"], f"unknown channel {err.args[0]!r}; "
                            f"one of {', '.join(recordings.CHANNELS)}, q_deg, q_ref_deg"
                            ) from None
    row = recordings.with_loop_health(console.storage, row)
    return Response(exports.json_bytes({"session_id": session_id, "every": every,
                                        "units": recordings.CHANNELS,
                                        "loop_health": row.loop_health, "legs": doc}),
                    media_type="application/json", headers=exports.loop_health_header(row))


@router.get("/{session_id}/export/{kind}",
            responses={200: {"content": {"text/csv": {}, "application/octet-stream": {},
                                         "application/zip": {}, "text/plain": {},
                                         "application/fhir+json": {}},
                             "description": "the export file"}, **answers(404)})
def export(session_id: SessionId, kind: Literal["csv", "mcap", "mot", "bundle", "fhir"],
           who: UserDep, console: ConsoleDep) -> Response:
    row = recordings.with_loop_health(console.storage, session_for(console, who, session_id))
    patient = patient_for(console, who, row.patient_id)
    legs = recordings.read_samples(console.storage.samples, session_id,
                                   clinic_id=who.clinic_id)
    events_ = console.storage.events.for_session(session_id, clinic_id=who.clinic_id)
    console.storage.accounts.audit(who.user_id, f"export_{kind}", "session", session_id)
    body, media, suffix = exports.export(kind, row, patient, legs, events_)
    name = f"session-{session_id}.{suffix}"
    return Response(body, media_type=media,
                    headers={"Content-Disposition": f'attachment; filename="{name}"',
                             **exports.loop_health_header(row)})
