"""``EXO_DATABASE_URL`` picks the console's database: ``postgresql://`` a PostgreSQL server
(the app's setup, sign-in and patients then live there, and no SQLite file is made),
``sqlite:///PATH`` a SQLite file there; unset, the SQLite file in ``EXO_DATA_DIR``. A URL of
any other kind is refused naming the setting, its password never shown."""

from __future__ import annotations

from pathlib import Path

import psycopg
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from server.app.core.settings import Settings
from server.storage.db import database_location, redacted_url
from tests.support.server import CHEAP_ARGON2, PATIENT, do_setup, login


def test_the_url_names_the_database_and_the_default_stays_the_sqlite_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EXO_DATA_DIR", str(tmp_path / "data"))
    assert Settings().database == tmp_path / "data" / "exoconsole.sqlite3"
    monkeypatch.setenv("EXO_DATABASE_URL", f"sqlite:///{tmp_path / 'other.sqlite3'}")
    assert Settings().database == tmp_path / "other.sqlite3"
    monkeypatch.setenv("EXO_DATABASE_URL", "sqlite:///relative/x.sqlite3")
    assert Settings().database == Path("relative/x.sqlite3")
    url = "postgresql://exo:pw@db.example:5433/clinic"
    monkeypatch.setenv("EXO_DATABASE_URL", url)
    assert Settings().database == url


@pytest.mark.parametrize("url", ["mysql://u:s3cr3t@h/x", "sqlite:///", "sqlite://x"])
def test_another_kind_of_url_is_refused_naming_the_setting(
        url: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EXO_DATABASE_URL", url)
    with pytest.raises(ValidationError) as refused:
        Settings()
    text = str(refused.value)
    assert "database_url" in text and "sqlite:///PATH" in text and "s3cr3t" not in text


def test_a_password_is_redacted() -> None:
    assert redacted_url("postgresql://exo:s3cr3t@db:5432/c?sslmode=require") == (
        "postgresql://exo:***@db:5432/c?sslmode=require")
    assert redacted_url("postgresql://exo@/c?host=/tmp") == "postgresql://exo@/c?host=/tmp"
    assert database_location(Path("x")) == Path("x")


def test_the_console_runs_on_postgresql(tmp_path: Path, postgres_url: str,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    from server.app.main import create_app

    monkeypatch.setenv("EXO_DATABASE_URL", postgres_url)
    app = create_app(Settings(data_dir=tmp_path / "data", **CHEAP_ARGON2))
    with TestClient(app) as client:
        health = client.get("/api/v1/health").json()
        do_setup(client, app)
        headers = login(client, "admin")
        created = client.post("/api/v1/patients", json=PATIENT, headers=headers)
        assert created.status_code == 201, created.text
        listed = client.get("/api/v1/patients").json()
        taken = client.post("/api/v1/patients", json=PATIENT, headers=headers)
        clinic = client.post("/api/v1/clinics", json={"name": "South"}, headers=headers)
        # No check before the insert: PostgreSQL's unique violation is the route's 409.
        twice = client.post("/api/v1/clinics", json={"name": "South"}, headers=headers)
    assert health["schema_version"] == 6
    assert [p["code"] for p in listed["items"]] == [PATIENT["code"]]
    assert taken.status_code == 422 and "already used" in taken.text
    assert clinic.status_code == 201, clinic.text
    assert twice.status_code == 409 and "exists" in twice.text
    with psycopg.connect(postgres_url) as conn:  # the rows are in PostgreSQL itself
        assert conn.execute("SELECT code FROM patients").fetchall() == [(PATIENT["code"],)]
        users = conn.execute("SELECT username, system FROM users").fetchall()
        assert users == [("admin", 1)]
        audited = conn.execute("SELECT COUNT(*) FROM audit WHERE clinic_id IS NOT NULL")
        assert audited.fetchone()[0] >= 1
    assert not (tmp_path / "data" / "exoconsole.sqlite3").exists()
