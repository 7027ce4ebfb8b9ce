"""``exoconsole migrate-db``: a console's SQLite database (the demo's: real recordings of
simulated sessions, through the real app) copied into a real PostgreSQL server; the console
then serves the same answers from PostgreSQL as it did from SQLite (the demo therapist's
login, session list, samples bit for bit and events). A non-empty target is refused, a copy
that fails leaves the target empty, and the copy comes back into SQLite unchanged."""

from __future__ import annotations

import hashlib
import json
import sqlite3
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.cli.main import main
from server.storage import Database
from server.storage.copy import COPY_ORDER, contents
from tests.support.postgres import PostgresServer, postgres_server, postgres_url  # noqa: F401
from tests.support.server import build_app

DEMO_LOGIN = {"username": "demo", "password": "demo-password"}


@pytest.fixture
def demo_sqlite(tmp_path: Path) -> Path:
    """The SQLite file a ``serve --demo`` console left (its lifespan seeded it)."""
    app = build_app(tmp_path / "sqlite", demo=True)
    with TestClient(app):
        pass
    return tmp_path / "sqlite" / "exoconsole.sqlite3"


def _migrate(capsys: pytest.CaptureFixture[str], source: str, target: str
             ) -> tuple[int, dict[str, Any] | None, str]:
    code = main(["migrate-db", "--from", source, "--to", target, "--json"])
    out, err = capsys.readouterr()
    return code, (json.loads(out) if code == 0 else None), err


def _sqlite_facts(path: Path) -> tuple[dict[str, int], list[tuple[int, str, int, str]]]:
    """Row counts and (session, leg, seq, SHA-256 of the bytes) of every chunk, read with
    the sqlite3 module itself (not the code under test)."""
    conn = sqlite3.connect(path)
    try:
        counts = {t: conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
                  for t in COPY_ORDER}
        chunks = [(s, leg, seq, hashlib.sha256(data).hexdigest()) for s, leg, seq, data in
                  conn.execute("SELECT session_id, leg, seq, data FROM sample_chunks "
                               "ORDER BY session_id, leg, seq")]
    finally:
        conn.close()
    return counts, chunks


def _served(database_url: str | None, data_dir: Path) -> dict[str, Any]:
    """The demo therapist's answers from a console on ``database_url`` (None: the SQLite
    file in ``data_dir``), signed in through the app's own login."""
    settings = {} if database_url is None else {"database_url": database_url}
    app = build_app(data_dir, **settings)
    with TestClient(app) as client:
        assert client.post("/api/v1/auth/login", json=DEMO_LOGIN).status_code == 200
        listed = client.get("/api/v1/sessions", params={"limit": 100}).json()
        out: dict[str, Any] = {"sessions": listed, "samples": {}, "events": {}}
        for item in listed["items"]:
            sid = item["id"]
            body = client.get(f"/api/v1/sessions/{sid}/samples", params={"format": "binary"})
            assert body.status_code == 200
            out["samples"][sid] = hashlib.sha256(body.content).hexdigest()
            out["events"][sid] = client.get(f"/api/v1/sessions/{sid}/events").json()
        out["patients"] = client.get("/api/v1/patients").json()
    return out


def test_a_demo_database_moves_to_postgresql_and_serves_the_same(
        demo_sqlite: Path, postgres_url: str, tmp_path: Path,  # noqa: F811
        capsys: pytest.CaptureFixture[str]) -> None:
    before = _served(None, demo_sqlite.parent)  # the SQLite console's answers (audited too)
    counts, chunks = _sqlite_facts(demo_sqlite)
    assert counts["sample_chunks"] > 50 and counts["sessions"] >= 6 and counts["audit"] > 0
    code, report, err = _migrate(capsys, f"sqlite:///{demo_sqlite}", postgres_url)
    assert code == 0, err
    assert report is not None and report["rows"] == counts
    assert report["sample_chunk_bytes"] > 1_000_000
    db = Database(postgres_url)
    try:
        copied = db.read(lambda c: [
            (int(s), str(leg), int(seq), hashlib.sha256(bytes(data)).hexdigest())
            for s, leg, seq, data in c.execute(
                "SELECT session_id, leg, seq, data FROM sample_chunks "
                "ORDER BY session_id, leg, seq").fetchall()])
        assert copied == chunks
        newest = max(c.id for c in _clinics(db))
        assert _new_clinic_id(db) == newest + 1  # the id generators moved past the copy
    finally:
        db.close()
    after = _served(postgres_url, tmp_path / "pg-console")
    assert after["samples"] == before["samples"]
    assert after["events"] == before["events"]
    assert after["sessions"] == before["sessions"] and after["patients"] == before["patients"]


def _clinics(db: Database) -> list[Any]:
    from server.storage import Storage

    return Storage.over(db).accounts.clinics()


def _new_clinic_id(db: Database) -> int:
    from server.storage import Storage

    return Storage.over(db).accounts.create_clinic("after the copy").id


def test_a_target_with_rows_is_refused_and_left_as_it_was(
        demo_sqlite: Path, postgres_url: str, capsys: pytest.CaptureFixture[str]  # noqa: F811
        ) -> None:
    code, first, err = _migrate(capsys, f"sqlite:///{demo_sqlite}", postgres_url)
    assert code == 0, err
    code, _, err = _migrate(capsys, f"sqlite:///{demo_sqlite}", postgres_url)
    assert code == 2 and "not empty" in err and "clinics" in err
    db = Database(postgres_url)
    try:
        assert db.read(lambda c: contents(c, db.dialect)).rows == (first or {})["rows"]
    finally:
        db.close()


def test_a_copy_that_fails_leaves_the_target_empty(
        demo_sqlite: Path, postgres_url: str, capsys: pytest.CaptureFixture[str]  # noqa: F811
        ) -> None:
    """SQLite keeps a text in a REAL column; PostgreSQL refuses it, halfway through."""
    conn = sqlite3.connect(demo_sqlite)
    conn.execute("UPDATE events SET at = 'yesterday' WHERE id = (SELECT MAX(id) FROM events)")
    conn.commit()
    conn.close()
    code, _, err = _migrate(capsys, f"sqlite:///{demo_sqlite}", postgres_url)
    assert code == 1 and "events" in err and "nothing was written" in err
    db = Database(postgres_url)
    try:
        rows = db.read(lambda c: contents(c, db.dialect)).rows
        assert set(rows.values()) == {0}
    finally:
        db.close()


def test_the_copy_comes_back_into_sqlite_unchanged(
        demo_sqlite: Path, postgres_url: str, tmp_path: Path,  # noqa: F811
        capsys: pytest.CaptureFixture[str]) -> None:
    assert _migrate(capsys, str(demo_sqlite), postgres_url)[0] == 0
    back = tmp_path / "back" / "exoconsole.sqlite3"
    code, report, err = _migrate(capsys, postgres_url, f"sqlite:///{back}")
    assert code == 0, err
    assert report is not None and report["rows"] == _sqlite_facts(demo_sqlite)[0]
    assert _sqlite_facts(back) == _sqlite_facts(demo_sqlite)


def test_a_crashed_consoles_unfinished_sessions_arrive_interrupted(
        demo_sqlite: Path, postgres_url: str, capsys: pytest.CaptureFixture[str]  # noqa: F811
        ) -> None:
    """A console killed while its sessions ran, its database moved before it started again:
    in the clinic's database nothing would ever end those sessions (their station may
    never start again), so the copy ends them, when they were last known to run; the source
    is left as it was."""
    conn = sqlite3.connect(demo_sqlite)
    first, second = (r[0] for r in conn.execute(
        "SELECT id FROM sessions ORDER BY id LIMIT 2"))
    conn.execute("UPDATE sessions SET status = 'running', ended_at = NULL, station = NULL "
                 "WHERE id = ?", (first,))
    conn.execute("UPDATE sessions SET status = 'faulted', ended_at = NULL, "
                 "station = 'ward-x' WHERE id = ?", (second,))
    conn.commit()
    # When each was last known to run: its last stored sample, else its last event.
    last = dict(conn.execute(
        "SELECT id, COALESCE(last_sample_at, (SELECT MAX(at) FROM events e WHERE "
        "e.session_id = s.id)) FROM sessions s WHERE id IN (?, ?)", (first, second)
        ).fetchall())
    assert all(v is not None for v in last.values())
    conn.close()
    before = _sqlite_facts(demo_sqlite)
    code, report, err = _migrate(capsys, f"sqlite:///{demo_sqlite}", postgres_url)
    assert code == 0, err
    assert report is not None and report["interrupted_sessions"] == [first, second]
    db = Database(postgres_url)
    try:
        rows = db.read(lambda c: c.execute(
            "SELECT id, status, ended_at FROM sessions WHERE ended_at IS NULL OR id IN (?, ?) "
            "ORDER BY id", (first, second)).fetchall())
        assert [tuple(r) for r in rows] == [(first, "interrupted", last[first]),
                                            (second, "interrupted", last[second])]
        events = db.read(lambda c: c.execute(
            "SELECT session_id, detail FROM events WHERE kind = 'interrupted' ORDER BY id"
            ).fetchall())
        assert [e[0] for e in events] == [first, second]
        assert all("migrate-db" in json.loads(e[1])["reason"] for e in events)
    finally:
        db.close()
    assert _sqlite_facts(demo_sqlite) == before  # the source is not touched
    conn = sqlite3.connect(demo_sqlite)
    assert conn.execute("SELECT COUNT(*) FROM sessions WHERE ended_at IS NULL").fetchone() == (2,)
    conn.close()


def test_bad_arguments_name_the_flag(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                     ) -> None:
    assert main(["migrate-db", "--from", str(tmp_path / "none.sqlite3"),
                 "--to", f"sqlite:///{tmp_path / 'b.sqlite3'}"]) == 2
    assert "--from: no SQLite database" in capsys.readouterr().err
    assert main(["migrate-db", "--from", "mysql://u:secret@h/x", "--to", "sqlite:///x"]) == 2
    err = capsys.readouterr().err
    assert "neither sqlite:///PATH nor postgresql://" in err and "secret" not in err
    same = tmp_path / "a.sqlite3"
    assert main(["migrate-db", "--from", str(same), "--to", f"sqlite:///{same}"]) == 2
    assert "the same database" in capsys.readouterr().err
