"""A patient's custom routines (an uploaded CSV or OpenSim .mot, accepted once validated):
one repository, typed rows. A listing leaves out the angle tables (they can be long)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from server.storage import json_text
from server.storage.db import Database


@dataclass(frozen=True, slots=True)
class CustomRoutine:
    id: int
    clinic_id: int
    patient_id: int
    name: str
    device: str
    routine: str  # 'acl' or 'gait'
    source_format: str  # 'csv' or 'mot'
    source_columns: list[str]
    rate_hz: float
    n_samples: int
    duration_s: float
    created_by: int | None
    created_at: float
    #: Rows (t [s], then each joint's clinical angle [rad]); None in a listing.
    angle_table: list[list[float]] | None


def _routine(row: Any, table: str | None) -> CustomRoutine:
    return CustomRoutine(int(row[0]), int(row[1]), int(row[2]), str(row[3]), str(row[4]),
                         str(row[5]), str(row[6]), json_text.load(row[7]), float(row[8]),
                         int(row[9]), float(row[10]), row[11], float(row[12]),
                         json_text.load_or_none(table))


class CustomRoutines:
    def __init__(self, db: Database) -> None:
        self.db = db

    def add(self, *, clinic_id: int, patient_id: int, name: str, device: str, routine: str,
            source_format: str, source_columns: list[str], rate_hz: float, n_samples: int,
            duration_s: float, angle_table: list[list[float]], user_id: int | None) -> int:
        return int(self.db.write(lambda c: c.execute(
            "INSERT INTO custom_routines (clinic_id, patient_id, name, device, routine, "
            "source_format, source_columns, rate_hz, n_samples, duration_s, angle_table, "
            "created_by, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
            (clinic_id, patient_id, name, device, routine, source_format,
             json_text.dump(source_columns), rate_hz, n_samples, duration_s,
             json_text.dump(angle_table), user_id, time.time())).fetchone()[0]))

    def for_patient(self, patient_id: int, *, clinic_id: int | None
                    ) -> list[CustomRoutine]:
        """A patient's custom routines, oldest first, without their tables (of clinic
        ``clinic_id`` only, when given)."""
        rows = self.db.read(lambda c: c.execute(
            "SELECT id, clinic_id, patient_id, name, device, routine, source_format, "
            "source_columns, rate_hz, n_samples, duration_s, created_by, created_at "
            "FROM custom_routines WHERE patient_id = ? "
            "AND (CAST(? AS BIGINT) IS NULL OR clinic_id = ?) ORDER BY id",
            (patient_id, clinic_id, clinic_id)).fetchall())
        return [_routine(r, None) for r in rows]

    def get(self, routine_id: int, *, clinic_id: int | None) -> CustomRoutine | None:
        """The routine with its table (of clinic ``clinic_id`` only, when given)."""
        row = self.db.read(lambda c: c.execute(
            "SELECT id, clinic_id, patient_id, name, device, routine, source_format, "
            "source_columns, rate_hz, n_samples, duration_s, created_by, created_at, "
            "angle_table FROM custom_routines WHERE id = ? "
            "AND (CAST(? AS BIGINT) IS NULL OR clinic_id = ?)",
            (routine_id, clinic_id, clinic_id)).fetchone())
        return None if row is None else _routine(row, row[13])
