"""The fast replay reader: exact decoding, host-time order over a rotated set, filters, damage."""

from __future__ import annotations

import math
import random

import pytest
from mcap.reader import make_reader
from replay_fixtures import T0, can_frames, drive_records, write_recording, write_unchunked

from replay.reader import (
    ReplayReport,
    iter_messages,
    iter_timed,
    recording_span,
)
from vehicle import layout
from vehicle.recording import read_records
from vehicle.records import CanFrame, GnssFix, NmeaSentence

ODD_FRAMES = [
    CanFrame(T0, "c", 0x1A0, bytes(range(8))),
    CanFrame(T0, "c", 0x1FFFFFFF, b"\x01", is_extended=True, source_ts_ns=(1 << 63) + 5),
    CanFrame(T0, "c", 0x7FF, bytes(range(64)), is_fd=True, bitrate_switch=True,
             error_state_indicator=True),
    CanFrame(T0, "c", 0x0, b"", is_error_frame=True),
    CanFrame(T0, "c", 0x123, b"", is_remote=True, dlc=8),
    CanFrame(T0, "c", 0x123, bytes(200)),  # longer than 127: two-byte length varint
    CanFrame(T0, "c", 0x10, b"\x00" * 8, dlc=15),
]


@pytest.mark.parametrize("frame", ODD_FRAMES, ids=range(len(ODD_FRAMES)))
def test_can_decoder_reads_back_every_odd_frame(frame):
    payload = layout.encode_can_frame(frame)
    assert layout.decode_can_frame(payload, T0, "c") == frame


def test_can_decoder_skips_unknown_fields_as_protobuf_does():
    payload = layout.encode_can_frame(ODD_FRAMES[0]) + b"\x58\x01"  # field 11, varint
    assert layout.decode_can_frame(payload, T0, "c") == ODD_FRAMES[0]


def test_reads_exactly_what_the_foundation_reader_reads(drive):
    assert list(iter_messages(drive)) == list(read_records(drive))


def test_rotated_set_is_merged_in_host_time_order(tmp_path):
    records = drive_records(900)
    # three "rotated" files with interleaved (not consecutive) content, small chunks
    parts = [records[i::3] for i in range(3)]
    paths = [write_recording(tmp_path / f"part{i}.mcap", part, chunk_size=2048)
             for i, part in enumerate(parts)]
    merged = list(iter_messages(list(reversed(paths))))
    assert [r.t_ns for r in merged] == sorted(r.t_ns for r in records)
    assert sorted(map(repr, merged)) == sorted(map(repr, records))


def test_overlapping_chunks_inside_one_file_are_sorted(tmp_path):
    frames = can_frames(2000)
    shuffled = frames[:]
    random.Random(4).shuffle(shuffled)  # written out of order: every chunk spans the drive
    path = write_recording(tmp_path / "shuffled.mcap", shuffled, chunk_size=4096)
    assert list(iter_messages(path)) == frames


def test_topic_globs_and_time_window(drive):
    fixes = list(iter_messages(drive, topics=["/gnss/*/fix"]))
    assert fixes and all(isinstance(r, GnssFix) for r in fixes)
    not_can = list(iter_messages(drive, topics=["/nmea/*", "/gnss/*"]))
    assert {type(r) for r in not_can} == {GnssFix, NmeaSentence}
    window = list(iter_timed(drive, start_ns=T0 + 100_000_000, end_ns=T0 + 199_000_000))
    times = [t for t, _topic, _r in window]
    assert times[0] == T0 + 100_000_000 and times[-1] == T0 + 199_000_000
    assert len([1 for _t, topic, _r in window if topic == "/can/chassis/raw"]) == 100


def test_span_comes_from_the_index(drive):
    span = recording_span(drive)
    assert span.start_ns == T0
    assert span.end_ns == T0 + 299_000_000
    assert span.messages == 306


def test_truncated_file_plays_what_is_readable_and_reports_the_loss(tmp_path):
    frames = can_frames(5000)
    path = write_recording(tmp_path / "full.mcap", frames, chunk_size=8192)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3 + 17])  # mid-chunk, no summary, no footer
    report = ReplayReport()
    played = list(iter_messages(cut, report=report))
    assert 0 < len(played) < len(frames)
    assert played == frames[: len(played)]  # a prefix, in order, nothing invented
    assert report.damaged and not report.files[0].indexed
    text = report.summary()
    assert "truncated" in text and str(cut) in text and f"played {len(played)}" in text


def test_corrupt_chunk_is_skipped_and_counted(tmp_path):
    frames = can_frames(3000)
    path = write_recording(tmp_path / "d.mcap", frames, chunk_size=8192)
    with open(path, "rb") as f:
        chunk = make_reader(f).get_summary().chunk_indexes[7]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 20] ^= 0xFF  # compressed bytes
    path.write_bytes(bytes(data))
    report = ReplayReport()
    played = list(iter_messages(path, report=report))
    info = report.files[0]
    assert info.indexed and info.chunks_lost == 1
    assert info.messages_lost > 0
    assert len(played) + info.messages_lost == len(frames)
    assert set(played) <= set(frames)
    assert "unreadable" in report.summary()


def test_not_an_mcap_file(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"hello world, not mcap at all")
    report = ReplayReport()
    assert list(iter_messages(path, report=report)) == []
    assert "bad magic" in report.summary()


def test_unchunked_file_is_read_too(tmp_path):
    frames = can_frames(50)
    path = write_unchunked(tmp_path / "flat.mcap", frames)
    report = ReplayReport()
    assert list(iter_messages(path, report=report)) == frames
    assert not report.damaged


def test_consecutive_rotated_files_play_in_time_order(tmp_path):
    frames = can_frames(3000)
    paths = [write_recording(tmp_path / f"seg{i}.mcap", frames[i * 1000:(i + 1) * 1000],
                             chunk_size=4096) for i in range(3)]
    report = ReplayReport()
    assert list(iter_messages([paths[2], paths[0], paths[1]], report=report)) == frames
    assert [f.messages for f in report.files] == [1000, 1000, 1000]


@pytest.mark.parametrize("compression", ["lz4", ""])
def test_other_chunk_compressions(tmp_path, compression):
    from vehicle.recording import RecordingWriter

    frames = can_frames(2000)
    path = tmp_path / f"c{compression}.mcap"
    with RecordingWriter(path, chunk_size=8192, compression=compression) as writer:
        for frame in frames:
            writer.write(frame)
    assert list(iter_messages(path)) == frames
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    played = list(iter_messages(cut))
    assert 0 < len(played) < len(frames) and played == frames[: len(played)]


def test_json_from_other_tools_with_nan_literals_is_still_decoded(tmp_path):
    """Our writers never write NaN (``allow_nan=False``), other tools' JSON encoders do; the
    fast JSON parser refuses such literals, so they go through the standard library's."""
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("foxglove.LocationFix", "jsonschema", b"{}")
        channel = w.register_channel("/gnss/ttyUSB0/fix", "json", schema)
        for k, hdop in enumerate(("1.5", "NaN", "0.9")):
            text = ('{"frame_id":"ttyUSB0","latitude":48.1,"longitude":11.5,'
                    f'"gnss":{{"quality":2,"hdop":{hdop}}}}}')
            w.add_message(channel, log_time=T0 + k, publish_time=T0 + k, data=text.encode())
        w.finish()
    fixes = [r for r in read_records(path) if isinstance(r, GnssFix)]
    assert [f.t_ns - T0 for f in fixes] == [0, 1, 2]
    assert fixes[0].hdop == 1.5 and math.isnan(fixes[1].hdop) and fixes[2].hdop == 0.9
