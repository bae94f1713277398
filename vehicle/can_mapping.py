"""Profile-driven CAN encoding and decoding: wheel pulses, yaw rate, speed <-> raw frames.

The vehicle profile (:mod:`vehicle.profile`) names the DBC message and signal of every
quantity; cantools does the bit packing (decoding reads the mapped signals through
:mod:`vehicle.can_fastpath`, compiled from and checked against cantools' signal definitions
once per DBC and kept by :mod:`vehicle.dbc_tables`, so decoding loads cantools only for what
the fast path does not decode).
This module adds only what a DBC cannot say:

* units and sign conventions of the profile (yaw rate positive = left turn, ISO 8855; speed
  in m/s; VW-style magnitude plus a separate sign bit),
* wheel pulse counters wrapped to the profile's ``counter_bits`` (the simulator) and kept raw
  for unwrapping downstream (:mod:`vehicle.odometry`),
* the rolling ``COUNTER`` and the ``CHECKSUM`` of messages whose DBC comment declares
  "CHECKSUM is the XOR of bytes 1..7" (the trasse bench DBC). Other checksums (e.g. VW's
  AUTOSAR CRC-8 with per-message magic bytes) are left 0 on encode and not verified on decode.

The simulator encodes with :class:`CanEncoder`; the logger, replay and the online matcher decode
with :class:`ProfileDecoder`. Frames whose id is not in the mapping decode to ``None``; mapped
frames that cannot be decoded raise :class:`UndecodableFrame`, which names the frame and the
reason and converts to a :class:`~vehicle.records.Diagnostic`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vehicle.can_columns import ERROR_FRAME as ERROR_FLAG
from vehicle.can_columns import EXTENDED as EXTENDED_FLAG
from vehicle.can_columns import REMOTE as REMOTE_FLAG
from vehicle.can_columns import CanColumns
from vehicle.can_fastpath import SignalExtractor
from vehicle.dbc_tables import MessageTable, has_xor_checksum
from vehicle.errors import TrasseError
from vehicle.profile import VehicleProfile
from vehicle.records import CanFrame, Diagnostic

FORWARD, STANDSTILL, REVERSE = 1, 0, -1  # normalised wheel directions
DEFAULT_BUS = "can0"


# --------------------------------------------------------------------------- decoded values


@dataclass(frozen=True, slots=True)
class WheelPulses:
    """Raw (wrapped) pulse counters of one frame (unwrap: :class:`vehicle.odometry.PulseUnwrapper`).

    ``directions`` are normalised: +1 forward, -1 reverse, 0 standstill or unknown (the counts
    of such a wheel cannot be signed). Wheels without a direction signal are absent from it.
    """

    t_ns: int
    source_ts_ns: int | None
    counts: dict[str, int]  # wheel name (vehicle.profile.WHEELS) -> raw counter
    directions: dict[str, int] = field(default_factory=dict)
    modulus: int = 1024  # counters wrap from modulus-1 to 0
    counter: int | None = None  # the message's rolling COUNTER, if it has one


@dataclass(frozen=True, slots=True)
class WheelSpeeds:
    t_ns: int
    source_ts_ns: int | None
    speeds_mps: dict[str, float]
    counter: int | None = None


@dataclass(frozen=True, slots=True)
class YawRate:
    """Yaw rate in rad/s, positive counter-clockwise seen from above (left turn)."""

    t_ns: int
    source_ts_ns: int | None
    rate_rad_s: float
    counter: int | None = None


@dataclass(frozen=True, slots=True)
class VehicleSpeed:
    t_ns: int
    source_ts_ns: int | None
    speed_mps: float
    counter: int | None = None


Decoded = WheelPulses | WheelSpeeds | YawRate | VehicleSpeed


@dataclass(frozen=True, slots=True)
class DecodedColumns:
    """One quantity of many frames of one message (:meth:`ProfileDecoder.decode_columns`).

    ``kind`` is ``pulses``, ``speeds``, ``yaw`` or ``speed``; ``index`` its place among the
    quantities of the message (the order :meth:`ProfileDecoder.decode_all` returns them in);
    ``rows`` the frames' rows in the columns; ``values`` the arrays the fields of the
    per-frame type hold (``t_ns`` plus e.g. ``counts``/``directions`` per wheel).
    """

    kind: str
    index: int
    rows: np.ndarray
    values: dict[str, Any]



class UndecodableFrame(TrasseError):
    """A frame with a mapped id whose payload cannot be decoded (length, checksum, remote...)."""

    def __init__(self, frame: CanFrame, message: str, reason: str) -> None:
        self.frame, self.message_name, self.reason = frame, message, reason
        super().__init__(f"CAN frame 0x{frame.arbitration_id:X} ({message}) on bus "
                         f"{frame.bus!r} at t_ns={frame.t_ns}: {reason}")

    def to_diagnostic(self) -> Diagnostic:
        return Diagnostic(self.frame.t_ns, f"can:{self.frame.bus}", "undecodable_frame",
                          str(self), {"id": self.frame.arbitration_id,
                                      "message": self.message_name,
                                      "data": self.frame.data.hex()})


# --------------------------------------------------------------------------- helpers


def xor_checksum(data: bytes) -> int:
    """XOR of bytes 1..7 (the trasse bench DBC's CHECKSUM in byte 0)."""
    value = int.from_bytes(data[1:8], "little")  # fold the 56 bits: one XOR per halving
    value ^= value >> 32
    value ^= value >> 16
    value ^= value >> 8
    return value & 0xFF


def _direction_codes(profile: VehicleProfile) -> dict[int, int]:
    m = profile.can.wheel_pulses
    return {m.direction_forward: FORWARD, m.direction_reverse: REVERSE}


def _raw_range(signal: Any) -> tuple[float, float]:
    """Physical values the signal's bits can hold (lo, hi)."""
    lo, hi = ((-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1) if signal.is_signed
              else (0, (1 << signal.length) - 1))
    a, b = lo * signal.scale + signal.offset, hi * signal.scale + signal.offset
    return (a, b) if a <= b else (b, a)


def _zero_or_offset(signal: Any) -> float:
    """Physical 0 when the signal can represent it, else its raw 0 (= the offset)."""
    raw = -signal.offset / signal.scale
    lo, hi = ((-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1) if signal.is_signed
              else (0, (1 << signal.length) - 1))
    return 0.0 if lo <= round(raw) <= hi else signal.offset


class _MessageCodec:
    """One DBC message: defaults for unmapped signals, COUNTER and CHECKSUM handling."""

    def __init__(self, message: Any) -> None:
        self.message = message
        self.names = {s.name for s in message.signals}
        # every signal the mapping does not set: the DBC's initial value, else physical 0
        self.defaults = {s.name: s.initial if s.initial is not None else _zero_or_offset(s)
                         for s in message.signals}
        self.has_counter = "COUNTER" in self.names
        self.counter_modulus = 1 << next(
            (s.length for s in message.signals if s.name == "COUNTER"), 4)
        self.xor_checksum = has_xor_checksum(message)
        checksum = next((s for s in message.signals if s.name == "CHECKSUM"), None)
        self._checksum_in_byte0 = (checksum is not None and checksum.start == 0
                                   and checksum.length == 8
                                   and checksum.byte_order == "little_endian")
        self.next_counter = 0
        self.limits = {sig.name: _raw_range(sig) for sig in message.signals}

    def encode(self, values: Mapping[str, float]) -> bytes:
        data = dict(self.defaults)
        for name, value in values.items():  # saturate like an ECU instead of wrapping bits
            lo, hi = self.limits[name]
            data[name] = min(max(value, lo), hi)
        if self.has_counter:
            data["COUNTER"] = self.next_counter
            self.next_counter = (self.next_counter + 1) % self.counter_modulus
        payload = self.message.encode(data, scaling=True, padding=False, strict=False)
        if self.xor_checksum:
            value = xor_checksum(payload)
            if self._checksum_in_byte0:
                payload = bytes([value]) + payload[1:]
            else:
                data["CHECKSUM"] = value
                payload = self.message.encode(data, scaling=True, strict=False)
        return payload


# --------------------------------------------------------------------------- encoding


@dataclass(frozen=True, slots=True)
class CanSample:
    """What the vehicle's ECUs put on the bus at one instant (simulator input).

    ``pulse_counts`` are the unwrapped running counts per wheel (wrapped here); ``directions``
    normalised (+1, -1, 0) per wheel. ``None`` leaves that message out of this epoch.
    """

    t_ns: int
    pulse_counts: Mapping[str, int] | None = None
    directions: Mapping[str, int] | None = None
    yaw_rate_rad_s: float | None = None
    speed_mps: float | None = None
    wheel_speeds_mps: Mapping[str, float] | None = None


class CanEncoder:
    """Encode samples into the raw frames a real car with this profile would send.

    Keeps each message's rolling COUNTER, so use one encoder per simulated drive. Frames of
    one epoch get host times ``t_ns + k·stagger_ns`` (k = message index) like ECUs that are
    not phase-locked.
    """

    def __init__(self, profile: VehicleProfile, *, bus: str | None = None,
                 stagger_ns: int = 250_000) -> None:
        if profile.can is None:
            raise TrasseError(f"{profile.name}: profile has no [can] section to encode")
        self.profile = profile
        self.can = profile.can
        self.bus = bus or profile.can.bus or DEFAULT_BUS
        self.stagger_ns = stagger_ns
        db = profile.dbc
        self._codecs: dict[str, _MessageCodec] = {}
        for mapping in (self.can.wheel_pulses, self.can.wheel_speeds, self.can.yaw_rate,
                        self.can.vehicle_speed):
            if mapping is not None and mapping.message not in self._codecs:
                self._codecs[mapping.message] = _MessageCodec(
                    db.get_message_by_name(mapping.message))
        if self.can.wheel_pulses is not None:
            m = self.can.wheel_pulses
            self._dir_raw = {FORWARD: m.direction_forward, REVERSE: m.direction_reverse}
            # the raw code for "standstill": the DBC's choice named so, else 0
            self._dir_standstill = 0
            for sig_name in m.direction_signals.values():
                sig = db.get_message_by_name(m.message).get_signal_by_name(sig_name)
                for raw, name in (sig.choices or {}).items():
                    if "stand" in str(name).lower():
                        self._dir_standstill = int(raw)
                break

    def _frame(self, t_ns: int, message: str, values: Mapping[str, float]) -> CanFrame:
        codec = self._codecs[message]
        data = codec.encode(values)
        return CanFrame(t_ns=t_ns, bus=self.bus, arbitration_id=codec.message.frame_id,
                        data=data, is_extended=codec.message.is_extended_frame)

    def encode(self, sample: CanSample) -> list[CanFrame]:
        """The frames of one epoch, in message order."""
        frames: list[CanFrame] = []
        can = self.can
        t = sample.t_ns
        if sample.pulse_counts is not None and can.wheel_pulses is not None:
            m = can.wheel_pulses
            values: dict[str, float] = {}
            for wheel, sig in m.signals.items():
                values[sig] = int(sample.pulse_counts.get(wheel, 0)) % m.counter_modulus
            directions = sample.directions or {}
            for wheel, sig in m.direction_signals.items():
                d = directions.get(wheel, STANDSTILL)
                values[sig] = self._dir_raw.get(d, self._dir_standstill)
            frames.append(self._frame(t, m.message, values))
        if sample.wheel_speeds_mps is not None and can.wheel_speeds is not None:
            m = can.wheel_speeds
            values = {sig: abs(sample.wheel_speeds_mps.get(w, 0.0)) / m.unit_factor
                      for w, sig in m.signals.items()}
            frames.append(self._frame(t + len(frames) * self.stagger_ns, m.message, values))
        if sample.yaw_rate_rad_s is not None and can.yaw_rate is not None:
            m = can.yaw_rate
            value = sample.yaw_rate_rad_s / m.unit_factor * m.sign
            if m.sign_signal:
                negative = value < 0
                values = {m.signal: abs(value),
                          m.sign_signal: m.sign_signal_negative if negative
                          else 1 - m.sign_signal_negative}
            else:
                values = {m.signal: value}
            frames.append(self._frame(t + len(frames) * self.stagger_ns, m.message, values))
        if sample.speed_mps is not None and can.vehicle_speed is not None:
            m = can.vehicle_speed
            values = {m.signal: abs(sample.speed_mps) / m.unit_factor}
            frames.append(self._frame(t + len(frames) * self.stagger_ns, m.message, values))
        return frames


def encode_frames(profile: VehicleProfile, samples: Iterable[CanSample], *,
                  bus: str | None = None) -> Iterator[CanFrame]:
    """Frames for a sequence of samples (one :class:`CanEncoder`, so COUNTERs roll on)."""
    encoder = CanEncoder(profile, bus=bus)
    for sample in samples:
        yield from encoder.encode(sample)


# --------------------------------------------------------------------------- decoding


class _DecodedMessage:
    """One mapped message for decoding: its compiled table, and cantools' Message only when
    something must go through cantools (a message or signal the fast path does not decode,
    or ``use_cantools``), so a DBC whose tables are cached never imports cantools."""

    __slots__ = ("_message", "_profile", "has_counter", "name", "xor_checksum")

    def __init__(self, table: MessageTable, profile: VehicleProfile) -> None:
        self.name = table.name
        self.has_counter = table.has_counter
        self.xor_checksum = table.xor_checksum
        self._profile = profile
        self._message: Any = None

    @property
    def message(self) -> Any:  # cantools.database.can.Message
        if self._message is None:
            self._message = self._profile.dbc.get_message_by_name(self.name)
        return self._message


class ProfileDecoder:
    """Decode raw frames into SI values through the profile's mapping and its DBC.

    ``decode`` returns ``None`` for frames the mapping does not use (everything else on a real
    bus), one of :data:`Decoded` for mapped frames, and raises :class:`UndecodableFrame` for
    mapped frames that are damaged. ``bus`` restricts decoding to frames of that bus.

    Signals are extracted by :mod:`vehicle.can_fastpath` (only those the mapping reads, two to
    three times faster than cantools' full decode) where it supports the message, else by
    cantools; ``use_cantools=True`` forces cantools for every message (the reference the fast
    path is tested against, and the baseline of ``benchmarks/bench_matcher.py``).
    """

    def __init__(self, profile: VehicleProfile, *, bus: str | None = None,
                 use_cantools: bool = False) -> None:
        if profile.can is None:
            raise TrasseError(f"{profile.name}: profile has no [can] section to decode")
        self.profile = profile
        self.bus = bus
        can = profile.can
        db = profile.dbc_tables
        by_id: dict[tuple[int, bool], tuple[str, MessageTable]] = {}
        for kind, mapping in (("pulses", can.wheel_pulses), ("speeds", can.wheel_speeds),
                              ("yaw", can.yaw_rate), ("speed", can.vehicle_speed)):
            if mapping is None:
                continue
            message = db.get_message_by_name(mapping.message)
            key = (message.frame_id, message.is_extended)
            by_id.setdefault(key, (kind, message))
            if by_id[key][0] != kind:
                # one message carrying two quantities (e.g. speed in the pulse frame)
                by_id[key] = (by_id[key][0] + "+" + kind, by_id[key][1])
        self._directions = _direction_codes(profile) if can.wheel_pulses else {}
        if can.wheel_pulses is not None:
            self._pulse_signals = tuple(can.wheel_pulses.signals.items())
            self._direction_signals = tuple(can.wheel_pulses.direction_signals.items())
            self._pulse_modulus = can.wheel_pulses.counter_modulus
        if can.wheel_speeds is not None:
            self._speed_signals = tuple(can.wheel_speeds.signals.items())
        if can.yaw_rate is not None:
            m = can.yaw_rate
            self._yaw_fields = (m.signal, m.sign_signal, m.sign_signal_negative, m.sign,
                                m.unit_factor)
        if can.vehicle_speed is not None:
            self._speed_fields = (can.vehicle_speed.signal, can.vehicle_speed.unit_factor)
        convert = {"pulses": self._pulses, "speeds": self._wheel_speeds, "yaw": self._yaw,
                   "speed": self._speed}
        convert_columns = {"pulses": self._pulses_columns, "speeds": self._wheel_speeds_columns,
                           "yaw": self._yaw_columns, "speed": self._speed_columns}
        self._columns_by_id: dict[tuple[int, bool], tuple[Any, ...]] = {}
        # per mapped id: (converters, message, its name, DBC length, XOR checksum?, fast
        # extractor of the signals the mapping reads or None for cantools)
        self._by_id: dict[tuple[int, bool], tuple[tuple[Any, ...], _DecodedMessage, str, int,
                                                 bool, SignalExtractor | None]] = {}
        for key, (kinds, table) in by_id.items():
            kind_list = kinds.split("+")
            names = [n for kind in kind_list for n in self._signal_names(kind)]
            if table.has_counter:
                names.append("COUNTER")
            codec = _DecodedMessage(table, profile)
            self._by_id[key] = (tuple(convert[k] for k in kind_list), codec, table.name,
                                table.length, table.xor_checksum,
                                None if use_cantools else table.extractor(names))
            self._columns_by_id[key] = (tuple((k, convert_columns[k]) for k in kind_list),
                                        codec, table.name, table.length,
                                        table.xor_checksum, self._by_id[key][5])

    def _signal_names(self, kind: str) -> list[str]:
        """The DBC signals the mapping of ``kind`` reads (see the converters below)."""
        can = self.profile.can
        if kind == "pulses":
            m = can.wheel_pulses
            return [*m.signals.values(), *m.direction_signals.values()]
        if kind == "speeds":
            return list(can.wheel_speeds.signals.values())
        if kind == "yaw":
            m = can.yaw_rate
            return [m.signal, m.sign_signal] if m.sign_signal else [m.signal]
        return [can.vehicle_speed.signal]

    @property
    def frame_ids(self) -> set[int]:
        """Arbitration ids this decoder uses (e.g. for a python-can receive filter)."""
        return {fid for fid, _ext in self._by_id}

    def decode(self, frame: CanFrame) -> Decoded | None:
        """The first quantity of the frame (see :meth:`decode_all` for shared frames)."""
        values = self.decode_all(frame)
        return values[0] if values else None

    def decode_all(self, frame: CanFrame) -> list[Decoded]:
        if self.bus is not None and frame.bus != self.bus:
            return []
        entry = self._by_id.get((frame.arbitration_id, frame.is_extended))
        if entry is None:
            return []
        converters, codec, name, length, has_xor, extract = entry
        if frame.is_error_frame or frame.is_remote:
            raise UndecodableFrame(frame, name, "error or remote frame carries no data")
        data = frame.data
        if len(data) < length:
            raise UndecodableFrame(frame, name, f"{len(data)} data bytes, the DBC "
                                                f"says {length}")
        if has_xor and data[0] != xor_checksum(data):
            raise UndecodableFrame(frame, name, f"checksum 0x{data[0]:02X} != XOR of "
                                                f"bytes 1..7 0x{xor_checksum(data):02X}")
        if extract is not None:
            sig = extract(data)
        else:
            try:
                sig = codec.message.decode(data, decode_choices=False, scaling=True)
            except Exception as exc:  # cantools raises several types for bad payloads
                raise UndecodableFrame(frame, name, f"cantools: {exc}") from exc
        counter = int(sig["COUNTER"]) if "COUNTER" in sig else None
        return [convert(frame, sig, counter) for convert in converters]

    def decode_columns(self, cols: CanColumns) -> tuple[list[DecodedColumns],
                                                       list[tuple[int, UndecodableFrame]]]:
        """:meth:`decode_all` for many frames at once (the matcher's file path).

        Returns one :class:`DecodedColumns` per quantity and mapped message (rows in the
        columns' order) and the undecodable frames as (row, error), the same errors
        :meth:`decode_all` raises: rows that fail the vectorised checks (error or remote
        frame, too short, XOR checksum) are decoded one by one to raise them.
        """
        decoded: list[DecodedColumns] = []
        errors: list[tuple[int, UndecodableFrame]] = []
        ids, flags = cols.arbitration_id, cols.flags
        extended = (flags & EXTENDED_FLAG) != 0
        wanted_bus = None
        if self.bus is not None:
            wanted_bus = np.array([b == self.bus for b in cols.buses], bool)[cols.bus]
        for (fid, ext), entry in self._columns_by_id.items():
            kinds, codec, _name, length, has_xor, extract = entry
            sel = (ids == fid) & (extended == ext)
            if wanted_bus is not None:
                sel &= wanted_bus
            rows = np.flatnonzero(sel)
            if not len(rows):
                continue
            data8 = cols.data8[rows]
            bad = ((flags[rows] & (ERROR_FLAG | REMOTE_FLAG)) != 0) | (cols.length[rows] < length)
            if has_xor:
                bad |= data8[:, 0] != np.bitwise_xor.reduce(data8[:, 1:8], axis=1)
            if extract is not None and extract.vectorised:
                good = rows[~bad]
                signals = extract.columns(data8[~bad])
            else:  # cantools, frame by frame (multiplexed messages and the like)
                good, signals = self._cantools_columns(cols, rows, bad, codec)
            for k in np.flatnonzero(bad):
                try:
                    self.decode_all(cols.frame(int(rows[k])))
                except UndecodableFrame as exc:
                    errors.append((int(rows[k]), exc))
                else:  # the vectorised checks and decode_all disagree: impossible by design
                    raise AssertionError(f"frame 0x{fid:X} passed decode_all's checks")
            for index, (kind, convert) in enumerate(kinds):
                decoded.append(DecodedColumns(kind, index, good, convert(cols, good, signals)))
        return decoded, errors

    def _cantools_columns(self, cols: CanColumns, rows: np.ndarray, bad: np.ndarray,
                          codec: _DecodedMessage) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        good, values = [], []
        for k in np.flatnonzero(~bad):
            try:
                values.append(codec.message.decode(cols.payload(int(rows[k])),
                                                   decode_choices=False, scaling=True))
                good.append(int(rows[k]))
            except Exception:  # cantools raises several types: decode_all names the error
                bad[k] = True
        names = values[0].keys() if values else ()
        return (np.array(good, np.int64),
                {n: np.array([float(v[n]) for v in values]) for n in names})

    # the column converters: (columns, rows, signals of those rows) -> arrays of the quantity

    def _pulses_columns(self, cols: CanColumns, rows: np.ndarray, sig: dict[str, np.ndarray]
                        ) -> dict[str, Any]:
        codes = self._directions
        counts = {w: np.rint(sig[s]).astype(np.int64) for w, s in self._pulse_signals}
        dirs = {}
        for w, s in self._direction_signals:
            code = np.trunc(sig[s])
            out = np.zeros(len(code), np.int64)
            for raw, normalised in codes.items():
                out[code == raw] = normalised
            dirs[w] = out
        return {"t_ns": cols.t_ns[rows], "counts": counts, "directions": dirs}

    def _wheel_speeds_columns(self, cols: CanColumns, rows: np.ndarray,
                              sig: dict[str, np.ndarray]) -> dict[str, Any]:
        factor = self.profile.can.wheel_speeds.unit_factor
        return {"t_ns": cols.t_ns[rows],
                "speeds_mps": {w: sig[s] * factor for w, s in self._speed_signals}}

    def _yaw_columns(self, cols: CanColumns, rows: np.ndarray, sig: dict[str, np.ndarray]
                     ) -> dict[str, Any]:
        signal, sign_signal, negative, sign, factor = self._yaw_fields
        value = sig[signal]
        if sign_signal:
            value = np.where(np.trunc(sig[sign_signal]) == negative, -np.abs(value),
                             np.abs(value))
        rate = value * sign * factor
        return {"t_ns": cols.t_ns[rows], "rate_rad_s": np.where(np.isfinite(rate), rate, 0.0)}

    def _speed_columns(self, cols: CanColumns, rows: np.ndarray, sig: dict[str, np.ndarray]
                       ) -> dict[str, Any]:
        signal, factor = self._speed_fields
        return {"t_ns": cols.t_ns[rows], "speed_mps": sig[signal] * factor}

    # one converter per quantity: (frame, decoded signals, COUNTER) -> value; the mapping's
    # fields are read from attributes bound in __init__, since these run for every frame

    def _pulses(self, frame: CanFrame, sig: dict[str, Any], counter: int | None) -> WheelPulses:
        directions = self._directions
        counts = {w: round(float(sig[s])) for w, s in self._pulse_signals}
        dirs = {w: directions.get(int(sig[s]), STANDSTILL) for w, s in self._direction_signals}
        return WheelPulses(frame.t_ns, frame.source_ts_ns, counts, dirs, self._pulse_modulus,
                           counter)

    def _wheel_speeds(self, frame: CanFrame, sig: dict[str, Any], counter: int | None
                      ) -> WheelSpeeds:
        factor = self.profile.can.wheel_speeds.unit_factor
        return WheelSpeeds(frame.t_ns, frame.source_ts_ns,
                           {w: float(sig[s]) * factor for w, s in self._speed_signals}, counter)

    def _yaw(self, frame: CanFrame, sig: dict[str, Any], counter: int | None) -> YawRate:
        signal, sign_signal, negative, sign, factor = self._yaw_fields
        value = float(sig[signal])
        if sign_signal:
            value = -abs(value) if int(sig[sign_signal]) == negative else abs(value)
        rate = value * sign * factor
        return YawRate(frame.t_ns, frame.source_ts_ns, rate if math.isfinite(rate) else 0.0,
                       counter)

    def _speed(self, frame: CanFrame, sig: dict[str, Any], counter: int | None
               ) -> VehicleSpeed:
        signal, factor = self._speed_fields
        return VehicleSpeed(frame.t_ns, frame.source_ts_ns, float(sig[signal]) * factor, counter)
