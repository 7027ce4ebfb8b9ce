"""Migration 0005 (the sessions' ``loop_health`` JSON column), on SQLite and PostgreSQL: a
database at schema version 4 with an ended session upgrades in place, its row intact and its
health NULL; the recorder's end writes the health and a later fill never replaces it."""

from __future__ import annotations

import shutil
from pathlib import Path

from server.storage import Database, Storage
from server.storage.db import MIGRATIONS_DIR, migrations
from server.storage.dialect import Connection

GOOD = {"verdict": "good", "poor": False, "partial": False, "reasons": [], "message": None,
        "periods_run": 1000, "missed_deadlines": 0, "skipped_periods": 0, "skip_gaps": [],
        "lateness_p50_us": 21.0, "lateness_p99_us": 48.5, "lateness_max_us": 90.0,
        "lateness_p99_bound_us": 200.0}


def _version_4_database(url: str, tmp: Path) -> None:
    """A database as a console of schema version 4 left it, with one ended session (each
    dialect's migrations 1 to 4, then the row)."""
    old = tmp / "migrations-v4"
    (old / "postgresql").mkdir(parents=True)
    for number, file in migrations(MIGRATIONS_DIR):
        if number <= 4:
            shutil.copy(file, old)
            shutil.copy(MIGRATIONS_DIR / "postgresql" / file.name, old / "postgresql")
    db = Database(url, old)
    assert db.version == 4
    now = 1.7e9

    def rows(c: Connection) -> None:
        c.execute("INSERT INTO clinics (id, name, created_at) VALUES (1, 'c', ?)", (now,))
        c.execute("INSERT INTO patients (id, clinic_id, code, version, profile, created_at, "
                  "updated_at) VALUES (1, 1, 'P', 1, '{}', ?, ?)", (now, now))
        c.execute("INSERT INTO sessions (id, patient_id, clinic_id, patient_version, status, "
                  "routine, device, pace, legs_requested, legs_run, config, config_hash, "
                  "software_version, created_at, ended_at, skipped_periods, outcome) VALUES "
                  "(1, 1, 1, 1, 'finished', 'acl', 'sim', 'fast', 'right', 'right', '{}', "
                  "'h', 'old', ?, ?, 0, '{\"periods\": 10}')", (now, now + 10))
    try:
        db.write(rows)
    finally:
        db.close()


def _column_types(db: Database, table: str) -> dict[str, str]:
    if db.dialect.name == "sqlite":
        query = "SELECT name, type FROM pragma_table_info(?)"
    else:
        query = ("SELECT column_name, data_type FROM information_schema.columns WHERE "
                 "table_schema = current_schema() AND table_name = ?")
    return {str(r[0]): str(r[1]).upper() for r in db.read(
        lambda c: c.execute(query, (table,)).fetchall())}


def test_migration_5_adds_the_loop_health_column_and_keeps_the_rows(database_url: str,
                                                                    tmp_path: Path) -> None:
    numbers = [n for n, _ in migrations()]
    assert 5 in numbers
    assert migrations()[4][1].name == "0005_session_loop_health.sql"
    _version_4_database(database_url, tmp_path)
    db = Database(database_url)
    try:
        assert db.version >= 5 and db.integrity_check() == "ok"
        assert _column_types(db, "sessions")["loop_health"] == "TEXT"
        row = Storage.over(db).sessions.get(1, clinic_id=None)
        assert row is not None
        assert (row.status, row.outcome, row.loop_health) == ("finished", {"periods": 10},
                                                              None)
    finally:
        db.close()


def test_the_end_writes_the_health_and_a_later_fill_never_replaces_it(
        database_url: str, tmp_path: Path) -> None:
    _version_4_database(database_url, tmp_path)
    db = Database(database_url)
    try:
        sessions = Storage.over(db).sessions
        sessions.set_loop_health(1, {**GOOD, "partial": True})  # none stored: written
        row = sessions.get(1, clinic_id=None)
        assert row is not None and row.loop_health == {**GOOD, "partial": True}
        poor = {**GOOD, "verdict": "poor", "poor": True, "missed_deadlines": 3,
                "reasons": ["3 missed deadlines"]}
        sessions.end(1, status="faulted", ended_at=1.7e9 + 20, fault="overrun",
                     fault_message=None, stop_category="1", skipped_periods=0,
                     outcome={"periods": 20}, metrics=None, loop_health=poor)
        row = sessions.get(1, clinic_id=None)
        assert row is not None and row.loop_health == poor
        sessions.set_loop_health(1, GOOD)  # one is stored: kept
        row = sessions.get(1, clinic_id=None)
        assert row is not None and row.loop_health == poor
        listed, total = sessions.page(1, None, None, 0, 10)
        assert total == 1 and listed[0].loop_health == poor
    finally:
        db.close()
