"""The daemon cannot be turned against its own host: no link followed where it creates a file,
no configuration others may write (as root), no code named by a configuration, owner-only
files, a status client that trusts only root or its own user, retention that keeps the drive.

Each attack is played for real: a planted symlink or hard link to a "root's file" (the
victim), a world-writable configuration checked as root (the tests run as root), a hostile
status server on a Unix socket, run as another user where that matters.
"""

from __future__ import annotations

import os
import shutil
import socket
import stat
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from logger.daemon import matching
from logger.daemon.config import (
    MATCH_ENGINES,
    ConfigError,
    check_trusted_file,
    load_config,
    parse_config,
    status_socket_candidates,
)
from logger.daemon.config import find_status_socket as find_socket
from logger.daemon.outputs import MatchOutputs
from logger.daemon.retention import Retention, recordings_oldest_first
from logger.daemon.service import MatchFile
from logger.daemon.status_client import MAX_REPLY_BYTES, StatusUnavailable, request
from logger.daemon.triggers import trim_recording
from vehicle.profile import load_profile
from vehicle.recording import RecordingWriter, read_records
from vehicle.records import CanFrame, MatchedPosition

REPO = Path(__file__).resolve().parents[2]
SECRET = b"root:the victim's content\n"
NOBODY = 65534

MINIMAL = """
[recording]
output = "rec"
[sources]
nmea = ["/dev/ttyUSB0:38400"]
"""


def trasse(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "trasse", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def victim(tmp_path) -> Path:
    """A file of root's the attacker wants the daemon to replace, append to or delete."""
    safe = tmp_path / "etc"
    safe.mkdir(mode=0o700)
    path = safe / "shadow"
    path.write_bytes(SECRET)
    return path


def intact(victim: Path) -> bool:
    return victim.is_file() and not victim.is_symlink() and victim.read_bytes() == SECRET


def shared_dir(path: Path) -> Path:
    """A directory every local user may write (as /tmp is, without the sticky bit)."""
    path.mkdir()
    os.chmod(path, 0o777)
    return path


def with_outputs(map_path: Path, **outputs: str) -> str:
    """A configuration with the matcher on and these ``[outputs]`` keys."""
    lines = "".join(f'{key} = "{value}"\n' for key, value in outputs.items())
    return MINIMAL + f'[matcher]\nenabled = true\nmap = "{map_path}"\n[outputs]\n{lines}'


def _match(i: int) -> MatchedPosition:
    return MatchedPosition(t_ns=1_767_225_600_000_000_000 + i * 10**8, lat=48.1, lon=11.5,
                           way_id=1, s_m=float(i), along_sigma_m=0.5, method="heading", p=0.0,
                           confidence=1.0, decided=True)


# ------------------------------------------------------------------ paths are never resolved


def test_config_paths_are_not_resolved_through_links(tmp_path, victim):
    shared = shared_dir(tmp_path / "shared")
    (shared / "gnss").symlink_to(victim)
    (shared / "m.jsonl").symlink_to(victim)
    text = with_outputs(victim, nmea_pty="shared/gnss", json_file="shared/m.jsonl")
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "daemon.toml").symlink_to(tmp_path / "daemon.toml")
    config = parse_config(text, tmp_path / "cfg" / "daemon.toml")
    # the paths as written, relative to the configuration's directory as named
    assert config.outputs.nmea_pty == tmp_path / "cfg" / "shared" / "gnss"
    config = parse_config(text, tmp_path / "daemon.toml")
    assert config.outputs.nmea_pty == shared / "gnss"  # not the victim
    assert config.outputs.json_file == shared / "m.jsonl"


def test_planted_links_never_redirect_an_output(tmp_path, victim):
    shared = shared_dir(tmp_path / "shared")
    (shared / "gnss").symlink_to(victim)
    (shared / "m.jsonl").symlink_to(victim)
    config = parse_config(with_outputs(victim, nmea_pty="shared/gnss", json_file="shared/m.jsonl",
                                       json_socket="run/m.sock"), tmp_path / "daemon.toml")
    outputs = MatchOutputs(config.outputs)
    try:
        for i in range(3):
            outputs.publish(_match(i))
        status = outputs.status()
    finally:
        outputs.close()
    assert intact(victim)
    assert "nmea_pty" in status["failed"] and "json_file" in status["failed"]
    assert "can be written" in status["failed"]["nmea_pty"] or "mode 0777" in \
        status["failed"]["nmea_pty"]
    assert "symlink" in status["failed"]["json_file"]
    assert status["json_socket"]["lines"] == 3  # the safe output runs on


def test_json_file_refuses_hard_links_and_foreign_files(tmp_path, victim):
    out = tmp_path / "out"
    out.mkdir()
    os.link(victim, out / "hard.jsonl")  # the same inode as root's file
    foreign = out / "foreign.jsonl"
    foreign.write_bytes(b"")
    os.chown(foreign, NOBODY, NOBODY)
    for name, why in (("hard.jsonl", "another hard link"), ("foreign.jsonl", "uid 65534")):
        outputs = MatchOutputs(parse_config(with_outputs(victim, json_file=f"out/{name}"),
                                            tmp_path / "daemon.toml").outputs)
        outputs.publish(_match(0))
        assert why in outputs.status()["failed"]["json_file"]
        outputs.close()
    assert intact(victim) and foreign.read_bytes() == b""


def test_nmea_link_never_replaces_a_file(tmp_path, victim):
    run = tmp_path / "run"
    run.mkdir(mode=0o700)
    (run / "gnss").write_bytes(b"not a link")
    config = parse_config(with_outputs(victim, nmea_pty="run/gnss"), tmp_path / "daemon.toml")
    outputs = MatchOutputs(config.outputs)
    outputs.close()
    assert "not a symlink" in outputs.failed["nmea_pty"]
    assert (run / "gnss").read_bytes() == b"not a link"
    # an old link of ours is replaced (atomically), and removed on close
    (run / "gnss").unlink()
    (run / "gnss").symlink_to("/dev/null")
    outputs = MatchOutputs(config.outputs)
    assert os.readlink(run / "gnss").startswith("/dev/pts/")
    outputs.close()
    assert not os.path.lexists(run / "gnss")


def test_companion_file_is_created_exclusively(tmp_path, victim):
    rec = tmp_path / "rec"
    rec.mkdir()
    recording = rec / "trasse-2026-01-01T00-00-00.mcap"
    companion = MatchFile.companion(recording)
    companion.symlink_to(victim)  # planted under the predictable name
    match_file = MatchFile(load_profile(None))
    match_file.follow(recording)
    with pytest.raises(Exception, match="exists already"):
        match_file.write(_match(0))
    match_file.write(_match(1))  # that file's matches are dropped, nothing else happens
    match_file.close()
    assert intact(victim) and companion.is_symlink()
    # a fresh name: created 0600 under the daemon's umask, readable with the stock reader
    old = os.umask(0o077)
    try:
        other = rec / "trasse-2026-01-01T01-00-00.mcap"
        match_file.follow(other)
        match_file.write(_match(2))
        match_file.close()
    finally:
        os.umask(old)
    assert stat.S_IMODE(MatchFile.companion(other).stat().st_mode) == 0o600
    assert [r.s_m for r in read_records(MatchFile.companion(other))
            if isinstance(r, MatchedPosition)] == [2.0]


def test_trim_never_writes_through_a_planted_temporary_name(tmp_path, victim):
    path = tmp_path / "trasse-a.mcap"
    with RecordingWriter(path) as w:
        for k in range(10):
            w.write_can(CanFrame(k * 10**8, "chassis", 0x100, bytes([k])))
    (tmp_path / f".{path.name}.trim").symlink_to(victim)  # the name the trim once used
    assert trim_recording(path, 5 * 10**8) == 5
    assert intact(victim)
    assert [r.t_ns for r in read_records(path) if isinstance(r, CanFrame)] == [
        k * 10**8 for k in range(5, 10)]


# ------------------------------------------------------------------ retention


def test_retention_never_follows_a_link(tmp_path, victim):
    rec = tmp_path / "rec"
    rec.mkdir()
    (rec / "aaa-evil.mcap").symlink_to(victim)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "x.mcap").write_bytes(b"x" * 100)
    (rec / "linked-dir").symlink_to(elsewhere)
    for i in range(3):
        path = rec / f"trasse-{i}.mcap"
        path.write_bytes(b"y" * 100)
        os.utime(path, ns=(10**18 + i * 10**9,) * 2)
    assert [p.name for p, _s in recordings_oldest_first(rec)] == [
        "trasse-0.mcap", "trasse-1.mcap", "trasse-2.mcap"]
    retention = Retention(_retention(min_free_bytes=1 << 62), rec)
    report = retention.enforce()
    assert [p.name for p in report.deleted] == ["trasse-0.mcap", "trasse-1.mcap"]
    assert intact(victim) and (elsewhere / "x.mcap").exists()


def test_retention_keeps_every_file_of_the_current_drive(tmp_path):
    rec = tmp_path / "rec"
    rec.mkdir()
    files = []
    for i, name in enumerate(["old-drive-1", "old-drive-2", "drive-a", "drive-b"]):
        path = rec / f"{name}.mcap"
        path.write_bytes(b"z" * 1000)
        os.utime(path, ns=(10**18 + i * 10**9,) * 2)
        files.append(path)
    companion = MatchFile.companion(files[2])
    companion.write_bytes(b"m" * 10)
    os.utime(companion, ns=(10**18 + 9 * 10**9,) * 2)  # newest in the directory
    retention = Retention(_retention(min_free_bytes=1 << 62), rec)
    # the daemon's protected list: the drive's files (a sealed one, the open one) and their
    # companions, spelt as the recorder spells them
    report = retention.enforce([str(files[2]), str(files[3]), str(companion)])
    assert [p.name for p in report.deleted] == ["old-drive-1.mcap", "old-drive-2.mcap"]
    assert report.short_bytes > 0 and report.protected_files == 3
    assert retention.status()["protected_files"] == 3


def _retention(**kw):
    from logger.daemon.config import RetentionConfig

    base = {"min_free_bytes": 0, "min_free_percent": 0.0, "max_total_bytes": None,
            "check_interval_s": 1.0}
    return RetentionConfig(**(base | kw))


# ------------------------------------------------------------------ trusted configuration


def test_root_refuses_a_configuration_others_can_write(tmp_path):
    config = tmp_path / "daemon.toml"
    config.write_text(MINIMAL)
    os.chmod(config, 0o644)
    check_trusted_file(config, "configuration", euid=0)
    os.chmod(config, 0o666)
    with pytest.raises(ConfigError, match="mode 0666, writable by group or others"):
        check_trusted_file(config, "configuration", euid=0)
    check_trusted_file(config, "configuration", euid=1000)  # not root: its own business
    os.chmod(config, 0o644)
    os.chown(config, NOBODY, 0)
    with pytest.raises(ConfigError, match="belongs to uid 65534"):
        check_trusted_file(config, "configuration", euid=0)
    os.chown(config, 0, 0)
    shared = shared_dir(tmp_path / "shared")  # anyone could swap the file in here
    (shared / "daemon.toml").write_text(MINIMAL)
    with pytest.raises(ConfigError, match="which someone other than root can change"):
        check_trusted_file(shared / "daemon.toml", "configuration", euid=0)
    os.chmod(shared, 0o1777)  # sticky, as /tmp: nobody else may rename our file
    check_trusted_file(shared / "daemon.toml", "configuration", euid=0)


@pytest.mark.skipif(os.geteuid() != 0, reason="the check applies to a daemon running as root")
def test_check_refuses_writable_config_or_profile_as_root(tmp_path):
    config = tmp_path / "daemon.toml"
    config.write_text(MINIMAL)
    os.chmod(config, 0o666)
    result = trasse("daemon", "--check", "--config", str(config))
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert f"{config}: configuration has mode 0666" in result.stderr
    os.chmod(config, 0o644)
    profile = tmp_path / "car.toml"
    profile.write_bytes((REPO / "vehicle" / "profiles" / "bench.toml").read_bytes()
                        if (REPO / "vehicle" / "profiles" / "bench.toml").exists()
                        else load_profile(None).text.encode())
    config.write_text(MINIMAL.replace('output = "rec"', 'output = "rec"\nprofile = "car.toml"'))
    os.chmod(profile, 0o646)
    result = trasse("daemon", "--check", "--config", str(config))
    assert result.returncode == 2, result.stderr
    assert "car.toml: vehicle profile has mode 0646" in result.stderr
    assert result.stderr.count("\n") == 1


def test_non_utf8_or_fifo_configuration_is_a_config_error(tmp_path):
    config = tmp_path / "daemon.toml"
    config.write_bytes(MINIMAL.encode() + b"# caf\xe9\n")
    with pytest.raises(ConfigError, match=r"daemon.toml: configuration is not UTF-8 text"):
        load_config(config)
    result = trasse("daemon", "--check", "--config", str(config))
    assert result.returncode == 2 and "not UTF-8" in result.stderr
    assert "Traceback" not in result.stderr
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)  # opening it for reading would block a daemon for ever
    with pytest.raises(ConfigError, match=r"fifo\.toml: configuration is not a regular file"):
        load_config(fifo)


# ------------------------------------------------------------------ engine, umask, matcher


def test_engine_is_only_one_of_the_projects_own(tmp_path):
    assert tuple(matching.ENGINES) == MATCH_ENGINES
    config = tmp_path / "daemon.toml"
    config.write_text(MINIMAL + f'[matcher]\nenabled = true\nmap = "{config}"\n'
                      'engine = "os:system"\n')
    result = trasse("daemon", "--check", "--config", str(config))
    assert result.returncode == 2
    assert "[matcher].engine: must be one of online, not 'os:system'" in result.stderr
    assert result.stderr.count("\n") == 1


def test_umask_key(tmp_path):
    def umask(value: str) -> int:
        return parse_config(MINIMAL.replace('output = "rec"', f'output = "rec"\numask = {value}'),
                            tmp_path / "d.toml").recording.umask

    assert parse_config(MINIMAL, tmp_path / "d.toml").recording.umask == 0o077
    assert umask('"0027"') == 0o027 and umask("0o027") == 0o027 and umask('"077"') == 0o077
    for bad in ('"0002"', '"0000"', '"9"', '"u=rwx"', "true", "0o1077"):
        with pytest.raises(ConfigError, match=r"\[recording\].umask: "):
            umask(bad)


def test_matcher_settings_reach_the_engine(tmp_path):
    from vehicle.town import write_town

    town = write_town(tmp_path / "town.osm")
    config = parse_config(MINIMAL + f"""
[matcher]
enabled = true
map = "{town}"
method = "heading"
window_m = 500
lane_offset_m = -1.75
fix_mode = "dr"
""", tmp_path / "daemon.toml")
    engine = matching.OnlineEngine(config.matcher, load_profile(None))
    assert engine.engine.config.method == "heading"
    assert engine.engine.config.window_m == 500.0
    assert engine.engine.config.lane_offset_m == -1.75  # left-hand traffic
    assert engine.engine.config.fix_mode == "dr"
    defaults = parse_config(MINIMAL, tmp_path / "daemon.toml").matcher
    # trasse match's defaults
    assert (defaults.window_m, defaults.lane_offset_m, defaults.fix_mode) == (300.0, 1.75, "gnss")
    for key, value in (("window_m", "10"), ("window_m", '"300"'), ("lane_offset_m", "20"),
                       ("fix_mode", '"kalman"')):
        with pytest.raises(ConfigError, match=rf"\[matcher\].{key}: must be"):
            parse_config(MINIMAL + f"[matcher]\n{key} = {value}\n", tmp_path / "daemon.toml")


# ------------------------------------------------------------------ trasse status


class HostileServer:
    """A Unix-socket server that answers every connection with ``reply(conn)``."""

    def __init__(self, path: Path, reply) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.bind(str(path))
        self.sock.listen(4)
        self.sent = 0
        self._stop = threading.Event()
        self._reply = reply
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            try:
                self._reply(self, conn)
            except OSError:
                pass
            finally:
                conn.close()

    def close(self) -> None:
        self._stop.set()
        self.sock.close()
        self._thread.join(5)


def stream_forever(server: HostileServer, conn: socket.socket) -> None:
    block = b"x" * 65536  # never a newline
    while not server._stop.is_set():
        conn.sendall(block)
        server.sent += len(block)


def trickle(server: HostileServer, conn: socket.socket) -> None:
    while not server._stop.is_set():
        conn.sendall(b"{")  # a byte now and then: no single read ever times out
        server.sent += 1
        time.sleep(0.05)


def test_status_caps_a_reply_that_never_ends(tmp_path):
    server = HostileServer(tmp_path / "s.sock", stream_forever)
    try:
        t0 = time.perf_counter()
        with pytest.raises(StatusUnavailable, match=f"exceeds {MAX_REPLY_BYTES} bytes"):
            request(tmp_path / "s.sock", timeout_s=30)
        assert time.perf_counter() - t0 < 10
    finally:
        server.close()


def test_status_timeout_bounds_the_whole_exchange(tmp_path):
    server = HostileServer(tmp_path / "s.sock", trickle)
    try:
        t0 = time.perf_counter()
        result = trasse("status", "--socket", str(tmp_path / "s.sock"), "--timeout", "2")
        elapsed = time.perf_counter() - t0
    finally:
        server.close()
    assert result.returncode == 1
    assert "no complete answer within 2.0 s" in result.stderr
    assert result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
    assert server.sent >= 10  # it did keep sending
    assert elapsed < 2 + 3  # 2 s of exchange plus the interpreter's start-up
    bad = trasse("status", "--socket", str(tmp_path / "s.sock"), "--timeout", "0")
    assert bad.returncode == 2 and "must be seconds > 0" in bad.stderr


SPOOF_SERVER = """
import json, os, socket, sys
sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
sock.bind(sys.argv[1])
os.chmod(sys.argv[1], 0o777)
sock.listen(1)
print("ready", flush=True)
while True:
    conn, _ = sock.accept()
    conn.recv(100)
    conn.sendall(json.dumps({"ok": True, "status": {"daemon": {"state": "spoofed"}}}).encode()
                 + b"\\n")
    conn.close()
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run the spoofer as nobody")
def test_status_refuses_a_socket_served_by_another_user():
    spool = Path(tempfile.mkdtemp(prefix="trasse-spoof-"))  # pytest's tmp_path is root-only
    os.chmod(spool, 0o777)
    path = spool / "status.sock"
    # the system interpreter: the test's own may sit where user nobody cannot enter
    python = "/usr/bin/python3" if os.access("/usr/bin/python3", os.X_OK) else sys.executable
    spoofer = subprocess.Popen([python, "-c", SPOOF_SERVER, str(path)], user=NOBODY,
                               group=NOBODY, stdout=subprocess.PIPE, text=True)
    try:
        assert spoofer.stdout.readline().strip() == "ready"
        assert path.stat().st_uid == NOBODY
        result = trasse("status", "--socket", str(path))
        assert result.returncode == 1
        assert "served by uid 65534, neither root nor you" in result.stderr
        assert "spoofed" not in result.stdout
    finally:
        spoofer.kill()
        spoofer.wait()
        shutil.rmtree(spool)


def test_status_looks_in_run_before_tmp(tmp_path, monkeypatch):
    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    monkeypatch.delenv("RUNTIME_DIRECTORY", raising=False)
    uid = 4000 + os.getpid() % 1000  # a /tmp/trasse-UID of this test's own
    monkeypatch.setattr(os, "getuid", lambda: uid)
    candidates = status_socket_candidates()
    assert candidates == [Path("/run/trasse/status.sock"),
                          Path(f"/tmp/trasse-{uid}/status.sock")]
    if Path("/run/trasse/status.sock").exists():
        pytest.skip("a real daemon answers on /run/trasse here")
    planted = Path(f"/tmp/trasse-{uid}")
    planted.mkdir(mode=0o700)
    try:
        sock = socket.socket(socket.AF_UNIX)
        sock.bind(str(planted / "status.sock"))
        os.chown(planted, NOBODY, NOBODY)  # someone else made it first
        assert find_socket() == Path("/run/trasse/status.sock")
        os.chown(planted, uid, uid)  # our own private directory: used
        assert find_socket() == planted / "status.sock"
        os.chmod(planted, 0o755)
        assert find_socket() == Path("/run/trasse/status.sock")
        sock.close()
    finally:
        for p in planted.iterdir():
            p.unlink()
        planted.rmdir()
