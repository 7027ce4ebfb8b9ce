"""Security headers on every response of the console's two origins.

The console's own pages are plain ES modules and a stylesheet: its Content-Security-Policy
admits scripts, styles and connections of its own origin only (no inline script or style,
no ``eval``), frames only from itself (``/viewer/{view}/``, which redirects) and the 3D
viewer's origin, and lets no other site frame it. The viewer's origin serves viser's
self-contained client, whose one HTML page carries its scripts and styles inline and
compiles WebAssembly: there the policy names who may frame it (the console) and what it may
reach (its own origin, whose WebSocket the console proxies), nothing more.

Everything under ``/api/`` is patient data or an export of it: ``Cache-Control: no-store``
keeps it out of the browser's and any proxy's caches. FastAPI's ``/docs`` page loads its
scripts from a CDN and inlines one, so it gets only the framing rule.
"""

from __future__ import annotations

import re

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

#: The host part of a Host header we echo into a policy (anything else is left out).
_HOST = re.compile(r"^[A-Za-z0-9.\-]+$|^\[[0-9A-Fa-f:.]+\]$")
COMMON = {"X-Content-Type-Options": "nosniff", "Referrer-Policy": "no-referrer"}
DOCS_PATHS = ("/docs", "/redoc")


def _host_name(scope: Scope) -> str | None:
    for name, value in scope.get("headers", ()):
        if name == b"host":
            host = value.decode("latin-1")
            name_part = host.rsplit(":", 1)[0] if not host.endswith("]") else host
            if host.startswith("[") and "]:" in host:
                name_part = host.split("]:", 1)[0] + "]"
            return name_part if _HOST.match(name_part) else None
    return None


def _origins(scope: Scope, port: int | None) -> str:
    """``http(s)://<the Host the browser used>:port`` (both schemes: behind a TLS proxy the
    scheme the browser sees is not ours to know)."""
    host = _host_name(scope)
    if host is None or not port:
        return ""
    return f"http://{host}:{port} https://{host}:{port}"


def console_policy(scope: Scope) -> str:
    viewer_port = getattr(scope["app"].state, "viewer_port", None)
    frames = _origins(scope, viewer_port)
    return ("default-src 'self'; script-src 'self'; style-src 'self'; "
            "img-src 'self' data: blob:; font-src 'self'; connect-src 'self'; "
            f"worker-src 'self' blob:; frame-src 'self' {frames}; "
            "frame-ancestors 'none'; object-src 'none'; base-uri 'none'; "
            "form-action 'self'")


def viewer_policy(scope: Scope, console_port: int) -> str:
    framers = _origins(scope, console_port)
    # viser's client compiles WebAssembly (its scene decoders): 'wasm-unsafe-eval' allows that
    # and nothing else of eval.
    return ("default-src 'self'; script-src 'self' 'unsafe-inline' 'wasm-unsafe-eval' blob:; "
            "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
            "font-src 'self' data:; connect-src 'self' blob: data:; worker-src 'self' blob:; "
            f"frame-ancestors {framers or chr(39) + 'none' + chr(39)}; object-src 'none'; "
            "base-uri 'none'; form-action 'none'")


class SecurityHeaders:
    """Pure ASGI middleware: the headers above on every HTTP response. ``viewer_of``: the
    console's port when this is the viewer's origin (None: the console itself)."""

    def __init__(self, app: ASGIApp, viewer_of: int | None = None) -> None:
        self.app = app
        self.viewer_of = viewer_of

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path: str = scope["path"]
        if self.viewer_of is not None:
            policy = viewer_policy(scope, self.viewer_of)
        elif path.startswith(DOCS_PATHS):
            policy = "frame-ancestors 'none'"
        else:
            policy = console_policy(scope)
        no_store = path.startswith("/api/")

        async def with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in COMMON.items():
                    headers[name] = value
                headers["Content-Security-Policy"] = policy
                if self.viewer_of is None:
                    headers["X-Frame-Options"] = "DENY"
                if no_store:
                    headers["Cache-Control"] = "no-store"
            await send(message)

        await self.app(scope, receive, with_headers)
