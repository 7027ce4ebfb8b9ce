"""A session's events (state changes, faults, commands, markers, its end): one
repository, typed rows. The audit trail is :class:`server.storage.accounts.Accounts`'."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from server.storage import json_text
from server.storage.db import Database


@dataclass(frozen=True, slots=True)
class EventRow:
    id: int
    at: float  # Unix time it was written
    t: float | None  # [s] session time, when it has one
    kind: str
    detail: dict[str, Any]
    user_id: int | None


class Events:
    def __init__(self, db: Database) -> None:
        self.db = db

    def add(self, session_id: int, kind: str, detail: dict[str, Any], t: float | None = None,
            user_id: int | None = None, wait: bool = True) -> None:
        """Written in order with the session's samples (one writer); ``wait=False`` queues
        it (the drain thread must not wait on the disk)."""
        fut = self.db.submit(lambda c: c.execute(
            "INSERT INTO events (session_id, at, t, kind, detail, user_id) VALUES "
            "(?, ?, ?, ?, ?, ?)",
            (session_id, time.time(), t, kind, json_text.dump(detail), user_id)))
        if wait:
            fut.result(30.0)

    def for_session(self, session_id: int, after_id: int = 0, *,
                    clinic_id: int | None) -> list[EventRow]:
        """The session's events after ``after_id``, oldest first (none for another
        clinic's session, with ``clinic_id``)."""
        rows = self.db.read(lambda c: c.execute(
            "SELECT id, at, t, kind, detail, user_id FROM events WHERE session_id = ? AND "
            "id > ? AND (CAST(? AS BIGINT) IS NULL OR session_id IN "
            "(SELECT id FROM sessions WHERE clinic_id = ?)) ORDER BY id",
            (session_id, after_id, clinic_id, clinic_id)).fetchall())
        return [EventRow(int(r[0]), float(r[1]), r[2], str(r[3]), json_text.load(r[4]), r[5])
                for r in rows]
