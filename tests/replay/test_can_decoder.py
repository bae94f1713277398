"""The one CanFrame decoder (``vehicle/_canwire.c`` behind :func:`vehicle.layout.decode_can_frame`,
the reader's chunk walk and its columns) pinned against a stranger's decoding.

The oracle is ``mcap-protobuf-support``: it decodes the stored schema with the protobuf library,
knowing nothing of trasse. Worked examples: a frame decoded by hand from its bytes, and the 135,468
real frames of the comma2k19 RAV4 segment (comma.ai, MIT) written as a trasse recording.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from replay.reader import ReplayReport, iter_batches, iter_column_batches
from vehicle import layout
from vehicle.can_columns import parse_can_payloads
from vehicle.recording import RecordingWriter
from vehicle.records import CanFrame

SEGMENT = "comma2k19/rav4_2018-08-02_segment40"


def protobuf_reference(payload: bytes, t_ns: int, bus: str) -> CanFrame:
    """The frame as the protobuf library reads the payload (the test oracle)."""
    msg = layout.can_frame_message_class().FromString(payload)
    data = bytes(msg.data)
    return CanFrame(t_ns, bus, msg.id, data, msg.extended,
                    None if msg.dlc == len(data) else msg.dlc, msg.fd, msg.bitrate_switch,
                    msg.error_state_indicator, msg.error_frame, msg.remote,
                    msg.source_time_ns or None)


def test_a_frame_decoded_by_hand():
    # 08 A4 01: field 1 (id) = 0x24 | 0x01 << 7 = 164; 10 01: extended; 18 03: dlc 3 (the
    # data's length, so the frame's dlc is None); 22 03 01 02 03: data; 40 01: error frame;
    # 50 96 01: source time 22 | 1 << 7 = 150
    payload = bytes.fromhex("08a401" "1001" "1803" "2203010203" "4001" "509601")
    frame = layout.decode_can_frame(payload, 7, "1")
    assert frame == CanFrame(7, "1", 164, b"\x01\x02\x03", is_extended=True,
                             is_error_frame=True, source_ts_ns=150)
    cols, unusual = parse_can_payloads(payload + bytes(8), np.array([0]),
                                       np.array([len(payload)]))
    assert not unusual[0]
    assert (int(cols["id"][0]), int(cols["flags"][0]), int(cols["src"][0]),
            int(cols["data_start"][0]), int(cols["length"][0])) == (164, 1 | 16, 150, 9, 3)


@settings(max_examples=400, deadline=None)
@given(payload=st.binary(max_size=40) | st.builds(
    lambda head, tail: head + tail,
    st.sampled_from([bytes.fromhex("08a401"), bytes.fromhex("2203010203"),
                     bytes.fromhex("5080808080808080808001"), b""]),
    st.binary(max_size=12)))
def test_any_payload_decodes_as_the_protobuf_library_reads_it(payload):
    try:
        expected = protobuf_reference(payload, 1, "c")
    except Exception:  # the library refuses it: so must trasse, with its own error
        with pytest.raises(layout.UndecodablePayload):
            layout.decode_can_frame(payload, 1, "c")
        return
    assert layout.decode_can_frame(payload, 1, "c") == expected


@pytest.fixture(scope="module")
def rav4(shared_data, tmp_path_factory):
    """The segment's raw CAN frames (as comma logged them) written as a trasse recording."""
    folder = shared_data / SEGMENT / "CAN" / "raw_can"
    t = np.load(folder / "t", allow_pickle=False)
    address = np.load(folder / "address", allow_pickle=False)
    src = np.load(folder / "src", allow_pickle=False)
    data = np.load(folder / "data", allow_pickle=False)
    rng = random.Random(21)
    frames = []
    for k in range(len(t)):
        raw = bytes(data[k]).ljust(8, b"\x00")  # dtype S8 strips trailing NULs
        extended = int(address[k]) > 0x7FF
        frames.append(CanFrame(round(float(t[k]) * 1e9) + k, str(int(src[k])), int(address[k]),
                               raw, is_extended=extended,
                               source_ts_ns=rng.choice([None, 1_533_000_000_000_000_000 + k])))
    path = tmp_path_factory.mktemp("rav4") / "rav4.mcap"
    with RecordingWriter(path, chunk_size=256 * 1024) as writer:
        for frame in frames:
            writer.write(frame)
    return path, frames


@pytest.mark.shared
def test_real_frames_read_as_mcap_protobuf_support_decodes_them(rav4):
    path, frames = rav4
    stranger = []
    with open(path, "rb") as f:
        for _schema, channel, message, proto in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            data = bytes(proto.data)
            stranger.append(CanFrame(
                message.log_time, channel.metadata.get("bus") or channel.topic.split("/")[2],
                proto.id, data, proto.extended, None if proto.dlc == len(data) else proto.dlc,
                proto.fd, proto.bitrate_switch, proto.error_state_indicator, proto.error_frame,
                proto.remote, proto.source_time_ns or None))
    assert len(stranger) == len(frames) == 135_468
    report = ReplayReport()
    mine = [record for batch in iter_batches(path, report=report) for _t, _topic, record in batch]
    assert not report.damaged
    def key(fr: CanFrame) -> tuple[int, str]:
        return fr.t_ns, fr.bus

    assert sorted(mine, key=key) == sorted(stranger, key=key) == sorted(frames, key=key)
    # the columns hold the same fields, frame for frame
    rows = [b.can.frame(i) for b in iter_column_batches(path) for i in range(len(b.can))]
    assert rows == mine
