"""``iter_column_batches`` reads exactly what ``iter_batches`` reads, only as columns.

Every file shape the record reader handles (odd frames, out-of-order writes, rotated and
overlapping sets, time windows, truncation, corrupt chunks, a lying message index, unchunked
files, other compressions) must give the same (log_time, topic, record) sequence and the same
report.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from mcap.reader import make_reader
from replay_fixtures import T0, can_frames, drive_records, write_recording, write_unchunked
from test_reader import ODD_FRAMES

from replay.reader import ReplayReport, iter_batches, iter_column_batches
from vehicle import layout
from vehicle.can_columns import parse_can_payloads
from vehicle.recording import RecordingWriter
from vehicle.records import CanFrame


def _assert_same(paths, **kwargs) -> list:
    r1, r2 = ReplayReport(), ReplayReport()
    expected = [m for batch in iter_batches(paths, report=r1, **kwargs) for m in batch]
    batches = list(iter_column_batches(paths, report=r2, **kwargs))
    got = [m for batch in batches for m in batch.timed()]
    assert got == expected
    assert [type(m[2]) for m in got] == [type(m[2]) for m in expected]
    assert r2 == r1
    for batch in batches:  # rows of the columns in time order: the decoder relies on it
        if batch.can is not None:
            assert np.all(np.diff(batch.can.pos) > 0)
    return got


def test_odd_frames_and_a_drive(tmp_path):
    records = drive_records(600) + [CanFrame(T0 + 7 + k, f.bus, f.arbitration_id, f.data,
                                             f.is_extended, f.dlc, f.is_fd, f.bitrate_switch,
                                             f.error_state_indicator, f.is_error_frame,
                                             f.is_remote, f.source_ts_ns)
                                    for k, f in enumerate(ODD_FRAMES)]
    records.sort(key=lambda r: r.t_ns)
    path = write_recording(tmp_path / "odd.mcap", records, chunk_size=4096)
    got = _assert_same(path)
    assert len(got) == len(records) and {type(r) for _t, _topic, r in got} >= {CanFrame}
    _assert_same(path, topics=["/can/*/raw", "/gnss/*/fix"])
    _assert_same(path, start_ns=T0 + 100_000_000, end_ns=T0 + 199_000_000)


def test_out_of_order_writes_and_overlapping_chunks(tmp_path):
    frames = can_frames(3000)
    shuffled = frames[:]
    random.Random(4).shuffle(shuffled)
    path = write_recording(tmp_path / "shuffled.mcap", shuffled, chunk_size=4096)
    got = _assert_same(path)
    assert [r for _t, _topic, r in got] == frames


def test_rotated_and_overlapping_sets(tmp_path):
    records = drive_records(900)
    parts = [write_recording(tmp_path / f"part{i}.mcap", records[i::3], chunk_size=2048)
             for i in range(3)]
    _assert_same(list(reversed(parts)))
    frames = can_frames(3000)
    segments = [write_recording(tmp_path / f"seg{i}.mcap", frames[i * 1000:(i + 1) * 1000],
                                chunk_size=4096) for i in range(3)]
    _assert_same([segments[2], segments[0], segments[1]])


def test_truncated_and_corrupt_files(tmp_path):
    frames = can_frames(5000)
    path = write_recording(tmp_path / "full.mcap", frames, chunk_size=8192)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3 + 17])
    got = _assert_same(cut)
    assert 0 < len(got) < len(frames)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[7]
    broken = bytearray(data)
    broken[chunk.chunk_start_offset + chunk.chunk_length - 20] ^= 0xFF
    bad = tmp_path / "corrupt.mcap"
    bad.write_bytes(bytes(broken))
    _assert_same(bad)


def test_a_message_index_that_does_not_fit_the_records_changes_nothing(tmp_path):
    # the records are walked (in C), the message index is not what the reader goes by
    frames = can_frames(3000)
    path = write_recording(tmp_path / "d.mcap", frames, chunk_size=8192)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[3]
    data = bytearray(path.read_bytes())
    entry = min(chunk.message_index_offsets.values()) + 15  # first (log time, offset) pair
    data[entry + 8] ^= 0x01  # the offset now points one byte off
    path.write_bytes(bytes(data))
    got = _assert_same(path)
    assert [r for _t, _topic, r in got] == frames


def test_unchunked_and_other_compressions(tmp_path):
    frames = can_frames(500)
    flat = write_unchunked(tmp_path / "flat.mcap", frames)
    assert [r for _t, _topic, r in _assert_same(flat)] == frames
    for compression in ("lz4", ""):
        path = tmp_path / f"c{compression}.mcap"
        with RecordingWriter(path, chunk_size=8192, compression=compression) as writer:
            for frame in frames:
                writer.write(frame)
        _assert_same(path)


@pytest.mark.parametrize("frame", ODD_FRAMES, ids=range(len(ODD_FRAMES)))
def test_vectorised_protobuf_decoder_reads_every_field(frame):
    payload = layout.encode_can_frame(frame)
    buf = np.frombuffer(b"\x00" * 3 + payload + bytes(64), np.uint8)
    cols, unusual = parse_can_payloads(buf, np.array([3]), np.array([3 + len(payload)]))
    assert not unusual[0]  # also a 10-byte varint (source time at or above 2**63)
    start, length = int(cols["data_start"][0]), int(cols["length"][0])
    assert buf[start:start + length].tobytes() == frame.data
    assert int(cols["id"][0]) == frame.arbitration_id
    assert int(cols["src"][0]) == (frame.source_ts_ns or 0)
    assert int(cols["dlc"][0]) == frame.length
    flags = int(cols["flags"][0])
    assert [bool(flags & bit) for bit in (1, 2, 4, 8, 16, 32)] == [
        frame.is_extended, frame.is_fd, frame.bitrate_switch, frame.error_state_indicator,
        frame.is_error_frame, frame.is_remote]


def test_unknown_protobuf_fields_are_left_to_the_record_decoder():
    payload = layout.encode_can_frame(ODD_FRAMES[0])
    odd = [payload + b"\x58\x01", payload + b"\x20\x01", payload[:-3]]  # field 11; wire type
    buf = np.frombuffer(b"".join(odd) + bytes(64), np.uint8)
    ends = np.cumsum([len(p) for p in odd])
    _cols, unusual = parse_can_payloads(buf, ends - [len(p) for p in odd], ends)
    assert unusual.tolist() == [True, True, True]
