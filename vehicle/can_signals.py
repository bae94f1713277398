"""DBC signal decoding for ``/can/<bus>/signals``: every frame the profile's DBC knows.

Which bus the DBC belongs to: the profile's ``[can].bus`` when a recorded bus has that name,
otherwise every recorded bus (a bench with one bus rarely names it like the car's).
Undecodable frames (wrong length, bad multiplexer) are reported once per message id and
then counted, so a misconfigured DBC cannot flood ``/diagnostics``.

The recorder decodes a batch of frames at a time (:meth:`SignalDecoder.decode_rows`, off the
receive thread): the frames of each plain DBC message are extracted together as numpy
columns by :mod:`vehicle.can_fastpath` (compiled from cantools' own signal definitions and
checked against cantools before use) and written through a per-message JSON template; a
message the fast path does not support (multiplexed, float signals, more than 8 bytes)
goes through cantools frame by frame, as does every frame too short for its message.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from vehicle.can_fastpath import SignalExtractor, compile_extractor
from vehicle.layout import CAN_ERROR_FRAME, CAN_EXTENDED, CAN_REMOTE
from vehicle.profile import VehicleProfile
from vehicle.records import CanFrame, Diagnostic

#: (log time, publish time, JSON bytes) of one ``/can/<bus>/signals`` message
SignalMessage = tuple[int, int, bytes]
_JSON = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


class _Plan:
    """How one DBC message is decoded in columns: its extractor and its JSON template."""

    __slots__ = ("extractor", "ints", "length", "names", "template")

    def __init__(self, message: Any, extractor: SignalExtractor) -> None:
        self.extractor = extractor
        self.length = message.length
        self.names = [s.name for s in message.signals]
        fields = {f[0]: f for f in (*extractor._little, *extractor._big)}
        # cantools keeps a signal an int when its scale and offset are ints
        self.ints = [isinstance(fields[n][4], int) and isinstance(fields[n][5], int)
                     for n in self.names]
        # the JSON ``json.dumps`` writes for {"id", "message", "signals"}: ints as %d, floats
        # as repr (what json uses for floats; the values are finite: integer raw values)
        body = ",".join(_JSON(n).replace("%", "%%") + (":%d" if i else ":%r")
                        for n, i in zip(self.names, self.ints, strict=True))
        name = _JSON(message.name).replace("%", "%%")
        self.template = f'{{"id":{message.frame_id},"message":{name},"signals":{{{body}}}}}'

    @staticmethod
    def exact(extractor: SignalExtractor) -> bool:
        """The columns are float64: every value must be an integer below 2**53 or a float."""
        for _name, _shift, mask, _sign, scale, offset in (*extractor._little, *extractor._big):
            if isinstance(scale, int) and mask * abs(scale) + abs(offset) >= 1 << 53:
                return False
        return True


class SignalDecoder:
    """``database``: a cantools database instead of the profile's DBC (``profile`` None:
    every bus)."""

    def __init__(self, profile: VehicleProfile | None, bus_names: list[str], *,
                 database: Any = None) -> None:
        db = database if database is not None else profile.dbc  # type: ignore[union-attr]
        self._messages = {(m.frame_id, bool(m.is_extended_frame)): m for m in db.messages}
        wanted = profile.can.bus if profile is not None and profile.can is not None else None
        self.buses: set[str] | None = {wanted} if wanted in bus_names else None
        self.failures: dict[tuple[str, int], int] = {}
        self._plans: dict[tuple[int, bool], _Plan | None] = {}
        self._pending: dict[str, list[tuple[int, int, bytes, int, int, int]]] = {}
        self.pending_rows = 0

    def prepare(self) -> None:
        """Compile every message's column decoder now (each is checked against cantools on
        68 payloads): done lazily it would hold the writer for tens of milliseconds while
        recording."""
        for key in self._messages:
            self._plan(key)

    def add_rows(self, bus: str, rows: list[tuple[int, int, bytes, int, int, int]]) -> None:
        """Keep the mapped frames of a batch for :meth:`take` (numpy works per call, so the
        columns are cheap only over many frames: a chunk's worth, not a 5 ms batch)."""
        if self.buses is not None and bus not in self.buses:
            return
        messages = self._messages
        mapped = [row for row in rows if (row[1], bool(row[3] & CAN_EXTENDED)) in messages
                  and not row[3] & (CAN_ERROR_FRAME | CAN_REMOTE)]
        if mapped:
            self._pending.setdefault(bus, []).extend(mapped)
            self.pending_rows += len(mapped)

    def take(self) -> list[tuple[str, list[SignalMessage], list[Diagnostic]]]:
        """Decode every frame kept by :meth:`add_rows`: (bus, signal messages, diagnostics)."""
        pending, self._pending, self.pending_rows = self._pending, {}, 0
        return [(bus, *self.decode_rows(bus, rows)) for bus, rows in pending.items()]

    def decode(self, frame: CanFrame) -> tuple[str, dict[str, Any]] | Diagnostic | None:
        """One frame through cantools: ``(message name, signals)``, a Diagnostic the first time
        an id fails, else None. For tools that walk a file frame by frame (``trasse decode``);
        the recorder decodes in batches (:meth:`decode_rows`)."""
        if frame.is_error_frame or frame.is_remote:
            return None
        message = self._messages.get((frame.arbitration_id, bool(frame.is_extended)))
        if message is None or (self.buses is not None and frame.bus not in self.buses):
            return None
        return self._cantools(message, frame.bus, frame.t_ns, frame.arbitration_id,
                              bytes(frame.data))

    def _cantools(self, message: Any, bus: str, t_ns: int, arbitration_id: int, data: bytes
                  ) -> tuple[str, dict[str, Any]] | Diagnostic | None:
        try:
            values = message.decode_simple(data, decode_choices=False)
        except Exception as exc:  # cantools raises DecodeError, ValueError, struct.error, ...
            key = (bus, arbitration_id)
            count = self.failures.get(key, 0) + 1
            self.failures[key] = count
            if count > 1:
                return None
            return Diagnostic(t_ns, f"can:{bus}", "undecodable_frame",
                              f"can:{bus}: frame 0x{arbitration_id:X} "
                              f"({message.name}, {len(data)} bytes) does not decode with "
                              f"the DBC: {exc}; later failures of this id are only counted",
                              {"id": arbitration_id, "message": message.name,
                               "data": data.hex(), "error": str(exc)})
        return message.name, values  # numbers only: choices are not decoded

    def _plan(self, key: tuple[int, bool]) -> _Plan | None:
        if key not in self._plans:
            message = self._messages[key]
            extractor = compile_extractor(message, [s.name for s in message.signals])
            self._plans[key] = (_Plan(message, extractor) if extractor is not None
                                and extractor.vectorised and _Plan.exact(extractor)
                                and message.signals else None)
        return self._plans[key]

    def decode_rows(self, bus: str, rows: list[tuple[int, int, bytes, int, int, int]]
                    ) -> tuple[list[SignalMessage], list[Diagnostic]]:
        """The signal messages of a batch of one bus's rows (see ``logger.can_source``),
        grouped by DBC message, and the diagnostics of frames that do not decode."""
        if self.buses is not None and bus not in self.buses:
            return [], []
        messages = self._messages
        groups: dict[tuple[int, bool], list[int]] = {}
        for i, row in enumerate(rows):
            flags = row[3]
            if flags & (CAN_ERROR_FRAME | CAN_REMOTE):
                continue
            key = (row[1], bool(flags & CAN_EXTENDED))
            if key in messages:
                group = groups.get(key)
                if group is None:
                    groups[key] = [i]
                else:
                    group.append(i)
        out: list[SignalMessage] = []
        diagnostics: list[Diagnostic] = []
        for key, members in groups.items():
            plan = self._plan(key)
            if plan is not None:
                members = self._columns(plan, rows, members, out)
            for i in members:  # cantools, frame by frame
                t_ns, arbitration_id, data, _flags, _dlc, source_ts = rows[i]
                decoded = self._cantools(messages[key], bus, t_ns, arbitration_id, data)
                if isinstance(decoded, Diagnostic):
                    diagnostics.append(decoded)
                elif decoded is not None:
                    out.append((t_ns, source_ts or t_ns, _signals_json(arbitration_id, *decoded)))
        return out, diagnostics

    @staticmethod
    def _columns(plan: _Plan, rows: list[tuple[int, int, bytes, int, int, int]],
                 members: list[int], out: list[SignalMessage]) -> list[int]:
        """Decode the members long enough for the message as columns into ``out``; returns
        the others (too short: cantools reports them)."""
        length = plan.length
        datas = [rows[i][2] for i in members]
        if all(len(d) == 8 for d in datas):
            usable, blob = members, b"".join(datas)
        else:
            usable = [i for i, d in zip(members, datas, strict=True) if len(d) >= length]
            blob = b"".join(rows[i][2][:8].ljust(8, b"\0") for i in usable)
        if not usable:
            return members
        columns = plan.extractor.columns(np.frombuffer(blob, np.uint8).reshape(-1, 8))
        values = [columns[n].astype(np.int64).tolist() if is_int else columns[n].tolist()
                  for n, is_int in zip(plan.names, plan.ints, strict=True)]
        template = plan.template
        for i, fields in zip(usable, zip(*values, strict=True), strict=True):
            t_ns = rows[i][0]
            out.append((t_ns, rows[i][5] or t_ns, (template % fields).encode()))
        if len(usable) == len(members):
            return []
        taken = set(usable)
        return [i for i in members if i not in taken]


def _signals_json(arbitration_id: int, message: str, signals: dict[str, Any]) -> bytes:
    """``trasse.CanSignals`` JSON of a frame cantools decoded (NaN/inf as null)."""
    try:
        return _JSON({"id": arbitration_id, "message": message, "signals": signals}).encode()
    except ValueError:  # a NaN/inf IEEE-float signal: JSON has no such number
        return _JSON({"id": arbitration_id, "message": message, "signals": {
            k: v if isinstance(v, int) or (v == v and abs(v) != float("inf")) else None
            for k, v in signals.items()}}).encode()
