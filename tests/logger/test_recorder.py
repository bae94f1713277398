"""Recorder engine in-process: python-can virtual buses, real MCAP files read back by mcap."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

import can
import pytest
from mcap.reader import make_reader

from logger.output import file_name
from logger.recorder import Recorder
from tools.bench_traffic import expected_frame, frame_sequence
from vehicle.errors import RecordingError, TrasseError
from vehicle.profile import load_profile
from vehicle.recording import read_metadata, read_records
from vehicle.records import CanFrame, Diagnostic


def _send(channel: str, first: int, count: int, pause_every: int = 0) -> None:
    with can.Bus(interface="virtual", channel=channel) as bus:
        for seq in range(first, first + count):
            arb, data = expected_frame(seq)
            bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
            if pause_every and seq % pause_every == 0:
                time.sleep(0.002)


def _frames(paths: list[Path]) -> list[CanFrame]:
    return [r for p in paths for r in read_records(p) if isinstance(r, CanFrame)]


def _wait_for(predicate, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_records_frames_signals_metadata_and_hook(tmp_path):
    seen: list[object] = []
    out = tmp_path / "r.mcap"
    recorder = Recorder(["virtual:rec1,name=chassis"], [], out, profile=load_profile(),
                        on_record=seen.append)
    recorder.start()
    assert recorder.wait_connected()
    _send("rec1", 0, 800)
    # 800 frames + 300 decoded signal messages + the "started" diagnostic
    _wait_for(lambda: recorder.status()["messages"] >= 1101)
    status = recorder.status()
    recorder.stop()

    frames = _frames([out])
    assert [frame_sequence(f.data) for f in frames] == list(range(800))
    assert all(f.bus == "chassis" and f.arbitration_id == expected_frame(i)[0]
               for i, f in enumerate(frames))
    assert all(a.t_ns <= b.t_ns for a, b in itertools.pairwise(frames))
    # the stock mcap reader sees the layout's topics
    with open(out, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert {"/can/chassis/raw", "/can/chassis/signals", "/diagnostics"} <= topics
    signals = [r for r in read_records(out) if isinstance(r, tuple)]
    # ids 0x1A0, 0x1B0, 0x1C0 of every 8 are in the bench DBC
    assert len(signals) == 300
    assert {s[1]["message"] for s in signals} == {"WHEEL_PULSES", "YAW_RATE", "VEHICLE_SPEED"}
    meta = read_metadata(out)
    assert meta.vehicle_profile_name == "trasse bench"
    assert meta.dbc_files[0]["name"] == "trasse_bench.dbc" and len(meta.dbc_files[0]["sha256"]) \
        == 64
    assert meta.extra["recording_id"] == recorder.recording_id
    # the hook saw every record written, in order
    hooked = [r for r in seen if isinstance(r, CanFrame)]
    assert hooked == frames
    assert status["buses"]["chassis"]["connected"] and status["current_file"] == str(out)
    assert set(status) >= {"uptime_s", "buses", "ports", "current_file", "bytes_written",
                           "files"}


def test_error_frames_and_bus_off_go_to_diagnostics(tmp_path):
    out = tmp_path / "e.mcap"
    recorder = Recorder(["virtual:rec2"], [], out)
    recorder.start()
    assert recorder.wait_connected()
    with can.Bus(interface="virtual", channel="rec2") as bus:
        # controller: rx error passive, then bus-off, then restarted (SocketCAN error classes)
        bus.send(can.Message(arbitration_id=0x004, is_error_frame=True,
                             data=bytes([0, 0x10, 0, 0, 0, 0, 0, 0])))
        bus.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))
        bus.send(can.Message(arbitration_id=0x100, is_error_frame=True, data=bytes(8)))
    _wait_for(lambda: recorder.status()["buses"]["rec2"]["errors"] == 3)
    recorder.stop()
    diags = [r for r in read_records(out) if isinstance(r, Diagnostic)]
    kinds = [d.kind for d in diags if d.source == "can:rec2"]
    assert kinds[:3] == ["error_passive", "bus_off", "bus_recovered"]
    assert "error_frames" in kinds
    raw = [f for f in _frames([out]) if f.is_error_frame]
    assert [f.arbitration_id for f in raw] == [0x004, 0x040, 0x100]


def test_missing_source_is_retried_while_the_rest_records(tmp_path):
    out = tmp_path / "m.mcap"
    recorder = Recorder(["socketcan:trasse_missing0", "virtual:rec3"], [],
                        out)
    recorder.start()
    _wait_for(lambda: recorder.status()["buses"]["rec3"]["connected"])
    _send("rec3", 0, 50)
    _wait_for(lambda: recorder.status()["buses"]["rec3"]["frames"] == 50)
    status = recorder.status()
    recorder.stop()
    assert status["buses"]["trasse_missing0"]["state"] == "unavailable"
    assert len(_frames([out])) == 50
    diags = [r for r in read_records(out) if isinstance(r, Diagnostic)]
    unavailable = [d for d in diags if d.kind == "unavailable"]
    assert len(unavailable) == 1 and unavailable[0].source == "can:trasse_missing0"


def test_rotation_by_size_loses_and_duplicates_nothing(tmp_path):
    recorder = Recorder(["virtual:rec4"], [], tmp_path, rotate_bytes=40_000)
    recorder.start()
    assert recorder.wait_connected()
    _send("rec4", 0, 6000, pause_every=200)
    _wait_for(lambda: recorder.status()["buses"]["rec4"]["frames"] == 6000)
    recorder.stop()
    files = sorted(tmp_path.glob("*.mcap"))
    assert files == [Path(p) for p in recorder.status()["files"]]  # name order = time order
    assert len(files) >= 3
    seqs = [frame_sequence(f.data) for f in _frames(files)]
    assert seqs == list(range(6000))
    for path in files:  # every part is a complete, indexed file of its own
        with open(path, "rb") as f:
            assert make_reader(f).get_summary().statistics.message_count > 0
        assert read_metadata(path).extra["recording_id"] == recorder.recording_id


def test_rotation_by_duration_and_on_request(tmp_path):
    recorder = Recorder(["virtual:rec5"], [], tmp_path, rotate_seconds=0.3)
    recorder.start()
    assert recorder.wait_connected()
    _send("rec5", 0, 200, pause_every=10)  # 20 pauses of >= 2 ms
    time.sleep(0.35)
    _send("rec5", 200, 100)
    _wait_for(lambda: recorder.status()["buses"]["rec5"]["frames"] == 300)
    time.sleep(0.05)  # the writer has them too
    recorder.new_file()
    _wait_for(lambda: len(recorder.status()["files"]) >= 3)
    _send("rec5", 300, 100)
    _wait_for(lambda: recorder.status()["buses"]["rec5"]["frames"] == 400)
    recorder.stop()
    files = [Path(p) for p in recorder.status()["files"]]
    assert files == sorted(files)
    per_file = [[frame_sequence(f.data) for f in _frames([p])] for p in files]
    # (a last file may hold only the "stopped" diagnostic, written > 0.3 s later)
    assert [p for p in per_file if p] == [list(range(200)), list(range(200, 300)),
                                          list(range(300, 400))]


def test_single_file_cannot_rotate_and_bad_specs_are_named(tmp_path):
    with pytest.raises(RecordingError, match="directory"):
        Recorder(["virtual:x"], [], tmp_path / "one.mcap", rotate_bytes=10)
    recorder = Recorder(["virtual:x"], [], tmp_path / "one.mcap")
    with pytest.raises(RecordingError, match="single-file"):
        recorder.new_file()
    with pytest.raises(TrasseError, match="unknown python-can interface 'nope'"):
        Recorder(["nope:can0"], [], tmp_path)
    with pytest.raises(TrasseError, match="share the topic"):
        Recorder(["virtual:a,name=x", "virtual:b,name=x"], [], tmp_path)
    with pytest.raises(TrasseError, match="nothing to record"):
        Recorder([], [], tmp_path)


def test_file_names_sort_by_start_time():
    names = [file_name(t, i) for i, t in enumerate(
        [1_700_000_000_000_000_000, 1_700_000_000_123_000_000, 1_700_000_100_000_000_000], 1)]
    assert names == sorted(names)
    assert names[1] == "trasse-20231114T221320.123Z-0002.mcap"
