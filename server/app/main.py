"""``create_app(settings)``: the console's FastAPI application.

The lifespan builds everything (nothing is built at import time): the database (migrated),
the controller catalogue, the running-sessions registry; it marks sessions a previous
server left running as ``interrupted``; on an empty database it makes the one-time setup
link; with ``demo`` it adds synthetic patients and recorded sessions. On shutdown it stops
every running session safely and waits for its recording before closing the database.

Until the first administrator exists, only ``/api/v1/health`` and ``/api/v1/setup`` (and
the static pages) answer; every other API path says setup is needed (503).

The 3D views are served on a second port of the same server (``viewer_port``), started and
stopped by the lifespan: a cross-origin iframe renders in a process of its own
(server/viewer/origin.py).
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from exocore.catalogue import default_catalogue
from exocore.validation import ConfigError
from server.app.console import Console
from server.app.core.body_limit import BodyLimit
from server.app.core.errors import from_config_error
from server.app.core.headers import SecurityHeaders
from server.app.core.security import LoginThrottle, Passwords
from server.app.core.settings import RESEARCH_NOTICE, Settings
from server.app.routers import (
    audit,
    auth,
    catalogue,
    health,
    heartbeat,
    live,
    patients,
    reports,
    routines,
    sessions,
    setup,
    users,
    views,
)
from server.app.services.live_sessions import RunningSessions
from server.assets import web_dir
from server.storage import Database, Storage
from server.viewer.origin import ORIGIN_AGENT_CLUSTER, ViewerListener, viewer_app

logger = logging.getLogger(__name__)

#: The static console: the checkout's ``web/``, or the installed package's copy.
WEB_DIR = web_dir()
NOTICE_HEADER = "X-Research-Use"
#: Paths that answer before setup (everything else under /api and the docs waits).
OPEN_BEFORE_SETUP = ("/api/v1/health", "/api/v1/setup")


class SetupGateAndNotice:
    """Pure ASGI middleware (cheaper than ``@app.middleware``, and it leaves WebSockets and
    streamed bodies alone): the research-use header on every response, and the setup gate
    (503 on the API and the docs until the first administrator exists); ``headers``: more
    headers for every response (the viewer origin's ``Origin-Agent-Cluster``)."""

    def __init__(self, app: ASGIApp, headers: dict[str, str] | None = None) -> None:
        self.app = app
        self.headers = {NOTICE_HEADER: RESEARCH_NOTICE, **(headers or {})}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        console: Console | None = getattr(scope["app"].state, "console", None)
        path: str = scope["path"]
        if console is not None and console.needs_setup and (
                path.startswith("/api/") or path in ("/docs", "/openapi.json")) \
                and not path.startswith(OPEN_BEFORE_SETUP) \
                and await run_in_threadpool(console.still_needs_setup):
            response = JSONResponse(
                {"detail": "setup needed: open the one-time setup link `exoconsole serve` "
                           "printed to create the first administrator"}, status_code=503,
                headers={NOTICE_HEADER: RESEARCH_NOTICE})
            await response(scope, receive, send)
            return

        async def with_notice(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in self.headers.items():
                    headers[name] = value
            await send(message)

        await self.app(scope, receive, with_notice)


def setup_link(console: Console) -> str:
    return f"{console.settings.base_url.rstrip('/')}/setup?token={console.setup_token}"


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = Database(settings.database, pool_size=settings.database_pool_size)
        storage = Storage.over(db)
        console = Console(
            settings=settings, db=db, storage=storage, catalogue=default_catalogue(),
            sessions=RunningSessions(storage, settings.max_running_sessions,
                                     settings.flush_seconds, settings.live_rate_hz,
                                     settings.unattended_end_s),
            limiter=LoginThrottle(settings.login_attempts, settings.login_window_s,
                                  settings.login_free_failures, settings.login_delay_s),
            passwords=Passwords(settings.argon2_time_cost, settings.argon2_memory_kib))
        # This station's sessions only: other stations on a shared database run theirs.
        storage.sessions.run_as_station(settings.station, settings.station_address)
        console.interrupted_at_start = storage.sessions.mark_unfinished_interrupted()
        if console.interrupted_at_start:
            logger.warning("sessions interrupted by the previous server's end: %s",
                           console.interrupted_at_start)
        if settings.demo:
            from server.app.services.demo import seed_demo
            seed_demo(console.storage, console.passwords, console.catalogue)
        if console.storage.accounts.count_users() == 0:
            console.new_setup_token()
            logger.warning("no administrator yet: open %s to create one (one-time link)",
                           setup_link(console))
        app.state.console = console
        views.views_of(app).linger_s = settings.live_view_linger_s
        # The 3D views' own origin (a second port): see server/viewer/origin.py.
        viewer = viewer_app(app, [views.viewer_router])
        viewer.add_middleware(SetupGateAndNotice, headers={ORIGIN_AGENT_CLUSTER: "?1"})
        viewer.add_middleware(SecurityHeaders, viewer_of=settings.port)
        listener = ViewerListener(viewer, settings.host, settings.viewer_port)
        try:
            app.state.viewer_port = await listener.start()
        except BaseException:
            console.sessions.shutdown()
            db.close()
            raise
        try:
            yield
        finally:
            await listener.stop()
            views.close_views(app)
            console.sessions.shutdown()
            db.close()

    app = FastAPI(title="exoconsole", version="1", lifespan=lifespan,
                  description=RESEARCH_NOTICE + " The REST API of the therapy console.")

    app.add_middleware(SetupGateAndNotice)
    app.add_middleware(BodyLimit)
    app.add_middleware(SecurityHeaders)

    @app.exception_handler(ConfigError)
    async def config_error(request: Request, exc: ConfigError) -> Response:
        err = from_config_error(exc)
        return JSONResponse({"detail": err.detail}, status_code=err.status_code)

    @app.exception_handler(RequestValidationError)
    async def invalid_request(request: Request, exc: RequestValidationError) -> Response:
        # FastAPI's default, minus the echoed input (it may hold a patient's data or NaN,
        # which JSON cannot carry).
        detail = [{"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")),
                   "type": str(e.get("type", ""))} for e in exc.errors()]
        return JSONResponse({"detail": detail}, status_code=422)

    for module in (health, setup, auth, users, audit, patients, routines, catalogue, sessions,
                   reports, live, heartbeat, views):
        app.include_router(module.router)

    web_dir = settings.web_dir or WEB_DIR
    if (web_dir / "index.html").is_file():
        app.mount("/", StaticFiles(directory=web_dir, html=True), name="web")
    return app
