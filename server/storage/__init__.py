"""The console's storage: SQLite (one writer thread, readers per thread) behind :class:`Store`.

SQL lives only in this package, so another database can replace it without touching routes.
"""

from server.storage.chunks import (
    LZ4_CODEC,
    SAMPLE_CODEC,
    blosc2_records_into,
    decode_chunk,
    decode_chunk_bytes,
    decode_chunk_into,
    decode_chunks_into,
    encode_chunk,
    transcode,
)
from server.storage.db import Database, DatabaseTooNewError
from server.storage.store import FINAL_STATUSES, Store

__all__ = ["FINAL_STATUSES", "LZ4_CODEC", "SAMPLE_CODEC", "Database", "DatabaseTooNewError",
           "Store", "blosc2_records_into", "decode_chunk", "decode_chunk_bytes",
           "decode_chunk_into", "decode_chunks_into", "encode_chunk", "transcode"]
