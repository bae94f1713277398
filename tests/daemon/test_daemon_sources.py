"""Sources missing when the daemon starts are retried: it starts anyway and records them later."""

from __future__ import annotations

import contextlib
import json
import signal

import pytest
from daemon_harness import Daemon, Pty, gga, port, read_all
from mcap.reader import make_reader

from logger.daemon.cli_status import recorder_streams

pytestmark = pytest.mark.slow


def test_missing_sources_at_start_are_retried(tmp_path):
    # no SocketCAN on this machine: can9 cannot open; the GNSS port does not exist yet
    daemon = Daemon(tmp_path, f"""
[recording]
output = "rec"
flush_interval_s = 0.2
[sources]
can = ["socketcan:can9"]
nmea = ["{tmp_path / 'gps0'}:9600"]
[retention]
min_free_bytes = 0
[status]
socket = "run/status.sock"
""")
    gps = None
    try:
        daemon.wait_note("READY=1")  # ready although nothing can be opened yet
        status = daemon.wait("both missing", lambda s: not port(s).get("connected") and all(
            b["state"] == "unavailable" for _n, b in recorder_streams(s["recorder"], "can")))
        assert status["daemon"]["state"] == "running"
        gps = Pty(tmp_path / "gps0")  # the receiver is plugged in
        daemon.wait("port found", lambda s: port(s).get("connected"))
        sentences = [gga(i) for i in range(10)]
        for sentence in sentences:
            gps.write(sentence)
        daemon.wait("recorded", lambda s: port(s).get("sentences", 0) >= 10)
        assert daemon.terminate() == 0, daemon.log()
    finally:
        daemon.close()
        if gps is not None:
            with contextlib.suppress(OSError):
                gps.unplug()
    _seqs, texts, _speeds, _files = read_all(tmp_path / "rec")
    assert texts == sentences
    (path,) = (tmp_path / "rec").glob("*.mcap")
    with open(path, "rb") as f:
        kinds = [json.loads(m.data)["kind"] for _s, c, m in make_reader(f).iter_messages(
            topics=["/diagnostics"])]
    assert "unavailable" in kinds  # the missing bus is on record, not silently ignored


def test_reload_to_an_unusable_output_keeps_recording(tmp_path):
    gps = Pty(tmp_path / "gps0")
    text = f"""
[recording]
output = "rec"
flush_interval_s = 0.2
[sources]
nmea = ["{tmp_path / 'gps0'}:9600"]
[retention]
min_free_bytes = 0
[status]
socket = "run/status.sock"
"""
    daemon = Daemon(tmp_path, text)
    (tmp_path / "notadir").write_text("a file where the new output directory should be")
    try:
        daemon.wait_note("READY=1")
        daemon.wait("port", lambda s: port(s).get("connected"))
        sentences = [gga(i) for i in range(5)]
        for sentence in sentences:
            gps.write(sentence)
        daemon.wait("recorded", lambda s: port(s).get("sentences", 0) >= 5)
        daemon.config.write_text(text.replace('output = "rec"', 'output = "notadir"'))
        daemon.proc.send_signal(signal.SIGHUP)
        daemon.wait_note("READY=1")
        status = daemon.wait("reloaded", lambda s: s["daemon"]["reloads"] == 1
                             and port(s).get("connected"))
        assert status["recorder"]["current_file"].startswith(str(tmp_path / "rec"))
        assert "recorder cannot start with the new settings" in daemon.log()
        more = [gga(i) for i in range(5, 10)]
        for sentence in more:
            gps.write(sentence)
        daemon.wait("recorded after reload", lambda s: port(s).get("sentences", 0) >= 5)
        assert daemon.terminate() == 0, daemon.log()
    finally:
        daemon.close()
        with contextlib.suppress(OSError):
            gps.unplug()
    _seqs, texts, _speeds, _files = read_all(tmp_path / "rec")
    assert texts == sentences + more
