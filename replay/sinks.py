"""Where replayed messages go: one small protocol, a few concrete sinks, one table of schemes.

A sink's ``send(topic, record, t_ns)`` (``t_ns``: the message's host time, which records that
are plain ``(topic, data)`` tuples do not carry) returns True when it delivered the record and
False when the record is not for it (a CAN bus ignores NMEA), so the player can count both.
``--to`` specs:

=========================  ===============================================================
``stdout`` (or ``-``)      CAN as candump ``-l`` lines, every other message as one JSON
                           object per line (``topic``, ``t_ns``, ``message``)
``null``                   discard (measure the reader and scheduler alone)
``can:INTERFACE:CHANNEL``  a python-can bus, e.g. ``can:udp_multicast:239.0.0.1``,
                           ``can:socketcan:vcan0``, ``can:virtual:bench``; options as for
                           ``trasse record --can``: ``,key=value`` go to ``can.Bus``, and
                           ``,name=BUS`` sends only the recorded bus ``BUS``
``pty``                    a new pseudo-terminal; NMEA is written to it, its path printed
``serial:PORT[:BAUD]``     a serial port (pyserial), NMEA sentences with CR LF
``mcap:FILE``              a new recording: cut a time window, keep some topics, or merge
                           a rotated set into one file (layout topics only)
=========================  ===============================================================

The in-process sink for the matcher is :class:`CallbackSink` (library use). Other packages add
a scheme with one line in :data:`SINK_SCHEMES`.
"""

from __future__ import annotations

import base64
import json
import math
import os
import sys
from collections.abc import Callable, Iterable, Sized
from pathlib import Path
from typing import IO, Protocol

import can

from vehicle import layout
from vehicle.can_message import frame_to_message
from vehicle.can_spec import CanSpec, open_bus, parse_can_spec
from vehicle.errors import TrasseError
from vehicle.netns import refuse_multicast_off_loopback
from vehicle.recording import RecordingMetadata, RecordingWriter
from vehicle.records import CanFrame, Diagnostic, GnssFix, MatchedPosition, NmeaSentence, TruthPose
from vehicle.safe_output import PendingOutput


class Sink(Protocol):
    def send(self, topic: str, record: object, t_ns: int | None = None) -> bool: ...

    def close(self) -> None: ...


class CallbackSink:
    """Call ``fn(record)`` for every record (optionally only some record types)."""

    def __init__(self, fn: Callable[[object], object],
                 types: tuple[type, ...] | None = None) -> None:
        self.fn = fn
        self.types = types

    def send(self, topic: str, record: object, t_ns: int | None = None) -> bool:
        if self.types is not None and not isinstance(record, self.types):
            return False
        self.fn(record)
        return True

    def send_batch(self, batch: list[tuple[int, str, object]]) -> int:
        """The player's ``--max`` path: a whole chunk per call, one Python frame less per
        message. Returns how many were delivered."""
        fn = self.fn
        if self.types is None:
            for _t, _topic, record in batch:
                fn(record)
            return len(batch)
        types = self.types
        delivered = 0
        for _t, _topic, record in batch:
            if isinstance(record, types):
                fn(record)
                delivered += 1
        return delivered

    def close(self) -> None:
        pass


class NullSink:
    def send(self, topic: str, record: object, t_ns: int | None = None) -> bool:
        return True

    def send_columns(self, batch: Sized) -> int:
        """A whole batch (CAN as columns, :mod:`vehicle.can_columns`), for the player."""
        return len(batch)

    def close(self) -> None:
        pass


class CanBusSink:
    """Send every :class:`CanFrame` (of the recorded bus ``only_bus``, if given) onto one
    python-can bus; other records are skipped."""

    def __init__(self, bus: can.BusABC, owns_bus: bool = True,
                 only_bus: str | None = None) -> None:
        self.bus = bus
        self.owns_bus = owns_bus
        self.only_bus = only_bus
        self.errors = 0

    @classmethod
    def open(cls, spec: CanSpec) -> CanBusSink:
        """The bus of ``spec`` (only its recorded bus's frames if ``name=`` was given)."""
        refuse_multicast_off_loopback(spec.interface, f"--to can:{spec.text}")
        return cls(open_bus(spec), only_bus=spec.name if spec.named else None)

    def send(self, topic: str, record: object, t_ns: int | None = None) -> bool:
        if not isinstance(record, CanFrame):
            return False
        if self.only_bus is not None and record.bus != self.only_bus:
            return False
        try:
            self.bus.send(frame_to_message(record))
        except can.CanError:
            self.errors += 1
            return False
        return True

    def close(self) -> None:
        if self.owns_bus:
            self.bus.shutdown()


class NmeaStreamSink:
    """Write NMEA sentences (CR LF terminated) to a pty master or a serial port.

    Writes never block the replay: a pty nobody reads fills up, and then sentences are
    dropped and counted (``dropped``) rather than stalling the schedule of the CAN frames.
    """

    def __init__(self, write: Callable[[bytes], object], close: Callable[[], object],
                 name: str) -> None:
        self._write = write
        self._close = close
        self.name = name
        self.dropped = 0

    @classmethod
    def pty(cls, announce: IO[str] | None = sys.stderr) -> NmeaStreamSink:
        master, slave = os.openpty()
        os.set_blocking(master, False)
        name = os.ttyname(slave)
        if announce is not None:
            print(f"replay: NMEA on pseudo-terminal {name}", file=announce, flush=True)

        def close() -> None:
            os.close(master)
            os.close(slave)  # held open until now so writes never fail before a reader opens

        return cls(lambda b: os.write(master, b), close, name)

    @classmethod
    def serial(cls, port: str, baudrate: int = 9600) -> NmeaStreamSink:
        import serial

        try:
            ser = serial.Serial(port, baudrate=baudrate, timeout=0, write_timeout=0)
        except (serial.SerialException, ValueError) as exc:
            raise TrasseError(f"cannot open serial port {port}: {exc}") from exc

        def write(data: bytes) -> None:
            try:
                ser.write(data)
            except serial.SerialTimeoutException as exc:  # output buffer full
                raise BlockingIOError(str(exc)) from exc

        return cls(write, ser.close, port)

    def send(self, topic: str, record: object, t_ns: int | None = None) -> bool:
        if not isinstance(record, NmeaSentence):
            return False
        try:
            self._write(record.text.encode("ascii", "replace") + b"\r\n")
        except BlockingIOError:
            self.dropped += 1
            return False
        return True

    def close(self) -> None:
        self._close()


class McapSink:
    """Write what is played into a new trasse recording (like ``rosbag2 convert``/filter).

    Records of the layout are written with their own writer methods; plain ``(topic, dict)``
    tuples (CAN signals, vehicle signals, truth route) as JSON on their topic. Topics outside
    the layout cannot be written and are counted in ``skipped``.

    The file is written under a temporary name and renamed into place by :meth:`close`;
    :meth:`abort` (a failed or interrupted replay) leaves an earlier file as it was. It is
    never one of ``inputs`` and replaces an existing recording only with ``replace``.
    """

    def __init__(self, path: str | os.PathLike[str],
                 metadata: RecordingMetadata | None = None, *,
                 inputs: Iterable[str | os.PathLike[str]] = (), replace: bool = False) -> None:
        self._pending = PendingOutput(path, inputs=inputs, replace=replace, what="recording")
        try:
            self.writer = RecordingWriter(self._pending.path,
                                          metadata or RecordingMetadata(source="replay"),
                                          replace=True)  # its own fresh temporary name
        except BaseException:
            self._pending.discard()
            raise
        self.skipped = 0

    def send(self, topic: str, record: object, t_ns: int | None = None) -> bool:
        if isinstance(record, tuple):
            obj = record[1] if len(record) == 2 else None
            if isinstance(obj, dict) and t_ns is not None and \
                    layout.topic_kind(topic) in layout.SCHEMA_OF_KIND:
                self.writer.write_json(topic, obj, t_ns)
                return True
            self.skipped += 1
            return False
        self.writer.write(record)
        return True

    @property
    def path(self) -> Path:
        """Where the recording goes (it appears there on :meth:`close`)."""
        return self._pending.target

    def close(self) -> None:
        """Finish the recording and put it in place."""
        try:
            self.writer.close()
        except BaseException as exc:
            self._pending.discard()
            explained = self._pending.explain(exc)
            if explained is exc:
                raise
            raise explained from None
        self._pending.commit()

    def abort(self, exc: BaseException | None = None) -> BaseException | None:
        """Drop the unfinished recording (an earlier file at the path stays as it was);
        returns ``exc`` explained (a failed write named after the file)."""
        self.writer.abandon()
        self._pending.discard()
        return self._pending.explain(exc)


def candump_stamp(t_ns: int) -> str:
    """``(seconds.microseconds)``, candump's timestamp of a frame at host time ``t_ns``."""
    return f"({t_ns // 1_000_000_000}.{t_ns % 1_000_000_000 // 1000:06d})"


def candump_frame_text(frame: CanFrame) -> str:
    """``123#DEADBEEF``, ``12345678#``, ``123#R``, ``123##1AABB`` (FD), as candump writes."""
    if frame.is_error_frame:
        ident = f"{0x20000000 | frame.arbitration_id:08X}"
    elif frame.is_extended:
        ident = f"{frame.arbitration_id:08X}"
    else:
        ident = f"{frame.arbitration_id:03X}"
    if frame.is_remote:
        return f"{ident}#R" + (str(frame.length) if frame.length else "")
    if frame.is_fd:
        flags = (1 if frame.bitrate_switch else 0) | (2 if frame.error_state_indicator else 0)
        return f"{ident}##{flags:X}{frame.data.hex().upper()}"
    text = f"{ident}#{frame.data.hex().upper()}"
    if frame.dlc is not None and len(frame.data) == 8 and 8 < frame.dlc <= 15:
        text += f"_{frame.dlc:X}"  # classic CAN DLC 9..15 (candump -8 style)
    return text


def json_line(topic: str, record: object, t_ns: int | None = None) -> str:
    """One JSON object for a non-CAN message: its topic, host time and the payload as the
    recording stores it (the layout's JSON; bytes of a foreign encoding as base64), so
    ``jq`` and scripts read replayed GNSS, diagnostics or matches without trasse."""
    t_ns = getattr(record, "t_ns", t_ns)
    if isinstance(record, NmeaSentence):
        message: object = {"port": record.port, "text": record.text}
    elif isinstance(record, GnssFix):
        message = layout.fix_to_json(record)
    elif isinstance(record, MatchedPosition):
        message = layout.match_to_json(record)
    elif isinstance(record, Diagnostic):
        message = layout.diagnostic_to_json(record)
    elif isinstance(record, TruthPose):
        message = layout.truth_pose_to_json(record)
    elif isinstance(record, tuple) and len(record) == 2:
        topic, message = record
    else:
        message = record
    if isinstance(message, bytes | bytearray | memoryview):
        message = {"data_base64": base64.b64encode(bytes(message)).decode("ascii")}
    obj = {"topic": topic, "t_ns": t_ns, "message": message}
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=str)
    except ValueError:  # NaN or inf somewhere: JSON has null for "no value"
        return json.dumps(_finite(obj), separators=(",", ":"), default=str)


def _finite(obj: object) -> object:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_finite(v) for v in obj]
    return obj


class StdoutSink:
    """``--to stdout``: candump ``-l`` lines for CAN frames (``candump -L``/``canplayer``
    syntax with the bus as interface), one JSON object per line for everything else."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        self.stream = stream if stream is not None else sys.stdout

    def send(self, topic: str, record: object, t_ns: int | None = None) -> bool:
        if isinstance(record, CanFrame):
            line = f"{candump_stamp(record.t_ns)} {record.bus} {candump_frame_text(record)}"
        else:
            line = json_line(topic, record, t_ns)
        self.stream.write(line + "\n")
        return True

    def close(self) -> None:
        self.stream.flush()


def _can_sink(rest: str) -> Sink:
    spec = parse_can_spec(rest, option="--to", scheme="can:")  # the logger's --can syntax
    return CanBusSink.open(spec)


def _serial_sink(rest: str) -> Sink:
    port, _, baud = rest.rpartition(":") if rest.rsplit(":", 1)[-1].isdigit() else (rest, "", "")
    if not port:
        raise TrasseError("serial sink must be serial:PORT[:BAUD]")
    return NmeaStreamSink.serial(port, int(baud) if baud else 9600)


#: scheme -> factory(rest of the spec after "scheme:")
SINK_SCHEMES: dict[str, Callable[[str], Sink]] = {
    "stdout": lambda rest: StdoutSink(),
    "-": lambda rest: StdoutSink(),
    "null": lambda rest: NullSink(),
    "can": _can_sink,
    "pty": lambda rest: NmeaStreamSink.pty(),
    "serial": _serial_sink,
    "mcap": lambda rest: McapSink(rest),
    "foxglove": lambda rest: __import__("replay.foxglove_live").foxglove_live.FoxgloveLiveSink.from_spec(rest),  # noqa: E501  (lazy: the SDK loads only when used)
}


def open_sink(spec: str) -> Sink:
    """A sink from a ``--to`` spec (see the module docstring)."""
    scheme, _, rest = spec.partition(":")
    factory = SINK_SCHEMES.get(scheme)
    if factory is None:
        raise TrasseError(f"unknown sink {spec!r}; use one of: stdout, null, "
                          "can:INTERFACE:CHANNEL, pty, serial:PORT[:BAUD], mcap:FILE")
    return factory(rest)
