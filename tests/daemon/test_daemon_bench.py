"""`trasse daemon` end to end on a bench: udp_multicast CAN + NMEA on a pseudo-terminal.

The daemon runs as a subprocess exactly as systemd would start it (NOTIFY_SOCKET, WATCHDOG_USEC,
JOURNAL_STREAM set); the test is the bench: it sends numbered CAN frames and NMEA sentences,
asks the daemon's status socket, pulls the serial port away and brings it back, sends SIGHUP
and SIGTERM, and then reads every file with the stock ``mcap`` reader (protobuf decoder from
mcap-protobuf-support, no trasse code) to check that nothing sent while the sources were
connected is missing or duplicated.
"""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import sys
import time

import can
import pytest
from daemon_harness import REPO, Daemon, Pty, bus_frames, gga, port, read_all, send

from logger.daemon.cli_status import recorder_streams
from vehicle.can_mapping import CanEncoder, CanSample
from vehicle.profile import load_profile

GROUP = "239.74.163.10"
pytestmark = [pytest.mark.netns, pytest.mark.slow]


# ------------------------------------------------------------------ the test


CONFIG = """
[recording]
output = "rec"
rotate_bytes = 0
rotate_seconds = 0
flush_interval_s = 0.2
[sources]
can = ["udp_multicast:{group},port=43321,name=bench"]
nmea = ["{gps}:38400"]
[retention]
min_free_bytes = 0
check_interval_s = 0.5
[status]
socket = "run/status.sock"
[log]
level = "info"
"""


def test_daemon_on_the_bench(tmp_path, private_netns):
    gps = Pty(tmp_path / "gps0")
    daemon = Daemon(tmp_path, CONFIG.format(group=GROUP, gps=tmp_path / "gps0"))
    sender = can.Bus(interface="udp_multicast", channel=GROUP, port=43321)
    try:
        ready = daemon.wait_note("READY=1")
        assert "STATUS=" in ready
        assert daemon.wait_note("WATCHDOG=1", timeout=5)
        daemon.wait("sources connected", lambda s: port(s).get("connected") and all(
            b.get("connected") for _n, b in recorder_streams(s["recorder"], "can")))
        first_file = daemon.status()["recorder"]["current_file"]

        # phase 1: CAN and NMEA
        seq, sentences = 0, []
        for i in range(20):
            sentences.append(gga(i))
            gps.write(sentences[-1])
        seq = send(sender, seq, 1000)
        daemon.wait("phase 1 recorded", lambda s: bus_frames(s) >= seq and
                    port(s).get("sentences", 0) >= 20)

        # the serial port goes away (USB unplug) and comes back as a new device
        gps.unplug()
        daemon.wait("port lost", lambda s: not port(s).get("connected"))
        seq = send(sender, seq, 500)  # CAN keeps recording meanwhile
        gps = Pty(tmp_path / "gps0")
        daemon.wait("port back", lambda s: port(s).get("connected"))
        for i in range(20, 40):
            sentences.append(gga(i))
            gps.write(sentences[-1])
        daemon.wait("phase 2 recorded", lambda s: bus_frames(s) >= seq and
                    port(s).get("sentences", 0) >= 40)

        # status over the socket, and the human form of `trasse status`
        status = daemon.status()
        assert status["daemon"]["state"] == "running"
        assert status["disk"]["free_bytes"] > 0
        assert port(status)["quality"] == "DGPS" and port(status)["dgps"] is True
        assert status["matcher"] == {"enabled": False}
        human = subprocess.run([sys.executable, "-m", "trasse", "status", "--socket",
                                str(daemon.socket)], cwd=REPO, capture_output=True, text=True,
                               timeout=30)
        assert human.returncode == 0, human.stderr
        assert "CAN      bench" in human.stdout and "DGPS" in human.stdout
        as_json = subprocess.run([sys.executable, "-m", "trasse", "status", "--json",
                                  "--socket", str(daemon.socket)], cwd=REPO,
                                 capture_output=True, text=True, timeout=30)
        assert json.loads(as_json.stdout)["daemon"]["pid"] == daemon.proc.pid

        # SIGHUP with a broken configuration: refused, the running one stays
        good = daemon.config.read_text()
        daemon.config.write_text(good.replace("[retention]", "[retention]\nmin_free = 1"))
        daemon.proc.send_signal(signal.SIGHUP)
        assert "reload refused" in daemon.wait_note("STATUS=reload refused")
        assert "[retention].min_free: unknown key" in daemon.log()
        assert daemon.status()["daemon"]["reloads"] == 0
        assert daemon.status()["recorder"]["current_file"] == first_file
        daemon.config.write_text(good)

        # SIGHUP: re-read the configuration, new file
        daemon.proc.send_signal(signal.SIGHUP)
        assert daemon.wait_note("RELOADING=1")
        daemon.wait_note("READY=1")
        status = daemon.wait("new file", lambda s: s["recorder"]["current_file"] != first_file
                             and s["daemon"]["reloads"] == 1)
        seq = send(sender, seq, 1000)
        for i in range(40, 50):
            sentences.append(gga(i))
            gps.write(sentences[-1])
        daemon.wait("phase 3 recorded", lambda s: bus_frames(s) >= seq and
                    port(s).get("sentences", 0) >= 50)

        # SIGHUP with changed recording settings: the recorder is restarted (new counters)
        daemon.config.write_text(good.replace("flush_interval_s = 0.2", "flush_interval_s = 0.3"))
        daemon.proc.send_signal(signal.SIGHUP)
        assert daemon.wait_note("RELOADING=1")
        daemon.wait_note("READY=1")
        daemon.wait("recorder restarted", lambda s: s["daemon"]["reloads"] == 2 and
                    port(s).get("connected") and bus_frames(s) == 0 and all(
                        b.get("connected") for _n, b in recorder_streams(s["recorder"], "can")))
        base = seq
        seq = send(sender, seq, 500)
        for i in range(50, 60):
            sentences.append(gga(i))
            gps.write(sentences[-1])
        daemon.wait("phase 4 recorded", lambda s: bus_frames(s) >= seq - base and
                    port(s).get("sentences", 0) >= 10)
        assert "restarting the recorder" in daemon.log()

        # SIGTERM: clean stop, every file finalised
        assert daemon.terminate() == 0, daemon.log()
        daemon.wait_note("STOPPING=1", timeout=2, alive=False)
        log = daemon.log()
        assert "<6>" in log and "Traceback" not in log  # journald priorities, no crash
        assert not daemon.socket.exists()
    finally:
        sender.shutdown()
        daemon.close()
        with contextlib.suppress(OSError):
            gps.unplug()

    seqs, texts, _speeds, files = read_all(tmp_path / "rec")
    assert files >= 3  # each SIGHUP started a new file
    assert sorted(seqs) == list(range(seq)), f"missing {sorted(set(range(seq)) - set(seqs))[:20]}"
    assert len(seqs) == len(set(seqs))  # no duplicate at a file boundary
    assert texts == sentences  # every sentence, in order, across the reconnect and the new file


TRIGGER_CONFIG = CONFIG.replace("[status]", """[trigger]
mode = "moving"
speed_source = "can"
min_speed_mps = 1.0
hold_s = 0.5
pre_s = 1.0
[status]""").replace("rotate_seconds = 0", "rotate_seconds = 0\nprofile = \"{profile}\"")


def test_moving_trigger_keeps_only_the_drive(tmp_path, private_netns):
    gps = Pty(tmp_path / "gps0")
    profile = load_profile()
    daemon = Daemon(tmp_path, TRIGGER_CONFIG.format(group=GROUP, gps=tmp_path / "gps0",
                                                    profile=profile.path))
    sender = can.Bus(interface="udp_multicast", channel=GROUP, port=43321)
    encoder = CanEncoder(profile, bus="bench")

    def speed_frames(speed_mps: float, seconds: float) -> None:
        for _ in range(int(seconds * 50)):
            (frame,) = [f for f in encoder.encode(CanSample(0, speed_mps=speed_mps))
                        if f.arbitration_id == 0x1C0]
            sender.send(can.Message(arbitration_id=0x1C0, data=frame.data,
                                    is_extended_id=False))
            time.sleep(0.02)

    try:
        daemon.wait_note("READY=1")
        daemon.wait("bus connected", lambda s: all(
            b.get("connected") for _n, b in recorder_streams(s["recorder"], "can")))
        speed_frames(0.0, 1.5)  # parked
        assert daemon.status()["trigger"]["active"] is False
        speed_frames(10.0, 2.0)  # driving
        # (waited for, not read at once: on a loaded machine the daemon may still be
        # working through the last frames when they have all been sent)
        daemon.wait("trigger active", lambda s: s["trigger"]["active"] is True, timeout=5.0)
        speed_frames(0.0, 2.0)  # parked again: lapses after hold_s
        daemon.wait("trigger lapsed", lambda s: not s["trigger"]["active"])
        assert daemon.terminate() == 0, daemon.log()
    finally:
        sender.shutdown()
        daemon.close()
        with contextlib.suppress(OSError):
            gps.unplug()

    decoder = profile.dbc.get_message_by_name("VEHICLE_SPEED")
    _seqs, _texts, speeds, files = read_all(tmp_path / "rec")
    values = [decoder.decode(bytes.fromhex(hexdata))["VEHICLE_SPEED"] for _t, hexdata in speeds]
    # the file open when the drive began, cut to its pre-roll, and the drive's file; the
    # parked file after the drive was deleted
    assert files == 2
    assert values.count(36.0) == 100  # every driving frame (10 m/s = 36 km/h) was kept
    # parked frames kept: pre-roll (1 s = 50 frames) + hold (0.5 s = 25) + a tick or two
    start = values.index(36.0)
    pre_roll_s = (speeds[start][0] - speeds[0][0]) / 1e9
    assert 0.8 <= pre_roll_s <= 1.0 and set(values[:start]) == {0.0}  # pre-roll before it
    assert values.count(0.0) <= 50 + 25 + 30


RETENTION_CONFIG = CONFIG.replace("rotate_bytes = 0", "rotate_bytes = 20000").replace(
    "min_free_bytes = 0", "min_free_bytes = 0\nmax_total_bytes = 100000")


def test_retention_deletes_oldest_closed_files_while_recording(tmp_path, private_netns):
    """The quota is met by deleting the earlier drive's files, oldest first, while the new
    drive records; the current drive's files are never deleted."""
    drives: list[list[str]] = []
    seq = 0
    for drive in range(2):  # each daemon run is one drive (mode "always")
        gps = Pty(tmp_path / "gps0")
        text = CONFIG if drive == 0 else RETENTION_CONFIG
        daemon = Daemon(tmp_path, text.replace("rotate_bytes = 0", "rotate_bytes = 20000")
                        .format(group=GROUP, gps=tmp_path / "gps0"))
        sender = can.Bus(interface="udp_multicast", channel=GROUP, port=43321)
        try:
            daemon.wait_note("READY=1")
            daemon.wait("bus connected", lambda s: all(
                b.get("connected") for _n, b in recorder_streams(s["recorder"], "can")))
            for _ in range(3):
                seq = send(sender, seq, 2000, rate_hz=4000)
            wanted_deletions = 3 if drive else 0
            status = daemon.wait("recorded", lambda s, n=6000, d=wanted_deletions:
                                 bus_frames(s) >= n and s["disk"]["deleted_files"] >= d)
            assert daemon.terminate() == 0, daemon.log()
            drives.append([str(p) for p in status["recorder"]["files"]])
        finally:
            sender.shutdown()
            daemon.close()
            with contextlib.suppress(OSError):
                gps.unplug()
        if drive == 1:
            assert "retention: deleted" in daemon.log()
    first, second = drives
    left = sorted(str(p) for p in (tmp_path / "rec").glob("*.mcap"))
    # the first drive's oldest files went, its newest stayed; the second drive is whole
    assert len(first) >= 5 and len(second) >= 4
    kept_first = [p for p in left if p in first]
    assert kept_first == first[len(first) - len(kept_first):] and len(kept_first) < len(first)
    assert all(p in left for p in second)
    seqs, _texts, _speeds, _files = read_all(tmp_path / "rec")
    assert seqs == list(range(seqs[0], seq))  # contiguous up to the last frame sent
    assert seqs[0] > 0
