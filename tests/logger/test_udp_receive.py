"""The compiled udp_multicast receive loop (``logger/_udprecv.c``): every field of every kind of
frame python-can sends arrives in the file, read back by the stock mcap reader; a datagram the
C decoder does not take is decoded by python-can and counted, an undecodable one counted too;
the decoder agrees with python-can's own on every datagram it accepts."""

from __future__ import annotations

import socket
import time

import can
import msgpack
import pytest
from can.interfaces.udp_multicast.utils import pack_message, unpack_message
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from logger import _udprecv
from logger.recorder import Recorder
from logger.status import format_status
from vehicle.layout import CAN_BRS, CAN_ERROR_FRAME, CAN_ESI, CAN_EXTENDED, CAN_FD, CAN_REMOTE
from vehicle.recording import read_records
from vehicle.records import Diagnostic

SENT = [
    can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01\x02\x03"),
    can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True, data=bytes(range(8))),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b""),
    can.Message(arbitration_id=0x42, is_extended_id=False, is_remote_frame=True, dlc=5),
    can.Message(arbitration_id=0x1F000001, is_extended_id=True, is_remote_frame=True, dlc=0),
    can.Message(arbitration_id=0x040, is_extended_id=False, is_error_frame=True,
                data=b"\x00\x10\x00\x00\x00\x00\x00\x00"),
    can.Message(arbitration_id=0x3AA, is_extended_id=False, is_fd=True, bitrate_switch=True,
                data=bytes(range(64))),
    can.Message(arbitration_id=0x1234567, is_extended_id=True, is_fd=True,
                error_state_indicator=True, data=bytes(range(100, 112))),
    can.Message(arbitration_id=0x10, is_extended_id=False, is_fd=True, data=b"\xAA" * 7,
                channel="vcan0"),
]
# python-can decodes these (defaults for what is missing, a list as data), the C decoder does not
ODD = msgpack.packb({"arbitration_id": 0x321, "data": [9, 8, 7], "is_extended_id": False,
                     "channel": 2.5}, use_bin_type=True)
BROKEN = b"\xc1 not msgpack"


def _flags(msg: can.Message) -> int:
    return ((CAN_EXTENDED if msg.is_extended_id else 0) | (CAN_FD if msg.is_fd else 0)
            | (CAN_BRS if msg.bitrate_switch else 0)
            | (CAN_ESI if msg.error_state_indicator else 0)
            | (CAN_ERROR_FRAME if msg.is_error_frame else 0)
            | (CAN_REMOTE if msg.is_remote_frame else 0))


def _record(tmp_path, spec: str, send) -> tuple[Recorder, list]:
    out = tmp_path / "udp.mcap"
    recorder = Recorder([spec], [], out)
    recorder.start()
    try:
        assert recorder.wait_connected()
        expected = send()
        deadline = time.monotonic() + 20
        bus = recorder.can_sources[0]
        while bus.frames + bus.undecodable + bus.fd_skipped < expected:
            assert time.monotonic() < deadline, recorder.status()
            time.sleep(0.02)
    finally:
        recorder.stop()
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        frames = [(message.log_time, message.publish_time, decoded)
                  for _schema, _channel, message, decoded
                  in reader.iter_decoded_messages(topics=["/can/udp/raw"])]
    return recorder, frames


@pytest.mark.slow
def test_every_kind_of_frame_arrives_field_by_field(private_netns, tmp_path):
    group, port = "239.74.163.41", 43141
    sender = can.Bus(interface="udp_multicast", channel=group, port=port, fd=True)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send() -> int:
        try:
            for msg in SENT[:4]:
                sender.send(msg)
            raw.sendto(ODD, (group, port))  # in the middle: its row keeps its place
            raw.sendto(BROKEN, (group, port))
            for msg in SENT[4:]:
                sender.send(msg)
        finally:
            sender.shutdown()
            raw.close()
        return len(SENT) + 2

    recorder, frames = _record(tmp_path, f"udp_multicast:{group},port={port},fd=True,name=udp",
                               send)
    expected = [*SENT[:4], unpack_message(ODD), *SENT[4:]]
    assert len(frames) == len(expected)
    for (log_time, publish_time, pb), msg in zip(frames, expected, strict=True):
        assert pb.id == msg.arbitration_id
        assert pb.extended == msg.is_extended_id
        assert bytes(pb.data) == bytes(msg.data)
        # the protobuf's dlc is 0 when it equals the payload length (trasse's writer omits it)
        assert (pb.dlc or len(pb.data)) == msg.dlc
        assert (pb.fd, pb.bitrate_switch, pb.error_state_indicator) == (
            msg.is_fd, msg.bitrate_switch, msg.error_state_indicator)
        assert (pb.error_frame, pb.remote) == (msg.is_error_frame, msg.is_remote_frame)
        # the kernel's receive time, the host time after it
        assert pb.source_time_ns == publish_time and 0 < publish_time <= log_time
    log_times = [f[0] for f in frames]
    assert log_times == sorted(set(log_times))  # strictly increasing: no shared log time

    status = recorder.status()["buses"]["udp"]
    assert (status["fallback_decoded"], status["undecodable"], status["drops"]) == (1, 1, 0)
    assert status["frames"] == len(expected) and status["errors"] == 1
    assert "UNDECODABLE 1" in format_status(recorder.status())
    diagnostics = [r for r in read_records(tmp_path / "udp.mcap") if isinstance(r, Diagnostic)]
    kinds = [d.kind for d in diagnostics]
    assert kinds.count("fallback_decoded") == 1 and kinds.count("undecodable_datagram") == 1


@pytest.mark.slow
def test_fd_frames_on_a_classic_bus_are_counted_not_recorded(private_netns, tmp_path):
    """python-can's udp_multicast bus is FD unless opened with fd=False; then, as python-can
    does, FD frames are not delivered, but here they are counted."""
    group, port = "239.74.163.42", 43142
    sender = can.Bus(interface="udp_multicast", channel=group, port=port, fd=True)

    def send() -> int:
        try:
            for msg in SENT:
                sender.send(msg)
        finally:
            sender.shutdown()
        return len(SENT)

    recorder, frames = _record(tmp_path, f"udp_multicast:{group},port={port},fd=False,name=udp",
                               send)
    classic = [m for m in SENT if not m.is_fd]
    assert [(pb.id, bytes(pb.data)) for _t, _p, pb in frames] == [
        (m.arbitration_id, bytes(m.data)) for m in classic]
    assert recorder.status()["buses"]["udp"]["fd_skipped"] == len(SENT) - len(classic)
    assert f"FD-SKIPPED {len(SENT) - len(classic)}" in format_status(recorder.status())
    kinds = [r.kind for r in read_records(tmp_path / "udp.mcap") if isinstance(r, Diagnostic)]
    assert kinds.count("fd_frames_skipped") == 1


def _python_can(datagram: bytes) -> tuple[int, bytes, int, int] | None:
    """What python-can's receiver makes of a datagram, as the C decoder's tuple."""
    try:
        msg = unpack_message(datagram, replace={"timestamp": 1.0}, check=True)
    except Exception:
        return None
    return msg.arbitration_id, bytes(msg.data), _flags(msg), msg.dlc


_messages = st.builds(
    dict, timestamp=st.floats(0, 2e9), arbitration_id=st.integers(0, 0x3FFFFFFF),
    is_extended_id=st.booleans(), is_remote_frame=st.booleans(), is_error_frame=st.booleans(),
    channel=st.one_of(st.none(), st.text(max_size=12), st.integers(0, 99)),
    dlc=st.integers(0, 70), data=st.binary(max_size=70), is_fd=st.booleans(),
    bitrate_switch=st.booleans(), error_state_indicator=st.booleans())


@settings(max_examples=400, deadline=None)
@given(_messages, st.data())
def test_the_c_decoder_takes_only_what_python_can_accepts_and_agrees(fields, data):
    """Valid and invalid field combinations, keys dropped, values retyped, bytes cut or
    flipped: whatever the C decoder returns python-can returns too."""
    mutation = data.draw(st.sampled_from(["none", "drop", "retype", "extra", "cut", "flip"]))
    if mutation == "drop":
        fields.pop(data.draw(st.sampled_from(sorted(fields))))
    elif mutation == "retype":
        key = data.draw(st.sampled_from(sorted(fields)))
        fields[key] = data.draw(st.one_of(st.integers(-5, 5), st.text(max_size=3), st.none(),
                                          st.lists(st.integers(0, 255), max_size=8)))
    elif mutation == "extra":
        fields["extra"] = 1
    datagram = msgpack.packb(fields, use_bin_type=True)
    if mutation == "cut":
        datagram = datagram[:data.draw(st.integers(0, len(datagram)))]
    elif mutation == "flip":
        at = data.draw(st.integers(0, len(datagram) - 1))
        datagram = datagram[:at] + bytes([datagram[at] ^ data.draw(st.integers(1, 255))]) \
            + datagram[at + 1:]
    ours = _udprecv.decode(datagram)
    if ours is not None:
        assert ours == _python_can(datagram)
    elif mutation == "none" and not (isinstance(fields["channel"], str)
                                     and not fields["channel"].isascii()):
        assert _python_can(datagram) is None  # pack_message's shape: only a rejected frame


def test_python_cans_own_datagrams_all_take_the_c_path():
    for msg in SENT:
        datagram = pack_message(msg)
        assert _udprecv.decode(datagram) == _python_can(datagram)
    assert _udprecv.decode(ODD) is None and _python_can(ODD) is not None
