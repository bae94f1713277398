"""Status socket (owner-only, JSON lines), sd_notify datagrams, journald log lines."""

from __future__ import annotations

import json
import logging
import os
import socket
import stat
import time

import pytest

from logger.daemon.journal import JournalFormatter
from logger.daemon.status_client import StatusUnavailable, get_status, request
from logger.daemon.status_server import StatusServer, StatusSocketError
from logger.daemon.systemd import Notifier, watchdog_interval_s


def test_status_socket_is_owner_only_and_answers(tmp_path):
    path = tmp_path / "run" / "status.sock"
    server = StatusServer(path, lambda: {"uptime_s": 1.5, "buses": {"chassis": {"frames": 7}}})
    try:
        assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
        assert stat.S_IMODE(path.lstat().st_mode) == 0o600
        assert stat.S_ISSOCK(path.lstat().st_mode)
        assert get_status(path) == {"uptime_s": 1.5, "buses": {"chassis": {"frames": 7}}}
        assert request(path, "ping")["pid"] == os.getpid()
        with pytest.raises(StatusUnavailable, match="unknown command"):
            request(path, "reboot")
        # raw protocol: one JSON line in, one JSON line out
        with socket.socket(socket.AF_UNIX) as s:
            s.connect(str(path))
            s.sendall(b"not json\n")
            reply = json.loads(s.makefile().readline())
        assert reply["ok"] is False and "bad request" in reply["error"]
        # a second daemon on the same socket is refused
        with pytest.raises(StatusSocketError, match="already answering"):
            StatusServer(path, dict)
    finally:
        server.close()
    assert not path.exists()
    with pytest.raises(StatusUnavailable, match="no daemon socket"):
        get_status(path)


def test_status_socket_refuses_a_shared_directory(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir(mode=0o777)
    os.chmod(shared, 0o777)
    with pytest.raises(StatusSocketError, match="must be private"):
        StatusServer(shared / "status.sock", dict)


def test_stale_socket_is_replaced(tmp_path):
    path = tmp_path / "run" / "status.sock"
    path.parent.mkdir(mode=0o700)
    dead = socket.socket(socket.AF_UNIX)
    dead.bind(str(path))
    dead.close()  # a crashed daemon's leftover: exists, nobody listens
    server = StatusServer(path, lambda: {"fresh": True})
    try:
        assert get_status(path) == {"fresh": True}
    finally:
        server.close()


def test_no_network_listener_unless_configured(tmp_path):
    server = StatusServer(tmp_path / "r" / "s.sock", dict)
    try:
        assert server.tcp_address is None
    finally:
        server.close()
    server = StatusServer(tmp_path / "r" / "s.sock", lambda: {"x": 1}, listen=("127.0.0.1", 0))
    try:
        host, port = server.tcp_address
        with socket.create_connection((host, port), timeout=5) as s:
            s.sendall(b'{"command": "status"}\n')
            assert json.loads(s.makefile().readline())["status"] == {"x": 1}
    finally:
        server.close()


def test_sd_notify_datagrams(tmp_path, monkeypatch):
    address = str(tmp_path / "notify.sock")
    systemd = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    systemd.bind(address)
    systemd.settimeout(2)
    notifier = Notifier(address)
    assert notifier.ready("recording 2 sources")
    assert systemd.recv(4096) == b"READY=1\nSTATUS=recording 2 sources"
    assert notifier.watchdog()
    assert systemd.recv(4096) == b"WATCHDOG=1"
    assert notifier.reloading()
    lines = systemd.recv(4096).decode().split("\n")
    assert lines[0] == "RELOADING=1" and lines[1].startswith("MONOTONIC_USEC=")
    assert notifier.stopping()
    assert systemd.recv(4096) == b"STOPPING=1"
    systemd.close()
    assert notifier.status("gone") is False  # systemd went away: no exception
    notifier.close()

    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    assert Notifier().enabled is False and Notifier().ready() is False


def test_notify_never_blocks_when_nobody_reads(tmp_path):
    address = str(tmp_path / "notify.sock")
    systemd = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    systemd.bind(address)  # bound, never read: its queue fills after a few datagrams
    notifier = Notifier(address)
    t0 = time.perf_counter()
    sent = [notifier.watchdog() for _ in range(500)]
    assert time.perf_counter() - t0 < 10  # blocking would hang: generous under load
    assert sent[0] is True and sent[-1] is False  # dropped, not stuck
    systemd.close()


def test_abstract_notify_socket():
    name = f"trasse-test-{os.getpid()}"
    systemd = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    systemd.bind("\0" + name)
    systemd.settimeout(2)
    try:
        assert Notifier("@" + name).status("hello")
        assert systemd.recv(100) == b"STATUS=hello"
    finally:
        systemd.close()


def test_watchdog_interval(monkeypatch):
    monkeypatch.setenv("WATCHDOG_USEC", "30000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    assert watchdog_interval_s() == 15.0
    monkeypatch.setenv("WATCHDOG_PID", "1")  # meant for another process
    assert watchdog_interval_s() is None
    monkeypatch.delenv("WATCHDOG_USEC")
    assert watchdog_interval_s() is None


def test_journal_lines_carry_syslog_priority():
    formatter = JournalFormatter("%(name)s: %(message)s")

    def line(level: int, msg: str) -> str:
        return formatter.format(logging.LogRecord("trasse", level, __file__, 1, msg, None, None))

    assert line(logging.INFO, "recording") == "<6>trasse: recording"
    assert line(logging.WARNING, "retention") == "<4>trasse: retention"
    assert line(logging.ERROR, "a\nb") == "<3>trasse: a\n<3>b"
