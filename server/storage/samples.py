"""A session's samples: the runtime's records in chunks of about one second, each
compressed with the codec its ``codec`` column names (:mod:`server.storage.chunks`)."""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass

from server.storage.db import Database
from server.storage.dialect import Connection


@dataclass(frozen=True, slots=True)
class ChunkRow:
    leg: str
    seq: int
    t0: float  # [s] session time of the chunk's first sample
    t1: float  # [s] and of its last
    n: int  # records in the chunk
    codec: str
    data: bytes


class SampleChunks:
    def __init__(self, db: Database) -> None:
        self.db = db

    def add_chunk(self, session_id: int, leg: str, seq: int, t0: float, t1: float, n: int,
                  codec: str, data: bytes, last_sample_at: float | None = None
                  ) -> Future[None]:
        """Queued (not awaited): the drain thread must not wait on the disk. With
        ``last_sample_at`` (the Unix time of the chunk's newest sample) the session's
        ``last_sample_at`` moves in the same transaction, so it never names a sample that
        was not stored."""
        def fn(c: Connection) -> None:
            c.execute("INSERT INTO sample_chunks (session_id, leg, seq, t0, t1, n, codec, "
                      "data) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                      (session_id, leg, seq, t0, t1, n, codec, data))
            if last_sample_at is not None:
                # Only forward (a CASE: SQLite's two-argument MAX is PostgreSQL's GREATEST).
                c.execute("UPDATE sessions SET last_sample_at = ? WHERE id = ? AND "
                          "(last_sample_at IS NULL OR last_sample_at < ?)",
                          (last_sample_at, session_id, last_sample_at))
        return self.db.submit(fn)

    def chunks(self, session_id: int, leg: str | None = None, t0: float | None = None,
               t1: float | None = None, *, clinic_id: int | None) -> list[ChunkRow]:
        """The session's chunks by leg and order (of one leg, and overlapping
        ``[t0, t1]``, when given; none for another clinic's session, with ``clinic_id``)."""
        rows = self.db.read(lambda c: c.execute(
            "SELECT leg, seq, t0, t1, n, codec, data FROM sample_chunks WHERE session_id = ? "
            "AND (CAST(? AS TEXT) IS NULL OR leg = ?) "
            "AND (CAST(? AS DOUBLE PRECISION) IS NULL OR t1 >= ?) "
            "AND (CAST(? AS DOUBLE PRECISION) IS NULL OR t0 <= ?) "
            "AND (CAST(? AS BIGINT) IS NULL OR session_id IN "
            "(SELECT id FROM sessions WHERE clinic_id = ?)) ORDER BY leg, seq",
            (session_id, leg, leg, t0, t0, t1, t1, clinic_id, clinic_id)).fetchall())
        return [ChunkRow(str(r[0]), int(r[1]), float(r[2]), float(r[3]), int(r[4]), str(r[5]),
                         bytes(r[6])) for r in rows]
