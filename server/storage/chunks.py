"""How a chunk of recorded samples is stored: the core's sample records, LZ4-compressed.

The bytes are :data:`exocore.runtime.samples.SAMPLE_DTYPE` records as the loop wrote them
(little-endian, packed), so the recording is lossless and any reader of the core's layout
reads it. The codec names the layout; a layout change gets a new codec name.

Why LZ4 (frame format): a minute at 1 kHz is 14.7 MB of records; LZ4 decompresses it in a
few milliseconds where zlib took 70–250 ms on this machine, and reading a whole session back
in under 100 ms is a target. It shrinks a real session's records about 1.6× (noisy encoder
readings and estimates leave little to find; zlib managed more at many times the cost).
Chunks written with zlib (the first codec) stay readable.
"""

from __future__ import annotations

import zlib

import lz4.frame
import numpy as np

from exocore.runtime.samples import SAMPLE_DTYPE

_LE = SAMPLE_DTYPE.newbyteorder("<")
SAMPLE_CODEC = f"lz4:exocore-sample:{SAMPLE_DTYPE.itemsize}"
_ZLIB_CODEC = f"zlib1:exocore-sample:{SAMPLE_DTYPE.itemsize}"


def encode_chunk(samples: np.ndarray) -> bytes:
    arr = np.ascontiguousarray(samples, dtype=_LE)
    return bytes(lz4.frame.compress(arr.tobytes(), compression_level=0))


def decode_chunk_bytes(codec: str, data: bytes) -> bytes:
    """The chunk's raw little-endian records."""
    if codec == SAMPLE_CODEC:
        return bytes(lz4.frame.decompress(data))
    if codec == _ZLIB_CODEC:
        return zlib.decompress(data)
    raise ValueError(f"sample chunk codec {codec!r} is not one this console reads "
                     f"({SAMPLE_CODEC!r})")


def decode_chunk(codec: str, data: bytes) -> np.ndarray:
    return np.frombuffer(decode_chunk_bytes(codec, data), dtype=_LE)
