"""The console's storage: SQLite (one writer thread, readers per thread) behind :class:`Store`.

SQL lives only in this package, so another database can replace it without touching routes.
"""

from server.storage.chunks import SAMPLE_CODEC, decode_chunk, decode_chunk_bytes, encode_chunk
from server.storage.db import Database, DatabaseTooNewError
from server.storage.store import FINAL_STATUSES, Store

__all__ = ["FINAL_STATUSES", "SAMPLE_CODEC", "Database", "DatabaseTooNewError", "Store",
           "decode_chunk", "decode_chunk_bytes", "encode_chunk"]
