"""Sign-in: the throttle slows whoever fails (per account and address, growing delays, and a
per-address limit) and never refuses the right password from an address that has not failed;
forwarding headers are believed only from named proxies; a password change or reset, a
disabled account and a changed role end the user's cookies and tokens at once; every failed,
throttled and refused attempt is audited with its source address."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.app.core.security import LoginThrottle
from tests.support.server import PASSWORD, bearer, build_app, do_setup, login


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def clinic(tmp_path: Path) -> Iterator[dict[str, Any]]:
    app = build_app(tmp_path, login_attempts=8)
    with TestClient(app) as admin:
        do_setup(admin, app)
        h = login(admin, "admin")
        for name, role in (("alice", "therapist"), ("boss", "admin")):
            r = admin.post("/api/v1/users", json={"username": name, "password": PASSWORD,
                                                  "role": role}, headers=h)
            assert r.status_code == 201, r.text
        yield {"app": app, "admin": admin, "admin_h": h, "db": tmp_path / "exoconsole.sqlite3"}


def _client(app: Any, address: str) -> TestClient:
    return TestClient(app, client=(address, 50000))


def _try(c: TestClient, user: str, password: str) -> int:
    return c.post("/api/v1/auth/login", json={"username": user, "password": password}
                  ).status_code


def test_wrong_passwords_do_not_lock_the_account_for_others(clinic: dict[str, Any]) -> None:
    app = clinic["app"]
    # Time stands still here: the growing delays are seconds, and on a loaded machine
    # seven password checks (argon2) took longer than the delay they had earned.
    console, clock = app.state.console, Clock()
    s = console.settings
    console.limiter = LoginThrottle(s.login_attempts, s.login_window_s, s.login_free_failures,
                                    s.login_delay_s, clock=clock)
    attacker, owner = _client(app, "10.0.0.66"), _client(app, "10.0.0.7")
    codes = [_try(attacker, "boss", "guess") for _ in range(7)]
    # Three free failures, then the pair must wait (a growing delay): 429 from there on.
    assert codes[:3] == [401] * 3 and set(codes[3:]) == {429}
    r = attacker.post("/api/v1/auth/login", json={"username": "boss", "password": PASSWORD})
    assert r.status_code == 429 and int(r.headers["Retry-After"]) >= 1
    # The owner, from an address that has not failed, gets in at once.
    assert _try(owner, "boss", PASSWORD) == 200
    attacker.close()
    owner.close()


def test_an_address_that_sprays_accounts_waits_for_all(clinic: dict[str, Any]) -> None:
    app = clinic["app"]
    sprayer, other = _client(app, "10.0.0.99"), _client(app, "10.0.0.8")
    for k in range(8):  # login_attempts=8 for this clinic: one failure per account name
        assert _try(sprayer, f"nobody{k}", "x") == 401
    assert _try(sprayer, "alice", PASSWORD) == 429  # the per-address limit
    assert _try(other, "alice", PASSWORD) == 200
    sprayer.close()
    other.close()


def test_the_throttles_delays_grow_and_end() -> None:
    clock = Clock()
    t = LoginThrottle(per_address=100, window=300.0, free=3, delay=1.0, clock=clock)
    for _ in range(3):
        assert t.retry_after("u", "a") == 0.0
        t.failed("u", "a")
    waits = []
    for _ in range(4):
        waits.append(t.retry_after("u", "a"))
        clock.now += waits[-1]
        t.failed("u", "a")
    assert waits == [1.0, 2.0, 4.0, 8.0]
    assert t.retry_after("u", "b") == 0.0 and t.retry_after("v", "a") == 0.0
    clock.now += 301.0  # a quiet window forgets the pair
    assert t.retry_after("u", "a") == 0.0
    t.failed("u", "a")
    assert t.retry_after("u", "a") == 0.0  # counting starts again
    t.succeeded("u", "a")
    # The cap: never more than the window.
    for _ in range(40):
        t.failed("u", "a")
    assert t.retry_after("u", "a") == 300.0


def test_failed_and_throttled_sign_ins_are_audited_with_the_address(clinic: dict[str, Any]
                                                                    ) -> None:
    attacker = _client(clinic["app"], "10.9.8.7")
    for _ in range(4):
        _try(attacker, "alice", "nope")
    _try(attacker, "ghost", "nope")
    attacker.close()
    conn = sqlite3.connect(clinic["db"])
    rows = conn.execute("SELECT action, json_extract(detail, '$.address'), "
                        "json_extract(detail, '$.username') FROM audit WHERE action LIKE "
                        "'login_%' ORDER BY id").fetchall()
    conn.close()
    assert [r[0] for r in rows] == ["login_failed"] * 3 + ["login_throttled", "login_failed"]
    assert {r[1] for r in rows} == {"10.9.8.7"}
    assert rows[-1][2] == "ghost"


@pytest.mark.parametrize("change", [{"password": "an entirely new one"}, {"disabled": True},
                                    {"role": "admin"}])
def test_a_reset_a_disable_or_a_role_change_ends_cookies_and_tokens(
        clinic: dict[str, Any], change: dict[str, Any]) -> None:
    app, admin, h = clinic["app"], clinic["admin"], clinic["admin_h"]
    alice = TestClient(app)
    alice_h = login(alice, "alice")
    token = bearer(alice, alice_h)
    script = TestClient(app)
    assert alice.get("/api/v1/patients").status_code == 200
    assert script.get("/api/v1/patients", headers=token).status_code == 200
    uid = alice.get("/api/v1/auth/me").json()["id"]
    assert admin.patch(f"/api/v1/users/{uid}", json=change, headers=h).status_code == 200
    assert alice.get("/api/v1/patients").status_code == 401
    assert script.get("/api/v1/patients", headers=token).status_code == 401
    alice.close()
    script.close()


def test_a_users_own_password_change_ends_their_other_logins(clinic: dict[str, Any]) -> None:
    app = clinic["app"]
    here, there, script = TestClient(app), TestClient(app), TestClient(app)
    here_h = login(here, "alice")
    login(there, "alice")
    token = bearer(here, here_h)
    r = here.post("/api/v1/auth/password", headers=here_h,
                  json={"current_password": "wrong", "new_password": "a brand new secret"})
    assert r.status_code == 403
    assert there.get("/api/v1/auth/me").status_code == 200  # a wrong attempt changes nothing
    r = here.post("/api/v1/auth/password", headers=here_h,
                  json={"current_password": PASSWORD, "new_password": "a brand new secret"})
    assert r.status_code == 204, r.text
    assert here.get("/api/v1/auth/me").status_code == 200
    assert there.get("/api/v1/auth/me").status_code == 401
    assert script.get("/api/v1/auth/me", headers=token).status_code == 401
    with TestClient(app) as again:
        assert _try(again, "alice", PASSWORD) == 401
        assert _try(again, "alice", "a brand new secret") == 200
    for c in (here, there, script):
        c.close()


def test_forwarded_headers_are_not_believed_by_default(tmp_path: Path) -> None:
    """A real ``exoconsole serve``: X-Forwarded-For from loopback does not change the address
    the throttle counts, unless the proxy is named in EXO_TRUSTED_PROXIES."""
    import httpx

    from tests.support.server import LiveServer

    for trusted in (None, '["127.0.0.1"]'):
        env = {"EXO_LOGIN_ATTEMPTS": "3", "EXO_ARGON2_TIME_COST": "1",
               "EXO_ARGON2_MEMORY_KIB": "1024"}
        if trusted:
            env["EXO_TRUSTED_PROXIES"] = trusted
        server = LiveServer(tmp_path / ("trusted" if trusted else "plain"), env=env)
        try:
            server.admin_token()
            with httpx.Client(base_url=server.url) as c:
                for k in range(3):
                    c.post("/api/v1/auth/login", json={"username": f"x{k}", "password": "y"},
                           headers={"X-Forwarded-For": "203.0.113.5"})
                r = c.post("/api/v1/auth/login", json={"username": "admin",
                                                       "password": PASSWORD},
                           headers={"X-Forwarded-For": "198.51.100.1"})
            # Untrusted: all four came from 127.0.0.1, which is now throttled. Trusted: the
            # header names the client, and 198.51.100.1 has not failed.
            assert r.status_code == (200 if trusted else 429), (trusted, r.text)
        finally:
            server.stop()


def test_the_database_and_its_folder_are_the_owners_alone(tmp_path: Path) -> None:
    import os
    import stat

    from server.storage import Database

    old = os.umask(0o022)  # the usual umask, which made them 0644 / 0755
    try:
        folder = tmp_path / "data"
        db = Database(folder / "exoconsole.sqlite3")
        db.write(lambda c: c.execute("INSERT INTO clinics (name, created_at) VALUES ('A', 0)"))
        modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in folder.iterdir()}
        db.close()
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700
        assert modes and set(modes.values()) == {0o600}, modes
        # A database left readable by others is tightened at the next start.
        os.chmod(folder, 0o755)
        os.chmod(folder / "exoconsole.sqlite3", 0o644)
        Database(folder / "exoconsole.sqlite3").close()
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700
        assert stat.S_IMODE((folder / "exoconsole.sqlite3").stat().st_mode) == 0o600
    finally:
        os.umask(old)
