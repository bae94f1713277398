"""NMEA 0183 text logs → raw sentences and decoded fixes, with or without time prefixes.

Framing is :class:`vehicle.nmea_framing.NmeaFramer` (NUL bytes, CR/LF variants, binary frames
and bad checksums handled as in live logging) and decoding :class:`vehicle.nmea_decode.
FixAssembler`, so an imported log decodes exactly like a recorded one.

Host time:

* **Prefixed logs** — each line starts with a host time before the ``$``: Unix seconds
  (``1700000000.123456``, also in parentheses or brackets as candump writes them) or ISO 8601
  (``2026-12-13T07:00:00.123Z``); that time is the sentence's ``t_ns`` (to the µs).
* **Plain logs** — only the receiver's clock exists, so each sentence gets the UTC time of its
  epoch: the time of day of GGA/RMC/GLL/GNS/ZDA on the date of RMC/ZDA (``--date`` when the log
  has none), rolled over at midnight; timeless sentences (GSA, GSV, VTG, proprietary) take the
  time of the epoch they follow.

Comment lines (``#``, as gpsd's captures start) are skipped. Everything the framer rejects is
kept as a diagnostic naming the line.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import replace
from datetime import UTC, date, datetime, timedelta
from pathlib import Path

from replay.importers import ImportOptions, anchor_ns, rejected
from vehicle.nmea_decode import FixAssembler
from vehicle.nmea_framing import NmeaFramer
from vehicle.records import Diagnostic, NmeaSentence

_NS = 1_000_000_000
_DAY_NS = 86_400 * _NS
_EPOCH_FIELD = {"GGA": 1, "RMC": 1, "GNS": 1, "ZDA": 1, "GLL": 5, "GBS": 1, "GST": 1}
_UNIX_PREFIX = re.compile(r"^[(\[]?(\d{9,11}(?:\.\d{1,9})?)[)\]]?$")


def _prefix_time_ns(prefix: str) -> int | None:
    text = prefix.strip().rstrip(",;:").strip()
    if not text:
        return None
    m = _UNIX_PREFIX.match(text)
    if m:
        sec, _, frac = m.group(1).partition(".")
        return int(sec) * _NS + int(frac.ljust(9, "0")) if frac else int(sec) * _NS
    text = text.strip("()[]")
    try:
        when = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return round(when.timestamp() * 1e6) * 1000


def _split_prefix(line: bytes) -> tuple[int | None, bytes]:
    """(host time of a prefix, the NMEA part) of one line; (None, line) without a prefix."""
    starts = [i for i in (line.find(b"$"), line.find(b"!")) if i > 0]
    if not starts:
        return None, line
    i = min(starts)
    t = _prefix_time_ns(line[:i].decode("ascii", "replace").replace("\x00", ""))
    return (t, line[i:]) if t is not None else (None, line)


def _lines(source: Path) -> list[bytes]:
    return source.read_bytes().splitlines(keepends=True)


def _is_comment(line: bytes) -> bool:
    return line.lstrip(b"\x00 \t").startswith(b"#")


def is_prefixed(lines: list[bytes]) -> bool:
    """Most of the first NMEA lines carry a host-time prefix."""
    votes = [(_split_prefix(line)[0] is not None) for line in lines[:400]
             if (b"$" in line or b"!" in line) and not _is_comment(line)][:50]
    return bool(votes) and sum(votes) * 2 > len(votes)


def _framed(source: Path, lines: list[bytes], prefixed: bool
            ) -> Iterator[tuple[int, NmeaSentence | Diagnostic]]:
    """(line number, framer output) in order; prefixed lines carry their host time."""
    framer = NmeaFramer(source.stem)
    t_ns = 0
    for number, line in enumerate(lines, 1):
        if _is_comment(line):
            continue
        data = line
        if prefixed:
            t, data = _split_prefix(line)
            t_ns = t if t is not None else t_ns
        for item in framer.feed(data, t_ns):
            yield number, item
    for item in framer.flush():
        yield len(lines), item


def _epoch_ns(text: str, day: date | None) -> tuple[int | None, date | None]:
    """(UTC ns of this sentence's time field, the date it tells) — None where it has none."""
    kind = text[3:6]
    index = _EPOCH_FIELD.get(kind)
    if index is None or text[1] == "P":
        return None, None
    fields = text.split("*")[0].split(",")
    new_day = None
    try:
        if kind == "RMC" and len(fields) > 9 and len(fields[9]) == 6:
            d = fields[9]
            new_day = date(2000 + int(d[4:6]), int(d[2:4]), int(d[0:2]))
        elif kind == "ZDA" and len(fields) > 4 and fields[4]:
            new_day = date(int(fields[4]), int(fields[3]), int(fields[2]))
        tod = fields[index] if len(fields) > index else ""
        if len(tod) < 6:
            return None, new_day
        tod_ns = (int(tod[0:2]) * 3600 + int(tod[2:4]) * 60) * _NS + round(float(tod[4:]) * 1e6
                                                                           ) * 1000
    except ValueError:
        return None, None
    return tod_ns, new_day


def _first_date(lines: list[bytes]) -> date | None:
    for line in lines:
        i = line.find(b"$")
        if i < 0:
            continue
        text = line[i:].decode("ascii", "replace").strip()
        if text[3:6] in ("RMC", "ZDA"):
            _tod, day = _epoch_ns(text, None)
            if day is not None:
                return day
    return None


def _receiver_times(items: list[tuple[int, NmeaSentence | Diagnostic]], start_day: date
                    ) -> tuple[list[int], list[tuple[int, str]]]:
    """UTC host time for every item of a plain log (see the module docstring), and the places
    (item index, text) where the receiver's clock went backwards: host time must not, so it
    holds there (the fix keeps the receiver's own time in ``utc_ns``)."""
    times: list[int | None] = []
    steps_back: list[tuple[int, str]] = []
    day = start_day
    last_tod: int | None = None
    current: int | None = None
    reported: int | None = None  # the stepped-back epoch already reported
    for k, (_number, item) in enumerate(items):
        if isinstance(item, NmeaSentence):
            tod, new_day = _epoch_ns(item.text, day)
            if new_day is not None:
                day = new_day
            if tod is not None:
                if new_day is None and last_tod is not None and tod < last_tod - _DAY_NS // 2:
                    day = day + timedelta(days=1)  # midnight passed without a date sentence
                last_tod = tod
                midnight = datetime(day.year, day.month, day.day, tzinfo=UTC)
                candidate = round(midnight.timestamp()) * _NS + tod
                if current is not None and candidate < current:
                    if candidate != reported:  # once per epoch, not per sentence
                        reported = candidate
                        back_s = (current - candidate) / 1e9
                        steps_back.append((k, f"receiver time went back {back_s:g} s; host "
                                              "time held"))
                else:
                    current = candidate
        times.append(current)
    first = next((t for t in times if t is not None), None)
    if first is None:
        midnight = datetime(start_day.year, start_day.month, start_day.day, tzinfo=UTC)
        return [round(midnight.timestamp()) * _NS] * len(times), steps_back
    return [first if t is None else t for t in times], steps_back


def read(source: Path, options: ImportOptions) -> Iterator[object]:
    port = options.port or source.stem
    lines = _lines(source)
    prefixed = is_prefixed(lines)
    items = list(_framed(source, lines, prefixed))
    notes: dict[int, str] = {}
    if prefixed:
        times = [item.t_ns for _n, item in items]
    else:
        start = _first_date(lines)
        if start is None:
            start = datetime.fromtimestamp(anchor_ns(options) / 1e9, tz=UTC).date()
            if not options.date:
                yield rejected(0, source, None, "no RMC/ZDA date in the log and no --date: "
                                                "times are on 1970-01-01")
        times, steps_back = _receiver_times(items, start)
        notes = dict(steps_back)
    assembler = FixAssembler(port)
    for k, ((number, item), t_ns) in enumerate(zip(items, times, strict=True)):
        if k in notes:
            yield rejected(t_ns, source, number, notes[k], item.text)
        if isinstance(item, NmeaSentence):
            sentence = NmeaSentence(t_ns, port, item.text)
            yield sentence
            yield from assembler.feed(sentence)
        else:
            yield replace(item, t_ns=t_ns, source=f"import:{source.name}",
                          message=f"{source}:{number}: {item.message}",
                          detail={**item.detail, "file": str(source), "line": number})
    yield from assembler.flush()

