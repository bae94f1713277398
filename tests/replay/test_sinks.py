"""Sinks with real parts: a python-can bench bus in a private netns, a pty read by pyserial,
stdout lines in candump's syntax."""

from __future__ import annotations

import io
import json
import threading

import can
import pytest
import serial
from replay_fixtures import T0, can_frames, drive_records, write_recording

from replay.player import Player
from replay.sinks import CanBusSink, NmeaStreamSink, StdoutSink, json_line, open_sink
from trasse.cli import main
from vehicle.can_message import message_to_frame
from vehicle.errors import TrasseError
from vehicle.records import CanFrame, Diagnostic, GnssFix, NmeaSentence

GROUP = "239.74.163.5"


def _listen(bus: can.BusABC, expected: int, out: list[can.Message]) -> None:
    while len(out) < expected:
        msg = bus.recv(timeout=3.0)
        if msg is None:
            return
        out.append(msg)


def _frames_for_bus(n: int) -> list[CanFrame]:
    frames = can_frames(n, step_ns=1_000_000)
    frames.append(CanFrame(T0 + n * 1_000_000, "chassis", 0x18FEF100, b"\x01\x02\x03",
                           is_extended=True))
    frames.append(CanFrame(T0 + (n + 1) * 1_000_000, "chassis", 0x123, bytes(range(12)),
                           is_fd=True, bitrate_switch=True))
    return frames


@pytest.mark.netns
def test_replay_to_a_bench_bus_is_received_frame_for_frame(tmp_path, private_netns):
    frames = _frames_for_bus(300)
    path = write_recording(tmp_path / "bus.mcap", frames)
    received: list[can.Message] = []
    with can.Bus(interface="udp_multicast", channel=GROUP, port=43117) as listener:
        thread = threading.Thread(target=_listen, args=(listener, len(frames), received))
        thread.start()
        sink = CanBusSink(can.Bus(interface="udp_multicast", channel=GROUP, port=43117))
        try:
            stats = Player(path, sink, rate=1.0).run()
        finally:
            sink.close()
        thread.join(5)
    assert stats.delivered == len(frames)
    got = [message_to_frame(m, bus="chassis", t_ns=0) for m in received]
    want = [CanFrame(0, "chassis", f.arbitration_id, f.data, f.is_extended, None, f.is_fd,
                     f.bitrate_switch) for f in frames]
    assert got == want


@pytest.mark.netns
def test_cli_replay_to_a_udp_multicast_bus(tmp_path, private_netns):
    frames = _frames_for_bus(50)
    path = write_recording(tmp_path / "bus.mcap", frames)
    received: list[can.Message] = []
    with can.Bus(interface="udp_multicast", channel=GROUP) as listener:  # default port
        thread = threading.Thread(target=_listen, args=(listener, len(frames), received))
        thread.start()
        assert main(["replay", str(path), "--rate", "4", "--to",
                     f"can:udp_multicast:{GROUP}"]) == 0
        thread.join(5)
    assert [(m.arbitration_id, bytes(m.data)) for m in received] == [
        (f.arbitration_id, f.data) for f in frames]


def test_cli_replay_to_a_virtual_can_bus(tmp_path):
    frames = _frames_for_bus(40)
    path = write_recording(tmp_path / "bus.mcap", frames)
    with can.Bus(interface="virtual", channel="trasse-replay-test") as listener:
        assert main(["replay", str(path), "--max", "--to",
                     "can:virtual:trasse-replay-test"]) == 0
        got = []
        while (msg := listener.recv(timeout=0.5)) is not None:
            got.append(message_to_frame(msg, bus="chassis").arbitration_id)
    assert got == [f.arbitration_id for f in frames]


def test_nmea_to_a_pty_is_read_by_pyserial(tmp_path):
    records = drive_records(300)
    path = write_recording(tmp_path / "nmea.mcap", records)
    sink = NmeaStreamSink.pty(announce=None)
    try:
        with serial.Serial(sink.name, timeout=1) as port:
            stats = Player(path, sink, rate=None).run()
            lines = [port.readline() for _ in range(3)]
    finally:
        sink.close()
    sentences = [r.text for r in records if isinstance(r, NmeaSentence)]
    assert stats.delivered == len(sentences) == 3
    assert [line.decode().rstrip("\r\n") for line in lines] == sentences
    assert all(line.endswith(b"\r\n") for line in lines)


def test_stdout_lines_are_candump_syntax():
    out = io.StringIO()
    sink = StdoutSink(out)
    sink.send("/can/chassis/raw", CanFrame(T0 + 123_456_000, "chassis", 0x1A0, b"\x01\xab"))
    sink.send("/can/chassis/raw", CanFrame(T0, "chassis", 0x18FEF100, b"", is_extended=True))
    sink.send("/can/chassis/raw", CanFrame(T0, "chassis", 0x123, b"", is_remote=True, dlc=4))
    sink.send("/can/chassis/raw", CanFrame(T0, "chassis", 0x7FF, b"\x11\x22", is_fd=True,
                                           bitrate_switch=True))
    assert out.getvalue().splitlines() == [
        "(1700000000.123456) chassis 1A0#01AB",
        "(1700000000.000000) chassis 18FEF100#",
        "(1700000000.000000) chassis 123#R4",
        "(1700000000.000000) chassis 7FF##11122",
    ]
    assert json.loads(json_line("/nmea/x/raw", NmeaSentence(T0, "x", "$GPGGA,1*00"))) == {
        "topic": "/nmea/x/raw", "t_ns": T0, "message": {"port": "x", "text": "$GPGGA,1*00"}}


def test_cli_replay_to_stdout(drive, capsys):
    assert main(["replay", str(drive), "--max", "--topics", "/nmea/*"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and all("$GPGGA" in line for line in lines)


def test_cli_replay_to_stdout_is_candump_and_json_lines(tmp_path, capsys):
    """CAN lines read back with python-can's own candump reader; every other line is one JSON
    object with the topic, host time and the recorded payload (no Python reprs)."""
    records = drive_records(300)
    records.append(Diagnostic(T0 + 5, "test", "note", "a diagnostic line"))
    records.sort(key=lambda r: r.t_ns)
    path = write_recording(tmp_path / "mixed.mcap", records)
    assert main(["replay", str(path), "--max"]) == 0
    lines = capsys.readouterr().out.splitlines()
    can_lines = [line for line in lines if not line.startswith("{")]
    json_lines = [json.loads(line) for line in lines if line.startswith("{")]
    assert len(can_lines) == 300 and len(json_lines) == 3 + 3 + 1
    log = tmp_path / "replayed.log"
    log.write_text("\n".join(can_lines) + "\n")
    frames = [r for r in records if isinstance(r, CanFrame)]
    read = list(can.CanutilsLogReader(log))
    assert [(m.arbitration_id, bytes(m.data), m.channel) for m in read] == [
        (f.arbitration_id, f.data, f.bus) for f in frames]
    assert read[0].timestamp == pytest.approx(frames[0].t_ns / 1e9, abs=1e-6)
    by_topic = {}
    for obj in json_lines:
        assert set(obj) == {"topic", "t_ns", "message"}
        by_topic.setdefault(obj["topic"], []).append(obj)
    assert [o["message"]["text"] for o in by_topic["/nmea/ttyUSB0/raw"]] == [
        r.text for r in records if isinstance(r, NmeaSentence)]
    fixes = by_topic["/gnss/ttyUSB0/fix"]
    assert [o["message"]["latitude"] for o in fixes] == pytest.approx(
        [r.lat for r in records if isinstance(r, GnssFix)])
    assert fixes[0]["t_ns"] == T0 + 50_001
    assert by_topic["/diagnostics"][0]["message"]["message"] == "a diagnostic line"


def test_bad_sink_specs_are_clear_errors():
    with pytest.raises(TrasseError, match="unknown sink"):
        open_sink("carrier-pigeon")
    with pytest.raises(TrasseError, match="can:INTERFACE:CHANNEL"):
        open_sink("can:virtual")


def test_nmea_to_a_serial_port_via_pyserial(tmp_path):
    import os

    records = drive_records(300)
    path = write_recording(tmp_path / "nmea.mcap", records)
    master, slave = os.openpty()
    try:
        sink = open_sink(f"serial:{os.ttyname(slave)}:115200")
        try:
            stats = Player(path, sink, rate=None).run()
        finally:
            sink.close()
        received = b""
        while received.count(b"\r\n") < 3:
            received += os.read(master, 4096)
    finally:
        os.close(master)
        os.close(slave)
    sentences = [r.text for r in records if isinstance(r, NmeaSentence)]
    assert stats.delivered == 3
    assert received.decode().split("\r\n")[:3] == sentences


def test_mcap_sink_cuts_filters_and_merges_into_a_new_recording(tmp_path):
    from replay_fixtures import can_frames as frames_of

    from replay.reader import iter_timed
    from vehicle.recording import RecordingMetadata, RecordingWriter, read_metadata

    parts = []
    for i in range(2):
        path = tmp_path / f"seg{i}.mcap"
        with RecordingWriter(path, RecordingMetadata(source="logger",
                                                     vehicle_profile_name="bench")) as w:
            for frame in frames_of(100, t0=T0 + i * 100_000_000):
                w.write(frame)
            w.write_json("/vehicle/imu/signals", {"message": "x", "signals": {"speed_mps": 1.0}},
                         T0 + i * 100_000_000 + 5)
        parts.append(path)
    out = tmp_path / "cut.mcap"
    assert main(["replay", *map(str, parts), "--max", "--start", "0.05", "--end", "0.1499",
                 "--to", f"mcap:{out}"]) == 0
    got = list(iter_timed(out))
    assert [t for t, _topic, _r in got] == sorted(t for t, _topic, _r in got)
    cans = [r for _t, topic, r in got if topic == "/can/chassis/raw"]
    assert [f.t_ns for f in cans] == [T0 + k * 1_000_000 for k in range(50, 150)]
    assert [r for _t, topic, r in got if topic == "/vehicle/imu/signals"] == [
        ("/vehicle/imu/signals", {"message": "x", "signals": {"speed_mps": 1.0}})]
    meta = read_metadata(out)
    assert meta.vehicle_profile_name == "bench" and meta.extra["replayed_from"] == \
        "seg0.mcap,seg1.mcap"
    with pytest.raises(TrasseError, match="same file as the input"):
        from replay.cli_replay import _mcap_sink

        _mcap_sink(str(parts[0]), parts)


def test_can_sink_options_and_bus_selection(tmp_path):
    frames = can_frames(10, bus="chassis") + can_frames(10, t0=T0 + 500, bus="body", ident=0x300)
    path = write_recording(tmp_path / "two.mcap", sorted(frames, key=lambda f: f.t_ns))
    with can.Bus(interface="virtual", channel="trasse-two-buses") as listener:
        sink = open_sink("can:virtual:trasse-two-buses,name=body,receive_own_messages=false")
        try:
            stats = Player(path, sink, rate=None).run()
        finally:
            sink.close()
        got = []
        while (msg := listener.recv(timeout=0.3)) is not None:
            got.append(msg.arbitration_id)
    assert stats.messages == 20 and stats.delivered == 10
    assert got == [f.arbitration_id for f in frames if f.bus == "body"]
    with pytest.raises(TrasseError, match="not key=value"):
        open_sink("can:virtual:x,oops")
