"""The hardened daemon as systemd runs it: SIGHUP never ends it, matching survives a reload,
its files are owner-only, and retention never deletes the drive it is recording (also on a
real full disk, a small tmpfs in a mount namespace).

GNSS only (NMEA on a pty), so no network namespace is needed.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial
from daemon_harness import REPO, Daemon, Pty, gga, gnss_daemon, port, read_all
from mcap.reader import make_reader
from test_daemon_matcher import config as matcher_config
from test_daemon_matcher import fixes

from vehicle.town import write_town

pytestmark = pytest.mark.slow

CONFIG = """
[recording]
output = "rec"
flush_interval_s = 0.2
rotate_bytes = 0
rotate_seconds = 0
{recording}
[sources]
nmea = ["{gps}:38400"]
[retention]
min_free_bytes = {min_free}
check_interval_s = 0.2
[status]
socket = "run/status.sock"
"""


def config(tmp: Path, recording: str = "", min_free: int = 0) -> str:
    return CONFIG.format(recording=recording, gps=tmp / "gps0", min_free=min_free)


def sighup(daemon: Daemon) -> None:
    daemon.proc.send_signal(signal.SIGHUP)


def refused(daemon: Daemon, why: str) -> None:
    sighup(daemon)
    note = daemon.wait_note("STATUS=reload refused")
    assert why in note, note
    status = daemon.status()
    assert status["daemon"]["reloads"] == 0 and status["daemon"]["state"] == "running"


def test_sighup_with_any_bad_file_keeps_the_running_config(tmp_path):
    good = config(tmp_path)
    profile = tmp_path / "car.toml"
    with gnss_daemon(tmp_path, good) as (daemon, gps):
        first = daemon.status()["recorder"]["current_file"]
        daemon.config.write_bytes(good.encode() + b"# caf\xe9 (Latin-1)\n")
        refused(daemon, "configuration is not UTF-8 text")
        profile.write_bytes(b'[vehicle]\nname = "\xff\xfe"\n')
        daemon.config.write_text(good.replace("{recording}", "").replace(
            'output = "rec"', 'output = "rec"\nprofile = "car.toml"'))
        refused(daemon, "car.toml")
        daemon.config.write_text(good.replace("[status]", '[matcher]\nengine = "os:system"\n'
                                              "[status]"))
        refused(daemon, "[matcher].engine: must be one of online")
        if os.geteuid() == 0:  # as root, a configuration others may write is refused
            daemon.config.write_text(good)
            os.chmod(daemon.config, 0o666)
            refused(daemon, "writable by group or others")
            os.chmod(daemon.config, 0o644)
        daemon.config.write_bytes(b"\x00\x01 not toml at all \xff")
        refused(daemon, "daemon.toml")
        for i in range(5):
            gps.write(gga(i))
        status = daemon.wait("still recording", lambda s: port(s).get("sentences", 0) >= 5)
        assert status["recorder"]["current_file"] == first  # nothing was applied
        daemon.config.write_text(good)
        sighup(daemon)
        daemon.wait_note("READY=1")
        daemon.wait("reloaded", lambda s: s["daemon"]["reloads"] == 1)
        assert daemon.terminate() == 0, daemon.log()
    assert "Traceback" not in daemon.log()
    _seqs, texts, _speeds, _files = read_all(tmp_path / "rec")
    assert texts == [gga(i) for i in range(5)]


def test_sighup_changing_matcher_and_outputs_keeps_matching(tmp_path):
    town = write_town(tmp_path / "town.osm")
    gps = Pty(tmp_path / "gps0")
    daemon = Daemon(tmp_path, matcher_config(tmp_path, town))
    epochs = fixes()
    try:
        daemon.wait_note("READY=1")
        daemon.wait("matcher ready", lambda s: port(s).get("connected")
                    and s["matcher"]["state"] == "running")
        for epoch in epochs[:50]:
            for sentence in epoch:
                gps.write(sentence)
            time.sleep(0.05)  # the fixes' own 20 Hz
        daemon.wait("matched", lambda s: s["matcher"]["matched"] >= 3)
        # change [matcher] and [outputs]: both restart, and stay on
        daemon.config.write_text(matcher_config(tmp_path, town, method="heading",
                                                json_file="match2.jsonl"))
        sighup(daemon)
        daemon.wait_note("READY=1")
        status = daemon.wait("matcher back", lambda s: s["daemon"]["reloads"] == 1 and
                             s["matcher"].get("state") == "running")
        assert status["matcher"]["enabled"] is True and status["matcher"]["method"] == "heading"
        assert "error" not in status["matcher"]
        outputs = status["outputs"]
        assert outputs["errors"] == 0 and "failed" not in outputs, outputs
        assert outputs["json_file"]["file"] == str(tmp_path / "match2.jsonl")
        assert outputs["nmea_pty"]["link"] == str(tmp_path / "out" / "gnss-matched")
        link = tmp_path / "out" / "gnss-matched"
        assert os.readlink(link).startswith("/dev/pts/")
        nav = serial.Serial(str(link), 38400, timeout=5)  # the new pty carries NMEA
        for epoch in epochs[50:]:
            for sentence in epoch:
                gps.write(sentence)
            time.sleep(0.05)  # the fixes' own 20 Hz
        status = daemon.wait("matched after reload", lambda s: s["matcher"]["matched"] >= 3
                             and s["matcher"]["queued"] == 0 and port(s)["fixes"] >= 119)
        line = nav.readline().decode()
        nav.close()
        assert line.startswith("$GP")
        after = status["matcher"]["matched"]
        assert daemon.terminate() == 0, daemon.log()
    finally:
        daemon.close()
        with contextlib.suppress(OSError):
            gps.unplug()
    assert len((tmp_path / "match2.jsonl").read_text().splitlines()) >= after
    # owner-only by default (umask 077): recordings, companions, the JSON lines, directories
    rec = tmp_path / "rec"
    assert stat.S_IMODE(rec.stat().st_mode) == 0o700
    assert stat.S_IMODE((tmp_path / "out").stat().st_mode) == 0o700
    made = [*rec.iterdir(), tmp_path / "match.jsonl", tmp_path / "match2.jsonl"]
    assert len(list(rec.glob("*.match.mcap"))) == 2  # one companion before, one after
    assert {stat.S_IMODE(p.stat().st_mode) for p in made} == {0o600}


def test_umask_key_lets_a_group_read(tmp_path):
    with gnss_daemon(tmp_path, config(tmp_path, recording='umask = "0027"')) as (daemon, gps):
        gps.write(gga(1))
        daemon.wait("recorded", lambda s: port(s).get("sentences", 0) >= 1)
        assert daemon.terminate() == 0, daemon.log()
    rec = tmp_path / "rec"
    assert stat.S_IMODE(rec.stat().st_mode) == 0o750
    assert {stat.S_IMODE(p.stat().st_mode) for p in rec.iterdir()} == {0o640}


def test_daemon_refuses_a_recording_directory_others_can_write(tmp_path):
    rec = tmp_path / "rec"
    rec.mkdir()
    os.chmod(rec, 0o777)
    daemon = Daemon(tmp_path, config(tmp_path))
    try:
        assert daemon.proc.wait(timeout=30) == 2  # a configuration error: no restart loop
    finally:
        daemon.close()
    assert "[recording].output" in daemon.log() and "chmod go-w" in daemon.log()
    assert list(rec.iterdir()) == []
    check = subprocess.run([sys.executable, "-m", "trasse", "daemon", "--check", "--config",
                            str(daemon.config)], cwd=REPO, capture_output=True, text=True,
                           timeout=60)
    assert check.returncode == 2 and "chmod go-w" in check.stderr


def _old_drive_file(path: Path) -> Path:
    """A closed recording of an earlier drive (a day older than anything now)."""
    from vehicle.recording import RecordingWriter

    with RecordingWriter(path) as w:
        w.write_nmea(_nmea("old"))
    day_ago = time.time_ns() - 86400 * 10**9
    os.utime(path, ns=(day_ago, day_ago))
    return path


def _nmea(port_name: str):
    from vehicle.records import NmeaSentence

    return NmeaSentence(t_ns=1, port=port_name, text=gga(0))


def test_retention_never_deletes_the_current_drive(tmp_path):
    # a threshold no disk meets: retention deletes all it may, every 0.2 s
    rec = tmp_path / "rec"
    rec.mkdir()
    old = _old_drive_file(rec / "trasse-old-drive.mcap")
    sent = []
    with gnss_daemon(tmp_path, config(tmp_path, min_free=1 << 62)) as (daemon, gps):
        for part in range(3):  # three files of one drive: two sealed by SIGHUP, one open
            for i in range(5):
                sent.append(gga(part * 5 + i))
                gps.write(sent[-1])
            n = len(sent)
            daemon.wait("recorded", lambda s, n=n: port(s).get("sentences", 0) >= n)
            if part < 2:
                sighup(daemon)
                daemon.wait_note("READY=1")
        time.sleep(1.5)  # several retention passes after the last file was sealed
        status = daemon.status()
        assert status["disk"]["deleted_files"] == 1, status["disk"]  # the earlier drive's
        assert status["disk"]["short_bytes"] > 0 and status["disk"]["protected_files"] == 3
        assert daemon.terminate() == 0, daemon.log()
    assert not old.exists()
    _seqs, texts, _speeds, files = read_all(rec)
    assert files == 3 and texts == sent  # the whole drive is there


def _mount_namespaces_work() -> bool:
    return shutil.which("unshare") is not None and subprocess.run(
        ["unshare", "-m", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _mount_namespaces_work(),
                    reason="needs mount namespaces (unshare -m) for a small tmpfs")
def test_full_disk_never_deletes_the_file_it_just_sealed(tmp_path):
    """rotate_bytes = 0 on a full disk: the recorder seals the drive's one file; retention
    deletes the earlier drive's file to make room, never the sealed one."""
    rec = tmp_path / "rec"
    rec.mkdir()
    old = _old_drive_file(tmp_path / "trasse-old-drive.mcap")
    # the recording directory is a 256 kB tmpfs in the daemon's own mount namespace, holding
    # one file of an earlier drive; the test sees it through /proc/PID/root
    wrap = ["unshare", "-m", "sh", "-c", 'mount -t tmpfs -o size=256k,mode=0700 tmpfs "$0" '
            '&& cp -p "$1" "$0"/ && shift && exec "$@"', str(rec), str(old)]
    with gnss_daemon(tmp_path, config(tmp_path, min_free=48 * 1024), wrap=wrap) as (daemon,
                                                                                     gps):
        view = Path(f"/proc/{daemon.proc.pid}/root") / str(rec).lstrip("/")
        first = daemon.status()["recorder"]["current_file"]
        assert {p.name for p in view.iterdir()} == {old.name, Path(first).name}
        i = 0
        deadline = time.monotonic() + 60
        # a receiver's UART does not wait for a reader: once the daemon's restarted recorder
        # reads no more, sentences are lost rather than the test blocked on a full pty
        os.set_blocking(gps.master, False)
        while daemon.status()["daemon"]["recorder_restarts"] == 0:  # until the disk is full
            assert time.monotonic() < deadline, daemon.log()
            for _ in range(50):
                with contextlib.suppress(BlockingIOError):
                    gps.write(gga(i) + " " + "x" * 60)
                i += 1
            time.sleep(0.05)
        time.sleep(2.0)  # ten retention passes after the sealing
        names = {p.name for p in view.iterdir()}
        assert Path(first).name in names, (names, daemon.log())
        assert old.name not in names  # the earlier drive made room
        with open(view / Path(first).name, "rb") as f:  # sealed: a valid file (its footer
            # has no summary, so the stock reader scans the complete chunks)
            count = sum(1 for _ in make_reader(f).iter_messages(topics=["/nmea/gps0/raw"]))
        assert count > 100
        assert daemon.status()["daemon"]["state"] == "running"
        assert daemon.terminate() == 0, daemon.log()
