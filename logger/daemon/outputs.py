"""Where the matched position goes besides the MCAP: NMEA on a pty, JSON lines on a socket/file.

* **NMEA on a pseudo-terminal**: navigation programs and gpsd read a serial port, so the
  daemon opens a pty and points a symlink (``[outputs].nmea_pty``) at its slave side; it
  writes GGA + RMC for every matched epoch (``gpsd -n /run/trasse/gnss-matched``). The link
  is made only in a directory of the daemon's own that nobody else may write (created 0700;
  an existing one may be 0750 so a reader in the daemon's group can enter it), and it never
  replaces anything but a symlink. GGA fix
  quality is 1 (GPS) when the matcher has decided the road and 6 (estimated) while it has
  not; RMC's mode indicator says the same (A / E).
* **JSON lines**: one :func:`vehicle.layout.match_to_json` object per line, to every client
  of a Unix socket (``[outputs].json_socket``, owner-only like the status socket) and/or
  appended to a file (``[outputs].json_file``, opened with ``O_NOFOLLOW`` and refused unless
  it is a plain file of our own with no other hard link: a link planted there cannot make
  the daemon append to someone else's file).

Neither may slow the daemon down: writes never block; a reader that falls behind loses the
oldest data (pty: unread input is flushed; socket: a client whose backlog exceeds a bound is
disconnected), and every loss is counted in the status. An output that cannot be opened is
logged and left off; the others run.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
import socket
import stat
import termios
import threading
import tty
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

import pynmea2

from logger.daemon.config import OutputsConfig
from logger.daemon.status_server import private_dir, remove_stale_socket
from vehicle import layout
from vehicle.errors import TrasseError
from vehicle.records import MatchedPosition

log = logging.getLogger("trasse.outputs")

MAX_CLIENT_BACKLOG_BYTES = 256 * 1024
MPS_PER_KNOT = 1852.0 / 3600.0


class OutputError(TrasseError):
    """An output cannot be created safely (a planted link, a foreign file, a shared folder)."""


def _degrees_minutes(value: float, width: int) -> str:
    degrees = int(abs(value))
    minutes = (abs(value) - degrees) * 60.0
    if round(minutes, 5) >= 60.0:  # 59.999996' must not print as 60.00000'
        degrees, minutes = degrees + 1, 0.0
    return f"{degrees:0{width}d}{minutes:08.5f}"


def nmea_sentences(match: MatchedPosition, talker: str = "GP",
                   speed_mps: float | None = None) -> list[str]:
    """GGA and RMC sentences (with checksums) for one matched epoch."""
    t = datetime.fromtimestamp(match.t_ns / 1e9, tz=UTC)
    hms = t.strftime("%H%M%S") + f".{t.microsecond // 10000:02d}"
    lat = _degrees_minutes(match.lat, 2)
    lon = _degrees_minutes(match.lon, 3)
    ns = "N" if match.lat >= 0 else "S"
    ew = "E" if match.lon >= 0 else "W"
    quality, mode = ("1", "A") if match.decided else ("6", "E")
    gga = pynmea2.GGA(talker, "GGA", (hms, lat, ns, lon, ew, quality, "", "", "", "M", "",
                                      "M", "", ""))
    speed = "" if speed_mps is None else f"{speed_mps / MPS_PER_KNOT:.2f}"
    course = "" if match.heading_deg is None else f"{match.heading_deg % 360.0:.1f}"
    rmc = pynmea2.RMC(talker, "RMC", (hms, "A", lat, ns, lon, ew, speed, course,
                                      t.strftime("%d%m%y"), "", "", mode))
    return [str(gga), str(rmc)]


class NmeaPty:
    """A pseudo-terminal whose slave (reached through a symlink) carries matched NMEA."""

    def __init__(self, link: Path, talker: str = "GP") -> None:
        self.link = link
        self.talker = talker
        self.master, self._slave = os.openpty()
        # We hold the slave open ourselves: readers may come and go without the master
        # seeing a hang-up, and we can flush what nobody read (tcflush below).
        tty.setraw(self._slave)
        os.set_blocking(self.master, False)
        self.slave_name = os.ttyname(self._slave)
        try:
            self._make_link()
        except BaseException:
            self.close()
            raise
        self.sentences = 0
        self.flushed = 0
        self._last: MatchedPosition | None = None

    def _make_link(self) -> None:
        link = self.link
        private_dir(link.parent, group_may_read=True)
        with contextlib.suppress(FileNotFoundError):
            if not stat.S_ISLNK(os.lstat(link).st_mode):
                raise OutputError(f"{link} exists and is not a symlink; not replacing it")
        # symlink() never follows or reuses an existing name, rename() replaces the link
        # itself, not what it points to; atomic: a reader never sees the link missing
        tmp = link.with_name(f".{link.name}.{os.getpid()}.{secrets.token_hex(4)}")
        os.symlink(self.slave_name, tmp)
        try:
            os.replace(tmp, link)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise

    def _speed(self, match: MatchedPosition) -> float | None:
        last, self._last = self._last, match
        if last is None or match.t_ns <= last.t_ns or last.way_id is None:
            return None
        ds = match.s_m - last.s_m  # along the matched route: only meaningful while on it
        return ds / ((match.t_ns - last.t_ns) / 1e9) if ds >= 0 else None

    def publish(self, match: MatchedPosition) -> None:
        data = "".join(s + "\r\n" for s in nmea_sentences(match, self.talker,
                                                          self._speed(match))).encode()
        try:
            os.write(self.master, data)
        except BlockingIOError:
            # Nobody reads: drop the stale backlog so a reader that comes later gets now.
            termios.tcflush(self._slave, termios.TCIFLUSH)
            self.flushed += 1
            with contextlib.suppress(BlockingIOError):
                os.write(self.master, data)
        self.sentences += 2

    def status(self) -> dict[str, Any]:
        return {"link": str(self.link), "pty": self.slave_name, "sentences": self.sentences,
                "backlog_flushes": self.flushed}

    def close(self) -> None:
        with contextlib.suppress(OSError):
            if os.readlink(self.link) == self.slave_name:
                self.link.unlink()
        for fd in (self.master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class JsonLineSocket:
    """A Unix socket that streams one JSON object per line to every connected client."""

    def __init__(self, path: Path) -> None:
        self.path = path
        private_dir(path.parent)
        remove_stale_socket(path)
        self._server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)
        try:
            self._server.bind(str(path))
        finally:
            os.umask(old)
        os.chmod(path, 0o600)
        self._server.listen(8)
        self._server.setblocking(False)
        self._clients: dict[socket.socket, bytearray] = {}
        self.lines = 0
        self.disconnected_slow = 0

    def poll(self) -> None:
        """Accept waiting clients (called on every publish and by the supervisor's tick)."""
        while True:
            try:
                client, _ = self._server.accept()
            except (BlockingIOError, InterruptedError):
                return
            client.setblocking(False)
            self._clients[client] = bytearray()

    def publish(self, line: bytes) -> None:
        self.poll()
        self.lines += 1
        for client, backlog in list(self._clients.items()):
            backlog += line
            try:
                sent = client.send(backlog)
            except BlockingIOError:
                sent = 0
            except OSError:  # reader went away
                self._drop(client)
                continue
            del backlog[:sent]
            if len(backlog) > MAX_CLIENT_BACKLOG_BYTES:
                log.warning("json stream: client %d bytes behind, disconnected", len(backlog))
                self.disconnected_slow += 1
                self._drop(client)

    def _drop(self, client: socket.socket) -> None:
        self._clients.pop(client, None)
        client.close()

    def status(self) -> dict[str, Any]:
        return {"socket": str(self.path), "clients": len(self._clients), "lines": self.lines,
                "disconnected_slow": self.disconnected_slow}

    def close(self) -> None:
        for client in list(self._clients):
            self._drop(client)
        self._server.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


class JsonLineFile:
    """Appends the same JSON lines to a file (flushed per line: ``tail -f`` works)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        flags = (os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
                 | os.O_NONBLOCK)  # non-blocking: a FIFO planted there must not hang us
        try:
            fd = os.open(path, flags, 0o666)  # the umask makes it 0600 by default
        except OSError as exc:
            if os.path.islink(path):
                raise OutputError(f"{path} is a symlink; the daemon does not follow it") from None
            raise OutputError(f"{path}: cannot open: {exc.strerror or exc}") from None
        st = os.fstat(fd)
        problem = ("is not a regular file" if not stat.S_ISREG(st.st_mode) else
                   f"belongs to uid {st.st_uid}, not to us" if st.st_uid != os.geteuid() else
                   "has another hard link" if st.st_nlink != 1 else None)
        if problem:
            os.close(fd)
            raise OutputError(f"{path} {problem}; not appending to it")
        os.set_blocking(fd, True)
        self._file: IO[bytes] = os.fdopen(fd, "ab")
        self.lines = 0

    def publish(self, line: bytes) -> None:
        self._file.write(line)
        self._file.flush()
        self.lines += 1

    def status(self) -> dict[str, Any]:
        return {"file": str(self.path), "lines": self.lines}

    def close(self) -> None:
        self._file.close()


class MatchOutputs:
    """Fans one matched position out to every configured output; one failing output is
    logged and disabled, the others keep going. Thread-safe: the matcher thread publishes,
    the supervisor polls and reads the status."""

    def __init__(self, config: OutputsConfig) -> None:
        self.errors = 0
        self.failed: dict[str, str] = {}  # output key -> why it could not be opened
        self._lock = threading.Lock()
        self._nmea = self._open("nmea_pty", lambda p: NmeaPty(p, config.nmea_talker),
                                config.nmea_pty)
        self._sinks: list[JsonLineSocket | JsonLineFile] = [
            sink for sink in (self._open("json_socket", JsonLineSocket, config.json_socket),
                              self._open("json_file", JsonLineFile, config.json_file))
            if sink is not None]

    def _open(self, key: str, make: Any, path: Path | None) -> Any:
        if path is None:
            return None
        try:
            return make(path)
        except (TrasseError, OSError) as exc:
            message = str(exc) if isinstance(exc, TrasseError) else f"{path}: {exc}"
            self.failed[key] = message
            self.errors += 1
            log.error("output [outputs].%s off: %s", key, message)
            return None

    def publish(self, match: MatchedPosition) -> None:
        line = json.dumps(layout.match_to_json(match), separators=(",", ":")).encode() + b"\n"
        with self._lock:
            self._publish(match, line)

    def _publish(self, match: MatchedPosition, line: bytes) -> None:
        for sink in [self._nmea, *self._sinks]:
            if sink is None:
                continue
            try:
                sink.publish(match if sink is self._nmea else line)
            except Exception as exc:
                self.errors += 1
                log.error("output %s failed, disabled: %s", type(sink).__name__, exc)
                self._disable(sink)

    def _disable(self, sink: object) -> None:
        if sink is self._nmea:
            self._nmea = None
        else:
            self._sinks.remove(sink)
        with contextlib.suppress(Exception):
            sink.close()

    def poll(self) -> None:
        with self._lock:
            for sink in self._sinks:
                if isinstance(sink, JsonLineSocket):
                    sink.poll()

    def status(self) -> dict[str, Any]:
        with self._lock:
            return self._status()

    def _status(self) -> dict[str, Any]:
        out: dict[str, Any] = {"errors": self.errors}
        if self.failed:
            out["failed"] = dict(self.failed)
        if self._nmea is not None:
            out["nmea_pty"] = self._nmea.status()
        for sink in self._sinks:
            out["json_socket" if isinstance(sink, JsonLineSocket) else "json_file"] = sink.status()
        return out

    def close(self) -> None:
        with self._lock:
            for sink in [self._nmea, *self._sinks]:
                if sink is not None:
                    with contextlib.suppress(Exception):
                        sink.close()
            self._nmea, self._sinks = None, []
