"""`trasse record` / `trasse recover` through the real CLI dispatcher, and the status line."""

from __future__ import annotations

import os
import signal
import threading
import time

import can
import pytest

from logger.status import format_status, parse_duration, parse_size
from tools.bench_traffic import expected_frame, nmea_epoch
from trasse.cli import main
from vehicle import layout
from vehicle.recording import iter_raw


def test_record_several_buses_and_ports_until_sigint(tmp_path, capsys):
    ptys = [os.openpty() for _ in range(2)]
    ttys = [os.ttyname(slave) for _master, slave in ptys]
    out = tmp_path / "multi.mcap"

    def drive() -> None:
        deadline = time.monotonic() + 30
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.05)  # the recorder has started once its file exists
        time.sleep(1.0)  # and opened its sources soon after
        with can.Bus(interface="virtual", channel="cliA") as a, \
                can.Bus(interface="virtual", channel="cliB") as b:
            for seq in range(100):
                arb, data = expected_frame(seq)
                a.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
                b.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        for master, _slave in ptys:
            os.write(master, "".join(s + "\r\n" for s in nmea_epoch(0) + nmea_epoch(1))
                     .encode())
        time.sleep(0.8)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=drive, daemon=True).start()
    code = main(["record", "--can", "virtual:cliA", "--can", "virtual:cliB,name=rear",
                 "--nmea", f"{ttys[0]}:115200", "--nmea", ttys[1], "-o", str(out),
                 "--status-interval", "0.3"])
    for master, slave in ptys:
        os.close(master)
        os.close(slave)
    assert code == 0
    counts: dict[str, int] = {}
    for channel, _message in iter_raw(out):
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts["/can/cliA/raw"] == 100 and counts["/can/rear/raw"] == 100
    assert all(counts[layout.nmea_raw_topic(t)] == 4 and counts[layout.gnss_fix_topic(t)] == 2
               for t in ttys)
    err = capsys.readouterr().err
    assert "cliA" in err and "fr/s" in err and "DGPS" in err
    assert f"messages in 1 file: {out}" in err


def test_cli_errors_are_one_clear_line(tmp_path, capsys):
    assert main(["record", "-o", str(tmp_path / "x.mcap")]) == 1
    assert "nothing to record" in capsys.readouterr().err
    assert main(["record", "--can", "bogus", "-o", str(tmp_path / "x.mcap")]) == 2
    assert "expected INTERFACE:CHANNEL" in capsys.readouterr().err
    assert main(["recover", str(tmp_path / "missing.mcap"), "-o", str(tmp_path / "y.mcap")]) == 1
    assert "no such file" in capsys.readouterr().err


def test_status_line_and_units():
    line = format_status({
        "uptime_s": 3723.5, "bytes_written": 12_345_678, "current_file": "/r/trasse-1.mcap",
        "buses": {"chassis": {"frames_per_s": 2001.4, "drops": 3, "errors": 0,
                              "state": "active"},
                  "body": {"frames_per_s": 0, "state": "bus_off", "errors": 5}},
        "ports": {"/dev/ttyUSB0": {"connected": True, "fixes": 83, "quality": "DGPS",
                                   "dgps": True, "correction_age_s": 1.24},
                  "/dev/ttyUSB1": {"connected": False}}})
    assert line == ("01:02:03 | chassis 2001 fr/s DROPS 3 | body 0 fr/s err 5 BUS_OFF | "
                    "/dev/ttyUSB0 fixes 83 DGPS age 1.2s | /dev/ttyUSB1 DISCONNECTED | "
                    "12.3 MB trasse-1.mcap")
    assert parse_size("512M") == 512 << 20 and parse_size("2GiB") == 2 << 30
    assert parse_size("1000") == 1000
    assert parse_duration("10m") == 600 and parse_duration("90") == 90
    assert parse_duration("1h") == 3600 and parse_duration("2min") == 120
    with pytest.raises(ValueError, match="not a size"):
        parse_size("lots")
    with pytest.raises(ValueError, match="duration must be > 0"):
        parse_duration("0s")


def test_sighup_starts_a_new_file_and_sigterm_finishes(tmp_path):
    out = tmp_path / "dir"

    def drive() -> None:
        deadline = time.monotonic() + 30
        while not any(out.glob("*.mcap")) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)
        with can.Bus(interface="virtual", channel="cliH") as bus:
            for seq in range(50):
                bus.send(can.Message(arbitration_id=0x300, data=expected_frame(seq)[1]))
            time.sleep(0.3)
            os.kill(os.getpid(), signal.SIGHUP)
            time.sleep(0.3)
            for seq in range(50, 80):
                bus.send(can.Message(arbitration_id=0x300, data=expected_frame(seq)[1]))
            time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=drive, daemon=True).start()
    assert main(["record", "--can", "virtual:cliH", "-o", str(out), "--status-interval",
                 "0"]) == 0
    files = sorted(out.glob("*.mcap"))
    per_file = [sum(1 for c, _m in iter_raw(f) if c.topic == "/can/cliH/raw") for f in files]
    assert per_file == [50, 30]
