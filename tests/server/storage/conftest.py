"""The storage tests' databases: every test that takes ``database_url``, ``database`` or
``storage`` runs twice, on a SQLite file (pytest's ``tmp_path``) and on a fresh database of
a real PostgreSQL server the test session starts (tests/support/postgres.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from server.storage import Database, Storage
from tests.support.postgres import (  # noqa: F401 (the fixtures)
    PostgresServer,
    postgres_server,
    postgres_url,
)

BACKENDS = ("sqlite", "postgresql")


@pytest.fixture(params=BACKENDS)
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty database of each backend, as the URL the console is given."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'db.sqlite3'}"
        return
    server: PostgresServer = request.getfixturevalue("postgres_server")
    with server.fresh_database() as url:
        yield url


@pytest.fixture
def database(database_url: str) -> Iterator[Database]:
    """The database at ``database_url``, migrated, closed after the test."""
    db = Database(database_url)
    try:
        yield db
    finally:
        db.close()


@pytest.fixture
def storage(database: Database) -> Storage:
    return Storage.over(database)
