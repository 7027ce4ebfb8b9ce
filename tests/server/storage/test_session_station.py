"""Sessions record the station that runs them (migration 0006), on both databases: two
stations (two consoles' own ``Database`` and ``Storage``) on one database each read the
other's sessions with their station and URL, and a station's start-up interrupts its own
unfinished sessions only — never another station's running one. A session recorded before
stations were (no station) is the embedded console's: a SQLite file's station takes it, a
station on a shared PostgreSQL server does not."""

from __future__ import annotations

from server.storage import Database, Storage

SESSION = {"patient_version": 1, "created_by": None, "status": "running", "routine": "acl",
           "device": "sim", "pace": "realtime", "legs_requested": "right",
           "legs_run": "right", "config": {}, "config_hash": "h", "software_version": "test"}


def _station(db: Database, station: str | None, url: str | None = None) -> Storage:
    storage = Storage.over(db)
    if station is not None:
        storage.sessions.run_as_station(station, url)
    return storage


def _clinic_and_patient(storage: Storage) -> tuple[int, int]:
    uid = storage.accounts.create_system_admin("North", "root", "hash")
    user = storage.accounts.user(uid)
    assert user is not None
    return user.clinic_id, storage.patients.create(user.clinic_id, "P1", None, {}, uid)


def _new_session(storage: Storage, clinic_id: int, patient_id: int, **kw: object) -> int:
    return storage.sessions.create(patient_id=patient_id, clinic_id=clinic_id,
                                   **{**SESSION, **kw})  # type: ignore[arg-type]


def test_each_station_records_itself_and_interrupts_only_its_own(database_url: str) -> None:
    first, second = Database(database_url), Database(database_url)
    try:
        ward1 = _station(first, "ward-1", "http://ward-1.clinic.example:8000")
        ward2 = _station(second, "ward-2")
        clinic, pid = _clinic_and_patient(ward1)
        on_1 = _new_session(ward1, clinic, pid, created_at=10.0)
        on_2 = _new_session(ward2, clinic, pid, created_at=11.0)
        ended_on_1 = _new_session(ward1, clinic, pid, status="finished", ended_at=12.0)
        seen_from_2 = ward2.sessions.get(on_1, clinic_id=None)
        assert seen_from_2 is not None
        assert (seen_from_2.station, seen_from_2.station_url) == (
            "ward-1", "http://ward-1.clinic.example:8000")
        page, _ = ward1.sessions.page(clinic, None, None, 0, 10)
        assert {r.id: (r.station, r.station_url) for r in page} == {
            on_1: ("ward-1", "http://ward-1.clinic.example:8000"), on_2: ("ward-2", None),
            ended_on_1: ("ward-1", "http://ward-1.clinic.example:8000")}

        # ward-2 restarts: its own session was left running, ward-1's still runs.
        assert ward2.sessions.mark_unfinished_interrupted() == [on_2]
        row_1 = ward1.sessions.get(on_1, clinic_id=None)
        row_2 = ward1.sessions.get(on_2, clinic_id=None)
        assert row_1 is not None and (row_1.status, row_1.ended_at) == ("running", None)
        assert row_2 is not None and (row_2.status, row_2.ended_at) == ("interrupted", 11.0)
        assert [e.kind for e in ward1.events.for_session(on_1, clinic_id=None)] == []
        assert ward2.sessions.mark_unfinished_interrupted() == []  # once
        assert ward1.sessions.mark_unfinished_interrupted() == [on_1]
    finally:
        first.close()
        second.close()


def test_a_session_without_a_station_is_the_embedded_consoles(database_url: str) -> None:
    """Rows from before migration 0006 (no station): the SQLite file's own console takes
    them; on PostgreSQL a named station leaves them, a repository told no station takes
    them (NULL is NULL)."""
    db = Database(database_url)
    try:
        unnamed = _station(db, None)
        clinic, pid = _clinic_and_patient(unnamed)
        old = _new_session(unnamed, clinic, pid, created_at=5.0)
        row = unnamed.sessions.get(old, clinic_id=None)
        assert row is not None and row.station is None
        named = _station(db, "ward-3")
        taken = named.sessions.mark_unfinished_interrupted()
        if db.dialect.name == "sqlite":
            assert taken == [old]
        else:
            assert taken == []
            assert unnamed.sessions.mark_unfinished_interrupted() == [old]
        row = named.sessions.get(old, clinic_id=None)
        assert row is not None and row.status == "interrupted"
    finally:
        db.close()
