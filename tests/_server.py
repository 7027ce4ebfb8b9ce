"""Helpers for the server's tests: an app on a fresh SQLite file, logged-in clients, and a
real ``exoconsole serve`` process on a loopback port."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
from fastapi import FastAPI
from fastapi.testclient import TestClient

from server.app.core.settings import Settings
from server.app.main import create_app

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


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


#: The supervisor limits a real-time session sent by a test gets where its subject is not
#: the loop's timing: the sessions API's ``limits`` (what tests/_runtime.py's ``ROOM`` is
#: for the runtime, and why).
TIMING_ROOM = {"overrun_budget": 1000, "stall_time": 0.2}


class LiveServer:
    """``exoconsole serve`` in its own process (killable), on a loopback port."""

    def __init__(self, data_dir: Path, port: int | None = None,
                 env: dict[str, str] | None = None) -> None:
        self.data_dir = data_dir
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = data_dir / f"server-{self.port}-{time.monotonic_ns()}.log"
        data_dir.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log, "w")  # noqa: SIM115 - closed in stop()
        env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "serve", "--port", str(self.port),
             "--data-dir", str(data_dir)], stdout=self._log, stderr=subprocess.STDOUT,
            env=env)
        deadline = time.monotonic() + 60.0
        while True:
            try:
                if httpx.get(f"{self.url}/api/v1/health", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the server did not start:\n{self.log.read_text()}")
            time.sleep(0.1)

    def setup_token(self) -> str:
        m = re.search(r"setup\?token=([A-Za-z0-9_-]+)", self.log.read_text())
        assert m, self.log.read_text()
        return m.group(1)

    def admin_token(self) -> str:
        """Set up the first admin and return an API token of theirs."""
        with httpx.Client(base_url=self.url) as c:
            r = c.post("/api/v1/setup", json={"token": self.setup_token(), "clinic": "Clinic A",
                                              "username": "admin", "password": PASSWORD})
            assert r.status_code == 201, r.text
            return self.token_for("admin")

    def token_for(self, username: str) -> str:
        with httpx.Client(base_url=self.url) as c:
            r = c.post("/api/v1/auth/login", json={"username": username, "password": PASSWORD})
            assert r.status_code == 200, r.text
            r = c.post("/api/v1/auth/tokens", json={"name": "tests"},
                       headers={"X-CSRF-Token": r.json()["csrf_token"]})
            assert r.status_code == 201, r.text
            return str(r.json()["token"])

    def kill(self) -> None:
        self.proc.kill()
        self.proc.wait(10)
        self._log.close()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(60)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._log.close()


@contextmanager
def live_server(data_dir: Path, env: dict[str, str] | None = None) -> Iterator[LiveServer]:
    """``exoconsole serve`` on ``data_dir``; ``env``: extra ``EXO_*`` settings."""
    server = LiveServer(data_dir, env=env)
    try:
        yield server
    finally:
        server.stop()
