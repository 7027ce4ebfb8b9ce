"""What differs between the two databases the console stores in — SQLite (the embedded
default) and PostgreSQL (a clinic's shared store) — kept in one small object, so the
repositories keep one SQL text per query.

The repositories write portable SQL with ``?`` placeholders; :meth:`Dialect.sql` turns it
into psycopg's ``%s`` style for PostgreSQL. What is not portable stays out of their SQL:
an inserted row's id comes back through ``RETURNING id`` (SQLite has it since 3.35), a
nullable parameter tested with ``IS NULL`` is cast (``CAST(? AS BIGINT) IS NULL``: PostgreSQL
cannot tell the type of a bare NULL parameter), flags are INTEGER 0/1 in both schemas and
``CASE WHEN ?`` takes a Python bool. The schema and its bookkeeping differ and live here and
in the migrations: ``PRAGMA user_version`` and ``sqlite_master`` against a
``schema_migrations`` table and ``information_schema``; BLOB against BYTEA; REAL (8 bytes in
SQLite) against DOUBLE PRECISION.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol


class Cursor(Protocol):
    """What the repositories use of a cursor (``sqlite3.Cursor`` and psycopg's alike)."""

    def fetchone(self) -> Any: ...

    def fetchall(self) -> list[Any]: ...

    @property
    def rowcount(self) -> int: ...


class Connection(Protocol):
    """What the repositories use of a connection: ``execute`` with ``?`` placeholders (a
    ``sqlite3.Connection``, or :class:`server.storage.postgres.PostgresConnection`)."""

    def execute(self, sql: str, parameters: Sequence[Any] = ..., /) -> Any: ...

    def executemany(self, sql: str, seq_of_parameters: Iterable[Sequence[Any]], /) -> Any: ...


@dataclass(frozen=True, slots=True)
class Dialect:
    name: str  # "sqlite" or "postgresql"
    #: The column type of binary data (the sample chunks).
    blob_type: str
    #: The names of the console's tables (not the bookkeeping's), one per row.
    tables_query: str
    #: The columns of one table, in order (one ``?``: the table's name), one per row.
    columns_query: str
    #: After rows were inserted with their ids given, what moves a table's id generator past
    #: them (``{table}``: its name); None: the database does it itself.
    id_generator_reset: str | None = None
    #: The driver's parameter marker (the repositories write ``?``).
    placeholder: str = "?"

    def sql(self, text: str) -> str:
        """``text`` (``?`` placeholders) in this dialect's parameter style."""
        return text if self.placeholder == "?" else _format_style(text)


@functools.lru_cache(maxsize=1024)
def _format_style(text: str) -> str:
    """``?`` → ``%s``, a literal ``%`` doubled (the repositories' SQL has no ``?`` inside a
    string literal; each query is one fixed text, so the cache holds them all)."""
    return text.replace("%", "%%").replace("?", "%s")


SQLITE = Dialect(
    name="sqlite", blob_type="BLOB",
    tables_query=("SELECT name FROM sqlite_master WHERE type = 'table' "
                  "AND name NOT LIKE 'sqlite_%' ORDER BY name"),
    columns_query="SELECT name FROM pragma_table_info(?) ORDER BY cid")

POSTGRESQL = Dialect(
    name="postgresql", blob_type="BYTEA",
    tables_query=("SELECT table_name FROM information_schema.tables WHERE table_schema = "
                  "current_schema() AND table_type = 'BASE TABLE' AND table_name <> "
                  "'schema_migrations' ORDER BY table_name"),
    columns_query=("SELECT column_name FROM information_schema.columns WHERE table_schema = "
                   "current_schema() AND table_name = ? ORDER BY ordinal_position"),
    id_generator_reset=("SELECT setval(pg_get_serial_sequence('{table}', 'id'), "
                        "COALESCE(MAX(id), 0) + 1, false) FROM {table}"),
    placeholder="%s")
