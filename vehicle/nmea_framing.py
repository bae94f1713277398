"""Serial bytes -> NMEA 0183 sentences, tolerant of everything a real receiver sends.

Receivers mix protocols on one port (u-blox UBX, SiRF binary, RTCM 3 corrections between the
NMEA lines), pad with NUL bytes, end lines with CR, LF or both, and a USB unplug cuts a line in
half. The framer never drops a byte silently: every complete ``$…``/``!…`` line becomes an
:class:`~vehicle.records.NmeaSentence` (even with a wrong checksum, so ``/nmea/<port>/raw`` is the
complete text stream), and everything that is not a good sentence is reported as a
:class:`~vehicle.records.Diagnostic` whose ``detail`` holds the raw text or bytes.

Written by hand because pynmea2 parses one given line but does not frame a byte stream, and no
maintained Python library frames mixed NMEA/UBX/SiRF/RTCM streams (gpsd's ``packet.c`` does it in
C; this follows its idea: recognise binary frames by sync bytes, length and checksum so that a
``$`` inside a binary payload does not start a false sentence).

Host time: ``feed(data, t_ns)`` gets the host time of ``data[0]``; with ``byte_time_ns`` (the
wire time of one byte, 10 bits / baud) the framer places every later byte, so a sentence's
``t_ns`` is the host time of its first byte (``$``) even when a read returned many lines at once.
"""

from __future__ import annotations

import base64
import bisect
import re
from dataclasses import dataclass

from vehicle.records import Diagnostic, NmeaSentence

#: NMEA 0183 allows 82 characters; proprietary sentences are often longer. Beyond this a line
#: is reported as ``too_long`` instead of waiting for a terminator forever.
MAX_SENTENCE_CHARS = 512
#: A run of non-NMEA bytes is reported in pieces of at most this size.
MAX_BINARY_RUN = 4096
#: Largest binary frame the framer waits for before deciding a sync pattern was noise.
MAX_BINARY_FRAME = 4096 + 8

_STARTS = b"$!"
_LINE_END = b"\r\n"
# Stops a sentence scan: anything but printable ASCII other than the start characters.
_STOP_RE = re.compile(rb"[^\x20\x22\x23\x25-\x7e]")
_ADDRESS_RE = re.compile(r"^[$!](?:[A-Z0-9]{5}|P[A-Z0-9]{3,}|[A-Z0-9]{4}Q),?", re.IGNORECASE)
_CHECKSUM_RE = re.compile(r"\*([0-9A-Fa-f]{2})\s*$")


def nmea_checksum(body: str) -> int:
    """XOR of the characters between the start character and ``*`` (NMEA 0183)."""
    value = 0
    for ch in body.encode("ascii", "replace"):
        value ^= ch
    return value


def check_sentence(text: str) -> tuple[str, str] | None:
    """Why ``text`` (one line without terminator) is not a good sentence, or ``None``.

    Returns ``(kind, message)``: ``malformed`` (no valid address field) or ``bad_checksum``.
    A sentence without a checksum is accepted, as gpsd does (old Garmin units send none).
    """
    if not _ADDRESS_RE.match(text):
        return "malformed", "no valid address field (talker + sentence type)"
    star = text.rfind("*")
    if star < 0:
        return None
    match = _CHECKSUM_RE.match(text, star)
    if match is None:
        return "bad_checksum", f"unreadable checksum field {text[star:]!r}"
    given = int(match.group(1), 16)
    computed = nmea_checksum(text[1:star])
    if given != computed:
        return "bad_checksum", f"checksum *{given:02X} does not match computed *{computed:02X}"
    return None


@dataclass(frozen=True, slots=True)
class _BinaryFrame:
    protocol: str
    length: int


def _ubx_frame(buf: bytearray, pos: int) -> _BinaryFrame | int | None:
    """u-blox UBX: B5 62 class id len16le payload ck_a ck_b (8-bit Fletcher)."""
    if len(buf) - pos < 6:
        return 0
    total = 8 + (buf[pos + 4] | buf[pos + 5] << 8)
    if total > MAX_BINARY_FRAME:
        return None
    if len(buf) - pos < total:
        return 0
    ck_a = ck_b = 0
    for byte in buf[pos + 2:pos + total - 2]:
        ck_a = (ck_a + byte) & 0xFF
        ck_b = (ck_b + ck_a) & 0xFF
    if ck_a == buf[pos + total - 2] and ck_b == buf[pos + total - 1]:
        return _BinaryFrame("ubx", total)
    return None


def _sirf_frame(buf: bytearray, pos: int) -> _BinaryFrame | int | None:
    """SiRF binary: A0 A2 len15be payload sum15be B0 B3."""
    if len(buf) - pos < 4:
        return 0
    length = (buf[pos + 2] & 0x7F) << 8 | buf[pos + 3]
    total = 8 + length
    if total > MAX_BINARY_FRAME:
        return None
    if len(buf) - pos < total:
        return 0
    payload = buf[pos + 4:pos + 4 + length]
    given = buf[pos + 4 + length] << 8 | buf[pos + 5 + length]
    if buf[pos + total - 2:pos + total] == b"\xb0\xb3" and (sum(payload) & 0x7FFF) == given:
        return _BinaryFrame("sirf", total)
    return None


def _crc24q_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 16
        for _ in range(8):
            crc <<= 1
            if crc & 0x1000000:
                crc ^= 0x1864CFB
        table.append(crc & 0xFFFFFF)
    return table


_CRC24Q = _crc24q_table()


def _rtcm3_frame(buf: bytearray, pos: int) -> _BinaryFrame | int | None:
    """RTCM 3: D3, 6 zero bits + len10, payload, CRC-24Q (DGPS/RTK corrections)."""
    if len(buf) - pos < 3:
        return 0
    if buf[pos + 1] & 0xFC:
        return None
    total = 6 + ((buf[pos + 1] & 0x03) << 8 | buf[pos + 2])
    if len(buf) - pos < total:
        return 0
    crc = 0
    for byte in buf[pos:pos + total - 3]:
        crc = ((crc << 8) & 0xFFFFFF) ^ _CRC24Q[(crc >> 16) ^ byte]
    if crc == int.from_bytes(buf[pos + total - 3:pos + total], "big"):
        return _BinaryFrame("rtcm3", total)
    return None


_BINARY_SYNC = {0xB5: (0x62, _ubx_frame), 0xA0: (0xA2, _sirf_frame), 0xD3: (None, _rtcm3_frame)}


class NmeaFramer:
    """Stateful framer for one port: feed it bytes as they arrive, get sentences and diagnostics.

    ``feed`` returns records in stream order. Call :meth:`flush` when the stream ends (port
    closed or unplugged) to report a cut-off last line and any pending binary bytes.
    """

    def __init__(self, port: str, *, byte_time_ns: int = 0) -> None:
        self.port = port
        self.source = f"nmea:{port}"
        self.byte_time_ns = byte_time_ns
        self._buf = bytearray()
        # (buffer offset, host time of that byte) per fed chunk, for byte -> time lookup
        self._seg_offsets: list[int] = []
        self._seg_times: list[int] = []
        self._seg_byte_ns: list[int] = []
        self._binary = bytearray()
        self._binary_t_ns = 0
        self._binary_protocols: dict[str, int] = {}
        self.sentences = 0
        self.bad = 0
        self.binary_bytes = 0

    # ----------------------------------------------------------------- public

    def feed(self, data: bytes, t_ns: int, byte_time_ns: int | None = None
             ) -> list[NmeaSentence | Diagnostic]:
        """Add bytes whose first byte arrived at host time ``t_ns``; return what is complete.

        ``byte_time_ns`` overrides the spacing of this chunk's bytes (a source that knows
        the bytes came faster than the baud rate, e.g. a pseudo-terminal).
        """
        if data:
            self._seg_offsets.append(len(self._buf))
            self._seg_times.append(t_ns)
            self._seg_byte_ns.append(self.byte_time_ns if byte_time_ns is None else byte_time_ns)
            self._buf += data
        out: list[NmeaSentence | Diagnostic] = []
        self._scan(out, final=False)
        return out

    def flush(self) -> list[NmeaSentence | Diagnostic]:
        """End of stream: report whatever is left (a cut-off line, binary bytes)."""
        out: list[NmeaSentence | Diagnostic] = []
        self._scan(out, final=True)
        self._end_binary_run(out)
        return out

    # ----------------------------------------------------------------- scanning

    def _time_at(self, offset: int) -> int:
        i = bisect.bisect_right(self._seg_offsets, offset) - 1
        return self._seg_times[i] + (offset - self._seg_offsets[i]) * self._seg_byte_ns[i]

    def _consume(self, n: int) -> None:
        """Drop the first ``n`` buffer bytes, keeping the time of the new first byte."""
        if n <= 0:
            return
        if n >= len(self._buf):
            self._buf.clear()
            self._seg_offsets.clear()
            self._seg_times.clear()
            self._seg_byte_ns.clear()
            return
        t_first = self._time_at(n)
        keep = bisect.bisect_right(self._seg_offsets, n)
        offsets = [o - n for o in self._seg_offsets[keep:]]
        times = self._seg_times[keep:]
        spacing = self._seg_byte_ns[keep:]
        if not offsets or offsets[0] != 0:
            offsets.insert(0, 0)
            times.insert(0, t_first)
            spacing.insert(0, self._seg_byte_ns[keep - 1])
        self._seg_offsets, self._seg_times, self._seg_byte_ns = offsets, times, spacing
        del self._buf[:n]

    def _scan(self, out: list[NmeaSentence | Diagnostic], final: bool) -> None:
        buf = self._buf
        pos = 0
        n = len(buf)
        while pos < n:
            byte = buf[pos]
            if byte in _STARTS:
                step = self._sentence(out, pos, final)
                if step == 0:
                    break  # wait for the rest of the line
                pos += step
            elif byte in _LINE_END or byte == 0 or byte == 0x20:
                pos += 1  # terminators, padding and NULs between sentences carry nothing
            else:
                sync = _BINARY_SYNC.get(byte)
                frame: _BinaryFrame | int | None = None
                if sync is not None and (sync[0] is None or (pos + 1 < n and buf[pos + 1] ==
                                                             sync[0]) or pos + 1 == n):
                    frame = sync[1](buf, pos)
                if frame == 0 and not final:
                    break  # maybe a binary frame: wait for its length
                if isinstance(frame, _BinaryFrame):
                    self._add_binary(out, pos, frame.length, frame.protocol)
                    pos += frame.length
                else:
                    self._add_binary(out, pos, 1, None)
                    pos += 1
        self._consume(pos)

    def _sentence(self, out: list[NmeaSentence | Diagnostic], pos: int, final: bool) -> int:
        """Handle a sentence starting at ``pos``; return bytes consumed, 0 = need more data."""
        buf = self._buf
        end = pos + 1
        limit = pos + MAX_SENTENCE_CHARS
        while True:
            stop = _STOP_RE.search(buf, end, min(limit, len(buf)))
            if stop is None:
                if len(buf) >= limit:
                    text = self._text(pos, limit)
                    self._end_binary_run(out)
                    self._report(out, self._time_at(pos), "too_long",
                                 f"no line end within {MAX_SENTENCE_CHARS} characters",
                                 {"text": text})
                    return limit - pos
                return self._cut_off(out, pos, len(buf)) if final else 0
            end = stop.start()
            byte = buf[end]
            if byte == 0:
                end += 1  # a NUL inside a line: ignored, the checksum decides
                continue
            break
        if byte in _LINE_END:
            self._end_binary_run(out)
            self._complete(out, pos, end)
            return end - pos
        if byte in _STARTS:
            self._end_binary_run(out)
            self._report(out, self._time_at(pos), "truncated",
                         "line interrupted by the start of the next sentence",
                         {"text": self._text(pos, end)})
            return end - pos
        # A non-ASCII byte: this '$' was part of binary data (or line noise), not a sentence.
        self._add_binary(out, pos, end - pos, None)
        return end - pos

    def _cut_off(self, out: list[NmeaSentence | Diagnostic], pos: int, end: int) -> int:
        self._end_binary_run(out)
        self._report(out, self._time_at(pos), "incomplete",
                     "line cut off at end of stream (no line terminator)",
                     {"text": self._text(pos, end)})
        return end - pos

    def _text(self, start: int, end: int) -> str:
        return self._buf[start:end].replace(b"\x00", b"").decode("ascii")

    def _complete(self, out: list[NmeaSentence | Diagnostic], pos: int, end: int) -> None:
        text = self._text(pos, end).rstrip(" ")
        t_ns = self._time_at(pos)
        out.append(NmeaSentence(t_ns, self.port, text))
        self.sentences += 1
        problem = check_sentence(text)
        if problem is not None:
            self._report(out, t_ns, problem[0], problem[1], {"text": text})

    def _report(self, out: list[NmeaSentence | Diagnostic], t_ns: int, kind: str, why: str,
                detail: dict) -> None:
        self.bad += 1
        text = detail.get("text")
        shown = f": {text[:100]!r}" if text is not None else ""
        out.append(Diagnostic(t_ns, self.source, kind, f"{self.source}: {why}{shown}", detail))

    # ----------------------------------------------------------------- binary runs

    def _add_binary(self, out: list[NmeaSentence | Diagnostic], pos: int, length: int,
                    protocol: str | None) -> None:
        if not self._binary:
            self._binary_t_ns = self._time_at(pos)
        elif len(self._binary) + length > MAX_BINARY_RUN:
            self._end_binary_run(out)
            self._binary_t_ns = self._time_at(pos)
        self._binary += self._buf[pos:pos + length]
        name = protocol or "unknown"
        self._binary_protocols[name] = self._binary_protocols.get(name, 0) + (
            1 if protocol else length)
        self.binary_bytes += length

    def _end_binary_run(self, out: list[NmeaSentence | Diagnostic]) -> None:
        if not self._binary:
            return
        data = bytes(self._binary)
        framed = {k: v for k, v in self._binary_protocols.items() if k != "unknown"}
        unknown = self._binary_protocols.get("unknown", 0)
        parts = [f"{v} {k.upper()} frame{'s' if v != 1 else ''}" for k, v in framed.items()]
        if unknown:
            parts.append(f"{unknown} unrecognised byte{'s' if unknown != 1 else ''}")
        out.append(Diagnostic(
            self._binary_t_ns, self.source, "binary_data",
            f"{self.source}: {len(data)} non-NMEA bytes ({', '.join(parts)})",
            {"bytes": len(data), "frames": framed, "unrecognised_bytes": unknown,
             "data_base64": base64.b64encode(data).decode("ascii")},
        ))
        self._binary.clear()
        self._binary_protocols = {}


def frame_bytes(data: bytes, port: str, t_ns: int = 0, byte_time_ns: int = 0
                ) -> list[NmeaSentence | Diagnostic]:
    """Frame a whole byte string at once (a capture file): ``feed`` plus ``flush``."""
    framer = NmeaFramer(port, byte_time_ns=byte_time_ns)
    return framer.feed(data, t_ns) + framer.flush()
