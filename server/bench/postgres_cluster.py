"""A real PostgreSQL server of its own, for the tests and the benchmarks: a cluster made with
``initdb`` in a temporary folder and started with ``pg_ctl`` on a unix socket in that folder
(no TCP port: nothing else on the machine can reach it, and no port can clash with another
run). Databases are ``CREATE DATABASE ... TEMPLATE`` copies of an empty UTF-8 template with
the C collation.

The binaries are looked up on ``PATH`` first, then where Debian's ``postgresql`` package puts
them (``/usr/lib/postgresql/<version>/bin``, newest version first); with neither,
:class:`PostgresNotFoundError` names the command that installs them.

``initdb`` refuses to run as root, and CI runs as root on a fresh machine: as root, the
cluster's folder is given to an unprivileged account (``postgres`` where the package made it,
else ``nobody``) and ``initdb`` / ``pg_ctl`` run as that account through ``runuser``. The
caller (root) still reaches the socket.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import os
import pwd
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import quote

logger = logging.getLogger(__name__)

INSTALL_COMMAND = "sudo apt-get install -y postgresql"
#: The cluster's superuser (trust authentication on the socket only).
SUPERUSER = "exoconsole"
#: The template every test database is copied from: empty, UTF-8, C collation.
TEMPLATE = "exo_template"
#: Accounts a root test run hands the cluster to, first found wins.
UNPRIVILEGED_ACCOUNTS = ("postgres", "nobody")
#: Where Debian's postgresql packages put the server's binaries (one folder per version).
DEBIAN_ROOT = Path("/usr/lib/postgresql")
#: [s] how long pg_ctl waits for the server to start or stop.
PG_CTL_WAIT_S = 60


class PostgresNotFoundError(RuntimeError):
    """No PostgreSQL server binaries on this machine (the message says how to install them)."""


def find_server_binaries(path: str | None = None,
                         debian_root: Path = DEBIAN_ROOT) -> Path:
    """The folder holding ``initdb`` and ``pg_ctl`` (which must sit together): on ``path``
    (default ``PATH``), else Debian's newest ``debian_root/<version>/bin``."""
    on_path = shutil.which("initdb", path=path)
    if on_path is not None and shutil.which("pg_ctl", path=path) is not None:
        return Path(os.path.realpath(on_path)).parent
    debian = sorted(debian_root.glob("*/bin/initdb"),
                    key=lambda p: _version_key(p.parent.parent.name), reverse=True)
    for initdb in debian:
        if (initdb.parent / "pg_ctl").exists():
            return initdb.parent
    raise PostgresNotFoundError(
        "a real PostgreSQL server is needed, but initdb and pg_ctl were found neither on "
        f"PATH nor in {debian_root}/<version>/bin: install it with  {INSTALL_COMMAND}")


def _version_key(name: str) -> tuple[int, ...]:
    return tuple(int(part) for part in name.split(".") if part.isdigit())


def _unprivileged_account() -> str | None:
    """The account to run the server as: None when this process is not root."""
    if os.geteuid() != 0:
        return None
    for name in UNPRIVILEGED_ACCOUNTS:
        with contextlib.suppress(KeyError):
            pwd.getpwnam(name)
            return name
    raise RuntimeError("running as root, and none of the accounts "
                       f"{UNPRIVILEGED_ACCOUNTS} exists to run PostgreSQL as (initdb refuses "
                       "root)")


class PostgresServer:
    """A running cluster; :meth:`fresh_database` hands out a new database per test."""

    def __init__(self, root: Path, binaries: Path, account: str | None) -> None:
        self.root = root
        self.binaries = binaries
        self.account = account
        self.data = root / "data"
        self.socket_dir = root
        self._names = itertools.count(1)

    # -- the server's life ----------------------------------------------------------------
    def _run(self, *argv: str) -> None:
        command = [str(self.binaries / argv[0]), *argv[1:]]
        if self.account is not None:
            command = ["runuser", "-u", self.account, "--", *command]
        done = subprocess.run(command, capture_output=True, text=True, cwd=self.root,
                              check=False)
        if done.returncode != 0:
            log = self.root / "server.log"
            tail = log.read_text(errors="replace")[-2000:] if log.exists() else ""
            raise RuntimeError(f"{' '.join(command)} failed ({done.returncode}):\n"
                               f"{done.stdout}{done.stderr}{tail}")

    def start(self, durable: bool = False) -> None:
        """``initdb`` and ``pg_ctl start``; ``durable``: with ``fsync`` and synchronous
        commits, as a clinic's server runs (a benchmark's), else without (the tests')."""
        if self.account is not None:
            account = pwd.getpwnam(self.account)
            os.chown(self.root, account.pw_uid, account.pw_gid)
        self._run("initdb", "-D", str(self.data), "-U", SUPERUSER, "--auth=trust",
                  "-E", "UTF8", "--no-locale", "--no-sync")
        # Durability is not what the tests check: no fsync keeps a test database's
        # CREATE/DROP cheap on a shared, loaded machine.
        options = (f"-c listen_addresses='' -c unix_socket_directories='{self.socket_dir}' "
                   "-c max_connections=200")
        if not durable:
            options += " -c fsync=off -c synchronous_commit=off -c full_page_writes=off"
        self._run("pg_ctl", "-D", str(self.data), "-l", str(self.root / "server.log"),
                  "-w", "-t", str(PG_CTL_WAIT_S), "-o", options, "start")
        self._admin(f"CREATE DATABASE {TEMPLATE} TEMPLATE template0 ENCODING 'UTF8' "
                    "LC_COLLATE 'C' LC_CTYPE 'C'")

    def stop(self) -> None:
        self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")

    # -- databases --------------------------------------------------------------------------
    def url(self, database: str) -> str:
        """A ``postgresql://`` URL of one database, over the socket."""
        return (f"postgresql://{SUPERUSER}@/{database}?host="
                f"{quote(str(self.socket_dir), safe='')}")

    def _admin(self, statement: str) -> None:
        import psycopg

        with psycopg.connect(self.url("postgres"), autocommit=True) as conn:
            conn.execute(statement)

    def server_version(self) -> str:
        """The server's ``server_version`` (``16.4 (Debian 16.4-1)``)."""
        import psycopg

        with psycopg.connect(self.url("postgres"), autocommit=True) as conn:
            row = conn.execute("SHOW server_version").fetchone()
            return str(row[0]) if row else ""

    def create_database(self) -> str:
        """A new empty database's name."""
        name = f"test_{os.getpid()}_{next(self._names)}"
        self._admin(f"CREATE DATABASE {name} TEMPLATE {TEMPLATE}")
        return name

    def drop_database(self, name: str) -> None:
        self._admin(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")

    @contextlib.contextmanager
    def fresh_database(self) -> Iterator[str]:
        """The URL of a new empty database, dropped afterwards."""
        name = self.create_database()
        try:
            yield self.url(name)
        finally:
            self.drop_database(name)


@contextlib.contextmanager
def running_postgres(durable: bool = False) -> Iterator[PostgresServer]:
    """A cluster in a new temporary folder, stopped and removed afterwards (``durable``: see
    :meth:`PostgresServer.start`)."""
    binaries = find_server_binaries()
    account = _unprivileged_account()
    # Directly under the system's temporary folder: pytest's tmp_path_factory folders are
    # 0700 root's (an unprivileged server could not reach its data), and a unix socket's
    # path must stay under ~100 bytes.
    root = Path(tempfile.mkdtemp(prefix="exo-pg-"))
    server = PostgresServer(root, binaries, account)
    try:
        server.start(durable)
        yield server
    finally:
        with contextlib.suppress(RuntimeError):
            server.stop()
        shutil.rmtree(root, ignore_errors=True)
