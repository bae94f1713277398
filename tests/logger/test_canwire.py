"""The hand-written CAN encoding: the exact bytes of protobuf's SerializeToString, and MCAP
files that the stock reader (with mcap-protobuf-support) reads back frame for frame."""

from __future__ import annotations

import random

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from logger import output as output_module
from logger.can_source import CanBatch
from logger.output import RecordingOutput
from vehicle import layout
from vehicle.recording import RecordingMetadata, read_records
from vehicle.records import CanFrame


def _random_frames(n: int, seed: int = 22) -> list[CanFrame]:
    """Every field's edge values: 0/1/127/128 and 29-bit ids, FD lengths, error and remote
    frames, empty data, a dlc other than the length, no source time, 64-bit source times."""
    rng = random.Random(seed)
    frames = []
    for i in range(n):
        extended = rng.random() < 0.3
        fd = rng.random() < 0.3
        arbitration_id = rng.choice([0, 1, 127, 128, 0x7FF, rng.getrandbits(11),
                                     rng.getrandbits(29) if extended else 0x1A0, 0x1FFFFFFF])
        length = rng.choice([0, 1, 8, 12, 48, 64] if fd else [0, 1, 2, 7, 8])
        data = rng.randbytes(length)
        dlc = rng.choice([None, None, rng.randrange(16), rng.randrange(200)])
        dlc = None if dlc == length else dlc  # a record's dlc is None when it is the length
        source_ts = rng.choice([None, 0, 1, 127, 128, 2**28 - 1, 2**28, 2**35 + 5,
                                rng.getrandbits(61), 1_797_784_207_781_213_500,
                                2**64 - 1])
        frames.append(CanFrame(1_000_000 + i, "b", arbitration_id, data, extended, dlc, fd,
                               rng.random() < 0.3, rng.random() < 0.3, rng.random() < 0.2,
                               rng.random() < 0.2, source_ts or None))
    return frames


def _row(f: CanFrame) -> tuple[int, int, bytes, int, int, int]:
    return (f.t_ns, f.arbitration_id, f.data, layout.can_frame_flags(f), f.length,
            f.source_ts_ns or 0)


def test_hand_encoder_writes_protobufs_bytes():
    frames = _random_frames(20_000)
    for frame in frames:
        assert layout.encode_can_frame(frame) == layout.encode_can_frame_protobuf(frame), frame
    # and protobuf reads them back as the same fields
    cls = layout.can_frame_message_class()
    for frame in frames[:2000]:
        back = layout.decode_can_frame(layout.encode_can_frame(frame), frame.t_ns, frame.bus)
        assert back == frame
        assert cls.FromString(layout.encode_can_frame(frame)).source_time_ns == \
            (frame.source_ts_ns or 0)


def test_compiled_records_are_protobuf_and_mcap_bytes():
    """The oracle: protobuf's own encoding of each frame behind the MCAP Message header."""
    from vehicle import _canwire as canwire

    frames = _random_frames(5000, seed=7)
    rows = [_row(f) for f in frames]
    records, pairs, t_min, t_max = canwire.encode_can_records(rows, 3, 1000)
    offset, expected = 0, []
    for f in frames:
        payload = layout.encode_can_frame(f)
        header = output_module._MESSAGE_HEAD(5, 22 + len(payload), 3, 0, f.t_ns,
                                             f.source_ts_ns or f.t_ns)
        expected.append(header + payload)
        assert pairs[16 * len(expected) - 16:16 * len(expected)] == \
            f.t_ns.to_bytes(8, "little") + (1000 + offset).to_bytes(8, "little")
        offset += len(header) + len(payload)
    assert records == b"".join(expected)
    assert (t_min, t_max) == (min(f.t_ns for f in frames), max(f.t_ns for f in frames))
    with pytest.raises(TypeError):
        canwire.encode_can_records([(1, 2, "not bytes", 0, 0, 0)], 1, 0)


@pytest.mark.parametrize("path", ["chunk", "add_message"])
def test_batches_read_back_by_the_stock_reader(tmp_path, monkeypatch, path):
    """The two ways a batch is appended (into the open chunk, and through mcap's own
    add_message where its writer's internals are not there) write the same readable file."""
    if path == "add_message":
        init = output_module._BatchAppender.__init__

        def without_internals(self, writer):
            init(self, writer)
            self.fast = False

        monkeypatch.setattr(output_module._BatchAppender, "__init__", without_internals)
    frames = _random_frames(6000, seed=3)
    out = RecordingOutput(tmp_path / "f.mcap", lambda _i: RecordingMetadata(), chunk_size=32768)
    rows = [_row(f) for f in frames]
    for k in range(0, len(rows), 250):
        out.write_can_rows("b", rows[k:k + 250])
        if k % 1000 == 0:
            out.flush()
    out.close()
    decoded = []
    with open(tmp_path / "f.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(frames)
        assert summary.statistics.message_start_time == frames[0].t_ns
        assert summary.statistics.message_end_time == frames[-1].t_ns
        assert len(summary.chunk_indexes) > 3
        for _schema, channel, message, pb in reader.iter_decoded_messages():
            assert channel.topic == "/can/b/raw"
            decoded.append((message.log_time, message.publish_time, pb.id, bytes(pb.data),
                            pb.dlc, pb.extended, pb.fd, pb.error_frame, pb.remote,
                            pb.source_time_ns))
    assert decoded == [(f.t_ns, f.source_ts_ns or f.t_ns, f.arbitration_id, f.data, f.length,
                        f.is_extended, f.is_fd, f.is_error_frame, f.is_remote,
                        f.source_ts_ns or 0) for f in frames]
    # the message indexes locate every message: a time window read through the index
    with open(tmp_path / "f.mcap", "rb") as f:
        window = [m.log_time for _s, _c, m in make_reader(f).iter_messages(
            starting_at=frames[1000].t_ns, ending_before=frames[1100].t_ns)]
    assert window == [f.t_ns for f in frames[1000:1100]]
    assert [r for r in read_records(tmp_path / "f.mcap")] == frames


def test_batch_rows_become_the_frames_they_were():
    frames = _random_frames(500, seed=5)
    assert CanBatch("b", [_row(f) for f in frames]).frames() == frames
