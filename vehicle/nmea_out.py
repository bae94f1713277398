"""NMEA 0183 output of a simulated receiver: GGA, GSA, RMC, VTG per epoch, DGPS fields included.

The one NMEA sentence writer: the daemon's matched-position output and the bench traffic
format their fields with :func:`lat_field`, :func:`lon_field`, :func:`utc_fields` and
:func:`sentence` too.

pynmea2 renders the sentences (and their checksums); this module only formats the fields the
way receivers do: ``ddmm.mmmmm`` coordinates, UTC ``hhmmss.ss``, GGA fix quality 2 with the age
of the differential corrections and the reference station id while DGPS is on, RMC/VTG FAA mode
letters, GSA 2D/3D mode with the DOPs, and empty position fields when there is no fix.

Host times: a sentence's ``t_ns`` is when its first byte reaches the host — the epoch's output
time plus the transmission time of the sentences before it at the port's baud rate (10 bits per
character), as a logger reading the serial port would stamp it.
"""

from __future__ import annotations

import datetime as dt
import math

import pynmea2

from vehicle.records import FixQuality, NmeaSentence
from vehicle.sensors.gnss import GnssEpoch

KNOT_MPS = 1852.0 / 3600.0
SENTENCES = ("GGA", "GSA", "RMC", "VTG")
_FAA = {FixQuality.GPS: "A", FixQuality.DGPS: "D", FixQuality.INVALID: "N"}


def _degrees_minutes(value: float, width: int, decimals: int) -> str:
    degrees = int(abs(value))
    minutes = (abs(value) - degrees) * 60.0
    if round(minutes, decimals) >= 60.0:  # 59.999996' must not print as 60.00000'
        degrees, minutes = degrees + 1, 0.0
    return f"{degrees:0{width}d}{minutes:0{decimals + 3}.{decimals}f}"


def lat_field(value: float, decimals: int = 5) -> tuple[str, str]:
    """``ddmm.mmmmm`` and ``N``/``S``: the two latitude fields of GGA, RMC, GLL."""
    return _degrees_minutes(value, 2, decimals), "N" if value >= 0 else "S"


def lon_field(value: float, decimals: int = 5) -> tuple[str, str]:
    """``dddmm.mmmmm`` and ``E``/``W``: the two longitude fields."""
    return _degrees_minutes(value, 3, decimals), "E" if value >= 0 else "W"


def utc_fields(utc_ns: int) -> tuple[str, str]:
    """``hhmmss.ss`` and ``ddmmyy`` of a UTC time (truncated to centiseconds, as receivers do)."""
    stamp = dt.datetime.fromtimestamp(utc_ns // 1_000_000_000, tz=dt.UTC)
    centis = (utc_ns % 1_000_000_000) // 10_000_000
    return f"{stamp:%H%M%S}.{centis:02d}", f"{stamp:%d%m%y}"


def sentence(talker: str, kind: str, fields: tuple[str, ...]) -> str:
    """One sentence with ``$`` and ``*hh`` (pynmea2 renders it and computes the checksum)."""
    return str(getattr(pynmea2, kind)(talker, kind, tuple(fields)))


def epoch_sentences(epoch: GnssEpoch, lon: float, lat: float, talker: str = "GP",
                    kinds: tuple[str, ...] = SENTENCES) -> list[str]:
    """The sentences of one epoch (with ``$`` and ``*hh``, without CR LF)."""
    time_s, date_s = utc_fields(epoch.utc_ns)
    valid = epoch.valid and math.isfinite(lat) and math.isfinite(lon)
    lat_s, lat_h = lat_field(lat) if valid else ("", "")
    lon_s, lon_h = lon_field(lon) if valid else ("", "")
    mode = _FAA.get(epoch.quality, "A") if valid else "N"
    knots = f"{epoch.speed_mps / KNOT_MPS:.2f}" if valid else ""
    kmh = f"{epoch.speed_mps * 3.6:.2f}" if valid else ""
    course = f"{epoch.course_deg:.1f}" if valid and epoch.course_deg is not None else ""
    out = []
    for kind in kinds:
        if kind == "GGA":
            fields = (time_s, lat_s, lat_h, lon_s, lon_h, str(int(epoch.quality)),
                      f"{epoch.satellites:02d}", f"{epoch.hdop:.1f}" if valid else "",
                      f"{epoch.altitude_m:.1f}" if valid else "", "M" if valid else "",
                      "48.0" if valid else "", "M" if valid else "",
                      f"{epoch.correction_age_s:.1f}" if epoch.correction_age_s is not None
                      else "",
                      f"{epoch.station_id:04d}" if epoch.station_id is not None else "")
        elif kind == "GSA":
            prns = [f"{p:02d}" for p in range(1, epoch.satellites + 1)][:12] if valid else []
            fields = ("A", "3" if valid else "1", *prns, *[""] * (12 - len(prns)),
                      f"{epoch.pdop:.1f}" if valid else "", f"{epoch.hdop:.1f}" if valid else "",
                      f"{epoch.vdop:.1f}" if valid else "")
        elif kind == "RMC":
            fields = (time_s, "A" if valid else "V", lat_s, lat_h, lon_s, lon_h, knots, course,
                      date_s, "", "", mode)
        elif kind == "VTG":
            fields = (course, "T" if course else "", "", "M", knots, "N", kmh, "K", mode)
        else:
            raise ValueError(f"cannot write NMEA sentence type {kind!r}")
        out.append(sentence(talker, kind, fields))
    return out


def epoch_records(epoch: GnssEpoch, lon: float, lat: float, port: str, baud: int,
                  talker: str = "GP", kinds: tuple[str, ...] = SENTENCES
                  ) -> list[NmeaSentence]:
    """The epoch's sentences as records, each stamped with the host time of its first byte."""
    ns_per_char = 10 * 1_000_000_000 / baud
    chars = 0  # characters sent before this sentence (integer ns arithmetic: no float drift)
    records = []
    for text in epoch_sentences(epoch, lon, lat, talker, kinds):
        records.append(NmeaSentence(epoch.host_ns + round(chars * ns_per_char), port, text))
        chars += len(text) + 2  # the sentence and its CR LF
    return records
