"""One GNSS receiver on a serial port (pyserial): bytes -> sentences -> fixes, surviving unplugs.

The thread reads whatever bytes are waiting (at least one, so a burst is stamped when its first
byte arrives), back-dates the first byte of a read by the wire time of the bytes after it, and
hands them to :class:`~vehicle.nmea_framing.NmeaFramer` and
:class:`~vehicle.nmea_decode.FixAssembler`. When the port vanishes (USB unplug: the read raises)
the cut-off line and the pending epoch are flushed, the port is reopened every ``retry_s``
by its path (udev symlinks such as ``/dev/serial/by-id/…`` come back under the same name),
and the gap goes to ``/diagnostics``. A port missing at start is retried the same way.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial

from logger.source_thread import SourceThread
from vehicle.clock import HostClock
from vehicle.errors import TrasseError
from vehicle.nmea_decode import FixAssembler
from vehicle.nmea_framing import NmeaFramer
from vehicle.records import Diagnostic, NmeaSentence

DEFAULT_BAUD = 9600
BITS_PER_BYTE = 10  # 8N1: start + 8 data + stop


@dataclass(frozen=True)
class SerialSpec:
    """``PORT[:BAUD]``."""

    text: str
    port: str
    baud: int


def parse_nmea_spec(text: str, default_baud: int = DEFAULT_BAUD) -> SerialSpec:
    port, sep, baud = text.rpartition(":")
    if not sep or not baud.isdigit():
        port, baud = text, str(default_baud)
    if not port:
        raise TrasseError(f"--nmea {text!r}: expected PORT[:BAUD], e.g. /dev/ttyUSB0:38400")
    value = int(baud)
    if not 50 <= value <= 10_000_000:
        raise TrasseError(f"--nmea {text!r}: baud rate {value} is out of range")
    return SerialSpec(text, port, value)


class SerialSource(SourceThread):
    """Read one NMEA port in its own thread; sentences, fixes and diagnostics go to ``sink``."""

    kind = "nmea"

    def __init__(self, spec: SerialSpec, clock: HostClock, sink: Callable[[object], None], *,
                 retry_s: float = 0.5, read_timeout_s: float = 0.1) -> None:
        super().__init__(f"nmea:{spec.port}", clock, sink)
        self.spec = spec
        self.name = spec.port
        self.retry_s = retry_s
        self.read_timeout_s = read_timeout_s
        self.byte_time_ns = BITS_PER_BYTE * 1_000_000_000 // spec.baud
        self.framer = NmeaFramer(spec.port, byte_time_ns=self.byte_time_ns)
        self.assembler = FixAssembler(spec.port)
        self.bytes = 0

    # ----------------------------------------------------------------- control

    def status(self) -> dict[str, Any]:
        quality = self.assembler.quality
        last = self.assembler.last_fix
        return {
            "spec": self.spec.text, "sentences": self.framer.sentences,
            "fixes": self.assembler.fixes, "bad": self.framer.bad,
            "quality": quality.name if quality is not None else None,
            "dgps": bool(quality is not None and quality.is_corrected),
            "correction_age_s": last.correction_age_s if last is not None else None,
            "station_id": last.station_id if last is not None else None,
            "connected": self.connected, "bytes": self.bytes,
        }

    # ----------------------------------------------------------------- loop

    def _run(self) -> None:
        while not self._stop.is_set():
            port = self._open()
            if port is None:
                self._stop.wait(self.retry_s)
                continue
            try:
                self._receive(port)
            finally:
                with contextlib.suppress(serial.SerialException, OSError):
                    port.close()
                self.connected = False
                self._emit(self.framer.flush())
                for fix in self.assembler.flush():
                    self.sink(fix)
            self._stop.wait(self.retry_s)  # lost: do not hammer a failing device

    def _open(self) -> serial.Serial | None:
        try:
            port = serial.Serial(self.spec.port, self.spec.baud, timeout=self.read_timeout_s)
        except (serial.SerialException, OSError, ValueError) as exc:
            if not self._reported_unavailable:
                self._reported_unavailable = True
                self._lost_at_ns = self._lost_at_ns or self.clock.now_ns()
                self._diag("unavailable", f"cannot open: {exc}; retrying every "
                           f"{self.retry_s:g} s", error=str(exc))
            return None
        self.connected = True
        return port

    def _confirm(self) -> None:
        """The first read after (re)opening worked: the port is really back."""
        if self._lost_at_ns is not None:
            now = self.clock.now_ns()
            gap_s = (now - self._lost_at_ns) / 1e9
            self._diag("gap", f"port back after {gap_s:.1f} s; nothing was received in the gap",
                       gap_start_ns=self._lost_at_ns, gap_end_ns=now, gap_s=gap_s)
            self._lost_at_ns = None
        self._reported_unavailable = False

    def _receive(self, port: serial.Serial) -> None:
        last_end_ns = 0
        byte_ns = self.byte_time_ns
        confirmed = False
        while not self._stop.is_set():
            try:
                data = port.read(port.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as exc:
                # pyserial raises TypeError too when the fd vanished under it
                self._reported_unavailable = True
                if self._lost_at_ns is None:  # else: reopened but never worked, same outage
                    self._lost_at_ns = self.clock.now_ns()
                    self._diag("disconnected", f"read failed ({exc}); reopening every "
                               f"{self.retry_s:g} s", error=str(exc))
                return
            if not confirmed:
                self._confirm()
                confirmed = True
            end_ns = self.clock.now_ns()
            if not data:
                continue
            self.bytes += len(data)
            # The last byte arrived just before the read returned; the earlier ones one wire
            # time apart, but not before the previous read returned (then they came faster
            # than the baud rate, as on a pseudo-terminal: spread them over the interval).
            spread = (len(data) - 1) * byte_ns
            first_ns = max(end_ns - spread, last_end_ns)
            spacing = byte_ns if len(data) < 2 else min(byte_ns, (end_ns - first_ns) //
                                                        (len(data) - 1))
            last_end_ns = end_ns
            self._emit(self.framer.feed(data, first_ns, spacing))

    def _emit(self, records: list[NmeaSentence | Diagnostic]) -> None:
        sink, assembler = self.sink, self.assembler
        for record in records:
            sink(record)
            if isinstance(record, NmeaSentence):
                for fix in assembler.feed(record):
                    sink(fix)
