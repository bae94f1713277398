"""A time window or a topic filter reads only the chunks that can hold it (by the summary's
chunk indexes): proven by breaking every other chunk, which a read would report."""

from __future__ import annotations

from mcap.reader import make_reader
from replay_fixtures import T0, can_frames, write_recording

from replay.reader import ReplayReport, iter_column_batches, iter_messages


def _break_chunks(path, keep) -> int:
    """Flip a byte inside the compressed body of every chunk ``keep(chunk_index)`` rejects
    (its CRC or its compression then fails); returns how many were broken."""
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    broken = 0
    for ci in chunks:
        if not keep(ci):
            data[ci.chunk_start_offset + ci.chunk_length - 20] ^= 0xFF
            broken += 1
    path.write_bytes(bytes(data))
    return broken


def _read(path, **kwargs):
    report = ReplayReport()
    records = list(iter_messages(path, report=report, **kwargs))
    columns = ReplayReport()
    rows = [r for b in iter_column_batches(path, report=columns, **kwargs)
            for _t, _topic, r in b.timed()]
    assert rows == records and columns.summary() == report.summary()
    return records, report


def test_a_time_window_reads_only_its_chunks(tmp_path):
    frames = can_frames(20_000)  # 1 ms apart: 20 s
    path = write_recording(tmp_path / "long.mcap", frames, chunk_size=16 * 1024)
    lo, hi = T0 + 8_000_000_000, T0 + 9_000_000_000  # one second in the middle
    broken = _break_chunks(path, lambda ci: ci.message_end_time >= lo
                           and ci.message_start_time <= hi)
    assert broken > 20
    got, report = _read(path, start_ns=lo, end_ns=hi)
    assert got == [f for f in frames if lo <= f.t_ns <= hi]
    assert not report.damaged, report.summary()
    _everything, report = _read(path)  # the broken chunks are there, and would be counted
    assert report.files[0].chunks_lost == broken


def test_a_topic_filter_skips_chunks_without_its_channels(tmp_path):
    first = can_frames(6000, bus="a")
    second = can_frames(6000, t0=T0 + 6_000_000_000, bus="b", ident=0x300)
    path = write_recording(tmp_path / "two.mcap", first + second, chunk_size=16 * 1024)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    a = next(c.id for c in summary.channels.values() if c.topic == "/can/a/raw")
    broken = _break_chunks(path, lambda ci: set(ci.message_index_offsets) != {a})
    assert broken > 5
    got, report = _read(path, topics=["/can/b/*"])
    assert got == second
    assert not report.damaged, report.summary()
    _got, report = _read(path, topics=["/can/a/*"])
    assert report.files[0].chunks_lost == broken
