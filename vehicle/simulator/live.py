"""The live bench: a simulated drive emitted in real time (or faster) onto CAN and a serial port.

This is what the logger records on the bench: the same raw CAN frames on a python-can bus
(``udp_multicast`` inside a private network namespace, ``virtual`` in-process, or real
hardware) and the same NMEA sentences on a pseudo-terminal (``os.openpty``; the logger opens the
slave with pyserial like a USB receiver) or on a serial port via pyserial. Records are paced by
their host times divided by ``rate``.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import can

from vehicle.can_message import frame_to_message
from vehicle.errors import TrasseError
from vehicle.pty_port import RawPty
from vehicle.records import CanFrame, NmeaSentence


class PtyPort:
    """A pseudo-terminal whose slave end a logger opens as its GNSS serial port.

    Writes to the master are non-blocking: with nobody reading, sentences are dropped (counted)
    instead of stalling the CAN side of the bench.
    """

    def __init__(self) -> None:
        self._pty = RawPty()
        self.path = self._pty.path
        self.dropped = 0

    def write(self, data: bytes) -> None:
        if not self._pty.write(data):
            self.dropped += 1

    def close(self) -> None:
        self._pty.close()


class SerialPort:
    """A real (or socat) serial port through pyserial."""

    def __init__(self, url: str, baud: int) -> None:
        import serial

        try:
            self._port = serial.serial_for_url(url, baudrate=baud, write_timeout=1.0)
        except (serial.SerialException, ValueError) as exc:
            raise TrasseError(f"--nmea {url}: cannot open serial port: {exc}") from None
        self.path = url
        self.dropped = 0

    def write(self, data: bytes) -> None:
        import serial

        try:
            self._port.write(data)
        except serial.SerialTimeoutException:
            self.dropped += 1

    def close(self) -> None:
        self._port.close()


@dataclass
class LiveStats:
    can_frames: int = 0
    nmea_sentences: int = 0
    nmea_dropped: int = 0
    late_s: float = 0.0  # the largest lag behind the schedule


def run_live(records: Iterable[object], *, bus: can.BusABC | None, nmea_port=None,
             rate: float = 1.0, stop: threading.Event | None = None,
             clock: Callable[[], float] = time.monotonic) -> LiveStats:
    """Emit CAN frames and NMEA sentences at their (scaled) host times; other records skip."""
    if rate <= 0:
        raise TrasseError(f"--rate {rate}: must be > 0")
    stats = LiveStats()
    t0_ns: int | None = None
    start = clock()
    for record in records:
        if not isinstance(record, (CanFrame, NmeaSentence)):
            continue
        if stop is not None and stop.is_set():
            break
        if t0_ns is None:
            t0_ns = record.t_ns
        due = start + (record.t_ns - t0_ns) / 1e9 / rate
        wait = due - clock()
        if wait > 0:
            time.sleep(wait)
        else:
            stats.late_s = max(stats.late_s, -wait)
        if isinstance(record, CanFrame):
            if bus is not None:
                bus.send(frame_to_message(record, timestamp=time.time()))
                stats.can_frames += 1
        elif nmea_port is not None:
            nmea_port.write((record.text + "\r\n").encode("ascii"))
            stats.nmea_sentences += 1
    if nmea_port is not None:
        stats.nmea_dropped = nmea_port.dropped
    return stats
