"""The two dialects' migrations (``migrations/`` for SQLite, ``migrations/postgresql/`` for
PostgreSQL): one numbering, the same tables and columns, each migration applied whole or not
at all, and a database newer than this console refused on both."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from server.storage import Database, DatabaseTooNewError
from server.storage.db import MIGRATIONS_DIR, migrations
from server.storage.dialect import Connection


def _schema(db: Database) -> dict[str, list[str]]:
    def read(c: Connection) -> dict[str, list[str]]:
        tables = [str(r[0]) for r in c.execute(db.dialect.tables_query).fetchall()]
        return {t: [str(r[0]) for r in c.execute(db.dialect.columns_query, (t,)).fetchall()]
                for t in tables}
    return db.read(read)


def test_the_postgresql_migrations_are_the_sqlite_ones_one_for_one() -> None:
    sqlite_names = [p.name for _, p in migrations(MIGRATIONS_DIR)]
    postgres_names = [p.name for _, p in migrations(MIGRATIONS_DIR / "postgresql")]
    assert postgres_names == sqlite_names and len(sqlite_names) >= 5


def test_both_schemas_have_the_same_tables_and_columns_in_order(tmp_path: Path,
                                                                postgres_url: str) -> None:
    sqlite, postgres = Database(tmp_path / "db.sqlite3"), Database(postgres_url)
    try:
        assert sqlite.version == postgres.version
        sqlite_schema = _schema(sqlite)
        assert len(sqlite_schema) == 12 and "data" in sqlite_schema["sample_chunks"]
        assert _schema(postgres) == sqlite_schema
    finally:
        sqlite.close()
        postgres.close()


def _migrations_with(tmp_path: Path, extra_sqlite: str, extra_postgres: str) -> Path:
    """The shipped migrations and one more (in each dialect's folder)."""
    folder = tmp_path / "migrations"
    shutil.copytree(MIGRATIONS_DIR, folder)
    name = f"{migrations()[-1][0] + 1:04d}_extra.sql"
    (folder / name).write_text(extra_sqlite, encoding="utf-8")
    (folder / "postgresql" / name).write_text(extra_postgres, encoding="utf-8")
    return folder


def test_a_failing_migration_leaves_the_previous_version(database_url: str,
                                                         tmp_path: Path) -> None:
    Database(database_url).close()  # at the shipped version
    broken = "CREATE TABLE extra (id INTEGER PRIMARY KEY);\nINSERT INTO no_such_table VALUES (1);\n"
    with pytest.raises(Exception, match="no_such_table"):
        Database(database_url, _migrations_with(tmp_path, broken, broken))
    db = Database(database_url)
    try:
        assert db.version == migrations()[-1][0]
        assert "extra" not in _schema(db)  # the first statement went with the second
    finally:
        db.close()


def test_a_migration_applies_once_and_a_newer_database_is_refused(database_url: str,
                                                                  tmp_path: Path) -> None:
    extra = "CREATE TABLE extra (id INTEGER PRIMARY KEY);\n"
    newer = _migrations_with(tmp_path, extra, extra)
    first = Database(database_url, newer)
    first.close()
    again = Database(database_url, newer)  # nothing left to apply: no second CREATE TABLE
    try:
        assert first.version == again.version == migrations()[-1][0] + 1
        assert "extra" in _schema(again)
    finally:
        again.close()
    with pytest.raises(DatabaseTooNewError, match="newer than this console"):
        Database(database_url)


def test_postgresql_migrations_that_do_not_match_sqlite_are_refused(postgres_url: str,
                                                                    tmp_path: Path) -> None:
    folder = tmp_path / "migrations"
    shutil.copytree(MIGRATIONS_DIR, folder)
    (folder / "postgresql" / "0005_session_loop_health.sql").rename(
        folder / "postgresql" / "0005_loop_health.sql")
    with pytest.raises(RuntimeError, match="one for one"):
        Database(postgres_url, folder)


def test_the_test_server_is_found_in_debians_folder_or_fails_with_the_install_command(
        tmp_path: Path) -> None:
    from tests.support.postgres import INSTALL_COMMAND, find_server_binaries

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(pytest.fail.Exception, match=INSTALL_COMMAND):
        find_server_binaries(path=str(empty), debian_root=empty)
    for version in ("9.6", "15", "13"):
        folder = tmp_path / "lib" / version / "bin"
        folder.mkdir(parents=True)
        for name in ("initdb", "pg_ctl"):
            (folder / name).touch(mode=0o755)
    assert find_server_binaries(path=str(empty), debian_root=tmp_path / "lib") == (
        tmp_path / "lib" / "15" / "bin")
