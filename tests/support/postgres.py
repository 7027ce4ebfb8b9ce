"""A real PostgreSQL server for the tests: one cluster per test session
(:mod:`server.bench.postgres_cluster`: ``initdb`` and ``pg_ctl`` in a temporary folder,
listening only on a unix socket there). Each test gets a database of its own, ``CREATE
DATABASE ... TEMPLATE`` from an empty UTF-8 template with the C collation, dropped after the
test.

Without the server's binaries the tests that need it FAIL (never skip) with the command that
installs them.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager
from pathlib import Path

import pytest

from server.bench import postgres_cluster
from server.bench.postgres_cluster import (
    DEBIAN_ROOT,
    INSTALL_COMMAND,
    SUPERUSER,
    TEMPLATE,
    PostgresNotFoundError,
    PostgresServer,
)

__all__ = ["INSTALL_COMMAND", "SUPERUSER", "TEMPLATE", "PostgresServer",
           "find_server_binaries", "postgres_server", "postgres_url", "running_postgres"]


def find_server_binaries(path: str | None = None, debian_root: Path = DEBIAN_ROOT) -> Path:
    """:func:`server.bench.postgres_cluster.find_server_binaries`, a test failure (with the
    install command) when there are none."""
    try:
        return postgres_cluster.find_server_binaries(path, debian_root)
    except PostgresNotFoundError as exc:
        pytest.fail(f"the PostgreSQL tests need a real server: {exc}", pytrace=False)


def running_postgres() -> AbstractContextManager[PostgresServer]:
    """A cluster in a new temporary folder, stopped and removed afterwards."""
    find_server_binaries()  # a test failure naming the install command, before anything
    return postgres_cluster.running_postgres()


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[PostgresServer]:
    """The test session's PostgreSQL cluster (started on first use)."""
    with running_postgres() as server:
        yield server


@pytest.fixture
def postgres_url(postgres_server: PostgresServer) -> Iterator[str]:
    """A fresh, empty database of the session's cluster, as a ``postgresql://`` URL."""
    with postgres_server.fresh_database() as url:
        yield url
