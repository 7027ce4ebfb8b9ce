"""The console's database: migrations, one writer thread, readers. A SQLite file (the
embedded default) or, given a ``postgresql://`` URL, a PostgreSQL server (a clinic's shared
store, :mod:`server.storage.postgres`); the repositories run the same SQL on both
(:mod:`server.storage.dialect`).

Why one writer thread: SQLite allows one writer at a time; funnelling every write through
one connection on one thread makes writes strictly ordered (a session's sample chunks land
in order) and keeps ``database is locked`` out of request handlers. Readers use their own
connections (WAL lets them read while the writer writes). On PostgreSQL each console (each
station) keeps its one writer thread, so its own writes stay ordered, while several stations
write to the server at once; readers come from a connection pool.

Migrations are ``migrations/NNNN_name.sql`` files applied in order at start, each in one
transaction together with ``PRAGMA user_version = NNNN``, so a failed migration leaves the
database at the previous version. PostgreSQL's are ``migrations/postgresql/NNNN_name.sql``,
the same numbers and names, each applied in one transaction with its row in
``schema_migrations``. A database whose version is newer than the newest migration this
code knows is refused (:class:`DatabaseTooNewError`): an older console must not write a
schema it does not understand.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import re
import sqlite3
import threading
from collections.abc import Callable
from concurrent.futures import Future
from pathlib import Path
from typing import Any, Protocol, TypeVar
from urllib.parse import urlsplit, urlunsplit

from server.assets import migrations_dir
from server.storage.dialect import SQLITE, Connection, Dialect

logger = logging.getLogger(__name__)

T = TypeVar("T")

#: The migrations: the checkout's ``migrations/``, or the installed package's copy.
MIGRATIONS_DIR = migrations_dir()
_MIGRATION_NAME = re.compile(r"^(\d{4})_[a-z0-9_]+\.sql$")
#: [s] how long a connection waits for a lock before failing (readers during a checkpoint).
BUSY_TIMEOUT_MS = 5000


#: How a database URL names a SQLite file (what follows is the path: ``sqlite:///rel/x``
#: is relative, ``sqlite:////abs/x`` absolute) and a PostgreSQL server.
SQLITE_URL_PREFIX = "sqlite:///"
POSTGRESQL_URL_PREFIXES = ("postgresql://", "postgres://")
#: Readers a PostgreSQL console keeps at most (its request threads share them).
DEFAULT_POOL_SIZE = 10


class DatabaseTooNewError(RuntimeError):
    """The database was written by a newer console than this one."""


class IntegrityError(sqlite3.IntegrityError):
    """A write broke a constraint (a unique name taken, a missing row referenced), on either
    database. A subclass of sqlite3's, so code that catches that catches PostgreSQL's too."""


def database_location(location: Path | str) -> Path | str:
    """A SQLite file's path, or a PostgreSQL URL as given (``location``: a path, a
    ``sqlite:///PATH`` or a ``postgresql://`` URL)."""
    if isinstance(location, Path):
        return location
    if location.startswith(POSTGRESQL_URL_PREFIXES):
        return location
    if location.startswith(SQLITE_URL_PREFIX):
        path = location[len(SQLITE_URL_PREFIX):]
        if not path:
            raise ValueError("database URL sqlite:/// names no file: sqlite:///PATH")
        return Path(path)
    if "://" in location:
        raise ValueError(f"database URL {redacted_url(location)!r} is neither "
                         "sqlite:///PATH nor postgresql://[user[:password]@]host[:port]/name")
    return Path(location)


def redacted_url(url: str) -> str:
    """``url`` with its password (if any) replaced by ``***``, for logs and errors."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    netloc = parts.netloc.rsplit("@", 1)[1]
    user = parts.username or ""
    return urlunsplit(parts._replace(netloc=f"{user}:***@{netloc}"))


def migrations(directory: Path = MIGRATIONS_DIR) -> list[tuple[int, Path]]:
    found = []
    for path in sorted(directory.glob("*.sql")):
        m = _MIGRATION_NAME.match(path.name)
        if m is None:
            raise RuntimeError(f"migration file {path.name!r} is not named NNNN_name.sql")
        found.append((int(m.group(1)), path))
    numbers = [n for n, _ in found]
    if numbers != list(range(1, len(numbers) + 1)):
        raise RuntimeError(f"migrations must be numbered 0001, 0002, … without gaps: {numbers}")
    return found


def _connect(path: Path) -> sqlite3.Connection:
    # isolation_level=None: we issue BEGIN/COMMIT ourselves (explicit transactions).
    conn = sqlite3.connect(path, isolation_level=None, check_same_thread=False,
                           timeout=BUSY_TIMEOUT_MS / 1000)
    conn.row_factory = sqlite3.Row
    conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
    conn.execute("PRAGMA foreign_keys = ON")
    conn.execute("PRAGMA synchronous = FULL")
    return conn


def apply_migrations(conn: sqlite3.Connection, directory: Path = MIGRATIONS_DIR) -> int:
    """Bring the schema up to date; returns the resulting version."""
    known = migrations(directory)
    newest = known[-1][0] if known else 0
    current = int(conn.execute("PRAGMA user_version").fetchone()[0])
    if current > newest:
        raise DatabaseTooNewError(
            f"the database is at schema version {current}, newer than this console's "
            f"{newest}: it was written by a newer exoconsole; upgrade exoconsole (the "
            "database was not changed)")
    for number, path in known:
        if number <= current:
            continue
        script = path.read_text(encoding="utf-8")
        logger.info("applying migration %s", path.name)
        # executescript would COMMIT first; run the statements inside one transaction.
        conn.execute("BEGIN IMMEDIATE")
        try:
            for statement in _statements(script):
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {number}")
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
    return max(current, newest)


def _statements(script: str) -> list[str]:
    """Split a migration into statements (sqlite3.complete_statement finds the ends)."""
    out, buf = [], ""
    for line in script.splitlines(keepends=True):
        if not buf and line.strip().startswith("--"):
            continue
        buf += line
        if sqlite3.complete_statement(buf):
            if buf.strip():
                out.append(buf.strip())
            buf = ""
    if buf.strip():
        raise RuntimeError(f"incomplete statement at the end of a migration: {buf[:60]!r}")
    return out


def _private_file(path: Path) -> None:
    """The database holds health data: its folder is the owner's alone (0700) and the file,
    with SQLite's ``-wal`` and ``-shm`` beside it, 0600. SQLite gives those two the main
    file's mode, so the main file is made 0600 before SQLite opens it; a database made
    looser by an earlier console is tightened."""
    folder = path.parent
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    if folder.stat().st_mode & 0o077:
        os.chmod(folder, 0o700)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    os.close(fd)
    for file in (path, path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")):
        if file.exists() and file.stat().st_mode & 0o077:
            os.chmod(file, 0o600)


class _Backend(Protocol):
    """One database's connections: the writer's transactions and the readers'."""

    dialect: Dialect
    version: int

    def write_transaction(self, fn: Callable[[Any], T]) -> T: ...

    def read(self, fn: Callable[[Any], T]) -> T: ...

    def integrity_check(self) -> str: ...

    def close_writer(self) -> None: ...

    def close_readers(self) -> None: ...


class _SqliteBackend:
    """A SQLite file in WAL mode: the writer's connection and one reader per thread."""

    dialect = SQLITE

    def __init__(self, path: Path, migrations_dir: Path) -> None:
        self.path = path
        _private_file(path)
        conn = _connect(path)
        try:
            mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                raise RuntimeError(f"could not put {path} in WAL mode (got {mode})")
            self.version = apply_migrations(conn, migrations_dir)
        except BaseException:
            conn.close()
            raise
        self._writer_conn = conn
        self._local = threading.local()
        self._readers: list[sqlite3.Connection] = []
        self._readers_lock = threading.Lock()

    def write_transaction(self, fn: Callable[[sqlite3.Connection], T]) -> T:
        conn = self._writer_conn
        conn.execute("BEGIN IMMEDIATE")
        try:
            result = fn(conn)
            conn.execute("COMMIT")
        except BaseException as exc:
            conn.execute("ROLLBACK")
            if isinstance(exc, sqlite3.IntegrityError) and not isinstance(exc, IntegrityError):
                raise IntegrityError(str(exc)) from exc
            raise
        return result

    def reader(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = _connect(self.path)
            conn.execute("PRAGMA query_only = ON")
            self._local.conn = conn
            with self._readers_lock:
                self._readers.append(conn)
        return conn

    def read(self, fn: Callable[[sqlite3.Connection], T]) -> T:
        conn = self.reader()
        conn.execute("BEGIN")
        try:
            return fn(conn)
        finally:
            conn.execute("COMMIT")

    def integrity_check(self) -> str:
        return str(self.read(lambda c: c.execute("PRAGMA integrity_check").fetchone()[0]))

    def close_writer(self) -> None:
        self._writer_conn.close()

    def close_readers(self) -> None:
        with self._readers_lock:
            for conn in self._readers:
                # A connection made on a thread that has gone may refuse; it closes anyway.
                with contextlib.suppress(sqlite3.ProgrammingError):
                    conn.close()
            self._readers.clear()


class Database:
    """The console's database with one writer thread and readers: a SQLite file (a path,
    or ``sqlite:///PATH``) or a PostgreSQL server (``postgresql://…``)."""

    def __init__(self, location: Path | str, migrations_dir: Path = MIGRATIONS_DIR, *,
                 pool_size: int = DEFAULT_POOL_SIZE) -> None:
        target = database_location(location)
        self._backend: _Backend
        if isinstance(target, Path):
            self.path: Path | None = target
            self.url = SQLITE_URL_PREFIX + str(target)
            self._backend = _SqliteBackend(target, migrations_dir)
        else:
            from server.storage.postgres import PostgresBackend

            self.path = None
            self.url = target
            self._backend = PostgresBackend(target, migrations_dir, pool_size)
        self.dialect: Dialect = self._backend.dialect
        self.version = self._backend.version
        self._queue: queue.Queue[tuple[Callable[[Any], Any], Future[Any]] | None]
        self._queue = queue.Queue()
        self._thread = threading.Thread(target=self._write_loop, name="db-writer", daemon=True)
        self._thread.start()
        self._closed = False

    def describe(self) -> str:
        """Where the data is, for logs (a PostgreSQL URL without its password)."""
        return str(self.path) if self.path is not None else redacted_url(self.url)

    # -- writes -----------------------------------------------------------------------------
    def _write_loop(self) -> None:
        backend = self._backend
        while True:
            item = self._queue.get()
            if item is None:
                break
            fn, fut = item
            if not fut.set_running_or_notify_cancel():
                continue
            try:
                result = backend.write_transaction(fn)
            except BaseException as exc:
                fut.set_exception(exc)
            else:
                fut.set_result(result)
        backend.close_writer()

    def submit(self, fn: Callable[[Connection], T]) -> Future[T]:
        """Run ``fn(conn)`` in one transaction on the writer thread (does not wait)."""
        if self._closed:
            raise RuntimeError("the database is closed")
        fut: Future[T] = Future()
        self._queue.put((fn, fut))
        return fut

    def write(self, fn: Callable[[Connection], T], timeout: float | None = 30.0) -> T:
        """Run ``fn(conn)`` in one transaction on the writer thread and wait for it (at most
        ``timeout`` seconds; None: as long as it takes)."""
        return self.submit(fn).result(timeout)

    # -- reads ------------------------------------------------------------------------------
    def reader(self) -> sqlite3.Connection:
        """This thread's SQLite reader connection (SQLite only: PostgreSQL's readers are a
        pool, reached through :meth:`read`)."""
        if not isinstance(self._backend, _SqliteBackend):
            raise RuntimeError("a PostgreSQL database has no per-thread reader: use read()")
        return self._backend.reader()

    def read(self, fn: Callable[[Connection], T]) -> T:
        """Run ``fn(conn)`` on a reader connection, in one read transaction (one snapshot)."""
        return self._backend.read(fn)

    def integrity_check(self) -> str:
        """``ok``, or what is wrong (SQLite's ``PRAGMA integrity_check``; PostgreSQL, which
        checks its pages itself, answers whether the schema is at this console's version)."""
        return self._backend.integrity_check()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._queue.put(None)
        self._thread.join(30.0)
        self._backend.close_readers()
