"""The server's settings: one pydantic-settings class, read from ``EXO_*`` variables."""

from __future__ import annotations

import re
import socket
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from server.storage.db import DEFAULT_POOL_SIZE, database_location

#: Shown in every API response (header) and on every page.
RESEARCH_NOTICE = ("Research use only: exoconsole is not a certified medical device; a "
                   "qualified person must supervise every session on a patient.")

#: What a station id may hold: it is shown in messages and stored with each session.
STATION_ID_PATTERN = re.compile(r"^[A-Za-z0-9._-]{1,64}$")
STATION_ID_RULE = "1 to 64 characters, each a letter A-Z or a-z, a digit, '.', '_' or '-'"


def hostname_station_id(hostname: str | None = None) -> str:
    """The station id of a console not told one: this computer's host name (``hostname``:
    another), with any character a station id may not hold as ``-``, cut to 64."""
    name = re.sub(r"[^A-Za-z0-9._-]", "-", hostname or socket.gethostname())[:64]
    return name or "station"


class Settings(BaseSettings):
    """Everything ``exoconsole serve`` can be told (flags override the environment)."""

    # hide_input_in_errors: a refused EXO_DATABASE_URL may hold a password; the message
    # names the setting and shows the URL with the password replaced.
    model_config = SettingsConfigDict(env_prefix="EXO_", extra="forbid",
                                      hide_input_in_errors=True)

    data_dir: Path = Field(default=Path("exoconsole-data"),
                           description="where the SQLite database lives (unless "
                                       "EXO_DATABASE_URL names another database)")
    database_url: str | None = Field(
        default=None,
        description="the database: postgresql://[user[:password]@]host[:port]/name (a "
                    "clinic's shared PostgreSQL server, which several consoles may use at "
                    "once) or sqlite:///PATH (a SQLite file; sqlite:////abs/path for an "
                    "absolute one); unset: the SQLite file exoconsole.sqlite3 in data_dir")
    database_pool_size: int = Field(default=DEFAULT_POOL_SIZE, ge=1, le=200,
                                    description="PostgreSQL only: reader connections this "
                                                "console opens at most")
    station_id: str | None = Field(
        default=None,
        description="this console's name among the stations sharing one database (" +
                    STATION_ID_RULE + "); each session records the station that runs it, "
                    "only that station commands it, and at start-up a station marks only "
                    "its own unfinished sessions interrupted; unset: this computer's "
                    "host name")
    station_url: str | None = Field(
        default=None,
        description="the URL at which other stations' users reach this console (http:// "
                    "or https://), named when they try to command a session it runs; "
                    "unset: public_url, if set")
    host: str = Field(default="127.0.0.1", description="listen address (loopback unless told)")
    port: int = Field(default=8000, ge=0, le=65535, description="listen port")
    viewer_port: int = Field(default=0, ge=0, le=65535,
                             description="port of the 3D views' own origin, on the same host "
                                         "(0: any free port, chosen at start-up)")
    live_view_linger_s: float = Field(default=60.0, ge=0.0, le=3600.0,
                                      description="[s] a live 3D view stays open this long "
                                                  "after its session ended, then its viser "
                                                  "server closes")
    demo: bool = Field(default=False, description="add synthetic patients and a demo login")
    public_url: str | None = Field(default=None, description="the URL users open (setup link, "
                                                     "Origin check); default http://host:port")
    allowed_origins: list[str] = Field(default_factory=list,
                                       description="extra Origins allowed besides public_url")
    session_hours: float = Field(default=12.0, gt=0, le=24 * 30,
                                 description="browser login lifetime")
    secure_cookies: bool = Field(default=False,
                                 description="mark cookies Secure even on loopback (they "
                                             "always are when the console is not on "
                                             "loopback)")
    trusted_proxies: list[str] = Field(
        default_factory=list,
        description="addresses of reverse proxies whose X-Forwarded-For / X-Forwarded-Proto "
                    "are believed (uvicorn's forwarded-allow-ips); none by default, so a "
                    "client cannot pick the address the sign-in throttle counts")
    login_attempts: int = Field(default=20, ge=1, le=1000,
                                description="failed sign-ins from one address (any "
                                            "accounts) per window before it must wait")
    login_window_s: float = Field(default=300.0, gt=0, le=86400.0,
                                  description="[s] the sign-in throttle's window")
    login_free_failures: int = Field(default=3, ge=1, le=100,
                                     description="failures of one account from one address "
                                                 "before each further attempt waits")
    login_delay_s: float = Field(default=1.0, gt=0, le=600.0,
                                 description="[s] the first wait; it doubles with each "
                                             "further failure (at most the window)")
    argon2_time_cost: int = Field(default=3, ge=1, le=20, description="Argon2id passes")
    argon2_memory_kib: int = Field(default=65536, ge=1024, le=4 * 1024 * 1024,
                                   description="Argon2id memory [KiB]")
    max_running_sessions: int = Field(default=4, ge=1, le=32,
                                      description="real-time sessions the server runs at "
                                                  "once")
    flush_seconds: float = Field(default=0.25, gt=0, le=1.0,
                                 description="[s] a recorded sample is stored within this "
                                             "long (the recorder commits every half of it): "
                                             "a killed server loses at most this much")
    live_rate_hz: float = Field(default=100.0, ge=30, le=1000,
                                description="rate of the decimated samples sent to viewers")
    unattended_end_s: float = Field(
        default=120.0, ge=10.0, le=86400.0,
        description="[s] a real-time session that nothing moves (idle, faulted, e-stopped) "
                    "and that no client has sent a heartbeat or command for this long ends "
                    "by itself (its 1 kHz loop otherwise holds a CPU until someone presses "
                    "Stop); at least 10 s, longer than any controlled stop (6.5 s)")
    web_dir: Path | None = Field(default=None,
                                 description="static console (default: the repo's web/)")

    @field_validator("database_url")
    @classmethod
    def _known_database(cls, url: str | None) -> str | None:
        if url is not None:
            database_location(url)  # a clear ValueError for anything but the two kinds
        return url

    @field_validator("station_id")
    @classmethod
    def _station_id(cls, value: str | None) -> str | None:
        if value is not None and not STATION_ID_PATTERN.match(value):
            raise ValueError(f"EXO_STATION_ID must be {STATION_ID_RULE}; got {value!r}")
        return value

    @field_validator("station_url")
    @classmethod
    def _station_url(cls, value: str | None) -> str | None:
        if value is not None and not re.match(r"^https?://[^\s/]+", value):
            raise ValueError("EXO_STATION_URL must be an http:// or https:// URL (how other "
                             f"stations reach this console); got {value!r}")
        return value

    @property
    def station(self) -> str:
        """This console's station id (the setting, else the host name)."""
        return self.station_id or hostname_station_id()

    @property
    def station_address(self) -> str | None:
        """Where other stations' users reach this console (None: not known)."""
        return self.station_url or self.public_url

    @property
    def database_path(self) -> Path:
        """The SQLite file in ``data_dir`` (the database unless ``database_url`` is set)."""
        return self.data_dir / "exoconsole.sqlite3"

    @property
    def database(self) -> Path | str:
        """What the console opens: a SQLite file's path or a PostgreSQL URL."""
        if self.database_url is None:
            return self.database_path
        return database_location(self.database_url)

    @property
    def base_url(self) -> str:
        return self.public_url or f"http://{self.host}:{self.port}"
