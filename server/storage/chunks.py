"""How a chunk of recorded samples is stored: the core's sample records, zlib-compressed.

The bytes are :data:`exocore.runtime.samples.SAMPLE_DTYPE` records as the loop wrote them
(little-endian, packed), so the recording is lossless and any reader of the core's layout
reads it. The codec names the layout; a layout change gets a new codec name.
"""

from __future__ import annotations

import zlib

import numpy as np

from exocore.runtime.samples import SAMPLE_DTYPE

SAMPLE_CODEC = f"zlib1:exocore-sample:{SAMPLE_DTYPE.itemsize}"
#: zlib level 1: about 3× smaller than raw at a fraction of level 6's time; the writer
#: thread compresses nothing (the drain thread does) and the readback stays well under
#: 100 ms for a minute at 1 kHz.
_LEVEL = 1


def encode_chunk(samples: np.ndarray) -> bytes:
    arr = np.ascontiguousarray(samples, dtype=SAMPLE_DTYPE.newbyteorder("<"))
    return zlib.compress(arr.tobytes(), _LEVEL)


def decode_chunk(codec: str, data: bytes) -> np.ndarray:
    if codec != SAMPLE_CODEC:
        raise ValueError(f"sample chunk codec {codec!r} is not this console's {SAMPLE_CODEC!r}")
    raw = zlib.decompress(data)
    return np.frombuffer(raw, dtype=SAMPLE_DTYPE.newbyteorder("<"))
