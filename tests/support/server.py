"""Helpers for the server's tests: an app on a fresh SQLite file, logged-in clients, and a
real ``exoconsole serve`` process on a loopback port."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
from fastapi import FastAPI
from fastapi.testclient import TestClient

from server.app.core.settings import Settings
from server.app.main import create_app
from server.bench.server_process import ServerProcess, free_port

PASSWORD = "correct horse battery"
PATIENT: dict[str, Any] = {"code": "P-001", "sex": "female", "height_m": 1.68, "mass_kg": 64.0,
                           "birth_year": 1990, "affected_side": "right", "shank_m": 0.43,
                           "foot_m": 0.24}


#: Argon2id still, at its smallest memory (1 MiB, one pass): the tests hash and verify
#: dozens of passwords on a loaded 2-core machine. The default profile is tested in
#: test_passwords_are_argon2id_at_the_default_profile.
CHEAP_ARGON2 = {"argon2_time_cost": 1, "argon2_memory_kib": 1024}


def build_app(data_dir: Path, **settings: Any) -> FastAPI:
    return create_app(Settings(data_dir=data_dir, **{**CHEAP_ARGON2, **settings}))


def do_setup(client: TestClient, app: FastAPI, clinic: str = "Clinic A") -> None:
    token = app.state.console.setup_token
    r = client.post("/api/v1/setup", json={"token": token, "clinic": clinic,
                                           "username": "admin", "password": PASSWORD})
    assert r.status_code == 201, r.text


def login(client: TestClient, username: str, password: str = PASSWORD) -> dict[str, str]:
    """Log ``client`` in by cookie; returns the CSRF header for state-changing requests."""
    r = client.post("/api/v1/auth/login", json={"username": username, "password": password})
    assert r.status_code == 200, r.text
    return {"X-CSRF-Token": r.json()["csrf_token"]}


def bearer(client: TestClient, csrf: dict[str, str], name: str = "script") -> dict[str, str]:
    r = client.post("/api/v1/auth/tokens", json={"name": name}, headers=csrf)
    assert r.status_code == 201, r.text
    return {"Authorization": f"Bearer {r.json()['token']}"}


@dataclass(frozen=True, slots=True)
class AdminClient:
    """An app on a fresh SQLite file, set up, and a client logged in as its admin by cookie."""

    app: FastAPI
    client: TestClient
    headers: dict[str, str]  # the CSRF header of the admin's cookie login
    db: Path  # the app's SQLite file

    def token_headers(self, name: str = "script") -> dict[str, str]:
        """The ``Authorization`` header of a new API token of the admin's."""
        return bearer(self.client, self.headers, name)


@dataclass(frozen=True, slots=True)
class Console(AdminClient):
    """:class:`AdminClient` with one patient (:data:`PATIENT`) in the admin's clinic."""

    patient_id: int


@contextmanager
def admin_client(data_dir: Path, **settings: Any) -> Iterator[AdminClient]:
    """``build_app(data_dir, **settings)`` set up, its admin logged in, while the block runs."""
    app = build_app(data_dir, **settings)
    with TestClient(app) as c:
        do_setup(c, app)
        yield AdminClient(app, c, login(c, "admin"), data_dir / "exoconsole.sqlite3")


@contextmanager
def console_with_patient(data_dir: Path, **settings: Any) -> Iterator[Console]:
    """:func:`admin_client` and one patient of the admin's clinic."""
    with admin_client(data_dir, **settings) as admin:
        r = admin.client.post("/api/v1/patients", json=PATIENT, headers=admin.headers)
        assert r.status_code == 201, r.text
        yield Console(admin.app, admin.client, admin.headers, admin.db, r.json()["id"])




class LiveServer(ServerProcess):
    """``exoconsole serve`` in its own process (killable), on a loopback port: its output in a
    new log in ``data_dir`` each start, its first administrator the tests' ``admin``."""

    def __init__(self, data_dir: Path, port: int | None = None,
                 env: dict[str, str] | None = None) -> None:
        port = port or free_port()
        super().__init__(data_dir, data_dir / f"server-{port}-{time.monotonic_ns()}.log",
                         port=port, env={"PYTHONUNBUFFERED": "1", **(env or {})})

    def admin_token(self) -> str:
        """Set up the first admin and return an API token of theirs."""
        return self.first_admin_token("admin", PASSWORD, clinic="Clinic A", token_name="tests")

    def token_for(self, username: str, password: str = PASSWORD, *,
                  token_name: str = "tests") -> str:
        return super().token_for(username, password, token_name=token_name)


@contextmanager
def live_server(data_dir: Path, env: dict[str, str] | None = None) -> Iterator[LiveServer]:
    """``exoconsole serve`` on ``data_dir``; ``env``: extra ``EXO_*`` settings."""
    server = LiveServer(data_dir, env=env)
    try:
        yield server
    finally:
        server.stop()


def station_server(tmp_path: Path, database_url: str, station: str, port: int | None = None
                   ) -> tuple[LiveServer, str]:
    """``exoconsole serve`` as ``station`` on ``database_url`` (``port``: a restart's)."""
    port = port or free_port()
    url = f"http://127.0.0.1:{port}"
    env = {"EXO_DATABASE_URL": database_url, "EXO_STATION_ID": station,
           "EXO_STATION_URL": url, "EXO_MAX_RUNNING_SESSIONS": "2",
           **{f"EXO_{k.upper()}": str(v) for k, v in CHEAP_ARGON2.items()}}
    return LiveServer(tmp_path / station, port=port, env=env), url


def end_session(api: httpx.Client, sid: int, timeout: float = 60.0) -> None:
    """Stop the session (a moving leg comes to rest first), then end it."""
    assert api.post(f"/api/v1/sessions/{sid}/stop").status_code == 200
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s = api.get(f"/api/v1/sessions/{sid}").raise_for_status().json()
        if s["ended_at"] is not None:
            return
        if (s["live"] or {}).get("state") in ("idle", "faulted", "estopped"):
            api.post(f"/api/v1/sessions/{sid}/stop")
        time.sleep(0.2)
    raise AssertionError(f"session {sid} did not end in {timeout} s")


def recording(api: httpx.Client, sid: int, timeout: float = 30.0) -> dict[str, Any]:
    """The session once its loop has recorded samples (it runs)."""
    deadline = time.monotonic() + timeout
    while True:
        s = api.get(f"/api/v1/sessions/{sid}").raise_for_status().json()
        if (s["live"] or {}).get("samples_recorded", 0) > 0 or time.monotonic() > deadline:
            return dict(s)
        time.sleep(0.2)


def wait_ended(c: TestClient, h: dict[str, str], sid: int, seconds: float = 180.0
               ) -> dict[str, Any]:
    """The session once it has ended (its record), within ``seconds``."""
    deadline = time.monotonic() + seconds
    while (s := c.get(f"/api/v1/sessions/{sid}", headers=h).json())["ended_at"] is None:
        assert time.monotonic() < deadline, s["status"]
        time.sleep(0.1)
    return dict(s)


def wait_live_state(c: TestClient, h: dict[str, str], sid: int, state: str,
                    seconds: float = 60.0) -> None:
    """Wait until the running session's loop is in ``state``."""
    deadline = time.monotonic() + seconds
    while ((c.get(f"/api/v1/sessions/{sid}", headers=h).json().get("live") or {})
           .get("state") != state):
        assert time.monotonic() < deadline, f"session {sid} never reached {state}"
        time.sleep(0.05)
