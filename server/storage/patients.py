"""Patients and every version of their profiles: one repository, typed rows.

An update stores a new version beside the old ones (``patient_versions``), in the same
transaction as the patient's row; archiving hides a patient without deleting anything.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from server.storage import json_text
from server.storage.db import Database
from server.storage.dialect import Connection


@dataclass(frozen=True, slots=True)
class Patient:
    id: int
    clinic_id: int
    code: str
    name: str | None
    version: int
    profile: dict[str, Any]
    archived: bool
    created_at: float
    updated_at: float


@dataclass(frozen=True, slots=True)
class PatientVersion:
    version: int
    profile: dict[str, Any]
    changed_by: int | None
    changed_at: float


# ``clinic_id`` given, a read finds only that clinic's rows (NULL: any clinic's).
_BY_ID = ("SELECT id, clinic_id, code, name, version, profile, archived, created_at, "
          "updated_at FROM patients WHERE id = ? AND "
          "(CAST(? AS BIGINT) IS NULL OR clinic_id = ?)")
# A search pattern of NULL matches every patient; LIKE's wildcards in a search are escaped.
# LOWER on both sides: SQLite's LIKE ignores ASCII case and PostgreSQL's does not, so both
# match alike.
_SEARCH = ("(CAST(? AS TEXT) IS NULL OR LOWER(code) LIKE LOWER(?) ESCAPE '\\' "
           "OR LOWER(name) LIKE LOWER(?) ESCAPE '\\')")
_COUNT_LISTED = ("SELECT COUNT(*) FROM patients WHERE clinic_id = ? AND archived = ? AND "
                 + _SEARCH)
_LISTED = ("SELECT id, clinic_id, code, name, version, profile, archived, created_at, "
           "updated_at FROM patients WHERE clinic_id = ? AND archived = ? AND " + _SEARCH +
           " ORDER BY code LIMIT ? OFFSET ?")


def _patient(row: Any) -> Patient:
    return Patient(int(row[0]), int(row[1]), str(row[2]), row[3], int(row[4]),
                   json_text.load(row[5]), bool(row[6]), float(row[7]), float(row[8]))


def _like_pattern(search: str | None) -> str | None:
    if not search:
        return None
    escaped = search.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    return "%" + escaped + "%"


class Patients:
    def __init__(self, db: Database) -> None:
        self.db = db

    def create(self, clinic_id: int, code: str, name: str | None, profile: dict[str, Any],
               user_id: int | None) -> int:
        def fn(c: Connection) -> int:
            now = time.time()
            pid = int(c.execute(
                "INSERT INTO patients (clinic_id, code, name, version, profile, created_at, "
                "updated_at) VALUES (?, ?, ?, 1, ?, ?, ?) RETURNING id",
                (clinic_id, code, name, json_text.dump(profile), now, now)).fetchone()[0])
            c.execute("INSERT INTO patient_versions (patient_id, version, profile, changed_by, "
                      "changed_at) VALUES (?, 1, ?, ?, ?)",
                      (pid, json_text.dump(profile), user_id, now))
            return pid
        return self.db.write(fn)

    def update(self, patient_id: int, code: str, name: str | None, profile: dict[str, Any],
               user_id: int | None, *, clinic_id: int) -> int:
        """Store a new version of clinic ``clinic_id``'s patient; returns its number
        (LookupError, nothing changed, for another clinic's or a missing patient)."""
        def fn(c: Connection) -> int:
            now = time.time()
            # The version counts up in the UPDATE itself: two stations changing the patient
            # at once on PostgreSQL get two versions (the row is locked), not one twice.
            row = c.execute(
                "UPDATE patients SET code = ?, name = ?, version = version + 1, profile = ?, "
                "updated_at = ? WHERE id = ? AND clinic_id = ? RETURNING version",
                (code, name, json_text.dump(profile), now, patient_id, clinic_id)).fetchone()
            if row is None:
                raise LookupError(f"no patient {patient_id} in clinic {clinic_id}")
            version = int(row[0])
            c.execute("INSERT INTO patient_versions (patient_id, version, profile, changed_by, "
                      "changed_at) VALUES (?, ?, ?, ?, ?)",
                      (patient_id, version, json_text.dump(profile), user_id, now))
            return version
        return self.db.write(fn)

    def archive(self, patient_id: int, *, clinic_id: int) -> bool:
        """Archive clinic ``clinic_id``'s patient (False, nothing changed, when it has none
        with that id)."""
        return bool(self.db.write(lambda c: c.execute(
            "UPDATE patients SET archived = 1, updated_at = ? WHERE id = ? AND clinic_id = ?",
            (time.time(), patient_id, clinic_id)).rowcount))

    def get(self, patient_id: int, *, clinic_id: int | None) -> Patient | None:
        """The patient (of clinic ``clinic_id`` only: another clinic's is None, as a missing
        one; None only for the console's own work, never for a request)."""
        row = self.db.read(lambda c: c.execute(
            _BY_ID, (patient_id, clinic_id, clinic_id)).fetchone())
        return None if row is None else _patient(row)

    def code_taken(self, clinic_id: int, code: str, other_than: int | None) -> bool:
        """Another patient of the clinic (not ``other_than``) has ``code``."""
        return self.db.read(lambda c: c.execute(
            "SELECT 1 FROM patients WHERE clinic_id = ? AND code = ? AND "
            "(CAST(? AS BIGINT) IS NULL OR id <> ?)",
            (clinic_id, code, other_than, other_than)).fetchone()) is not None

    def page(self, clinic_id: int, search: str | None, offset: int, limit: int,
             archived: bool) -> tuple[list[Patient], int]:
        """One page of the clinic's patients by code (those whose code or name contains
        ``search``, when given), and how many there are in all."""
        pattern = _like_pattern(search)
        args = (clinic_id, int(archived), pattern, pattern, pattern)

        def fn(c: Connection) -> tuple[list[Patient], int]:
            total = int(c.execute(_COUNT_LISTED, args).fetchone()[0])
            rows = c.execute(_LISTED, (*args, limit, offset)).fetchall()
            return [_patient(r) for r in rows], total
        return self.db.read(fn)

    def versions(self, patient_id: int, *, clinic_id: int | None) -> list[PatientVersion]:
        """Every version of the patient's profile (none for another clinic's patient, with
        ``clinic_id``)."""
        rows = self.db.read(lambda c: c.execute(
            "SELECT version, profile, changed_by, changed_at FROM patient_versions "
            "WHERE patient_id = ? AND (CAST(? AS BIGINT) IS NULL OR patient_id IN "
            "(SELECT id FROM patients WHERE clinic_id = ?)) ORDER BY version",
            (patient_id, clinic_id, clinic_id)).fetchall())
        return [PatientVersion(int(r[0]), json_text.load(r[1]), r[2], float(r[3]))
                for r in rows]
