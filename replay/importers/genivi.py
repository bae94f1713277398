"""GENIVI positioning logs (Continental, GENIVI log-replayer): the old ``.gvsl`` and v4 ``.log``.

Old (v1) ``.gvsl``: ``<ms>$GVxxx,…`` with ms since the log's start and no absolute time:

========== =================================================================================
GVVEHSP    ``;valid;speed`` km/h (semicolons) → ``speed_mps``
GVGYRO     ``,sensor,yaw,pitch`` deg/s, yaw positive counter-clockwise → ``yaw_rate_dps``
GVODO      ``,sensor,count`` in cm (checked against the integrated speed) → ``odometer_m``
GVDRVDIR   ``,sensor,code``: 1 forward, 2 standstill (speed 0 in the Munich drive), else
           unknown → ``direction`` (1 / 0) plus the raw ``direction_code``
GVGPSP     ``,valid,lat,lon,alt`` (valid bits 1 lat, 2 lon, 4 alt) → a fix
GVGPSC     ``,valid,speed,heading,climb`` (bits 1, 2, 4; m/s, deg) → speed and course of the
           fix of the same epoch (nearest GVGPSP within 0.5 s)
GVWHTK     ``,valid,average,fl,fr,rl,rr``: running wheel tick counters (GENIVI's old
           ``TWheelticks``); valid bits 0x02 average, 0x10/0x20/0x40/0x80 the wheels (as GENIVI's
           own test log ``simple-whtk.gvsl`` uses them) → ``wheel_counter_<wheel>``
GVWHTKCONF ``,sensor,ticks`` → ``wheel_ticks_per_revolution``
========== =================================================================================

The units were inferred from the data and are checked by the tests (vehicle speed / 3.6
matches GPS speed; odometer counts per metre of integrated speed ≈ 100; yaw rate against the
GPS course rate has the opposite sign of a clockwise course).

v4 ``.log`` (``LogFileFormat.v4``; field order as GENIVI's ``gnsslog.c`` writes it):
``<ms>,<countdown>,$GVxxx,<ms>,…`` with ``GVGNSTIM`` (UTC; month counts from 0 as in
``struct tm``), ``GVGNSPOS`` (position, speed, heading, DOPs, satellites, fix status and type,
validity bits), ``GVSNSGYR`` (yaw/pitch/roll rate deg/s, temperature), ``GVSNSVSP`` (m/s),
``GVSNSACC`` (m/s²), ``GVSNSWHE`` (wheel rotation, ``TWheelData``: eight values, status bits,
the measurement interval in µs, validity bits) with the wheel each value belongs to from
``GVSNSWHECNF`` (axle and wheel index, ticks per revolution, circumference) → signed
``wheel_ticks_<wheel>`` per interval (:mod:`vehicle.wheel_ticks` makes wheel pulses of them).
Without ``GVSNSWHECNF`` the first two values are the rear left and right wheel, as GENIVI's
``nmea2gvl.py`` converter writes them (its lines also carry ``0X03`` run into its padding,
``0X030,0,0,0``: read as validity 0x03). ``GVGNSSAT`` (satellite details) is counted, not
imported.

Host time is the log's millisecond timestamp. v4 logs with a UTC time are anchored so host
time is UTC (``clock_offset_ns`` in the metadata). v1 logs (and v4 logs without a valid
``GVGNSTIM``) count from ``--date`` (an ISO time of the log's start), else from the date in the
file's header comment (``# created at 2011-06-07``), else from 1970-01-01 — and the import says
which it used.
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Iterator
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

from replay.importers import ImportOptions, JsonMessage, anchor_ns, rejected
from vehicle import layout
from vehicle.profile import WHEELS
from vehicle.records import Diagnostic, FixQuality, GnssFix

SOURCE = "genivi"
_V1 = re.compile(r"^(\d+)\$(GV[A-Z]+)[,;]?(.*)$")
_V4 = re.compile(r"^(\d+),(\d+),?\$(GV[A-Z]+|EX[A-Z]+),?(.*)$")
MS = 1_000_000
_DIRECTION = {1: 1, 2: 0}
_CREATED = re.compile(r"^#.*\bcreated (?:at|on)\s+(\d{4}-\d{2}-\d{2})", re.IGNORECASE)
#: GVWHTK (v1) valid bit -> counter name
_WHTK_BITS = ((0x02, "average"), (0x10, "front_left"), (0x20, "front_right"),
              (0x40, "rear_left"), (0x80, "rear_right"))
#: GVSNSWHECNF (axleIndex, wheelIndex) -> wheel (axles from the front, wheels from the left)
_AXLE_WHEEL = {(1, 1): "front_left", (1, 2): "front_right", (2, 1): "rear_left",
               (2, 2): "rear_right"}
_NMEA2GVL_ORDER = ("rear_left", "rear_right")  # nmea2gvl.py: rear wheels only
_WHEEL_UNIT_TICKS = 1


def _floats(fields: list[str], n: int) -> list[float]:
    if len(fields) < n:
        raise ValueError(f"{len(fields)} fields, expected {n}")
    return [float(x) for x in fields[:n]]


def _is_v4(source: Path) -> bool:
    with open(source, encoding="latin-1") as f:
        for line in f:
            line = line.strip()
            if line and not line.startswith("#"):
                return _V4.match(line) is not None
    return False


def v4_clock_offset_ns(source: Path) -> int:
    """UTC minus log time at the first GVGNSTIM with a valid date and time (0 if none)."""
    with open(source, encoding="latin-1") as f:
        for line in f:
            m = _V4.match(line.strip())
            if m is None or m.group(3) != "GVGNSTIM":
                continue
            fields = [x.strip() for x in m.group(4).split(",")]
            try:
                utc = _utc_ns(fields)
            except (ValueError, IndexError):
                continue
            if utc is not None:
                return utc - int(fields[0]) * MS
    return 0


def header_date(source: Path) -> str | None:
    """The date in the log's leading comments (``# created at 2011-06-07 by …``), if any."""
    with open(source, encoding="latin-1") as f:
        for line in f:
            if not line.startswith("#"):
                if line.strip():
                    return None
                continue
            m = _CREATED.match(line.strip())
            if m:
                return m.group(1)
    return None


def start_anchor(source: Path, options: ImportOptions) -> tuple[int, str]:
    """(host time of the log's zero, where it came from) for a log without a UTC anchor."""
    if options.date:
        return anchor_ns(options), f"--date {options.date}"
    day = header_date(source)
    if day is not None:
        when = ImportOptions(options.fmt, date=f"{day}T00:00:00Z")
        return anchor_ns(when), f"the file's header date {day} (00:00 UTC)"
    return 0, "nothing: the file has no date and no --date was given"


def _anchor_note(t_ns: int, source: Path, why: str) -> Diagnostic:
    if why.startswith("nothing"):
        text = (f"{source}: the log has no date: times start at the Unix epoch (1970-01-01); "
                "give --date YYYY-MM-DDTHH:MM:SSZ (when the log began) to place it")
    else:
        text = f"{source}: the log's start is taken from {why}"
    return Diagnostic(t_ns, f"import:{source.name}", "import_note", text, {"anchor": why})


def metadata(source: Path, options: ImportOptions) -> dict[str, str]:
    if _is_v4(source):
        offset = v4_clock_offset_ns(source)
        if offset:
            return {"genivi_format": "v4", "clock_offset_ns": str(offset),
                    "clock": "GENIVI log milliseconds + clock_offset_ns (GNSS UTC anchor)"}
        anchor, why = start_anchor(source, options)
        return {"genivi_format": "v4", "clock_offset_ns": str(anchor),
                "clock": f"GENIVI log milliseconds + clock_offset_ns (no GNSS UTC: from {why})"}
    anchor, why = start_anchor(source, options)
    return {"genivi_format": "v1", "clock_offset_ns": str(anchor),
            "clock": f"GENIVI log milliseconds since the log's start + clock_offset_ns ({why})"}


def read(source: Path, options: ImportOptions) -> Iterator[object]:
    items = list(_read_v4(source, options) if _is_v4(source) else _read_v1(source, options))
    anchors = [i for i in items if isinstance(i, Diagnostic) and "anchor" in i.detail]
    items = [i for i in items if not (isinstance(i, Diagnostic) and "anchor" in i.detail)]
    items.sort(key=lambda item: item.t_ns)  # GVGPSC lines precede their GVGPSP: a few ms apart
    first = items[0].t_ns if items else 0
    yield from (replace(note, t_ns=first) for note in anchors)  # said at the log's start
    yield from items


def _signals(t_ns: int, message: str, sample_ns: int | None = None,
             **signals: float | None) -> JsonMessage:
    """One source message as vehicle signals; ``sample_ns`` is the sensor's own time stamp."""
    return JsonMessage(layout.vehicle_signals_topic(SOURCE), t_ns,
                       {"message": message, "signals": signals}, sample_ns)


# --------------------------------------------------------------------------- v1 (.gvsl)


def _read_v1(source: Path, options: ImportOptions) -> Iterator[object]:
    anchor, why = start_anchor(source, options)
    yield _anchor_note(anchor, source, why)
    port = options.port or SOURCE
    positions: list[tuple[int, list[float]]] = []
    courses: list[tuple[int, list[float]]] = []
    skipped: Counter[str] = Counter()
    last_t = anchor
    with open(source, encoding="latin-1") as f:
        for number, raw in enumerate(f, 1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            m = _V1.match(line)
            if m is None:
                yield rejected(last_t, source, number, "not a GENIVI log line", line)
                continue
            t_ns = anchor + int(m.group(1)) * MS
            kind, fields = m.group(2), re.split(r"[,;]", m.group(3))
            try:
                if kind == "GVVEHSP":
                    valid, kmh = _floats(fields, 2)
                    yield _signals(t_ns, kind, speed_mps=kmh / 3.6 if valid else None)
                elif kind == "GVGYRO":
                    _sensor, yaw, pitch = _floats(fields, 3)
                    yield _signals(t_ns, kind, yaw_rate_dps=yaw, pitch_rate_dps=pitch)
                elif kind == "GVODO":
                    _sensor, count = _floats(fields, 2)
                    yield _signals(t_ns, kind, odometer_m=count / 100.0)
                elif kind == "GVDRVDIR":
                    _sensor, code = _floats(fields, 2)
                    yield _signals(t_ns, kind, direction=_DIRECTION.get(int(code), 0),
                                   direction_code=int(code))
                elif kind == "GVGPSP":
                    positions.append((t_ns, _floats(fields, 4)))
                elif kind == "GVGPSC":
                    courses.append((t_ns, _floats(fields, 4)))
                elif kind == "GVWHTK":
                    bits, *values = _floats(fields, 6)
                    if len(fields) != 6:
                        raise ValueError(f"{len(fields)} fields, expected 6")
                    yield _signals(t_ns, kind, **{
                        f"wheel_counter_{name}": value if int(bits) & bit else None
                        for (bit, name), value in zip(_WHTK_BITS, values, strict=True)})
                elif kind == "GVWHTKCONF":
                    _sensor, ticks = _floats(fields, 2)
                    yield _signals(t_ns, kind, wheel_ticks_per_revolution=ticks)
                else:
                    skipped[kind] += 1
                    continue
            except ValueError as exc:
                yield rejected(t_ns, source, number, f"{kind}: {exc}", line)
                continue
            last_t = t_ns
    yield from _v1_fixes(positions, courses, port)
    for kind, n in sorted(skipped.items()):
        yield Diagnostic(last_t, f"import:{source.name}", "import_skipped",
                         f"{source}: {n} {kind} lines not imported (no trasse record for them)",
                         {"message": kind, "lines": n})


def _v1_fixes(positions: list[tuple[int, list[float]]],
              courses: list[tuple[int, list[float]]], port: str) -> Iterator[GnssFix]:
    courses.sort()
    k = 0
    for t_ns, (valid, lat, lon, alt) in sorted(positions):
        bits = int(valid)
        if bits & 3 != 3:
            continue
        while k + 1 < len(courses) and abs(courses[k + 1][0] - t_ns) <= abs(courses[k][0] - t_ns):
            k += 1
        speed = course = None
        if courses and abs(courses[k][0] - t_ns) <= 500 * MS:
            cbits, c_speed, c_heading, _climb = courses[k][1]
            speed = c_speed if int(cbits) & 1 else None
            course = c_heading % 360.0 if int(cbits) & 2 else None
        yield GnssFix(t_ns, port, lat, lon, FixQuality.GPS,
                      altitude_m=alt if bits & 4 else None, speed_mps=speed, course_deg=course,
                      mode=3 if bits & 4 else 2)


# --------------------------------------------------------------------------- v4 (.log)

# GVGNSPOS validity bits (GENIVI gnss.h, EGNSSPositionValidityBits)
_ALT_MSL, _HSPEED, _HEADING, _HDOP, _USAT, _STAT, _TYPE = (0x4, 0x10, 0x40, 0x100, 0x400,
                                                           0x40000, 0x80000)
_DGNSS, _RTK_FIXED, _RTK_FLOAT = 0x2000, 0x4000, 0x8000  # EGNSSFixType


def _quality(fix_type: int) -> FixQuality:
    if fix_type & _RTK_FIXED:
        return FixQuality.RTK_FIXED
    if fix_type & _RTK_FLOAT:
        return FixQuality.RTK_FLOAT
    if fix_type & _DGNSS:
        return FixQuality.DGPS
    return FixQuality.GPS


def _utc_ns(fields: list[str]) -> int | None:
    """GVGNSTIM fields after the sentence's own timestamp: year, month (0-11), day, h, m, s,
    ms, scale, leap seconds, validity (1 time, 2 date)."""
    year, month, day, hour, minute, second, ms = (int(x) for x in fields[1:8])
    if int(fields[10], 16) & 3 != 3:
        return None
    when = datetime(year, month + 1, day, hour, minute, second, ms * 1000, tzinfo=UTC)
    return round(when.timestamp() * 1e6) * 1000


def _wheel_values(fields: list[str]) -> tuple[list[float], int, int | None, int]:
    """GVSNSWHE fields after the log timestamp and countdown: (data[8], status bits,
    measurement interval µs or None, validity bits), in the 12-field form (with the interval),
    the 11-field form (without) or nmea2gvl.py's 14 fields (see the module docstring)."""
    data = [float(x) for x in fields[1:9]]
    status = int(fields[9], 16)
    if len(fields) == 12:
        return data, status, int(fields[10]), int(fields[11], 16)
    if len(fields) == 11:
        return data, status, None, int(fields[10], 16)
    if (len(fields) == 14 and fields[11:] == ["0", "0", "0"]
            and re.fullmatch(r"0[Xx][0-9A-Fa-f]+0", fields[10])):
        return data, status, None, int(fields[10][:-1], 16)
    raise ValueError(f"{len(fields)} fields, expected 11 or 12")


class _WheelConfig:
    """The wheel each GVSNSWHE value belongs to, from the GVSNSWHECNF sequence (its countdown
    runs down to 0 over the array's elements)."""

    def __init__(self) -> None:
        self.wheels: dict[int, tuple[int, str | None]] = {}  # index -> (unit, wheel)
        self._pending: list[tuple[int, str | None]] = []
        self.default_used = False

    def add(self, countdown: int, fields: list[str]) -> dict[str, float | None]:
        unit, axle, wheel = int(fields[0]), int(fields[1]), int(fields[2])
        self._pending.append((unit, _AXLE_WHEEL.get((axle, wheel))))
        if countdown == 0:
            self.wheels = dict(enumerate(self._pending))
            self._pending = []
        bits = int(fields[9], 16)
        return {"wheel_ticks_per_revolution": float(fields[3]) if bits & 1 else None,
                "wheel_circumference_m": float(fields[4]) if bits & 2 else None}

    def assign(self, data: list[float], validity: int) -> dict[str, float | None]:
        wheels = self.wheels
        if not wheels:
            self.default_used = True
            wheels = {k: (_WHEEL_UNIT_TICKS, w) for k, w in enumerate(_NMEA2GVL_ORDER)}
        out: dict[str, float | None] = {f"wheel_ticks_{w}": None for w in WHEELS
                                        if any(w == v for _u, v in wheels.values())}
        for k, (unit, wheel) in wheels.items():
            if wheel is not None and unit == _WHEEL_UNIT_TICKS and validity & (1 << k):
                out[f"wheel_ticks_{wheel}"] = data[k]
        return out


def _read_v4(source: Path, options: ImportOptions) -> Iterator[object]:
    port = options.port or SOURCE
    utc_by_stamp: dict[int, int] = {}
    wheel_config = _WheelConfig()
    skipped: Counter[str] = Counter()
    out: list[object] = []
    last_t = 0
    with open(source, encoding="latin-1") as f:
        for number, raw in enumerate(f, 1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            m = _V4.match(line)
            if m is None:
                out.append(rejected(last_t, source, number, "not a GENIVI v4 log line", line))
                continue
            t_ns = int(m.group(1)) * MS
            kind = m.group(3)
            fields = [x.strip() for x in m.group(4).split(",")]
            try:
                if kind == "GVGNSTIM":
                    utc = _utc_ns(fields)
                    if utc is not None:
                        utc_by_stamp[int(fields[0])] = utc
                elif kind == "GVGNSPOS":
                    fix = _v4_fix(t_ns, fields, port, utc_by_stamp)
                    if fix is not None:
                        out.append(fix)
                elif kind == "GVSNSGYR":
                    yaw, pitch, roll, temp = _floats(fields[1:], 4)
                    bits = int(fields[5], 16)
                    out.append(_signals(t_ns, kind, int(fields[0]) * MS,
                                        yaw_rate_dps=yaw if bits & 1 else None,
                                        pitch_rate_dps=pitch if bits & 2 else None,
                                        roll_rate_dps=roll if bits & 4 else None,
                                        temperature_c=temp if bits & 8 else None))
                elif kind == "GVSNSVSP":
                    (speed,) = _floats(fields[1:], 1)
                    out.append(_signals(t_ns, kind, int(fields[0]) * MS, speed_mps=speed
                                        if int(fields[2], 16) & 1 else None))
                elif kind == "GVSNSACC":
                    ax, ay, az, temp = _floats(fields[1:], 4)
                    bits = int(fields[5], 16)
                    out.append(_signals(t_ns, kind, int(fields[0]) * MS,
                                        accel_x_mps2=ax if bits & 1 else None,
                                        accel_y_mps2=ay if bits & 2 else None,
                                        accel_z_mps2=az if bits & 4 else None,
                                        temperature_c=temp if bits & 8 else None))
                elif kind == "GVSNSWHECNF":
                    out.append(_signals(t_ns, kind, **wheel_config.add(int(m.group(2)),
                                                                       fields)))
                elif kind == "GVSNSWHE":
                    data, status, interval_us, validity = _wheel_values(fields)
                    out.append(_signals(
                        t_ns, kind, int(fields[0]) * MS, **wheel_config.assign(data, validity),
                        wheel_gap=1.0 if status & 1 else 0.0,
                        measurement_interval_s=interval_us / 1e6 if interval_us is not None
                        and validity & 0x100 else None))
                elif kind not in ("GVGNSVER", "GVSNSVER"):
                    skipped[kind] += 1
                    continue
            except (ValueError, IndexError) as exc:
                out.append(rejected(t_ns, source, number, f"{kind}: {exc}", line))
                continue
            last_t = t_ns
    shift = v4_clock_offset_ns(source)  # the whole log moves to UTC, also before the first fix
    if not shift:
        shift, why = start_anchor(source, options)
        if not why.startswith("nothing"):
            why += " (the log has no GVGNSTIM with a valid date and time)"
        yield _anchor_note(shift, source, why)
    if wheel_config.default_used:
        yield Diagnostic(last_t + shift, f"import:{source.name}", "import_note",
                         f"{source}: no $GVSNSWHECNF: GVSNSWHE values 0 and 1 taken as the rear "
                         "left and right wheel (GENIVI nmea2gvl.py's layout)", {})
    for item in out:
        if isinstance(item, JsonMessage) and item.publish_ns is not None:
            yield replace(item, t_ns=item.t_ns + shift, publish_ns=item.publish_ns + shift)
        else:
            yield replace(item, t_ns=item.t_ns + shift)
    for kind, n in sorted(skipped.items()):
        yield Diagnostic(last_t + shift, f"import:{source.name}", "import_skipped",
                         f"{source}: {n} {kind} lines not imported (no trasse record for them)",
                         {"message": kind, "lines": n})


def _v4_fix(t_ns: int, f: list[str], port: str, utc_by_stamp: dict[int, int]
            ) -> GnssFix | None:
    """GVGNSPOS fields after the log timestamp and countdown (gnsslog.c order)."""
    if len(f) != 24:
        raise ValueError(f"{len(f)} fields, expected 24")
    bits = int(f[23], 16)
    if bits & 3 != 3:
        return None
    status = int(f[19]) if bits & _STAT else None
    if status is not None and status < 2:  # GNSS_FIX_STATUS_NO or _TIME: no position
        return None
    fix_type = int(f[20], 16) if bits & _TYPE else 0
    return GnssFix(
        t_ns, port, float(f[1]), float(f[2]), _quality(fix_type),
        utc_ns=utc_by_stamp.get(int(f[0])), utc_has_date=int(f[0]) in utc_by_stamp,
        altitude_m=float(f[3]) if bits & _ALT_MSL else None,
        satellites=int(f[11]) if bits & _USAT else None,
        hdop=float(f[9]) if bits & _HDOP else None,
        speed_mps=float(f[5]) if bits & _HSPEED else None,
        course_deg=float(f[7]) % 360.0 if bits & _HEADING else None,
        mode={2: 2, 3: 3}.get(status) if status is not None else None,
    )
