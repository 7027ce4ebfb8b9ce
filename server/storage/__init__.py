"""The console's storage: SQLite (the embedded default) or PostgreSQL (a clinic's shared
store), one writer thread and readers, behind one repository per resource, grouped in
:class:`Storage`; every row comes back typed.

SQL lives only in this package, so routes do not know which database holds their data; the
repositories run one SQL text on both (:mod:`server.storage.dialect`).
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
from server.storage.db import Database, DatabaseTooNewError, IntegrityError
from server.storage.repositories import Storage
from server.storage.sessions import FINAL_STATUSES

__all__ = ["FINAL_STATUSES", "LZ4_CODEC", "SAMPLE_CODEC", "Database", "DatabaseTooNewError",
           "IntegrityError", "Storage", "blosc2_records_into", "decode_chunk", "decode_chunk_bytes",
           "decode_chunk_into", "decode_chunks_into", "encode_chunk", "transcode"]
