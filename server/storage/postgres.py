"""PostgreSQL as the console's database (psycopg 3, readers from psycopg_pool): the writer's
connection, the reader pool, the migrations in ``migrations/postgresql/`` with their
``schema_migrations`` table, and the connection the repositories' ``?`` SQL runs on.

Every connection is in autocommit mode and opens its transactions explicitly (as the SQLite
side does): a write is one ``BEGIN … COMMIT`` on the writer thread, a read one ``REPEATABLE
READ, READ ONLY`` transaction on a pooled connection, so a page and its count come from one
snapshot, as a SQLite read transaction gives.

Several consoles (stations) may share one server: migrations take an advisory lock, so
two consoles starting at once apply each migration once; each console's writes stay ordered
through its own writer thread.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, TypeVar

import psycopg
from psycopg.rows import RowMaker
from psycopg_pool import ConnectionPool

from server.storage.db import DatabaseTooNewError, IntegrityError, migrations, redacted_url
from server.storage.dialect import POSTGRESQL

logger = logging.getLogger(__name__)

T = TypeVar("T")

#: [s] how long opening a connection (the writer's, or the pool's first) may take.
CONNECT_TIMEOUT_S = 10
#: The advisory lock the migrations hold (any constant of this application: "exoc").
MIGRATION_LOCK = 0x65786F63
_BOOKKEEPING = ("CREATE TABLE IF NOT EXISTS schema_migrations (version INTEGER PRIMARY KEY, "
                "name TEXT NOT NULL, applied_at DOUBLE PRECISION NOT NULL)")
_BEGIN_READ = "BEGIN ISOLATION LEVEL REPEATABLE READ, READ ONLY"


class Row(tuple[Any, ...]):
    """A row read by position or by column name, as ``sqlite3.Row`` is."""

    _index: dict[str, int]

    def __new__(cls, values: Sequence[Any], index: dict[str, int]) -> Row:
        row = super().__new__(cls, values)
        row._index = index
        return row

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, str):
            return tuple.__getitem__(self, self._index[key])
        return tuple.__getitem__(self, key)

    def keys(self) -> list[str]:
        return list(self._index)


def named_rows(cursor: Any) -> RowMaker[Row]:
    """psycopg's row factory for :class:`Row`."""
    description = cursor.description or ()
    index = {column.name: i for i, column in enumerate(description)}

    def make(values: Sequence[Any]) -> Row:
        return Row(values, index)
    return make


class PostgresConnection:
    """A psycopg connection that runs the repositories' SQL (``?`` placeholders)."""

    __slots__ = ("raw",)

    def __init__(self, raw: psycopg.Connection[Row]) -> None:
        self.raw = raw

    def execute(self, sql: str, parameters: Sequence[Any] = (), /) -> psycopg.Cursor[Row]:
        # Binary results: a sample chunk's bytea comes as its bytes, not as hex text twice
        # its size that the client decodes.
        return self.raw.execute(POSTGRESQL.sql(sql), parameters, binary=True)

    def executemany(self, sql: str, seq_of_parameters: Iterable[Sequence[Any]], /) -> None:
        with self.raw.cursor() as cursor:
            cursor.executemany(POSTGRESQL.sql(sql), seq_of_parameters)


def connect(url: str) -> psycopg.Connection[Row]:
    """One autocommit connection to ``url`` whose rows read like ``sqlite3.Row``."""
    try:
        return psycopg.connect(url, autocommit=True, row_factory=named_rows,
                               connect_timeout=CONNECT_TIMEOUT_S)
    except psycopg.OperationalError as exc:
        raise ConnectionError(f"could not connect to the PostgreSQL database "
                              f"{redacted_url(url)}: {exc}".strip()) from exc


def postgres_migrations(migrations_dir: Path) -> list[tuple[int, Path]]:
    """The PostgreSQL migrations (``migrations_dir/postgresql``): the SQLite migrations'
    numbers and names, one for one, so both dialects share one numbering."""
    found = migrations(migrations_dir / "postgresql")
    sqlite_names = [path.name for _, path in migrations(migrations_dir)]
    names = [path.name for _, path in found]
    if names != sqlite_names:
        raise RuntimeError(f"the PostgreSQL migrations {names} are not the SQLite "
                           f"migrations {sqlite_names} one for one")
    return found


def _current_version(conn: psycopg.Connection[Row]) -> int:
    row = conn.execute("SELECT COALESCE(MAX(version), 0) FROM schema_migrations").fetchone()
    return int(row[0]) if row is not None else 0


def _refuse_newer(current: int, newest: int) -> None:
    if current > newest:
        raise DatabaseTooNewError(
            f"the database is at schema version {current}, newer than this console's "
            f"{newest}: it was written by a newer exoconsole; upgrade exoconsole (the "
            "database was not changed)")


def apply_postgres_migrations(conn: psycopg.Connection[Row], migrations_dir: Path) -> int:
    """Bring the schema up to date (each migration in one transaction with its row in
    ``schema_migrations``); returns the resulting version."""
    known = postgres_migrations(migrations_dir)
    newest = known[-1][0] if known else 0
    with conn.transaction():
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (MIGRATION_LOCK,))
        conn.execute(_BOOKKEEPING)
        current = _current_version(conn)
        _refuse_newer(current, newest)
    for number, path in known:
        if number <= current:
            continue
        with conn.transaction():
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (MIGRATION_LOCK,))
            current = _current_version(conn)  # another console may have gone first
            _refuse_newer(current, newest)
            if number <= current:
                continue
            logger.info("applying PostgreSQL migration %s", path.name)
            # The whole script in one execute: without parameters psycopg sends it as one
            # simple query, which takes several statements (and a function body's ';').
            conn.execute(path.read_text(encoding="utf-8").encode())
            conn.execute("INSERT INTO schema_migrations (version, name, applied_at) "
                         "VALUES (%s, %s, %s)", (number, path.name, time.time()))
            current = number
    return current


class _ReaderDroppedError(Exception):
    """A read's pooled connection was found dropped by the server."""

    def __init__(self, error: psycopg.OperationalError) -> None:
        super().__init__(str(error))
        self.error = error


class PostgresBackend:
    """A PostgreSQL database: the writer thread's connection and a pool of readers."""

    dialect = POSTGRESQL

    def __init__(self, url: str, migrations_dir: Path, pool_size: int) -> None:
        self.url = url
        self._writer = connect(url)
        self._pool: ConnectionPool[psycopg.Connection[Row]] = ConnectionPool(
            url, min_size=1, max_size=pool_size, open=False, name="exoconsole-readers",
            kwargs={"autocommit": True, "row_factory": named_rows,
                    "connect_timeout": CONNECT_TIMEOUT_S})
        try:
            self.version = apply_postgres_migrations(self._writer, migrations_dir)
            self._pool.open(wait=True, timeout=CONNECT_TIMEOUT_S)
        except BaseException:
            self._pool.close()
            self._writer.close()
            raise

    def write_transaction(self, fn: Callable[[PostgresConnection], T]) -> T:
        if self._writer.closed or self._writer.broken:
            # The server restarted or the network dropped: the write that found it so has
            # failed (its caller was told); the next one gets a new connection.
            logger.warning("the PostgreSQL writer's connection was lost: reconnecting")
            self._writer = connect(self.url)
        try:
            with self._writer.transaction():
                return fn(PostgresConnection(self._writer))
        except psycopg.IntegrityError as exc:
            raise IntegrityError(str(exc)) from exc

    def read(self, fn: Callable[[PostgresConnection], T]) -> T:
        try:
            return self._read_once(fn)
        except _ReaderDroppedError:
            # The server dropped pooled connections (it restarted): replace every idle one
            # it dropped, and run the read once more (a read changes nothing).
            logger.warning("the PostgreSQL server dropped a reader's connection: "
                           "reconnecting")
            self._pool.check()
        try:
            return self._read_once(fn)
        except _ReaderDroppedError as again:
            raise again.error from None

    def _read_once(self, fn: Callable[[PostgresConnection], T]) -> T:
        # BEGIN with its options in one statement: a read is three round trips, with COMMIT.
        with self._pool.connection() as conn:
            try:
                conn.execute(_BEGIN_READ)
                result = fn(PostgresConnection(conn))
            except psycopg.OperationalError as exc:
                if conn.broken:
                    raise _ReaderDroppedError(exc) from exc
                conn.execute("ROLLBACK")
                raise
            except BaseException:
                if not conn.broken:
                    conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")
            return result

    def integrity_check(self) -> str:
        """PostgreSQL checks its own pages (there is no integrity_check): ``ok`` when the
        server answers and the schema is at the version this console migrated it to."""
        version = self.read(lambda c: _current_version(c.raw))
        if version != self.version:
            return f"schema version {version}, expected {self.version}"
        return "ok"

    def close_writer(self) -> None:
        self._writer.close()

    def close_readers(self) -> None:
        self._pool.close()
