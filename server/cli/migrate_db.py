"""``exoconsole migrate-db``: copy a console's database into another (a SQLite file into a
clinic's PostgreSQL server, or back), checked by row counts and sample-chunk checksums.

Stop the console first: the source is read in one snapshot and what is written after it is
not copied. The source is brought to this console's schema version first, as ``exoconsole
serve`` would on start; the target must be empty, and stays so when anything fails.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def _same_database(source: Path | str, target: Path | str) -> bool:
    if isinstance(source, Path) and isinstance(target, Path):
        return source.resolve() == target.resolve()
    return source == target


def cmd_migrate_db(args: argparse.Namespace) -> int:
    from server.storage import Database
    from server.storage.copy import CopyError, TargetNotEmptyError, copy_database
    from server.storage.db import DatabaseTooNewError, database_location

    source_location = database_location(args.source)
    target_location = database_location(args.target)
    if _same_database(source_location, target_location):
        raise ValueError("--from and --to name the same database")
    if isinstance(source_location, Path) and not source_location.is_file():
        raise ValueError(f"--from: no SQLite database at {source_location}")
    try:
        source = Database(source_location)
    except (DatabaseTooNewError, ConnectionError) as exc:
        sys.stderr.write(f"exoconsole: --from: {exc}\n")
        return 2
    try:
        try:
            target = Database(target_location)
        except (DatabaseTooNewError, ConnectionError) as exc:
            sys.stderr.write(f"exoconsole: --to: {exc}\n")
            return 2
        try:
            done = copy_database(source, target)
        except TargetNotEmptyError as exc:
            sys.stderr.write(f"exoconsole: --to: {exc}\n")
            return 2
        except CopyError as exc:
            sys.stderr.write(f"exoconsole: {exc}\n")
            return 1
        finally:
            target.close()
    finally:
        source.close()
    copied = done.contents
    report: dict[str, Any] = {"from": source.describe(), "to": target.describe(),
                              "schema_version": target.version, "rows": copied.rows,
                              "sample_chunk_bytes": copied.chunk_bytes,
                              "sample_chunks_sha256": copied.chunk_sha256,
                              "interrupted_sessions": done.interrupted}
    if args.json:
        json.dump(report, sys.stdout, indent=2)
        sys.stdout.write("\n")
        return 0
    sys.stdout.write(f"copied {source.describe()} -> {target.describe()} "
                     f"(schema version {target.version}); the target matches:\n")
    for table, n in copied.rows.items():
        sys.stdout.write(f"  {table:<18}{n:>10} rows\n")
    sys.stdout.write(f"  sample chunks: {copied.chunk_bytes} bytes, SHA-256 "
                     f"{copied.chunk_sha256}\n")
    if done.interrupted:
        sys.stdout.write("  unfinished sessions, interrupted in the target: "
                         f"{', '.join(map(str, done.interrupted))}\n")
    return 0


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "migrate-db", help="copy the console's database into another (SQLite to PostgreSQL)",
        description=(__doc__ or "").split("\n")[0])
    p.add_argument("--from", dest="source", required=True, metavar="URL",
                   help="the database to copy: sqlite:///PATH (or a path) or postgresql://…")
    p.add_argument("--to", dest="target", required=True, metavar="URL",
                   help="the empty database to fill: postgresql://… or sqlite:///PATH")
    p.add_argument("--json", action="store_true", help="print the check as JSON")
    p.set_defaults(func=cmd_migrate_db)
