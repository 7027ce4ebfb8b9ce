"""Sessions: one repository, typed rows, and one method (one fixed SQL text) for each way a
session's row changes — created, ready (or failed to start), started, its live state as the
recorder sees it change, ended, annotated by the therapist, and interrupted by a restart.

Several stations (consoles, each with its own exoskeleton loop) may share one PostgreSQL
database: each session records the station that runs it (``station``, ``station_url``), and
a station's start-up interrupts only its own unfinished sessions, never another's running
one.
"""

from __future__ import annotations

import enum
import time
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

from server.storage import json_text
from server.storage.db import Database
from server.storage.dialect import Connection

#: Session statuses after which nothing runs any more.
FINAL_STATUSES = ("finished", "stopped", "faulted", "estopped", "interrupted", "failed")


class Keep(enum.Enum):
    """A column an update leaves as it is (None is a value: it writes NULL)."""

    KEEP = "keep"


KEEP = Keep.KEEP


@dataclass(frozen=True, slots=True)
class SessionRow:
    """Every column of ``sessions``, the JSON ones decoded."""

    id: int
    patient_id: int
    clinic_id: int
    patient_version: int
    created_by: int | None
    status: str
    routine: str
    device: str
    pace: str
    legs_requested: str
    legs_run: str
    config: dict[str, Any]
    config_hash: str
    software_version: str
    preview_id: int | None
    rate_hz: float | None
    internal_names: list[str] | None
    created_at: float
    started_at: float | None
    ended_at: float | None
    fault: str | None
    fault_message: str | None
    stop_category: str | None
    skipped_periods: int | None
    outcome: dict[str, Any] | None
    metrics: dict[str, Any] | None
    notes: str
    pain_score: int | None
    comfort_score: int | None
    #: The Unix time of the newest stored sample (moved by each chunk's write).
    last_sample_at: float | None
    #: The loop's health (exocore.service.loop_health.LoopHealth.to_dict); None: not yet
    #: computed (running, or recorded before the column existed).
    loop_health: dict[str, Any] | None
    #: The station that runs (ran) it (None: recorded before stations were, by the embedded
    #: console of a SQLite file, or by a repository told no station).
    station: str | None = None
    #: Where other stations' users reach that station (None: not known).
    station_url: str | None = None


_BY_ID = (
    "SELECT id, patient_id, clinic_id, patient_version, created_by, status, routine, device, "
    "pace, legs_requested, legs_run, config, config_hash, software_version, preview_id, "
    "rate_hz, internal_names, created_at, started_at, ended_at, fault, fault_message, "
    "stop_category, skipped_periods, outcome, metrics, notes, pain_score, comfort_score, "
    "last_sample_at, loop_health, station, station_url FROM sessions WHERE id = ? "
    "AND (CAST(? AS BIGINT) IS NULL OR clinic_id = ?)")
# A filter of NULL matches every session (cast: PostgreSQL cannot type a bare NULL).
_COUNT_LISTED = ("SELECT COUNT(*) FROM sessions WHERE clinic_id = ? "
                 "AND (CAST(? AS BIGINT) IS NULL OR patient_id = ?) "
                 "AND (CAST(? AS TEXT) IS NULL OR status = ?)")
_LISTED = (
    "SELECT id, patient_id, clinic_id, patient_version, created_by, status, routine, device, "
    "pace, legs_requested, legs_run, config, config_hash, software_version, preview_id, "
    "rate_hz, internal_names, created_at, started_at, ended_at, fault, fault_message, "
    "stop_category, skipped_periods, outcome, metrics, notes, pain_score, comfort_score, "
    "last_sample_at, loop_health, station, station_url FROM sessions WHERE clinic_id = ? "
    "AND (CAST(? AS BIGINT) IS NULL OR patient_id = ?) "
    "AND (CAST(? AS TEXT) IS NULL OR status = ?) "
    "ORDER BY id DESC LIMIT ? OFFSET ?")


def _session(r: Any) -> SessionRow:
    return SessionRow(
        id=int(r[0]), patient_id=int(r[1]), clinic_id=int(r[2]), patient_version=int(r[3]),
        created_by=r[4], status=str(r[5]), routine=str(r[6]), device=str(r[7]),
        pace=str(r[8]), legs_requested=str(r[9]), legs_run=str(r[10]),
        config=json_text.load(r[11]), config_hash=str(r[12]), software_version=str(r[13]),
        preview_id=r[14], rate_hz=r[15], internal_names=json_text.load_or_none(r[16]),
        created_at=float(r[17]), started_at=r[18], ended_at=r[19], fault=r[20],
        fault_message=r[21], stop_category=r[22], skipped_periods=r[23],
        outcome=json_text.load_or_none(r[24]), metrics=json_text.load_or_none(r[25]),
        notes=str(r[26]), pain_score=r[27], comfort_score=r[28], last_sample_at=r[29],
        loop_health=json_text.load_or_none(r[30]), station=r[31], station_url=r[32])


def _changed(value: Any) -> tuple[bool, Any]:
    """``(keep, value)`` parameters of a ``CASE WHEN ? THEN column ELSE ? END`` (a bool:
    PostgreSQL's CASE WHEN takes no integer)."""
    return (True, None) if value is KEEP else (False, value)


def interrupt_unfinished(c: Connection, reason: str, *, station: str | None,
                         stationless: bool, every_station: bool = False) -> list[int]:
    """Mark the unfinished sessions of ``station`` (and those with no station, when
    ``stationless``; of every station, when ``every_station``) ``interrupted`` at their last
    known moment, each with an ``interrupted`` event saying ``reason``; returns their ids
    (see :meth:`Sessions.mark_unfinished_interrupted`)."""
    rows = c.execute(
        "SELECT id, COALESCE(last_sample_at, (SELECT MAX(at) FROM events e WHERE "
        "e.session_id = s.id), started_at, created_at) FROM sessions s "
        "WHERE ended_at IS NULL AND status != 'failed' "
        "AND (? OR station = ? OR (station IS NULL AND ?)) ORDER BY id",
        (every_station, station, stationless)).fetchall()
    now = time.time()
    for sid, last in rows:
        c.execute("UPDATE sessions SET status = 'interrupted', ended_at = ? WHERE id = ?",
                  (last, sid))
        c.execute("INSERT INTO events (session_id, at, kind, detail) VALUES "
                  "(?, ?, 'interrupted', ?)", (sid, now, json_text.dump(
                      {"reason": reason, "last_sample_at": last})))
    return [int(r[0]) for r in rows]


class Sessions:
    def __init__(self, db: Database) -> None:
        self.db = db
        #: The station this console is (None until :meth:`run_as_station`): what a new
        #: session records, and whose unfinished sessions a start-up interrupts.
        self.station: str | None = None
        self.station_url: str | None = None

    def run_as_station(self, station: str, url: str | None) -> None:
        """This console is station ``station``, reached by other stations' users at ``url``
        (None: not known); set at start-up, before :meth:`mark_unfinished_interrupted`."""
        self.station, self.station_url = station, url

    # -- writes -----------------------------------------------------------------------------
    def create(self, *, patient_id: int, clinic_id: int, patient_version: int,
               created_by: int | None, status: str, routine: str, device: str, pace: str,
               legs_requested: str, legs_run: str, config: dict[str, Any], config_hash: str,
               software_version: str, preview_id: int | None = None,
               rate_hz: float | None = None, internal_names: list[str] | None = None,
               created_at: float | None = None, started_at: float | None = None,
               ended_at: float | None = None, skipped_periods: int | None = None,
               metrics: dict[str, Any] | None = None, notes: str = "",
               pain_score: int | None = None, comfort_score: int | None = None,
               loop_health: dict[str, Any] | None = None) -> int:
        """A new session (the API's: ``starting``; the demo's: a finished recording), run by
        this console's station."""
        values = (patient_id, clinic_id, patient_version, created_by, status, routine, device,
                  pace, legs_requested, legs_run, json_text.dump(config), config_hash,
                  software_version, preview_id, rate_hz, json_text.dump_or_none(internal_names),
                  time.time() if created_at is None else created_at, started_at, ended_at,
                  skipped_periods, json_text.dump_or_none(metrics), notes, pain_score,
                  comfort_score, json_text.dump_or_none(loop_health), self.station,
                  self.station_url)
        return int(self.db.write(lambda c: c.execute(
            "INSERT INTO sessions (patient_id, clinic_id, patient_version, created_by, status, "
            "routine, device, pace, legs_requested, legs_run, config, config_hash, "
            "software_version, preview_id, rate_hz, internal_names, created_at, started_at, "
            "ended_at, skipped_periods, metrics, notes, pain_score, comfort_score, "
            "loop_health, station, station_url) VALUES "
            "(?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) "
            "RETURNING id", values).fetchone()[0]))

    def mark_ready(self, session_id: int, internal_names: list[str]) -> None:
        """The loop runs (``idle``), with the names of its controller's internals."""
        self.db.write(lambda c: c.execute(
            "UPDATE sessions SET status = 'idle', internal_names = ? WHERE id = ?",
            (json_text.dump(internal_names), session_id)))

    def mark_failed(self, session_id: int, message: str) -> None:
        """The loop could not start."""
        self.db.write(lambda c: c.execute(
            "UPDATE sessions SET status = 'failed', fault_message = ? WHERE id = ?",
            (message, session_id)))

    def mark_started(self, session_id: int, at: float) -> None:
        self.db.write(lambda c: c.execute(
            "UPDATE sessions SET started_at = ? WHERE id = ?", (at, session_id)))

    def record_live_state(self, session_id: int, *, status: str | Keep = KEEP,
                          fault: str | Keep | None = KEEP,
                          fault_message: str | Keep | None = KEEP,
                          stop_category: str | Keep | None = KEEP) -> Future[Any]:
        """What the recorder saw change (the others :data:`KEEP` their value). Queued, not
        awaited: the drain thread must not wait on the disk."""
        params = (*_changed(status), *_changed(fault), *_changed(fault_message),
                  *_changed(stop_category), session_id)
        return self.db.submit(lambda c: c.execute(
            "UPDATE sessions SET status = CASE WHEN ? THEN status ELSE ? END, "
            "fault = CASE WHEN ? THEN fault ELSE ? END, "
            "fault_message = CASE WHEN ? THEN fault_message ELSE ? END, "
            "stop_category = CASE WHEN ? THEN stop_category ELSE ? END WHERE id = ?", params))

    def end(self, session_id: int, *, status: str, ended_at: float, fault: str | None,
            fault_message: str | None, stop_category: str | None,
            skipped_periods: int | None, outcome: dict[str, Any] | None,
            metrics: dict[str, Any] | None, loop_health: dict[str, Any] | None = None
            ) -> None:
        """The loop has exited: its final status, outcome, the recording's metrics and the
        loop's health."""
        params = (status, ended_at, fault, fault_message, stop_category, skipped_periods,
                  json_text.dump_or_none(outcome), json_text.dump_or_none(metrics),
                  json_text.dump_or_none(loop_health), session_id)
        self.db.write(lambda c: c.execute(
            "UPDATE sessions SET status = ?, ended_at = ?, fault = ?, fault_message = ?, "
            "stop_category = ?, skipped_periods = ?, outcome = ?, metrics = ?, "
            "loop_health = ? WHERE id = ?", params))

    def set_loop_health(self, session_id: int, loop_health: dict[str, Any]) -> None:
        """The loop's health of an ended session whose end did not write it (interrupted
        by a server's end, or recorded before the column existed), computed afterwards
        from its recording. Written only where none is stored: a health the recorder wrote
        when the loop ended is never replaced."""
        self.db.write(lambda c: c.execute(
            "UPDATE sessions SET loop_health = ? WHERE id = ? AND loop_health IS NULL",
            (json_text.dump(loop_health), session_id)))

    def set_therapist_notes(self, session_id: int, *, notes: str | Keep = KEEP,
                            pain_score: int | Keep | None = KEEP,
                            comfort_score: int | Keep | None = KEEP, clinic_id: int) -> bool:
        """The therapist's notes and scores (the others :data:`KEEP` their value) of clinic
        ``clinic_id``'s session (False, nothing changed, when it has none with that id)."""
        params = (*_changed(notes), *_changed(pain_score), *_changed(comfort_score),
                  session_id, clinic_id)
        return bool(self.db.write(lambda c: c.execute(
            "UPDATE sessions SET notes = CASE WHEN ? THEN notes ELSE ? END, "
            "pain_score = CASE WHEN ? THEN pain_score ELSE ? END, "
            "comfort_score = CASE WHEN ? THEN comfort_score ELSE ? END "
            "WHERE id = ? AND clinic_id = ?", params).rowcount))

    def mark_unfinished_interrupted(self) -> list[int]:
        """At start: sessions this station's previous server left running are
        ``interrupted``.

        Only this station's (:attr:`station`): on a database several stations share,
        another station's session still runs on its own loop. A session with no station
        (recorded before stations were) counts as this console's on SQLite, whose file is
        one console's, and on PostgreSQL only for a repository told no station (NULL is
        NULL); a station with an id never takes it.

        Running means not ended (``ended_at`` unset), whatever the status says: a faulted or
        e-stopped session whose loop still waited for an acknowledgement when the server
        died was left ``faulted`` and never ended. Its fault, message and stop category stay
        in their columns (the recorder writes them as they happen). It ends at its last
        stored sample (``last_sample_at``, written with each chunk), or, with none stored,
        at its last event, start or creation: when it was last known to run, not now. A
        ``failed`` start never ran and stays as it is."""

        return self.db.write(lambda c: interrupt_unfinished(
            c, "the server stopped while the session ran", station=self.station,
            stationless=self._claims_stationless))

    @property
    def _claims_stationless(self) -> bool:
        """A session without a station is this console's (see
        :meth:`mark_unfinished_interrupted`)."""
        return self.db.dialect.name == "sqlite" or self.station is None

    # -- reads ------------------------------------------------------------------------------
    def get(self, session_id: int, *, clinic_id: int | None) -> SessionRow | None:
        """The session (of clinic ``clinic_id`` only, when given: another clinic's is
        None, as a missing one)."""
        row = self.db.read(lambda c: c.execute(
            _BY_ID, (session_id, clinic_id, clinic_id)).fetchone())
        return None if row is None else _session(row)

    def page(self, clinic_id: int, patient_id: int | None, status: str | None, offset: int,
             limit: int) -> tuple[list[SessionRow], int]:
        """One page of the clinic's sessions, newest first (of one patient, with one
        status, when given), and how many there are in all."""
        args = (clinic_id, patient_id, patient_id, status, status)

        def fn(c: Connection) -> tuple[list[SessionRow], int]:
            total = int(c.execute(_COUNT_LISTED, args).fetchone()[0])
            rows = c.execute(_LISTED, (*args, limit, offset)).fetchall()
            return [_session(r) for r in rows], total
        return self.db.read(fn)
