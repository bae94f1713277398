"""The one MCAP record walk, pinned on a run of records built byte by byte from the spec
(opcode u8, length u64; a message body: channel u16, sequence u32, log time u64, publish time
u64, payload), then on a chunk the stock ``mcap`` writer made."""

from __future__ import annotations

import io
import struct

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from vehicle.mcap_walk import OP_MESSAGE, RecordWalk, count_messages


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _message(cid: int, seq: int, t: int, payload: bytes) -> bytes:
    return _record(OP_MESSAGE, struct.pack("<HIQQ", cid, seq, t, t) + payload)


def test_walk_by_hand() -> None:
    channel = _record(0x04, b"\x01\x00" + b"x" * 10)
    m1, m2 = _message(1, 0, 1000, b"ab"), _message(7, 1, 2000, b"")
    data = channel + m1 + m2 + m1[:20]  # the last record is cut off
    walk = RecordWalk(data)
    got = list(walk)
    a, b = len(channel), len(channel) + len(m1)
    assert [(op, off, end) for op, off, end, _c, _t in got] == [
        (0x04, 0, a), (OP_MESSAGE, a, b), (OP_MESSAGE, b, b + len(m2))]
    assert [(c, t) for op, _o, _e, c, t in got if op == OP_MESSAGE] == [(1, 1000), (7, 2000)]
    assert data[a + 31:b] == b"ab"
    assert walk.stopped_at == b + len(m2) and not walk.complete
    assert count_messages(data) == 2
    inner = RecordWalk(data, a, b + len(m2))
    assert [off for _op, off, *_ in inner] == [a, b] and inner.complete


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
    walk = RecordWalk(records)
    assert [op for op, *_ in walk][:2] == [0x03, 0x04]  # schema and channel, then messages
    assert walk.complete
