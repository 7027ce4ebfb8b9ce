"""The server's settings: one pydantic-settings class, read from ``EXO_*`` variables."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

#: Shown in every API response (header) and on every page.
RESEARCH_NOTICE = ("Research use only: exoconsole is not a certified medical device; a "
                   "qualified person must supervise every session on a patient.")


class Settings(BaseSettings):
    """Everything ``exoconsole serve`` can be told (flags override the environment)."""

    model_config = SettingsConfigDict(env_prefix="EXO_", extra="forbid")

    data_dir: Path = Field(default=Path("exoconsole-data"),
                           description="where the SQLite database lives")
    host: str = Field(default="127.0.0.1", description="listen address (loopback unless told)")
    port: int = Field(default=8000, ge=0, le=65535, description="listen port")
    viewer_port: int = Field(default=0, ge=0, le=65535,
                             description="port of the 3D views' own origin, on the same host "
                                         "(0: any free port, chosen at start-up)")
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

    @property
    def database_path(self) -> Path:
        return self.data_dir / "exoconsole.sqlite3"

    @property
    def base_url(self) -> str:
        return self.public_url or f"http://{self.host}:{self.port}"
