"""Every row of one console database copied into another, for ``exoconsole migrate-db``
(a SQLite file into a clinic's PostgreSQL server, or back).

The copy is one transaction on the target, read from one snapshot of the source, and it is
checked inside that transaction before it commits: each table's row count, and a SHA-256 over
every sample chunk (its key, codec and bytes) in key order, read back from the target. So a
copy that fails or does not match leaves the target as empty as it was. A target that holds
any row is refused: a copy merges nothing (ids are copied as they are).

A session the source's console left unfinished (it crashed, or was stopped while a session
ran, and never started again to close it) is ``interrupted`` in the target, in the same
transaction, after the check: on a shared database its station might never be started
again, and nothing else would end it. The source is left as it is.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from server.storage.db import Database
from server.storage.dialect import Connection, Dialect
from server.storage.sessions import interrupt_unfinished

#: The console's tables, each after the tables its rows reference.
COPY_ORDER = ("clinics", "users", "api_tokens", "web_sessions", "patients",
              "patient_versions", "previews", "sessions", "sample_chunks", "events", "audit",
              "custom_routines")
#: Each table's key (a stable order for reading in batches); the others' is ``id``.
_KEYS = {"web_sessions": "token_hash", "patient_versions": "patient_id, version",
         "sample_chunks": "session_id, leg, seq"}
#: Rows read and written at a time (a sample chunk is ~100 kB: a batch stays a few MB).
BATCH_ROWS = 100


class TargetNotEmptyError(RuntimeError):
    """The target database already holds rows."""


class CopyError(RuntimeError):
    """The copy failed (nothing was written to the target)."""


class CopyMismatchError(CopyError):
    """What the target holds after the copy is not what the source holds."""


@dataclass(frozen=True, slots=True)
class Contents:
    """What a database holds, as the copy checks it."""

    rows: dict[str, int]  # table → row count
    chunk_sha256: str  # over every sample chunk's key, codec and bytes, in key order
    chunk_bytes: int  # the chunks' bytes in all


@dataclass(frozen=True, slots=True)
class Copied:
    """What the copy wrote: the contents (checked equal to the source's), and the
    sessions it marked interrupted after the check."""

    contents: Contents
    interrupted: list[int]


def _rows(c: Connection, table: str, columns: Sequence[str]) -> Iterator[Sequence[Any]]:
    """The table's rows in key order, a batch at a time (within the caller's snapshot)."""
    sql = (f"SELECT {', '.join(columns)} FROM {table} ORDER BY {_KEYS.get(table, 'id')} "
           "LIMIT ? OFFSET ?")
    offset = 0
    while True:
        batch = c.execute(sql, (BATCH_ROWS, offset)).fetchall()
        yield from batch
        if len(batch) < BATCH_ROWS:
            return
        offset += len(batch)


def _columns(c: Connection, dialect: Dialect, table: str) -> list[str]:
    return [str(r[0]) for r in c.execute(dialect.columns_query, (table,)).fetchall()]


def _tables(c: Connection, dialect: Dialect) -> set[str]:
    return {str(r[0]) for r in c.execute(dialect.tables_query).fetchall()}


def contents(c: Connection, dialect: Dialect) -> Contents:
    """Row counts and the sample chunks' checksum of the database ``c`` reads."""
    rows = {t: int(c.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]) for t in COPY_ORDER}
    digest, size = hashlib.sha256(), 0
    for session_id, leg, seq, codec, data in _rows(
            c, "sample_chunks", ("session_id", "leg", "seq", "codec", "data")):
        blob = bytes(data)
        size += len(blob)
        digest.update(f"{session_id}\0{leg}\0{seq}\0{codec}\0{len(blob)}\0".encode())
        digest.update(blob)
    return Contents(rows, digest.hexdigest(), size)


def _check_schema(c: Connection, dialect: Dialect, what: str) -> None:
    tables = _tables(c, dialect)
    if tables != set(COPY_ORDER):
        raise RuntimeError(f"the {what} database's tables {sorted(tables)} are not the ones "
                           f"this console copies {sorted(COPY_ORDER)}")


def _copy_table(r: Connection, w: Connection, table: str, columns: list[str]) -> None:
    insert = (f"INSERT INTO {table} ({', '.join(columns)}) VALUES "
              f"({', '.join('?' for _ in columns)})")
    batch: list[Sequence[Any]] = []
    for row in _rows(r, table, columns):
        batch.append(tuple(row))
        if len(batch) == BATCH_ROWS:
            w.executemany(insert, batch)
            batch = []
    if batch:
        w.executemany(insert, batch)


def copy_database(source: Database, target: Database) -> Copied:
    """Copy every row of ``source`` into the empty ``target`` (both migrated to the same
    version); returns what both now hold, and the unfinished sessions it then marked
    interrupted. Raises :class:`TargetNotEmptyError` or :class:`CopyError` (the target
    unchanged)."""
    if source.version != target.version:
        raise RuntimeError(f"the source is at schema version {source.version} and the target "
                           f"at {target.version}")

    def copy(w: Connection) -> Copied:
        _check_schema(w, target.dialect, "target")
        filled = [t for t in COPY_ORDER
                  if w.execute(f"SELECT 1 FROM {t} LIMIT 1").fetchone() is not None]
        if filled:
            raise TargetNotEmptyError(
                f"the target database {target.describe()} is not empty (rows in "
                f"{', '.join(filled)}): migrate-db copies into an empty database only")

        def read(r: Connection) -> Contents:
            _check_schema(r, source.dialect, "source")
            for table in COPY_ORDER:
                columns = _columns(r, source.dialect, table)
                if set(columns) != set(_columns(w, target.dialect, table)):
                    raise RuntimeError(f"table {table}: the source's and the target's "
                                       "columns differ")
                try:
                    _copy_table(r, w, table, columns)
                except Exception as exc:  # the target's transaction rolls back
                    raise CopyError(f"copying table {table} failed: {exc} (nothing was "
                                    "written to the target)") from exc
            return contents(r, source.dialect)
        expected = source.read(read)
        if target.dialect.id_generator_reset is not None:
            for table in COPY_ORDER:
                if "id" in _columns(w, target.dialect, table):
                    w.execute(target.dialect.id_generator_reset.format(table=table))
        copied = contents(w, target.dialect)
        if copied != expected:
            raise CopyMismatchError(f"the copy does not match its source (source {expected}, "
                                    f"target {copied}): nothing was written")
        interrupted = interrupt_unfinished(
            w, "unfinished when its console's database was moved (migrate-db)",
            station=None, stationless=True, every_station=True)
        return Copied(copied, interrupted)
    return target.write(copy, timeout=None)
