"""The one MCAP record walk, pinned on a run of records built byte by byte from the spec
(opcode u8, length u64; a message body: channel u16, sequence u32, log time u64, publish time
u64, payload), then on a chunk the stock ``mcap`` writer made.

The walk is C (``vehicle/_canwire.c``); the oracle here is the spec's layout, written out."""

from __future__ import annotations

import io
import struct

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from vehicle.mcap_walk import OP_MESSAGE, count_messages, walk_messages


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _message(cid: int, seq: int, t: int, payload: bytes) -> bytes:
    return _record(OP_MESSAGE, struct.pack("<HIQQ", cid, seq, t, t) + payload)


def _all(data: bytes, **kwargs):
    kinds: dict[int, object] = {}
    channels: list[bytes] = []
    walk = walk_messages(data, kinds, lambda cid: kinds.__setitem__(cid, ("k", cid)),
                         channels.append, **kwargs)
    return walk, channels


def test_walk_by_hand() -> None:
    channel = _record(0x04, b"\x01\x00" + b"x" * 10)
    m1, m2 = _message(1, 0, 1000, b"ab"), _message(7, 1, 2000, b"")
    short = _record(OP_MESSAGE, b"\x01\x00" + bytes(10))  # too short for a message header
    data = channel + m1 + m2 + short + m1[:20]  # the last record is cut off
    walk, channels = _all(data)
    a, b = len(channel), len(channel) + len(m1)
    assert channels == [b"\x01\x00" + b"x" * 10]
    assert walk.rows.tolist() == [[a, b, 1, 1000, 0], [b, b + len(m2), 7, 2000, 1]]
    assert walk.entries == [("k", 1), ("k", 7)]
    assert data[a + 31:b] == b"ab"
    assert walk.short == 1
    assert walk.stopped_at == b + len(m2) + len(short) < len(data)  # stopped at the cut
    assert count_messages(data) == 3
    inner, _ = _all(data, start=a, stop=b + len(m2))
    assert inner.rows[:, 0].tolist() == [a, b] and inner.stopped_at == b + len(m2)
    window, _ = _all(data, lo=1500, hi=2000)  # log times within lo..hi only
    assert window.rows[:, 2].tolist() == [7]
    kinds: dict[int, object] = {1: None}  # channel 1 unwanted
    skip = walk_messages(data, kinds, lambda cid: kinds.__setitem__(cid, "x"))
    assert skip.rows[:, 2].tolist() == [7] and skip.entries == ["x"]


def test_walk_counts_a_real_chunk() -> None:
    out = io.BytesIO()
    writer = Writer(out, compression=CompressionType.NONE, chunk_size=1 << 20)
    writer.start()
    cid = writer.register_channel("/t", "json", writer.register_schema("s", "jsonschema", b"{}"))
    for i in range(250):
        writer.add_message(cid, log_time=i, publish_time=i, data=b"{}")
    writer.finish()
    raw = out.getvalue()
    (ci,) = make_reader(io.BytesIO(raw)).get_summary().chunk_indexes
    chunk = raw[ci.chunk_start_offset:ci.chunk_start_offset + ci.chunk_length]
    clen = struct.unpack_from("<I", chunk, 9 + 28)[0]
    records = chunk[9 + 32 + clen + 8:]  # after start, end, size, crc, compression, length
    assert count_messages(records) == 250
    walk, channels = _all(records)
    assert len(channels) == 1 and len(walk.rows) == 250  # a channel record, then messages
    assert walk.rows[:, 3].tolist() == list(range(250))
    assert walk.stopped_at == len(records)
