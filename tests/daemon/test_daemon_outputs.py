"""Matched-position outputs: NMEA on a real pty read with pyserial, JSON lines on a socket."""

from __future__ import annotations

import json
import os
import socket
import stat
import threading

import pynmea2
import serial

from logger.daemon.config import OutputsConfig
from logger.daemon.outputs import MatchOutputs, nmea_sentences
from vehicle.records import MatchedPosition

T0 = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z


def _match(i: int, decided: bool = True) -> MatchedPosition:
    return MatchedPosition(t_ns=T0 + i * 100_000_000, lat=48.1173 + i * 1e-5,
                           lon=-11.5166 + i * 1e-5, way_id=42, s_m=10.0 + i * 1.5,
                           along_sigma_m=0.4, method="heading", p=0.0, confidence=0.9,
                           decided=decided, heading_deg=45.0)


def test_nmea_sentences_parse_back():
    gga, rmc = (pynmea2.parse(s) for s in nmea_sentences(_match(3), "GN", speed_mps=15.0))
    assert gga.talker == "GN" and gga.sentence_type == "GGA"
    assert abs(gga.latitude - 48.11733) < 1e-7 and abs(gga.longitude - (-11.51657)) < 1e-7
    assert gga.gps_qual == 1
    assert rmc.status == "A" and rmc.mode_indicator == "A"
    assert abs(float(rmc.spd_over_grnd) * 1852 / 3600 - 15.0) < 0.01
    assert float(rmc.true_course) == 45.0
    assert rmc.datestamp.isoformat() == "2026-01-01"
    assert rmc.timestamp.isoformat().startswith("00:00:00.3")
    undecided = pynmea2.parse(nmea_sentences(_match(0, decided=False))[0])
    assert undecided.gps_qual == 6  # estimated while the road is undecided


def test_pty_and_json_outputs(tmp_path):
    run = tmp_path / "run"
    config = OutputsConfig(nmea_pty=run / "gnss-matched", json_socket=run / "match.sock",
                           json_file=tmp_path / "match.jsonl")
    outputs = MatchOutputs(config)
    try:
        assert os.path.islink(config.nmea_pty)
        assert stat.S_IMODE(config.json_socket.lstat().st_mode) == 0o600
        port = serial.Serial(str(config.nmea_pty), 38400, timeout=2)  # like gpsd would
        client = socket.socket(socket.AF_UNIX)
        client.connect(str(config.json_socket))
        client.settimeout(2)
        outputs.poll()  # accepts the client
        for i in range(5):
            outputs.publish(_match(i))
        lines = [port.readline().decode().strip() for _ in range(10)]
        fixes = [pynmea2.parse(line) for line in lines]
        assert [f.sentence_type for f in fixes] == ["GGA", "RMC"] * 5
        assert abs(fixes[8].latitude - (48.1173 + 4e-5)) < 1e-7
        # speed from the matched arclength: 1.5 m per 0.1 s
        assert abs(float(fixes[9].spd_over_grnd) * 1852 / 3600 - 15.0) < 0.01
        stream = client.makefile()
        got = [json.loads(stream.readline()) for _ in range(5)]
        assert [g["s_m"] for g in got] == [10.0, 11.5, 13.0, 14.5, 16.0]
        assert [json.loads(x)["t_ns"] for x in config.json_file.read_text().splitlines()] == [
            T0 + i * 100_000_000 for i in range(5)]
        status = outputs.status()
        assert status["nmea_pty"]["sentences"] == 10
        assert status["json_socket"]["clients"] == 1 and status["json_file"]["lines"] == 5
        port.close()
        client.close()
    finally:
        outputs.close()
    assert not config.nmea_pty.exists() and not config.json_socket.exists()


def test_nobody_reading_never_blocks(tmp_path):
    outputs = MatchOutputs(OutputsConfig(nmea_pty=tmp_path / "r" / "pty",
                                         json_socket=tmp_path / "r" / "m.sock"))
    try:
        stalled = socket.socket(socket.AF_UNIX)
        stalled.connect(str(tmp_path / "r" / "m.sock"))  # connects, never reads
        # Blocking would hang forever, so the loop runs in a thread that must finish; the
        # limit is a hang detector, generous enough for a loaded machine (speed is benchmarked).
        publisher = threading.Thread(
            target=lambda: [outputs.publish(_match(i)) for i in range(20_000)], daemon=True)
        publisher.start()
        publisher.join(timeout=300)
        assert not publisher.is_alive(), "publish blocked on a reader that never reads"
        status = outputs.status()
        assert status["nmea_pty"]["backlog_flushes"] > 0
        assert status["json_socket"]["disconnected_slow"] == 1
        assert status["errors"] == 0
        stalled.close()
        # a reader arriving now gets fresh sentences, not a stale backlog from long ago
        port = serial.Serial(str(tmp_path / "r" / "pty"), timeout=2)
        port.reset_input_buffer()
        outputs.publish(_match(99_999))
        line = port.readline().decode()
        while not line.startswith("$GPGGA"):
            line = port.readline().decode()
        assert abs(pynmea2.parse(line.strip()).latitude - (48.1173 + 99_999e-5)) < 1e-6
        port.close()
    finally:
        outputs.close()
