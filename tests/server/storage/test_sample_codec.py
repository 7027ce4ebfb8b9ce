"""The stored sample chunks and the compressed sample streams: lossless, bit for bit, in
every codec a recording may hold (the current Blosc2 one, and the LZ4 and zlib chunks of
older consoles), through the storage decoder, the client's stream decoder and the
samples endpoint."""

from __future__ import annotations

import hashlib
import itertools
import json
import shutil
import sqlite3
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from exocore.runtime.samples import SAMPLE_DTYPE
from exocore.runtime.states import STATES
from server.app.services import exports
from server.storage import (
    LZ4_CODEC,
    SAMPLE_CODEC,
    Database,
    decode_chunk,
    decode_chunk_into,
    decode_chunks_into,
    encode_chunk,
)
from server.storage.chunks import CODECS
from server.storage.db import MIGRATIONS_DIR, apply_migrations, migrations
from server.storage.samples import ChunkRow
from tests.support.paths import TEST_DATA
from tests.support.server import PATIENT, build_app, do_setup, login

LE = SAMPLE_DTYPE.newbyteorder("<")
DATA = TEST_DATA

#: Bit patterns no float arithmetic may touch on the way: quiet, signalling, negative and
#: payload-carrying NaNs, ±inf, ±0, the smallest and largest subnormals.
SPECIALS = np.array([0x7FF8000000000000, 0x7FF0000000000001, 0xFFF8000000000001,
                     0x7FFFFFFFFFFFFFFF, 0x7FF0000000000000, 0xFFF0000000000000,
                     0x0000000000000000, 0x8000000000000000, 0x0000000000000001,
                     0x000FFFFFFFFFFFFF, 0x800FFFFFFFFFFFFF], dtype=np.uint64)
_SALTED = ("q", "qd", "q_ref", "qd_ref", "tau_cmd", "tau", "tau_meas", "internals",
           "lateness", "compute")


def make_records(rng: np.random.Generator, n: int, leg: int = 0, start: int = 0,
                 noise: bool = False) -> np.ndarray:
    """``n`` records like a recording's (time and period counting up, slow random walks
    with noise in the joint columns), their float columns salted with :data:`SPECIALS`;
    ``noise``: every byte random instead (every bit pattern of every field)."""
    if noise:
        return rng.integers(0, 256, n * LE.itemsize, dtype=np.uint8).view(LE).copy()
    a = np.zeros(n, dtype=LE)
    period = start + np.arange(n, dtype=np.int64)
    a["t"] = period * 1e-3
    a["wall"] = 1000.0 + a["t"] + rng.normal(0.0, 1e-5, n)
    a["period"] = period
    a["state"] = rng.integers(0, len(STATES), n)
    a["torque_on"] = 1
    a["leg"] = leg
    for name in _SALTED:
        col = a[name]
        walk = np.cumsum(rng.normal(0.0, 1e-3, col.shape), axis=0)
        col[...] = walk + rng.normal(0.0, 1e-4, col.shape)
        bits = col.view("<u8")
        flat = bits if bits.ndim == 2 else bits[:, None]  # a view: writes land in `a`
        picks = rng.random(flat.shape) < 0.05
        flat[picks] = rng.choice(SPECIALS, int(picks.sum()))
    return a


def _cases() -> list[tuple[int, int, bool]]:
    rng = np.random.default_rng(12)
    sizes = [0, 1, 2, 7, 64, 1000, 1500]
    return [(k, int(rng.choice(sizes)), bool(k % 3 == 0)) for k in range(24)]


@pytest.mark.parametrize(("seed", "n", "noise"), _cases())
def test_every_codec_round_trips_records_bit_exactly(seed: int, n: int, noise: bool) -> None:
    records = make_records(np.random.default_rng(seed), n, noise=noise)
    if n >= 64 and not noise:  # the awkward values are there to survive
        bits = records["qd"].view("<u8")
        assert {0x7FF0000000000001, 0x0000000000000001, 0x8000000000000000} & set(
            bits.ravel().tolist())
    for codec in CODECS:
        data = encode_chunk(records, codec)
        assert decode_chunk(codec, data).tobytes() == records.tobytes(), codec
        into = np.empty(n, dtype=LE)
        decode_chunk_into(codec, data, into)
        assert into.tobytes() == records.tobytes(), codec


def test_the_new_codec_is_smaller_than_lz4_on_recording_like_records() -> None:
    # Why the codec changed: the shuffle finds what plain LZ4 cannot in these records.
    records = make_records(np.random.default_rng(3), 1000)
    assert len(encode_chunk(records, SAMPLE_CODEC)) < 0.9 * len(encode_chunk(records,
                                                                             LZ4_CODEC))


def test_a_chunk_that_does_not_hold_its_count_is_refused() -> None:
    records = make_records(np.random.default_rng(4), 10)
    for codec in CODECS:
        with pytest.raises(ValueError, match=r"10 records|9 records"):
            decode_chunk_into(codec, encode_chunk(records, codec), np.empty(9, dtype=LE))
    with pytest.raises(ValueError, match="codec 'zstd9:x'"):
        decode_chunk("zstd9:x", b"")


def _rows(rng: np.random.Generator, codecs: dict[str, list[str]], n: int = 300
          ) -> tuple[list[ChunkRow], dict[str, np.ndarray]]:
    """Stored-chunk rows of two legs (each chunk in the codec listed), and each leg's
    records."""
    rows, legs = [], {}
    for code, (leg, leg_codecs) in enumerate(codecs.items()):
        parts = []
        for seq, codec in enumerate(leg_codecs):
            rec = make_records(rng, n + seq, leg=code, start=seq * 1000)
            parts.append(rec)
            rows.append(ChunkRow(leg=leg, seq=seq, t0=float(rec["t"][0]),
                                 t1=float(rec["t"][-1]), n=rec.size, codec=codec,
                                 data=encode_chunk(rec, codec)))
        legs[leg] = np.concatenate(parts)
    return rows, legs


MIXED = {"left": [LZ4_CODEC, SAMPLE_CODEC, SAMPLE_CODEC],
         "right": [CODECS[2], SAMPLE_CODEC, LZ4_CODEC]}


def test_decode_chunks_into_fills_one_block_the_binary_body_sends_as_it_is() -> None:
    rows, legs = _rows(np.random.default_rng(5), MIXED)
    got = decode_chunks_into(rows)
    assert list(got) == ["left", "right"]
    for leg in legs:
        assert got[leg].tobytes() == legs[leg].tobytes()
    body, headers = exports.binary_samples(got)
    assert isinstance(body, memoryview)  # the decoded block itself: nothing joined
    assert bytes(body) == legs["left"].tobytes() + legs["right"].tobytes()
    assert headers["X-Leg-Counts"] == f"left:{legs['left'].size},right:{legs['right'].size}"
    # Arrays that are not one block (a time-filtered read) are joined instead.
    body, _ = exports.binary_samples({"left": legs["left"][::2], "right": legs["right"]})
    assert bytes(body) == legs["left"][::2].tobytes() + legs["right"].tobytes()


@pytest.mark.parametrize("seed", range(6))
def test_the_blosc2_stream_decodes_however_the_body_arrives(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    rows, legs = _rows(rng, MIXED)
    frames = exports.chunk_frames(rows, "blosc2")  # old chunks are transcoded on the way
    body = b"".join(frames)
    headers = {k.lower(): v for k, v in exports.stream_headers(rows, "blosc2").items()}
    assert headers["x-sample-stream"] == "blosc2/1"
    # Cut at random places: 1-byte pieces, cuts inside a frame's head and its payload.
    cuts = np.sort(rng.choice(len(body), size=40, replace=False))
    cuts = np.unique(np.concatenate([[0], cuts, cuts[:5] + 1, [len(body)]]).clip(0, len(body)))
    reader = exports.SampleStreamReader.for_response(headers)
    for a, b in itertools.pairwise(cuts):
        reader.feed(body[a:b])
    got = reader.records()
    assert {leg: a.tobytes() for leg, a in got.items()} == {
        leg: a.tobytes() for leg, a in legs.items()}
    whole = exports.read_blosc2_stream(body, headers)
    assert whole["right"].tobytes() == legs["right"].tobytes()
    lz4 = exports.read_lz4_stream(b"".join(exports.chunk_frames(rows, "lz4")))
    assert lz4["left"].tobytes() == legs["left"].tobytes()


def test_a_short_or_overfull_blosc2_stream_is_refused() -> None:
    rows, _ = _rows(np.random.default_rng(7), {"left": [SAMPLE_CODEC, SAMPLE_CODEC]})
    body = b"".join(exports.chunk_frames(rows, "blosc2"))
    headers = {k.lower(): v for k, v in exports.stream_headers(rows, "blosc2").items()}
    cut = exports.SampleStreamReader.for_response(headers)
    cut.feed(body[:-10])
    with pytest.raises(ValueError, match="ended inside a frame"):
        cut.records()
    first = exports.SampleStreamReader.for_response(headers)
    first.feed(body[:len(exports.chunk_frames(rows, "blosc2")[1]) + 5])
    with pytest.raises(ValueError, match="ended early"):
        first.records()
    small = exports.SampleStreamReader({"left": 10})
    with pytest.raises(ValueError, match="more left records than the 10"):
        small.feed(body)
    with pytest.raises(ValueError, match="not a blosc2/1 sample stream"):
        exports.SampleStreamReader.for_response({**headers, "x-sample-stream": "lz4/1"})


#: SHA-256 of the raw records in tests/data/lz4_stream_codec2.bin (``make_records`` of
#: seed 20261218: two 40-record chunks per leg), as the previous encoder was given them.
FIXTURE_SHA256 = "32e55b1a4aab05338b37b8ab1447b76c068d555396d3ccf6c0ed55395f0fbf1e"


def test_chunks_written_by_the_previous_lz4_encoder_still_decode() -> None:
    """tests/data/lz4_stream_codec2.bin: four chunks (two per leg) written by the previous
    console's encoder (``lz4.frame``, codec ``lz4:exocore-sample:221``; made by that
    commit's ``server/storage/chunks.py``), framed as its ``format=lz4`` stream."""
    blob = (DATA / "lz4_stream_codec2.bin").read_bytes()
    chunks, pos = [], 0
    while pos < len(blob):
        size, _leg = struct.unpack_from("<IB", blob, pos)
        chunks.append(blob[pos + 5:pos + 5 + size])
        pos += 5 + size
    assert len(chunks) == 4
    raw = b"".join(decode_chunk(LZ4_CODEC, c).tobytes() for c in chunks)
    assert hashlib.sha256(raw).hexdigest() == FIXTURE_SHA256
    legs = exports.read_lz4_stream(blob)  # a client of the old stream reads it as before
    assert legs["left"].tobytes() + legs["right"].tobytes() == raw
    rows = [ChunkRow(leg=("left", "right")[k // 2], seq=k % 2, t0=0.0, t1=0.0, n=40,
                     codec=LZ4_CODEC, data=c) for k, c in enumerate(chunks)]
    got = decode_chunks_into(rows)  # and so does every reader of a recording
    assert got["left"].tobytes() + got["right"].tobytes() == raw


def _session_with_chunks(app: Any, codecs: dict[str, list[str]]) -> tuple[int, dict]:
    storage = app.state.console.storage
    admin = storage.accounts.user_by_name("admin")
    pid = storage.patients.page(admin.clinic_id, None, 0, 10, False)[0][0].id
    sid = storage.sessions.create(
        patient_id=pid, clinic_id=admin.clinic_id, patient_version=1,
        created_by=admin.id, status="finished", routine="gait", device="sim",
        pace="fast", legs_requested="both", legs_run="both",
        config={"session": {"routine": "gait"}}, config_hash="x", software_version="test")
    rows, legs = _rows(np.random.default_rng(9), codecs)
    for row in rows:
        rec = decode_chunk(row.codec, row.data)
        storage.samples.add_chunk(sid, row.leg, row.seq, float(rec["t"][0]),
                                  float(rec["t"][-1]), row.n, row.codec, row.data).result(30.0)
    return sid, legs


def test_the_samples_endpoint_returns_the_same_records_in_every_format(
        tmp_path: Path) -> None:
    app = build_app(tmp_path)
    with TestClient(app) as c:
        do_setup(c, app)
        csrf = login(c, "admin")
        assert c.post("/api/v1/patients", json=PATIENT, headers=csrf).status_code == 201
        sid, legs = _session_with_chunks(app, MIXED)  # old LZ4 and zlib chunks among new
        url = f"/api/v1/sessions/{sid}/samples"
        expected = legs["left"].tobytes() + legs["right"].tobytes()

        binary = c.get(url, params={"format": "binary"})
        assert binary.status_code == 200
        dtype = np.dtype([tuple(f) for f in json.loads(binary.headers["X-Sample-Dtype"])])
        assert dtype == LE
        assert binary.content == expected
        lz4 = c.get(url, params={"format": "lz4"})
        assert lz4.headers["X-Sample-Stream"] == "lz4/1"
        got = exports.read_lz4_stream(lz4.content)
        assert got["left"].tobytes() + got["right"].tobytes() == expected
        b2 = c.get(url, params={"format": "blosc2"})
        assert int(b2.headers["Content-Length"]) == len(b2.content) < len(lz4.content)
        got = exports.read_blosc2_stream(b2.content, b2.headers)
        assert got["left"].tobytes() + got["right"].tobytes() == expected
        got = exports.fetch_records(c, sid)  # the scripts' way: streamed, decoded as it comes
        assert got["left"].tobytes() + got["right"].tobytes() == expected

        doc = c.get(url, params={"channels": "t,period"}).json()["legs"]
        for leg, arr in legs.items():
            assert doc[leg]["period"] == arr["period"].tolist()
            assert doc[leg]["t"] == arr["t"].tolist()
        part = c.get(url, params={"format": "binary", "t0": 0.1, "t1": 1.2})
        sel = [a[(a["t"] >= 0.1) & (a["t"] <= 1.2)] for a in legs.values()]
        assert part.content == b"".join(a.tobytes() for a in sel)
        csv = c.get(f"/api/v1/sessions/{sid}/export/csv")
        assert csv.status_code == 200
        assert csv.text.count("\n") == 1 + min(a.size for a in legs.values())

        refused = c.get(url, params={"format": "blosc2", "t0": 1.0})
        assert refused.status_code == 422
        assert "format=blosc2" in refused.text


def test_a_migrated_database_with_old_chunks_is_intact_and_reads(tmp_path: Path) -> None:
    """A database written at schema version 1 with the older codecs' chunks (as a previous
    console left it) is migrated by this one, passes ``PRAGMA integrity_check``, and its
    records read back bit for bit beside chunks this console adds."""
    first = tmp_path / "migrations-v1"
    first.mkdir()
    shutil.copy(migrations(MIGRATIONS_DIR)[0][1], first)
    path = tmp_path / "old.sqlite3"
    conn = sqlite3.connect(path, isolation_level=None)
    assert apply_migrations(conn, first) == 1
    now = 1.7e9
    conn.execute("INSERT INTO clinics (id, name, created_at) VALUES (1, 'c', ?)", (now,))
    conn.execute("INSERT INTO patients (id, clinic_id, code, version, profile, created_at, "
                 "updated_at) VALUES (1, 1, 'P', 1, '{}', ?, ?)", (now, now))
    conn.execute("INSERT INTO sessions (id, patient_id, clinic_id, patient_version, status, "
                 "routine, device, pace, legs_requested, legs_run, config, config_hash, "
                 "software_version, created_at) VALUES (1, 1, 1, 1, 'finished', 'gait', "
                 "'sim', 'fast', 'both', 'both', '{}', 'h', 'old', ?)", (now,))
    rows, legs = _rows(np.random.default_rng(11), {"left": [LZ4_CODEC, CODECS[2]],
                                                   "right": [LZ4_CODEC, LZ4_CODEC]})
    for row in rows:
        conn.execute("INSERT INTO sample_chunks VALUES (1, ?, ?, 0, 1, ?, ?, ?)",
                     (row.leg, row.seq, row.n, row.codec, row.data))
    conn.close()

    db = Database(path)
    try:
        assert db.version == migrations()[-1][0] > 1
        assert db.integrity_check() == "ok"
        from server.storage import Storage
        storage = Storage.over(db)
        extra = make_records(np.random.default_rng(12), 50, leg=1, start=5000)
        storage.samples.add_chunk(1, "right", 2, 5.0, 5.05, extra.size, SAMPLE_CODEC,
                                  encode_chunk(extra)).result(30.0)
        got = decode_chunks_into(storage.samples.chunks(1, None, None, None, clinic_id=None))
        assert got["left"].tobytes() == legs["left"].tobytes()
        assert got["right"].tobytes() == legs["right"].tobytes() + extra.tobytes()
        assert db.integrity_check() == "ok"
    finally:
        db.close()
