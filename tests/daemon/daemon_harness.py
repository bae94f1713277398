"""Bench parts shared by the daemon's end-to-end tests: a pty GNSS receiver, the daemon as a
subprocess with systemd's environment, and a reader that uses only the stock ``mcap`` package."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time
import tty
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import can
import pynmea2
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from logger.daemon.cli_status import recorder_streams
from logger.daemon.status_client import StatusUnavailable, get_status

REPO = Path(__file__).resolve().parents[2]


class Pty:
    """A pseudo-terminal standing in for a USB GNSS receiver, reached through a symlink."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        with contextlib.suppress(FileNotFoundError):
            link.unlink()
        link.symlink_to(os.ttyname(self.slave))

    def write(self, sentence: str) -> None:
        os.write(self.master, sentence.encode() + b"\r\n")

    def unplug(self) -> None:
        self.link.unlink()
        os.close(self.master)
        os.close(self.slave)


def gga(i: int) -> str:
    """A valid GGA whose time field numbers the sentence (hhmmss from i, DGPS quality)."""
    t = f"{i // 3600 % 24:02d}{i // 60 % 60:02d}{i % 60:02d}.00"
    return str(pynmea2.GGA("GP", "GGA", (t, "4807.03800", "N", "01131.00000", "E", "2", "09",
                                         "0.9", "545.4", "M", "46.9", "M", "1.2", "0042")))


def matcher_config(town: Path, sources: str, extra: str = "") -> str:
    """A daemon configuration recording ``sources`` (a ``[sources]`` line) into ``rec`` with
    the matcher on ``town``; ``extra`` goes on in the ``[matcher]`` table."""
    return f"""
[recording]
output = "rec"
flush_interval_s = 0.2
[sources]
{sources}
[retention]
min_free_bytes = 0
[status]
socket = "run/status.sock"
[matcher]
enabled = true
map = "{town}"
{extra}
"""


def street_fixes(x0: float, epochs: int, step_m: float) -> list[list[str]]:
    """GGA + RMC per epoch east along Querstraße 1 of the bundled town (y = 0) from x = ``x0``
    m, ``step_m`` apart, DGPS, UTC 0.05 s apart (so 20 step_m per second)."""
    from vehicle.town import town_xy_to_lonlat

    t0 = datetime(2026, 6, 1, 12, 0, 0, tzinfo=UTC).timestamp()
    out = []
    for i in range(epochs):
        lon, lat = town_xy_to_lonlat(x0 + i * step_m, 0.0)
        t = datetime.fromtimestamp(t0 + i * 0.05, UTC)
        hms = t.strftime("%H%M%S") + f".{t.microsecond // 10000:02d}"
        la = f"{int(lat):02d}{(lat - int(lat)) * 60:08.5f}"
        lo = f"{int(lon):03d}{(lon - int(lon)) * 60:08.5f}"
        gga = pynmea2.GGA("GP", "GGA", (hms, la, "N", lo, "E", "2", "10", "0.8", "300.0", "M",
                                        "48.0", "M", "1.0", "0042"))
        speed_kn = f"{step_m * 20 / 0.514444:.2f}"
        rmc = pynmea2.RMC("GP", "RMC", (hms, "A", la, "N", lo, "E", speed_kn, "90.0",
                                        t.strftime("%d%m%y"), "", "", "D"))
        out.append([str(gga), str(rmc)])
    return out


class Daemon:
    """``trasse daemon`` as systemd runs it. ``prelude``: Python run in the daemon process
    first (e.g. to put a test engine in its engine table); ``wrap``: a command line the
    daemon is exec'd from (e.g. a shell that mounts a small tmpfs in a mount namespace; it
    must end with ``exec "$@"``)."""

    def __init__(self, tmp: Path, config_text: str, *, prelude: str | None = None,
                 wrap: list[str] | None = None) -> None:
        self.tmp = tmp
        self.config = tmp / "daemon.toml"
        self.config.write_text(config_text)
        self.socket = tmp / "run" / "status.sock"
        self.notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        with contextlib.suppress(FileNotFoundError):  # an earlier run's, in this directory
            (tmp / "notify.sock").unlink()
        self.notify.bind(str(tmp / "notify.sock"))
        self.notify.settimeout(0.2)
        self.notes: list[str] = []
        env = dict(os.environ, NOTIFY_SOCKET=str(tmp / "notify.sock"), WATCHDOG_USEC="1000000",
                   JOURNAL_STREAM="8:12345", PYTHONUNBUFFERED="1")
        env.pop("WATCHDOG_PID", None)
        self.stderr = open(tmp / "daemon.stderr", "w+")  # noqa: SIM115 - closed in close()
        python = [sys.executable, "-m", "trasse"] if prelude is None else [
            sys.executable, "-c", prelude + "\nimport runpy\n"
            "runpy.run_module('trasse', run_name='__main__', alter_sys=True)"]
        self.proc = subprocess.Popen(
            [*(wrap or []), *python, "daemon", "--config", str(self.config)],
            cwd=REPO, env=env, stderr=self.stderr, stdout=subprocess.DEVNULL)

    def wait_note(self, prefix: str, timeout: float = 20.0, alive: bool = True) -> str:
        """Wait for an sd_notify datagram starting with ``prefix``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for note in self.notes:
                if note.startswith(prefix):
                    self.notes.remove(note)
                    return note
            with contextlib.suppress(TimeoutError):
                self.notes.append(self.notify.recv(4096).decode())
            assert not alive or self.proc.poll() is None, self.log()
        raise AssertionError(f"no {prefix!r} from the daemon; got {self.notes}\n{self.log()}")

    def status(self) -> dict:
        return get_status(self.socket)

    def wait(self, what: str, cond, timeout: float = 20.0) -> dict:
        deadline = time.monotonic() + timeout
        status: dict = {}
        while time.monotonic() < deadline:
            with contextlib.suppress(StatusUnavailable):
                status = self.status()
                if cond(status):
                    return status
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {what}: {json.dumps(status)[:3000]}\n"
                             f"{self.log()}")

    def log(self) -> str:
        if not self.stderr.closed:
            self.stderr.flush()
        return (self.tmp / "daemon.stderr").read_text()

    def terminate(self, timeout: float = 30.0) -> int:
        """SIGTERM, as systemd stops the service; the daemon's exit code."""
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=timeout)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.notify.close()
        self.stderr.close()


@contextlib.contextmanager
def gnss_daemon(tmp: Path, config_text: str, **kw) -> Iterator[tuple[Daemon, Pty]]:
    """A daemon recording the pty GNSS receiver ``tmp/gps0``, ready and connected; killed
    and the receiver unplugged afterwards, however the test ends."""
    gps = Pty(tmp / "gps0")
    daemon = Daemon(tmp, config_text, **kw)
    try:
        daemon.wait_note("READY=1")
        daemon.wait("port connected", lambda s: port(s).get("connected"))
        yield daemon, gps
    finally:
        daemon.close()
        with contextlib.suppress(OSError):
            gps.unplug()


def bus_frames(status: dict) -> int:
    return sum(b.get("frames", 0) for _n, b in recorder_streams(status["recorder"], "can"))


def port(status: dict) -> dict:
    ((_name, p),) = recorder_streams(status["recorder"], "nmea")
    return p


def read_all(directory: Path) -> tuple[list[int], list[str], list[tuple[int, float]], int]:
    """CAN sequence numbers, NMEA texts, (id, speed) of speed frames, files: stock reader only."""
    seqs, texts, files = [], [], 0
    speeds: list[tuple[int, float]] = []
    protobuf = DecoderFactory()
    for path in sorted(directory.glob("*.mcap")):
        files += 1
        with open(path, "rb") as f:
            reader = make_reader(f)
            assert reader.get_summary() is not None, f"{path.name} was not finalised"
            for schema, channel, message in reader.iter_messages():
                if channel.topic.startswith("/can/") and channel.topic.endswith("/raw"):
                    frame = protobuf.decoder_for(channel.message_encoding, schema)(message.data)
                    if frame.id == 0x321:
                        seqs.append(struct.unpack(">Q", frame.data)[0])
                    elif frame.id == 0x1C0:
                        speeds.append((message.log_time, bytes(frame.data).hex()))
                elif channel.topic.startswith("/nmea/"):
                    texts.append(json.loads(message.data)["text"])
    return seqs, texts, speeds, files


def send(bus: can.BusABC, start: int, count: int, rate_hz: float = 2000.0) -> int:
    t0 = time.perf_counter()
    for k in range(count):
        bus.send(can.Message(arbitration_id=0x321, data=struct.pack(">Q", start + k),
                             is_extended_id=False))
        ahead = (k + 1) / rate_hz - (time.perf_counter() - t0)
        if ahead > 0.002:
            time.sleep(ahead)
    return start + count


