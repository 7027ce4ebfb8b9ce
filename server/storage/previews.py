"""Session previews (the simulated run of an exact configuration on a patient's model):
stored with whether they passed, since a hardware start needs a passing one of the same
configuration hash."""

from __future__ import annotations

import time
from typing import Any

from server.storage import json_text
from server.storage.db import Database


class Previews:
    def __init__(self, db: Database) -> None:
        self.db = db

    def add(self, patient_id: int, config_hash: str, passed: bool, result: dict[str, Any],
            user_id: int | None) -> int:
        return int(self.db.write(lambda c: c.execute(
            "INSERT INTO previews (patient_id, config_hash, passed, result, created_by, "
            "created_at) VALUES (?, ?, ?, ?, ?, ?) RETURNING id",
            (patient_id, config_hash, int(passed), json_text.dump(result), user_id,
             time.time())).fetchone()[0]))

    def passing(self, patient_id: int, config_hash: str, *, clinic_id: int | None
                ) -> int | None:
        """The newest passing preview of this configuration for this patient (its id; of
        clinic ``clinic_id``'s patient only)."""
        row = self.db.read(lambda c: c.execute(
            "SELECT id FROM previews WHERE patient_id = ? AND config_hash = ? AND passed = 1 "
            "AND (CAST(? AS BIGINT) IS NULL OR patient_id IN "
            "(SELECT id FROM patients WHERE clinic_id = ?)) ORDER BY id DESC LIMIT 1",
            (patient_id, config_hash, clinic_id, clinic_id)).fetchone())
        return None if row is None else int(row[0])
