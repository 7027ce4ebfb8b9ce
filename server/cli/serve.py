"""``exoconsole serve``: the console's web server (FastAPI on uvicorn, SQLite in a folder)."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from server.app.core.settings import Settings
    from server.app.main import create_app

    overrides: dict[str, Any] = {}
    for name in ("host", "port", "viewer_port", "data_dir"):
        value = getattr(args, name)
        if value is not None:
            overrides[name] = value
    if args.demo:
        overrides["demo"] = True
    settings = Settings(**overrides)
    # The setup link and demo login are logged at WARNING by the app; make sure they show.
    logging.getLogger("server").setLevel(logging.INFO)
    from server.storage.db import redacted_url

    where = settings.database
    database = str(where.resolve()) if isinstance(where, Path) else redacted_url(where)
    sys.stderr.write(f"exoconsole: serving on {settings.base_url} as station "
                     f"{settings.station} (database {database})\n")
    if not settings.secure_cookies and not _on_loopback(settings):
        sys.stderr.write("exoconsole: not on loopback, so the login cookie is Secure: serve "
                         "it over HTTPS (a reverse proxy named in EXO_TRUSTED_PROXIES)\n")
    # uvicorn believes X-Forwarded-For from 127.0.0.1 unless told otherwise; a client on this
    # machine could then name any address to the sign-in throttle. Only named proxies count.
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port,
                log_level="warning", ws="websockets",
                proxy_headers=bool(settings.trusted_proxies),
                forwarded_allow_ips=",".join(settings.trusted_proxies) or "")
    return 0


def _on_loopback(settings: Any) -> bool:
    from urllib.parse import urlsplit

    from server.app.core.hosts import is_loopback

    return is_loopback(settings.host) and is_loopback(
        urlsplit(settings.base_url).hostname or "")


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("serve", help="start the console's web server and REST API",
                              description=(__doc__ or "").split("\n")[0])
    p.add_argument("--demo", action="store_true",
                   help="add synthetic patients with recorded sessions and a demo login")
    p.add_argument("--host", default=None, help="listen address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default 8000)")
    p.add_argument("--viewer-port", type=int, default=None,
                   help="port of the 3D views' own origin on the same host (default: any free "
                        "port; the console page is sent there)")
    p.add_argument("--data-dir", type=Path, default=None,
                   help="folder of the SQLite database (default ./exoconsole-data)")
    p.set_defaults(func=cmd_serve)
