"""The 3D views inside the console app: live views fed by the running session, replays
posed by the scrubber, all behind the console's login (its cookie, its clinic check).

Routes of the console (:data:`router`, included by ``create_app`` before the static pages):

* ``GET /viewer/{view}/``: a 307 to the same path on the viewer origin (the console's host,
  the viewer's port: :mod:`server.viewer.origin`), after the login check;
* ``POST /viewer/replay/{session}``: open a replay view of a recorded session (its own
  viser server: two browsers can replay different sessions, or the same one at different
  moments); ``POST /viewer/{view}/seek`` poses it at session time ``t``;
  ``POST /viewer/{view}/close`` closes it; ``GET /viewer/{view}/stats``: its pose updates
  and clients so far (``exoconsole bench live``); ``GET /viewer/{view}/pose``: what it
  draws now, read back from its scene (audited);
* ``GET /setup``: the console page (the server prints its one-time link as ``/setup``).

Routes of the viewer origin (:data:`viewer_router`, the only ones its port answers):

* ``GET /viewer/{view}/`` and ``WS /viewer/{view}``: viser's page and its socket. A live
  view (``live-{session}``) is opened on the first visit and fed from the session's live
  stream (the same decimated samples the charts get, at most :data:`POSE_RATE_HZ`). The
  socket's Origin must be the viewer origin itself (:func:`viewer_origins`).
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from fastapi import APIRouter, FastAPI, HTTPException, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse, Response
from pydantic import BaseModel, ConfigDict, Field
from starlette.requests import HTTPConnection

from exocore.models.device import DeviceSpec
from exocore.service import leg_names
from exocore.session import ROUTINE_DEVICES, SessionConfig
from server.app.access import UserDep, authenticate, session_for
from server.app.console import Console
from server.app.core.ids import MAX_ROWID, SessionId
from server.app.services import recordings
from server.storage.sessions import SessionRow
from server.viewer.origin import viewer_base, with_port
from server.viewer.proxy import ViewerRegistry, proxy_socket, refuse, viewer_page
from server.viewer.scene import SessionScene
from server.viewer.urdf import session_urdfs

log = logging.getLogger(__name__)

#: Pose updates sent to the 3D view per second at most: a screen shows 60, the eye needs
#: far fewer for a leg moving at gait speed, and each update is one scene message per link.
POSE_RATE_HZ = 30.0
#: Replay poses come from the recording decimated to this rate.
REPLAY_RATE_HZ = 100.0
#: Open replay views at most (each one is a viser server); the oldest closes first.
MAX_REPLAYS = 8
#: [s] a live view stays open this long after its session ended (the page still shows the
#: leg's last pose while the therapist reads the end), then its viser server closes: one
#: left per session would pile up servers, threads and ports over a clinic day.
LIVE_LINGER_S = 60.0

router = APIRouter(tags=["viewer"])


@dataclass
class _Replay:
    clinic_id: int
    session_id: int
    t: np.ndarray
    q: dict[str, np.ndarray]  # by leg, model radians (n, 2)
    q_ref: dict[str, np.ndarray]


@dataclass
class ConsoleViews:
    """The app's open 3D views: one viser server each (see :mod:`server.viewer.scene`)."""

    registry: ViewerRegistry = field(default_factory=ViewerRegistry)
    live_clinic: dict[str, int] = field(default_factory=dict)
    feeders: dict[str, asyncio.Task[None]] = field(default_factory=dict)
    replays: dict[str, _Replay] = field(default_factory=dict)
    counter: itertools.count[int] = field(default_factory=lambda: itertools.count(1))
    lock: threading.Lock = field(default_factory=threading.Lock)
    linger_s: float = LIVE_LINGER_S  # [s] see LIVE_LINGER_S

    def close_live(self, view_id: str, scene: SessionScene) -> None:
        """Close ``view_id`` if it is still ``scene`` (not a newer view under the id)."""
        with self.lock:
            if self.registry.get(view_id) is not scene:
                return
        self.registry.remove(view_id)

    def close_all(self) -> None:
        for task in self.feeders.values():
            task.cancel()
        self.feeders.clear()
        self.registry.close_all()


def views_of(app: FastAPI) -> ConsoleViews:
    """The app's views, made on first use (nothing is built at import time)."""
    views: ConsoleViews | None = getattr(app.state, "viewers", None)
    if views is None:
        views = ConsoleViews()
        app.state.viewers = views
    return views


def close_views(app: FastAPI) -> None:
    """Stop every viewer server (the app's lifespan calls this on shutdown)."""
    views: ConsoleViews | None = getattr(app.state, "viewers", None)
    if views is not None:
        views.close_all()


def _session_config(row: SessionRow) -> SessionConfig:
    config = row.config
    return SessionConfig.from_dict(config.get("session", config))


def _scene_for(row: SessionRow, legs_run: str | None = None) -> SessionScene:
    """The scene of a stored session: its legs as the runtime ran them (or ``legs_run``)."""
    urdfs = session_urdfs(_session_config(row))
    run = legs_run or row.legs_run or "both"
    legs = [leg for leg in urdfs if leg in leg_names(run)]
    return SessionScene({leg: urdfs[leg] for leg in legs or urdfs})


def _to_model(device: DeviceSpec, q_deg: list[list[float | None]]) -> np.ndarray:
    arr = np.array([[math.nan if v is None else v for v in row] for row in q_deg], dtype=float)
    return np.asarray(device.to_model(np.radians(arr)))


class _Poser:
    """Poses a live scene on a thread of its own, the newest pose only, at most
    :data:`POSE_RATE_HZ`.

    Why not on the event loop: posing both legs (measured and ghost) costs about 13 ms of
    Python (viser's URDF forward kinematics) per update on the 2-core test machine; at 30 Hz
    on the event loop that held it for 40 % of the time, and the heartbeats it relays to
    the loop then arrived up to 2 s apart (the loop stops the leg after 1 s without one).
    On a thread the event loop keeps running between the interpreter's switches (5 ms).
    """

    def __init__(self, scene: SessionScene, device: DeviceSpec, name: str) -> None:
        self.scene = scene
        self.device = device
        self._latest: dict[str, tuple[float, list[float | None], list[float | None]]] = {}
        self._wake = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def offer(self, leg: str, t: float, q_deg: list[float | None],
              q_ref_deg: list[float | None]) -> None:
        """The newest sample of ``leg``: its session time [s], its measured and reference
        angles [clinical degrees]."""
        self._latest[leg] = (t, q_deg, q_ref_deg)  # one dict store: atomic under the GIL
        self._wake.set()

    def close(self) -> None:
        self._closed = True
        self._wake.set()

    def _run(self) -> None:
        shown: dict[str, tuple[float, list[float | None], list[float | None]]] = {}
        while True:
            self._wake.wait()
            self._wake.clear()
            if self._closed:
                return
            latest = dict(self._latest)
            if set(latest) != set(self.scene.legs) or \
                    {leg: v[1:] for leg, v in latest.items()} == \
                    {leg: v[1:] for leg, v in shown.items()}:
                continue  # a leg that does not move is not redrawn (each update re-renders)
            q = {leg: _to_model(self.device, [v[1]])[-1] for leg, v in latest.items()}
            q_ref = {leg: _to_model(self.device, [v[2]])[-1] for leg, v in latest.items()}
            if all(np.all(np.isfinite(q[leg])) and np.all(np.isfinite(q_ref[leg]))
                   for leg in q):
                shown = latest
                try:
                    self.scene.show(q, q_ref, {leg: v[0] for leg, v in latest.items()})
                except Exception:  # a closed scene: the feed ends it
                    log.debug("pose update failed", exc_info=True)
            time.sleep(1.0 / POSE_RATE_HZ)


async def _feed(views: ConsoleViews, view_id: str, console: Console, session_id: int,
                scene: SessionScene, device: DeviceSpec) -> None:
    """Pose the live scene from the session's live stream (on a :class:`_Poser`)."""
    live = console.sessions.get(session_id)
    if live is None:
        return
    viewer = live.add_viewer(asyncio.get_running_loop())
    poser = _Poser(scene, device, f"pose-{view_id}")
    try:
        while True:
            message = await viewer.get()
            kind = message.get("type")
            if kind == "end":
                break
            if kind == "samples" and message.get("t"):
                poser.offer(message["leg"], float(message["t"][-1]), message["q_deg"][-1],
                            message["q_ref_deg"][-1])
    finally:
        poser.close()
        live.remove_viewer(viewer)
    try:
        await asyncio.sleep(views.linger_s)  # the session has ended: its last pose a while
        await run_in_threadpool(views.close_live, view_id, scene)
    finally:
        views.feeders.pop(view_id, None)


def _clinic_may_watch(console: Console, conn: HTTPConnection, view_id: str,
                      views: ConsoleViews) -> bool | None:
    """True when the caller may watch the view; None when nobody is logged in (401);
    False when the view is missing or another clinic's (404, like the API: another
    clinic's object is not told apart from a missing one)."""
    who = authenticate(console, conn.headers, conn.cookies)
    if who is None:
        return None
    if view_id.startswith("live-"):
        session_id = live_session_id(view_id)
        if session_id is None:
            return False
        return console.storage.sessions.get(session_id, clinic_id=who.clinic_id) is not None
    replay = views.replays.get(view_id)
    return replay is not None and replay.clinic_id == who.clinic_id


def live_session_id(view_id: str) -> int | None:
    """The session of a live view's id (``live-<session id>``, ASCII digits, 1 to 2^63 - 1:
    past that SQLite's integer overflows); None for anything else."""
    digits = view_id[5:] if view_id.startswith("live-") else ""
    if not (digits.isascii() and digits.isdigit()) or len(digits) > 19:
        return None
    session_id = int(digits)
    return session_id if 1 <= session_id <= MAX_ROWID else None


def _refusal(allowed: bool | None, view_id: str) -> HTTPException:
    if allowed is None:
        return HTTPException(status_code=401, detail="log in to watch this session")
    return HTTPException(status_code=404, detail=f"no 3D view {view_id!r} for this login")


async def _open_live(request: HTTPConnection, view_id: str) -> SessionScene | None:
    """The live view of a running session, opened (and fed) on first use."""
    views = views_of(request.app)
    scene = views.registry.get(view_id)
    if scene is not None or not view_id.startswith("live-"):
        return scene
    console: Console = request.app.state.console
    session_id = live_session_id(view_id)
    if session_id is None or console.sessions.get(session_id) is None:
        return None
    # The view's own row, for its scene: who may watch it is checked per connection
    # (:func:`_clinic_may_watch`, scoped by the watcher's clinic).
    row = await run_in_threadpool(partial(console.storage.sessions.get, session_id,
                                          clinic_id=None))
    if row is None:
        return None
    scene = await run_in_threadpool(_scene_for, row)
    with views.lock:
        existing = views.registry.get(view_id)
        if existing is None:
            views.registry.add(view_id, scene)
    if existing is not None:
        scene.close()
        return existing
    device = ROUTINE_DEVICES[_session_config(row).routine]
    views.feeders[view_id] = asyncio.get_running_loop().create_task(
        _feed(views, view_id, console, session_id, scene, device))
    return scene


@router.get("/setup", include_in_schema=False)
async def setup_page(request: Request) -> RedirectResponse:
    # The printed one-time link is /setup?token=…; the page's route for it is #/setup.
    return RedirectResponse(f"/#/setup?{request.url.query}", status_code=307)


@router.get("/viewer/{view_id}", include_in_schema=False)
async def viewer_slash(view_id: str) -> RedirectResponse:
    return RedirectResponse(f"/viewer/{view_id}/", status_code=307)


def viewer_port(conn: HTTPConnection) -> int:
    """The port the viewer origin listens on (the app's lifespan started it)."""
    port: int | None = getattr(conn.app.state, "viewer_port", None)
    if not port:
        raise HTTPException(status_code=503, detail="the 3D view's listener is not running")
    return port


@router.get("/viewer/{view_id}/", include_in_schema=False)
async def page_redirect(view_id: str, request: Request) -> RedirectResponse:
    """The console's address of a view: on to the viewer origin (see server/viewer/origin.py:
    a renderer process of its own), after the same login check the page itself makes."""
    console: Console = request.app.state.console
    views = views_of(request.app)
    allowed = await run_in_threadpool(_clinic_may_watch, console, request, view_id, views)
    if not allowed:
        raise _refusal(allowed, view_id)
    base = viewer_base(request, viewer_port(request))
    return RedirectResponse(f"{base}/viewer/{view_id}/", status_code=307,
                            headers={"Cache-Control": "no-store"})


#: The viewer origin's routes (its port answers nothing else): viser's page and its socket.
viewer_router = APIRouter(tags=["viewer"])


@viewer_router.get("/viewer/{view_id}", include_in_schema=False)
async def viewer_origin_slash(view_id: str) -> RedirectResponse:
    # viser's client derives its socket URL from the page URL; keep one canonical page.
    return RedirectResponse(f"/viewer/{view_id}/", status_code=307)


@viewer_router.get("/viewer/{view_id}/", include_in_schema=False)
async def page(view_id: str, request: Request) -> Response:
    console: Console = request.app.state.console
    views = views_of(request.app)
    allowed = await run_in_threadpool(_clinic_may_watch, console, request, view_id, views)
    if not allowed:
        raise _refusal(allowed, view_id)
    return viewer_page(await _open_live(request, view_id), view_id)


def viewer_origins(console: Console, host_header: str | None, port: int) -> set[str]:
    """Origins whose pages may open a view's socket: the viewer origin as reached from
    each origin the console allows (its own port replaced by the viewer's), nothing else."""
    return {with_port(origin, port) for origin in console.allowed_origins(host_header)}


@viewer_router.websocket("/viewer/{view_id}")
async def socket(websocket: WebSocket, view_id: str) -> None:
    console: Console = websocket.app.state.console
    views = views_of(websocket.app)
    origin = websocket.headers.get("origin")
    port = int(getattr(websocket.app.state, "viewer_port", 0) or 0)
    if origin is None or not port or origin not in viewer_origins(
            console, websocket.headers.get("host"), port):
        log.warning("viewer %s: refused handshake from origin %r", view_id, origin)
        await refuse(websocket, "origin not allowed")
        return
    allowed = await run_in_threadpool(_clinic_may_watch, console, websocket, view_id, views)
    if not allowed:
        await refuse(websocket, "not logged in, or not allowed to watch this session")
        return
    scene = await _open_live(websocket, view_id)
    if scene is None:
        await refuse(websocket, f"no open 3D view {view_id!r}")
        return
    await proxy_socket(websocket, scene)


@router.get("/viewer/{view_id}/stats", include_in_schema=False)
async def view_stats(view_id: str, request: Request, who: UserDep) -> dict[str, Any]:
    """How many pose updates the view has sent and to how many clients (bench live)."""
    console: Console = request.app.state.console
    views = views_of(request.app)
    scene = views.registry.get(view_id)
    if scene is None or not await run_in_threadpool(_clinic_may_watch, console, request,
                                                     view_id, views):
        raise HTTPException(status_code=404, detail=f"no open 3D view {view_id!r}")
    return {"view": view_id, "pose_updates": scene.pose_updates, "clients": scene.clients}


def _view_session(views: ConsoleViews, view_id: str) -> int | None:
    """The session a view draws (a live view's id says it; a replay knows it)."""
    replay = views.replays.get(view_id)
    return replay.session_id if replay is not None else live_session_id(view_id)


@router.get("/viewer/{view_id}/pose", include_in_schema=False)
async def view_pose(view_id: str, request: Request, who: UserDep) -> dict[str, Any]:
    """What the view draws now, read back from its scene: per leg its joints, the measured
    pose (``q``) and the ghost's (``q_ref``) [rad, model coordinates, as the recorded
    samples' ``q`` and ``q_ref``], and ``t`` [s], the session time of the sample they
    came from. A read of the session's data: audited."""
    console: Console = request.app.state.console
    views = views_of(request.app)
    scene = views.registry.get(view_id)
    session_id = _view_session(views, view_id)
    if scene is None or session_id is None or not await run_in_threadpool(
            _clinic_may_watch, console, request, view_id, views):
        raise HTTPException(status_code=404, detail=f"no open 3D view {view_id!r}")
    drawn = await run_in_threadpool(scene.drawn)
    await run_in_threadpool(console.storage.accounts.audit, who.user_id, "read_view_pose",
                            "session", session_id)
    return {"view": view_id, "session_id": session_id, "pose_updates": scene.pose_updates,
            "legs": drawn}


class ReplayOut(BaseModel):
    view: str
    t0: float
    t1: float
    legs: list[str]


class SeekIn(BaseModel):
    # Strict: lax mode reads true as 1.0 s.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)
    t: float = Field(ge=0.0, le=1e6, description="[s] session time")


def _load_replay(console: Console, row: SessionRow, clinic_id: int) -> _Replay:
    every = max(1, round(float(row.rate_hz or 1000.0) / REPLAY_RATE_HZ))
    legs = {leg: recordings.decimate(arr, every) for leg, arr in
            recordings.read_samples(console.storage.samples, row.id,
                                    clinic_id=clinic_id).items()}
    legs = {leg: arr for leg, arr in legs.items() if arr.size}
    if not legs:
        raise HTTPException(status_code=409, detail=f"session {row.id} has no samples")
    first = next(iter(legs.values()))
    return _Replay(clinic_id, row.id, first["t"].copy(),
                   {leg: arr["q"].copy() for leg, arr in legs.items()},
                   {leg: arr["q_ref"].copy() for leg, arr in legs.items()})


def _pose_at(scene: SessionScene, replay: _Replay, t: float) -> None:
    i = int(np.clip(np.searchsorted(replay.t, t), 0, replay.t.size - 1))
    q = {leg: arr[min(i, len(arr) - 1)] for leg, arr in replay.q.items() if leg in scene.legs}
    q_ref = {leg: arr[min(i, len(arr) - 1)] for leg, arr in replay.q_ref.items()
             if leg in scene.legs}
    if set(q) == set(scene.legs):
        scene.show(q, q_ref, {leg: float(replay.t[i]) for leg in q})


@router.post("/viewer/replay/{session_id}", status_code=201)
async def open_replay(session_id: SessionId, request: Request, who: UserDep) -> ReplayOut:
    console: Console = request.app.state.console
    views = views_of(request.app)
    row = await run_in_threadpool(session_for, console, who, session_id)
    replay = await run_in_threadpool(_load_replay, console, row, who.clinic_id)
    scene = await run_in_threadpool(_scene_for, row, "both")
    view_id = f"replay-{next(views.counter)}"
    with views.lock:
        views.registry.add(view_id, scene)
        views.replays[view_id] = replay
        while len(views.replays) > MAX_REPLAYS:
            oldest = next(iter(views.replays))
            views.replays.pop(oldest)
            views.registry.remove(oldest)
    await run_in_threadpool(_pose_at, scene, replay, float(replay.t[0]))
    console.storage.accounts.audit(who.user_id, "replay", "session", session_id)
    return ReplayOut(view=view_id, t0=float(replay.t[0]), t1=float(replay.t[-1]),
                     legs=sorted(scene.legs))


def _replay_of(request: Request, view_id: str, clinic_id: int
               ) -> tuple[SessionScene, _Replay]:
    views = views_of(request.app)
    replay = views.replays.get(view_id)
    scene = views.registry.get(view_id)
    if replay is None or scene is None or replay.clinic_id != clinic_id:
        raise HTTPException(status_code=404, detail=f"no open replay {view_id!r}")
    return scene, replay


@router.post("/viewer/{view_id}/seek")
async def seek(view_id: str, body: SeekIn, request: Request, who: UserDep) -> dict[str, Any]:
    scene, replay = _replay_of(request, view_id, who.clinic_id)
    await run_in_threadpool(_pose_at, scene, replay, body.t)
    return {"view": view_id, "t": body.t, "pose_updates": scene.pose_updates}


@router.post("/viewer/{view_id}/close", status_code=204)
async def close(view_id: str, request: Request, who: UserDep) -> None:
    _replay_of(request, view_id, who.clinic_id)
    views = views_of(request.app)
    with views.lock:
        views.replays.pop(view_id, None)
    with contextlib.suppress(Exception):
        views.registry.remove(view_id)


__all__ = ["POSE_RATE_HZ", "ConsoleViews", "close_views", "router", "viewer_origins",
           "viewer_port", "viewer_router", "views_of"]
