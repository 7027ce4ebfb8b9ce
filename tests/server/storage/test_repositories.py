"""Every repository on both databases (SQLite and a real PostgreSQL server, the ``storage``
fixture's two parameters): the same calls give the same typed rows, constraints refuse the
same writes, and what each query promises (a clinic's rows only, NULL filters matching
everything, case-insensitive search, versions counting up, chunks byte for byte) holds."""

from __future__ import annotations

import hashlib
import inspect
import threading

import numpy as np
import pytest

from server.storage import Database, IntegrityError, Storage

SESSION = {"patient_version": 1, "created_by": None, "status": "starting", "routine": "acl",
           "device": "sim", "pace": "fast", "legs_requested": "right", "legs_run": "right",
           "config": {"gain": 1.5, "nan": float("nan")}, "config_hash": "h1",
           "software_version": "test"}


def _clinic_with_admin(storage: Storage, clinic: str = "North") -> tuple[int, int]:
    uid = storage.accounts.create_system_admin(clinic, "root", "hash")
    user = storage.accounts.user(uid)
    assert user is not None
    return user.clinic_id, uid


def test_the_schema_is_migrated_to_the_newest_version(database: Database) -> None:
    from server.storage.db import migrations

    assert database.version == migrations()[-1][0] == 6
    assert database.integrity_check() == "ok"
    tables = [r[0] for r in database.read(
        lambda c: c.execute(database.dialect.tables_query).fetchall())]
    assert tables == sorted(["api_tokens", "audit", "clinics", "custom_routines", "events",
                             "patient_versions", "patients", "previews", "sample_chunks",
                             "sessions", "users", "web_sessions"])


def test_accounts_setup_users_and_a_taken_name_is_an_integrity_error(storage: Storage
                                                                      ) -> None:
    clinic_id, root = _clinic_with_admin(storage)
    assert storage.accounts.count_users() == 1 and storage.accounts.count_system_admins() == 1
    with pytest.raises(PermissionError):
        storage.accounts.create_system_admin("Other", "root2", "hash")
    south = storage.accounts.create_clinic("South")
    tid = storage.accounts.create_user(south.id, "ther", "h2", "therapist")
    assert tid > root
    with pytest.raises(IntegrityError):
        storage.accounts.create_user(clinic_id, "ther", "h3", "admin")
    with pytest.raises(IntegrityError):
        storage.accounts.create_clinic("South")
    assert [u.username for u in storage.accounts.users(None)] == ["root", "ther"]
    assert [u.username for u in storage.accounts.users(south.id)] == ["ther"]
    assert [c.name for c in storage.accounts.clinics()] == ["North", "South"]
    assert [c.name for c in storage.accounts.clinics(only=south.id)] == ["South"]
    root_user = storage.accounts.user_by_name("root")
    assert root_user is not None and root_user.role == "system" and not root_user.disabled


def test_a_password_change_ends_every_login_but_the_kept_one(storage: Storage) -> None:
    _clinic, uid = _clinic_with_admin(storage)
    accounts = storage.accounts
    for token in ("a", "b", "c"):
        accounts.create_web_login(token, uid, "csrf-" + token, 2e9)
    api = accounts.create_api_token(uid, "script", "th")
    found = accounts.user_by_api_token("th")
    assert found is not None and found.id == uid
    accounts.change_user(uid, password_hash="new", keep_session="b")
    assert [t for t in "abc" if accounts.web_login(t) is not None] == ["b"]
    assert accounts.user_by_api_token("th") is None
    assert accounts.api_tokens(uid)[0].revoked_at is not None
    assert not accounts.revoke_api_token(uid, api.id)  # already revoked: no row changed
    accounts.change_user(uid, disabled=True)  # no session kept
    assert accounts.web_login("b") is None
    login = accounts.web_login("a")
    assert login is None


def test_the_audit_row_takes_its_users_clinic(storage: Storage) -> None:
    north, root = _clinic_with_admin(storage)
    south = storage.accounts.create_clinic("South")
    ther = storage.accounts.create_user(south.id, "ther", "h", "therapist")
    storage.accounts.audit(root, "read", "patient", 1, {"why": "test"})
    storage.accounts.audit(ther, "read", "session", 2)
    storage.accounts.audit(None, "login_failed", "user", None)
    everyone, total = storage.accounts.audit_entries(None, 0, 10)
    assert total == 3 and [e.clinic_id for e in everyone] == [None, south.id, north]
    souths, total = storage.accounts.audit_entries(south.id, 0, 10)
    assert total == 1 and souths[0].object_type == "session" and souths[0].user_id == ther
    patients, total = storage.accounts.audit_entries(None, 0, 10, object_type="patient")
    assert total == 1 and patients[0].detail == {"why": "test"}


def test_patients_versions_search_and_clinic_scope(storage: Storage) -> None:
    north, root = _clinic_with_admin(storage)
    south = storage.accounts.create_clinic("South").id
    p = storage.patients
    a = p.create(north, "ACL-01", "Ann Example", {"mass": 70.0}, root)
    p.create(north, "GAIT_02", None, {"mass": 80.0}, root)
    p.create(north, "GAITX02", "Bo", {}, root)
    p.create(south, "ACL-01", "Other clinic", {}, None)
    assert p.update(a, "ACL-01", "Ann Example", {"mass": 71.5}, root, clinic_id=north) == 2
    assert p.update(a, "ACL-1", "Ann", {"mass": 72.0}, None, clinic_id=north) == 3
    row = p.get(a, clinic_id=north)
    assert row is not None and (row.code, row.version, row.profile) == ("ACL-1", 3,
                                                                        {"mass": 72.0})
    assert [(v.version, v.profile["mass"]) for v in p.versions(a, clinic_id=None)] == [
        (1, 70.0), (2, 71.5), (3, 72.0)]
    page, total = p.page(north, None, 0, 10, archived=False)
    assert total == 3 and [x.code for x in page] == ["ACL-1", "GAITX02", "GAIT_02"]
    page, total = p.page(north, "ann", 0, 10, archived=False)  # case ignored, name matched
    assert total == 1 and page[0].id == a
    page, total = p.page(north, "t_0", 0, 10, archived=False)  # '_' is no wildcard
    assert [x.code for x in page] == ["GAIT_02"] and total == 1
    page, total = p.page(north, None, 1, 1, archived=False)
    assert total == 3 and [x.code for x in page] == ["GAITX02"]
    assert p.code_taken(north, "GAIT_02", None)
    assert not p.code_taken(north, "ACL-1", a) and p.code_taken(north, "ACL-1", None)
    p.archive(a, clinic_id=north)
    assert p.page(north, None, 0, 10, archived=True)[1] == 1
    assert p.page(south, None, 0, 10, archived=False)[1] == 1
    with pytest.raises(IntegrityError):
        p.create(north, "GAIT_02", None, {}, root)


def _session(storage: Storage, clinic_id: int, patient_id: int, **kw: object) -> int:
    return storage.sessions.create(patient_id=patient_id, clinic_id=clinic_id,
                                   **{**SESSION, **kw})  # type: ignore[arg-type]


def test_sessions_live_state_keeps_what_it_is_not_given(storage: Storage) -> None:
    north, root = _clinic_with_admin(storage)
    pid = storage.patients.create(north, "P1", None, {}, root)
    sid = _session(storage, north, pid, created_at=100.0)
    s = storage.sessions
    s.mark_ready(sid, ["e", "i"])
    s.mark_started(sid, 101.0)
    s.record_live_state(sid, status="faulted", fault="overrun").result(10)
    s.record_live_state(sid, fault_message="late by 3 ms", stop_category="1").result(10)
    s.record_live_state(sid, fault=None).result(10)  # None is a value: written as NULL
    row = s.get(sid, clinic_id=None)
    assert row is not None
    assert (row.status, row.fault, row.fault_message, row.stop_category) == (
        "faulted", None, "late by 3 ms", "1")
    assert row.internal_names == ["e", "i"] and row.started_at == 101.0
    assert row.config == {"gain": 1.5, "nan": None}
    s.set_therapist_notes(sid, pain_score=3, clinic_id=north)
    s.set_therapist_notes(sid, notes="fine", clinic_id=north)
    row = s.get(sid, clinic_id=None)
    assert row is not None and (row.notes, row.pain_score, row.comfort_score) == (
        "fine", 3, None)


def test_session_pages_filter_by_patient_and_status_and_stay_in_the_clinic(
        storage: Storage) -> None:
    north, root = _clinic_with_admin(storage)
    south = storage.accounts.create_clinic("South").id
    p1 = storage.patients.create(north, "P1", None, {}, root)
    p2 = storage.patients.create(north, "P2", None, {}, root)
    p3 = storage.patients.create(south, "P3", None, {}, None)
    ids = [_session(storage, north, p1), _session(storage, north, p2, status="finished"),
           _session(storage, north, p1, status="finished"), _session(storage, south, p3)]
    page, total = storage.sessions.page(north, None, None, 0, 10)
    assert total == 3 and [r.id for r in page] == ids[2::-1]
    page, total = storage.sessions.page(north, p1, None, 0, 10)
    assert total == 2 and {r.patient_id for r in page} == {p1}
    page, total = storage.sessions.page(north, None, "finished", 0, 1)
    assert total == 2 and [r.id for r in page] == [ids[2]]
    page, total = storage.sessions.page(north, p3, None, 0, 10)  # another clinic's patient
    assert (page, total) == ([], 0)


def test_chunks_round_trip_byte_for_byte_and_move_last_sample_forward(storage: Storage
                                                                      ) -> None:
    north, root = _clinic_with_admin(storage)
    pid = storage.patients.create(north, "P1", None, {}, root)
    sid = _session(storage, north, pid, created_at=10.0)
    rng = np.random.default_rng(20261224)
    blobs = [rng.integers(0, 256, int(n), dtype=np.uint8).tobytes()
             for n in rng.integers(1, 300_000, 6)]
    blobs[0] = b"\x00" * 17 + b"\\x00'%s?" + blobs[0]  # NULs, escapes, placeholders
    at = [20.0, 22.0, 21.0, 23.0, 22.5, 24.0]  # not in order: only the newest counts
    futures = [storage.samples.add_chunk(sid, leg, seq, seq * 1.0, seq + 0.999, 7, "codec",
                                         blob, last_sample_at=t)
               for (leg, seq), blob, t in zip(
                   [("left", 0), ("left", 1), ("left", 2), ("right", 0), ("right", 1),
                    ("right", 2)], blobs, at, strict=True)]
    for fut in futures:
        fut.result(30)
    rows = storage.samples.chunks(sid, clinic_id=None)
    assert [(r.leg, r.seq) for r in rows] == [("left", 0), ("left", 1), ("left", 2),
                                             ("right", 0), ("right", 1), ("right", 2)]
    assert [hashlib.sha256(r.data).hexdigest() for r in rows] == [
        hashlib.sha256(b).hexdigest() for b in blobs]
    assert all(type(r.data) is bytes for r in rows)
    picked = storage.samples.chunks(sid, "right", 0.5, 1.5, clinic_id=None)
    assert [(r.leg, r.seq) for r in picked] == [("right", 0), ("right", 1)]
    assert len(storage.samples.chunks(sid, None, 2.0, None, clinic_id=None)) == 2
    row = storage.sessions.get(sid, clinic_id=None)
    assert row is not None and row.last_sample_at == 24.0
    with pytest.raises(IntegrityError):
        storage.samples.add_chunk(sid, "left", 1, 0.0, 1.0, 1, "codec", b"x").result(10)


def test_an_unfinished_session_is_interrupted_at_its_last_sample(storage: Storage) -> None:
    north, root = _clinic_with_admin(storage)
    pid = storage.patients.create(north, "P1", None, {}, root)
    with_samples = _session(storage, north, pid, created_at=5.0, status="running")
    storage.samples.add_chunk(with_samples, "right", 0, 0.0, 1.0, 1, "c", b"x",
                              last_sample_at=42.25).result(10)
    with_event = _session(storage, north, pid, created_at=6.0, status="faulted")
    storage.events.add(with_event, "fault", {"kind": "overrun"}, t=0.5)
    failed = _session(storage, north, pid, created_at=7.0, status="failed")
    ended = _session(storage, north, pid, created_at=8.0, status="finished", ended_at=9.0)
    assert sorted(storage.sessions.mark_unfinished_interrupted()) == [with_samples,
                                                                      with_event]
    first = storage.sessions.get(with_samples, clinic_id=None)
    assert first is not None and (first.status, first.ended_at) == ("interrupted", 42.25)
    second = storage.sessions.get(with_event, clinic_id=None)
    events = storage.events.for_session(with_event, clinic_id=None)
    assert second is not None and second.ended_at == events[0].at
    assert [e.kind for e in events] == ["fault", "interrupted"]
    after = storage.events.for_session(with_event, after_id=events[0].id, clinic_id=None)
    assert after[0].kind == "interrupted"
    for sid, status in ((failed, "failed"), (ended, "finished")):
        row = storage.sessions.get(sid, clinic_id=None)
        assert row is not None and row.status == status


def test_previews_and_custom_routines(storage: Storage) -> None:
    north, root = _clinic_with_admin(storage)
    pid = storage.patients.create(north, "P1", None, {}, root)
    assert storage.previews.passing(pid, "h", clinic_id=None) is None
    storage.previews.add(pid, "h", True, {"ok": 1}, root)
    newest = storage.previews.add(pid, "h", True, {"ok": 2}, root)
    storage.previews.add(pid, "h", False, {}, root)
    assert storage.previews.passing(pid, "h", clinic_id=None) == newest
    table = [[0.0, 0.1, 0.2], [0.01, 0.11, 0.21]]
    rid = storage.custom_routines.add(
        clinic_id=north, patient_id=pid, name="walk", device="sim", routine="gait",
        source_format="csv", source_columns=["t", "hip", "knee"], rate_hz=100.0,
        n_samples=2, duration_s=0.01, angle_table=table, user_id=root)
    listed = storage.custom_routines.for_patient(pid, clinic_id=None)
    assert [(r.id, r.angle_table) for r in listed] == [(rid, None)]
    got = storage.custom_routines.get(rid, clinic_id=None)
    assert got is not None and got.angle_table == table and got.rate_hz == 100.0
    with pytest.raises(IntegrityError):  # the CHECK on routine
        storage.custom_routines.add(
            clinic_id=north, patient_id=pid, name="x", device="sim", routine="run",
            source_format="csv", source_columns=[], rate_hz=1.0, n_samples=0,
            duration_s=0.0, angle_table=[], user_id=None)


def test_two_consoles_on_one_database_write_at_once(database_url: str) -> None:
    """Two stations (two Database objects, each its writer thread) changing one patient
    and adding their own sessions' events at once: every version is stored once, and no
    write is lost."""
    first, second = Database(database_url), Database(database_url)
    try:
        a, b = Storage.over(first), Storage.over(second)
        north, root = _clinic_with_admin(a)
        pid = a.patients.create(north, "P1", None, {"n": 0}, root)
        sessions = [_session(a, north, pid), _session(b, north, pid)]
        errors: list[BaseException] = []

        def station(storage: Storage, sid: int, tag: str) -> None:
            try:
                for i in range(15):
                    storage.patients.update(pid, "P1", None, {"by": tag, "i": i}, root,
                                            clinic_id=north)
                    storage.events.add(sid, "marker", {"i": i})
            except BaseException as exc:  # reported below
                errors.append(exc)
        threads = [threading.Thread(target=station, args=(s, sid, tag))
                   for s, sid, tag in zip((a, b), sessions, "ab", strict=True)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(120)
        assert errors == []
        versions = a.patients.versions(pid, clinic_id=None)
        assert [v.version for v in versions] == list(range(1, 32))
        assert sorted(v.profile.get("by", "") for v in versions).count("a") == 15
        for sid in sessions:
            assert [e.detail["i"] for e in b.events.for_session(sid, clinic_id=None)] \
                == list(range(15))
    finally:
        first.close()
        second.close()


def test_reads_given_a_clinic_find_only_that_clinics_rows(storage: Storage) -> None:
    """Defence in depth under the routes' per-object checks: with ``clinic_id`` the query
    itself leaves out another clinic's patient, session, routine, events and chunks."""
    north, root = _clinic_with_admin(storage)
    south = storage.accounts.create_clinic("South").id
    pid = storage.patients.create(north, "P1", None, {"m": 1}, root)
    sid = _session(storage, north, pid)
    storage.events.add(sid, "marker", {})
    storage.samples.add_chunk(sid, "right", 0, 0.0, 1.0, 1, "c", b"x").result(10)
    storage.previews.add(pid, "h", True, {}, root)
    rid = storage.custom_routines.add(
        clinic_id=north, patient_id=pid, name="r", device="sim", routine="acl",
        source_format="csv", source_columns=["t"], rate_hz=100.0, n_samples=1,
        duration_s=0.0, angle_table=[[0.0]], user_id=root)
    for clinic, found in ((north, True), (None, True), (south, False)):
        assert (storage.patients.get(pid, clinic_id=clinic) is not None) is found
        assert bool(storage.patients.versions(pid, clinic_id=clinic)) is found
        assert (storage.sessions.get(sid, clinic_id=clinic) is not None) is found
        assert bool(storage.events.for_session(sid, clinic_id=clinic)) is found
        assert bool(storage.samples.chunks(sid, clinic_id=clinic)) is found
        assert (storage.custom_routines.get(rid, clinic_id=clinic) is not None) is found
        assert bool(storage.custom_routines.for_patient(pid, clinic_id=clinic)) is found
        assert (storage.previews.passing(pid, "h", clinic_id=clinic) is not None) is found
    # A request's write names its clinic too: another clinic's id changes nothing.
    with pytest.raises(LookupError, match=f"no patient {pid} in clinic {south}"):
        storage.patients.update(pid, "P9", None, {"m": 9}, root, clinic_id=south)
    assert storage.patients.archive(pid, clinic_id=south) is False
    assert storage.sessions.set_therapist_notes(sid, notes="x", clinic_id=south) is False
    patient = storage.patients.get(pid, clinic_id=north)
    assert patient is not None and (patient.code, patient.version, patient.archived) == (
        "P1", 1, False)
    session = storage.sessions.get(sid, clinic_id=north)
    assert session is not None and session.notes == ""
    assert storage.sessions.set_therapist_notes(sid, notes="x", clinic_id=north) is True
    assert storage.patients.archive(pid, clinic_id=north) is True


#: Repository methods that take an object's id and change or read that object for a
#: request; each must be told the clinic (``clinic_id``, with no default) so that
#: a call cannot forget it. Writes the running session makes of its own rows are not here.
_BY_ID = ("session_id", "patient_id", "routine_id")
_OWN_WRITES = {("Sessions", "end"), ("Sessions", "mark_failed"), ("Sessions", "mark_ready"),
               ("Sessions", "mark_started"), ("Sessions", "record_live_state"),
               ("Sessions", "set_loop_health"), ("SampleChunks", "add_chunk"),
               ("Events", "add"), ("Previews", "add")}


def test_every_read_or_write_of_an_object_by_id_must_be_told_the_clinic() -> None:
    unscoped = []
    for field, cls in inspect.get_annotations(Storage, eval_str=True).items():
        if field == "db":
            continue
        for name, fn in inspect.getmembers(cls, inspect.isfunction):
            params = inspect.signature(fn).parameters
            if name.startswith("_") or (cls.__name__, name) in _OWN_WRITES or \
                    not any(p in params for p in _BY_ID):
                continue
            clinic = params.get("clinic_id")
            if clinic is None or clinic.default is not inspect.Parameter.empty:
                unscoped.append(f"{cls.__name__}.{name}")
    assert unscoped == []


def _drop_every_connection_but_this(url: str) -> int:
    """What a server restart does to the console's connections (the writer's, the pool's)."""
    import psycopg

    with psycopg.connect(url, autocommit=True) as admin:
        return len(admin.execute(
            "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = "
            "current_database() AND pid <> pg_backend_pid()").fetchall())


def test_connections_the_server_dropped_are_opened_again(postgres_url: str) -> None:
    """A read retries on a new connection (it changes nothing); the write that finds the
    writer's connection dropped fails, and the next one reconnects."""
    import psycopg

    db = Database(postgres_url)
    try:
        storage = Storage.over(db)
        north, _ = _clinic_with_admin(storage)
        assert _drop_every_connection_but_this(postgres_url) >= 2
        assert [c.name for c in storage.accounts.clinics()] == ["North"]
        with pytest.raises(psycopg.OperationalError):
            storage.accounts.create_clinic("lost with the connection")
        assert storage.accounts.create_clinic("South").id > north
        assert _drop_every_connection_but_this(postgres_url) >= 2
        assert [c.name for c in storage.accounts.clinics()] == ["North", "South"]
    finally:
        db.close()
