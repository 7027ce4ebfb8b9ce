"""Patients, previews, sessions, samples, events and audit writes behind plain methods (rows
come back as dicts); clinics, users, credentials and the audit's reads are
:mod:`server.storage.accounts`, with typed rows.

The routes never see SQL: a clinic-wide PostgreSQL store can implement the same methods.
JSON columns (profiles, configurations, metrics, details) are decoded on the way out.
"""

from __future__ import annotations

import json
import math
import sqlite3
import time
from typing import Any

from server.storage.db import Database

_JSON_COLUMNS = frozenset({"profile", "result", "config", "internal_names", "outcome",
                           "metrics", "detail", "source_columns", "angle_table"})
#: Session statuses after which nothing runs any more.
FINAL_STATUSES = ("finished", "stopped", "faulted", "estopped", "interrupted", "failed")


def _row(row: sqlite3.Row | None) -> dict[str, Any] | None:
    if row is None:
        return None
    out = dict(row)
    for key in _JSON_COLUMNS & out.keys():
        if out[key] is not None:
            out[key] = json.loads(out[key])
    return out


def _rows(rows: list[sqlite3.Row]) -> list[dict[str, Any]]:
    return [r for r in (_row(x) for x in rows) if r is not None]


def _finite(value: Any) -> Any:
    """NaN and ±inf become null: JSON has no such numbers (a reader would choke)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def _dump(value: Any) -> str:
    return json.dumps(_finite(value), sort_keys=True, allow_nan=False)


class Store:
    def __init__(self, db: Database) -> None:
        self.db = db

    # -- patients ---------------------------------------------------------------------------
    def create_patient(self, clinic_id: int, code: str, name: str | None,
                       profile: dict[str, Any], user_id: int | None) -> int:
        def fn(c: sqlite3.Connection) -> int:
            now = time.time()
            pid = int(c.execute(
                "INSERT INTO patients (clinic_id, code, name, version, profile, created_at, "
                "updated_at) VALUES (?, ?, ?, 1, ?, ?, ?)",
                (clinic_id, code, name, _dump(profile), now, now)).lastrowid or 0)
            c.execute("INSERT INTO patient_versions (patient_id, version, profile, changed_by, "
                      "changed_at) VALUES (?, 1, ?, ?, ?)", (pid, _dump(profile), user_id, now))
            return pid
        return self.db.write(fn)

    def update_patient(self, patient_id: int, code: str, name: str | None,
                       profile: dict[str, Any], user_id: int | None) -> int:
        def fn(c: sqlite3.Connection) -> int:
            now = time.time()
            version = int(c.execute("SELECT version FROM patients WHERE id = ?",
                                    (patient_id,)).fetchone()[0]) + 1
            c.execute("UPDATE patients SET code = ?, name = ?, version = ?, profile = ?, "
                      "updated_at = ? WHERE id = ?",
                      (code, name, version, _dump(profile), now, patient_id))
            c.execute("INSERT INTO patient_versions (patient_id, version, profile, changed_by, "
                      "changed_at) VALUES (?, ?, ?, ?, ?)",
                      (patient_id, version, _dump(profile), user_id, now))
            return version
        return self.db.write(fn)

    def archive_patient(self, patient_id: int) -> None:
        self.db.write(lambda c: c.execute(
            "UPDATE patients SET archived = 1, updated_at = ? WHERE id = ?",
            (time.time(), patient_id)))

    def get_patient(self, patient_id: int) -> dict[str, Any] | None:
        return _row(self.db.read(lambda c: c.execute(
            "SELECT * FROM patients WHERE id = ?", (patient_id,)).fetchone()))

    def patient_code_taken(self, clinic_id: int, code: str, other_than: int | None) -> bool:
        return self.db.read(lambda c: c.execute(
            "SELECT 1 FROM patients WHERE clinic_id = ? AND code = ? AND id IS NOT ?",
            (clinic_id, code, other_than)).fetchone()) is not None

    def list_patients(self, clinic_id: int, search: str | None, offset: int, limit: int,
                      archived: bool) -> tuple[list[dict[str, Any]], int]:
        where = "clinic_id = ? AND archived = ?"
        args: list[Any] = [clinic_id, int(archived)]
        if search:
            where += " AND (code LIKE ? ESCAPE '\\' OR name LIKE ? ESCAPE '\\')"
            pattern = "%" + search.replace("\\", "\\\\").replace("%", "\\%").replace(
                "_", "\\_") + "%"
            args += [pattern, pattern]

        def fn(c: sqlite3.Connection) -> tuple[list[dict[str, Any]], int]:
            total = int(c.execute(f"SELECT COUNT(*) FROM patients WHERE {where}",
                                  args).fetchone()[0])
            rows = c.execute(f"SELECT * FROM patients WHERE {where} ORDER BY code LIMIT ? "
                             "OFFSET ?", [*args, limit, offset]).fetchall()
            return _rows(rows), total
        return self.db.read(fn)

    def patient_versions(self, patient_id: int) -> list[dict[str, Any]]:
        return _rows(self.db.read(lambda c: c.execute(
            "SELECT version, profile, changed_by, changed_at FROM patient_versions "
            "WHERE patient_id = ? ORDER BY version", (patient_id,)).fetchall()))

    # -- previews ---------------------------------------------------------------------------
    # -- custom routines --------------------------------------------------------------------
    def add_custom_routine(self, *, clinic_id: int, patient_id: int, name: str, device: str,
                           routine: str, source_format: str, source_columns: list[str],
                           rate_hz: float, n_samples: int, duration_s: float,
                           angle_table: list[list[float]], user_id: int | None) -> int:
        return int(self.db.write(lambda c: c.execute(
            "INSERT INTO custom_routines (clinic_id, patient_id, name, device, routine, "
            "source_format, source_columns, rate_hz, n_samples, duration_s, angle_table, "
            "created_by, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (clinic_id, patient_id, name, device, routine, source_format,
             _dump(source_columns), rate_hz, n_samples, duration_s, _dump(angle_table),
             user_id, time.time())).lastrowid or 0))

    def custom_routines(self, patient_id: int) -> list[dict[str, Any]]:
        """A patient's custom routines, oldest first, without their tables."""
        return _rows(self.db.read(lambda c: c.execute(
            "SELECT id, clinic_id, patient_id, name, device, routine, source_format, "
            "source_columns, rate_hz, n_samples, duration_s, created_by, created_at "
            "FROM custom_routines WHERE patient_id = ? ORDER BY id", (patient_id,)
        ).fetchall()))

    def get_custom_routine(self, routine_id: int) -> dict[str, Any] | None:
        return _row(self.db.read(lambda c: c.execute(
            "SELECT * FROM custom_routines WHERE id = ?", (routine_id,)).fetchone()))

    def add_preview(self, patient_id: int, config_hash: str, passed: bool,
                    result: dict[str, Any], user_id: int | None) -> int:
        return int(self.db.write(lambda c: c.execute(
            "INSERT INTO previews (patient_id, config_hash, passed, result, created_by, "
            "created_at) VALUES (?, ?, ?, ?, ?, ?)",
            (patient_id, config_hash, int(passed), _dump(result), user_id, time.time())
        ).lastrowid or 0))

    def passing_preview(self, patient_id: int, config_hash: str) -> int | None:
        row = self.db.read(lambda c: c.execute(
            "SELECT id FROM previews WHERE patient_id = ? AND config_hash = ? AND passed = 1 "
            "ORDER BY id DESC LIMIT 1", (patient_id, config_hash)).fetchone())
        return None if row is None else int(row[0])

    # -- sessions ---------------------------------------------------------------------------
    def create_session(self, **values: Any) -> int:
        values = {k: (_dump(v) if k in _JSON_COLUMNS and v is not None else v)
                  for k, v in values.items()}
        values.setdefault("created_at", time.time())
        cols = ", ".join(values)
        marks = ", ".join("?" for _ in values)
        return int(self.db.write(lambda c: c.execute(
            f"INSERT INTO sessions ({cols}) VALUES ({marks})", tuple(values.values())
        ).lastrowid or 0))

    def update_session(self, session_id: int, wait: bool = True, **values: Any) -> None:
        values = {k: (_dump(v) if k in _JSON_COLUMNS and v is not None else v)
                  for k, v in values.items()}
        sets = ", ".join(f"{k} = ?" for k in values)
        fut = self.db.submit(lambda c: c.execute(
            f"UPDATE sessions SET {sets} WHERE id = ?", (*values.values(), session_id)))
        if wait:
            fut.result(30.0)

    def get_session(self, session_id: int) -> dict[str, Any] | None:
        return _row(self.db.read(lambda c: c.execute(
            "SELECT * FROM sessions WHERE id = ?", (session_id,)).fetchone()))

    def list_sessions(self, clinic_id: int, patient_id: int | None, status: str | None,
                      offset: int, limit: int) -> tuple[list[dict[str, Any]], int]:
        where, args = "clinic_id = ?", [clinic_id]
        if patient_id is not None:
            where += " AND patient_id = ?"
            args.append(patient_id)
        if status is not None:
            where += " AND status = ?"
            args.append(status)  # type: ignore[arg-type]

        def fn(c: sqlite3.Connection) -> tuple[list[dict[str, Any]], int]:
            total = int(c.execute(f"SELECT COUNT(*) FROM sessions WHERE {where}",
                                  args).fetchone()[0])
            rows = c.execute(f"SELECT * FROM sessions WHERE {where} ORDER BY id DESC "
                             "LIMIT ? OFFSET ?", [*args, limit, offset]).fetchall()
            return _rows(rows), total
        return self.db.read(fn)

    def mark_unfinished_interrupted(self) -> list[int]:
        """At start: sessions a previous server left running are ``interrupted``.

        Running means not ended (``ended_at`` unset), whatever the status says: a faulted or
        e-stopped session whose loop still waited for an acknowledgement when the server
        died was left ``faulted`` and never ended. Its fault, message and stop category stay
        in their columns (the recorder writes them as they happen). It ends at its last
        stored sample (``last_sample_at``, written with each chunk), or, with none stored,
        at its last event, start or creation: when it was last known to run, not now. A
        ``failed`` start never ran and stays as it is."""

        def fn(c: sqlite3.Connection) -> list[int]:
            rows = c.execute(
                "SELECT id, COALESCE(last_sample_at, (SELECT MAX(at) FROM events e WHERE "
                "e.session_id = s.id), started_at, created_at) FROM sessions s "
                "WHERE ended_at IS NULL AND status != 'failed'").fetchall()
            now = time.time()
            for sid, last in rows:
                c.execute("UPDATE sessions SET status = 'interrupted', ended_at = ? "
                          "WHERE id = ?", (last, sid))
                c.execute("INSERT INTO events (session_id, at, kind, detail) VALUES "
                          "(?, ?, 'interrupted', ?)", (sid, now, _dump(
                              {"reason": "the server stopped while the session ran",
                               "last_sample_at": last})))
            return [int(r[0]) for r in rows]
        return self.db.write(fn)

    # -- samples ----------------------------------------------------------------------------
    def add_chunk(self, session_id: int, leg: str, seq: int, t0: float, t1: float, n: int,
                  codec: str, data: bytes, last_sample_at: float | None = None) -> Any:
        """Queued (not awaited): the drain thread must not wait on the disk. With
        ``last_sample_at`` (the Unix time of the chunk's newest sample) the session's
        ``last_sample_at`` moves in the same transaction, so it never names a sample that
        was not stored."""
        def fn(c: sqlite3.Connection) -> None:
            c.execute("INSERT INTO sample_chunks (session_id, leg, seq, t0, t1, n, codec, "
                      "data) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                      (session_id, leg, seq, t0, t1, n, codec, data))
            if last_sample_at is not None:
                c.execute("UPDATE sessions SET last_sample_at = MAX(COALESCE(last_sample_at, "
                          "?), ?) WHERE id = ?", (last_sample_at, last_sample_at, session_id))
        return self.db.submit(fn)

    def chunks(self, session_id: int, leg: str | None, t0: float | None,
               t1: float | None) -> list[dict[str, Any]]:
        where, args = "session_id = ?", [session_id]
        if leg is not None:
            where += " AND leg = ?"
            args.append(leg)  # type: ignore[arg-type]
        if t0 is not None:
            where += " AND t1 >= ?"
            args.append(t0)  # type: ignore[arg-type]
        if t1 is not None:
            where += " AND t0 <= ?"
            args.append(t1)  # type: ignore[arg-type]
        return [dict(r) for r in self.db.read(lambda c: c.execute(
            f"SELECT leg, seq, t0, t1, n, codec, data FROM sample_chunks WHERE {where} "
            "ORDER BY leg, seq", args).fetchall())]

    # -- events and audit -------------------------------------------------------------------
    def add_event(self, session_id: int, kind: str, detail: dict[str, Any],
                  t: float | None = None, user_id: int | None = None, wait: bool = True) -> None:
        fut = self.db.submit(lambda c: c.execute(
            "INSERT INTO events (session_id, at, t, kind, detail, user_id) VALUES "
            "(?, ?, ?, ?, ?, ?)", (session_id, time.time(), t, kind, _dump(detail), user_id)))
        if wait:
            fut.result(30.0)

    def events(self, session_id: int, after_id: int = 0) -> list[dict[str, Any]]:
        return _rows(self.db.read(lambda c: c.execute(
            "SELECT id, at, t, kind, detail, user_id FROM events WHERE session_id = ? AND "
            "id > ? ORDER BY id", (session_id, after_id)).fetchall()))

    def audit(self, user_id: int | None, action: str, object_type: str,
              object_id: int | None, detail: dict[str, Any] | None = None) -> None:
        """Written before the request answers: an audit trail must hold every read whose
        data went out (so the reader waits for the commit, a few ms)."""
        self.db.write(lambda c: c.execute(
            "INSERT INTO audit (at, user_id, action, object_type, object_id, detail) VALUES "
            "(?, ?, ?, ?, ?, ?)",
            (time.time(), user_id, action, object_type, object_id, _dump(detail or {}))))
