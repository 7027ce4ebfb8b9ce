"""What the running server holds: settings, database and its repositories, controller
catalogue, running sessions.

One :class:`Console` per app, built in the lifespan (nothing at import time) and reached by
the routes through ``request.app.state.console``.
"""

from __future__ import annotations

import logging
import secrets
from dataclasses import dataclass, field
from urllib.parse import urlsplit

from exocore.catalogue import Catalogue
from server.app.core.hosts import LOOPBACK_HOSTS, is_loopback
from server.app.core.security import LoginThrottle, Passwords
from server.app.core.settings import Settings
from server.app.services.live_sessions import RunningSessions
from server.storage import Database, Storage

logger = logging.getLogger(__name__)



@dataclass
class Console:
    settings: Settings
    db: Database
    storage: Storage
    catalogue: Catalogue
    sessions: RunningSessions
    limiter: LoginThrottle
    passwords: Passwords
    #: The one-time setup secret while no user exists (None afterwards).
    setup_token: str | None = None
    interrupted_at_start: list[int] = field(default_factory=list)

    @property
    def secure_cookies(self) -> bool:
        """Cookies are Secure unless both the listen address and the public URL are this
        machine's own (a console on loopback over plain HTTP): anywhere else a cookie must
        never travel unencrypted."""
        public = urlsplit(self.settings.base_url)
        return self.settings.secure_cookies or public.scheme == "https" or not (
            is_loopback(self.settings.host) and is_loopback(public.hostname or ""))

    @property
    def needs_setup(self) -> bool:
        return self.setup_token is not None

    def still_needs_setup(self) -> bool:
        """True while no user exists. On a shared database another station may make the
        first administrator: this one's setup link then ends at the next request rather
        than refusing everything with 503 until it is restarted."""
        if self.setup_token is not None and self.storage.accounts.count_users() > 0:
            self.setup_token = None
            logger.info("an administrator exists (made on another station): setup is over")
        return self.setup_token is not None

    def new_setup_token(self) -> str:
        self.setup_token = secrets.token_urlsafe(24)
        return self.setup_token

    def allowed_origins(self, host_header: str | None) -> set[str]:
        """Origins whose pages may use our cookies on a WebSocket: the public URL, the
        configured extras, and the loopback address the request was sent to (a DNS-rebound
        name is not loopback, so it is not allowed)."""
        allowed = {self.settings.base_url.rstrip("/"), *self.settings.allowed_origins}
        if host_header:
            name = urlsplit(f"http://{host_header}").hostname or ""
            if name in LOOPBACK_HOSTS or f"[{name}]" in LOOPBACK_HOSTS:
                allowed.add(f"http://{host_header}")
        return allowed
