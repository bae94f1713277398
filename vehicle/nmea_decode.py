"""NMEA sentences -> one :class:`~vehicle.records.GnssFix` per receiver epoch (pynmea2 underneath).

A receiver reports one position epoch in several sentences: GGA (position, fix quality incl.
DGPS/RTK, satellites, HDOP, altitude, age of corrections, reference station), RMC (validity,
speed, course, date, FAA mode), VTG (speed, course), GSA (2D/3D mode, HDOP), GLL/GNS (position),
ZDA (date). :class:`FixAssembler` merges them into one fix, as gpsd does:

* an epoch is the set of sentences carrying the same UTC time of day (plus the timeless ones,
  VTG and GSA, that arrive between them);
* the epoch ends when a sentence with a new time arrives, or as soon as the sentence type that
  ended the previous epochs arrives (gpsd's "cycle ender"), so a fix is not held back a whole
  epoch waiting for the next one. The cycle end is learned from the stream and checked at
  every epoch: a receiver that changes its order (sentences after the supposed end, e.g. a
  1 Hz RMC between 10 Hz GGAs) makes it unlearned, and it must then hold twice as many
  epochs in a row before it is trusted again, so such receivers settle on waiting for the
  next time stamp;
* GGA is authoritative for validity and quality when present; RMC/GLL/GNS FAA mode letters
  give the quality otherwise.

``GnssFix.t_ns`` is the host time of the epoch's first sentence (closest to the measurement);
``utc_ns`` is the receiver's fix time (with date once RMC or ZDA gave one).
"""

from __future__ import annotations

import contextlib
import datetime as dt
from dataclasses import dataclass

import pynmea2

from vehicle.records import FixQuality, GnssFix, NmeaSentence

KNOT_MPS = 1852.0 / 3600.0
_NS_PER_S = 1_000_000_000
_DAY_NS = 86_400 * _NS_PER_S
_SAME_EPOCH_NS = 7_000_000  # GLL 5 ms off GGA seen; distinct epochs 10 ms apart seen too
_EPOCH_DATE = dt.date(1970, 1, 1)
_WANTED = frozenset({"GGA", "RMC", "VTG", "GSA", "GLL", "GNS", "ZDA"})
_TIMED = frozenset({"GGA", "RMC", "GLL", "GNS", "ZDA"})

#: FAA mode indicator (NMEA 2.3+: RMC, GLL, VTG, GNS) -> fix quality
_FAA_QUALITY = {
    "A": FixQuality.GPS, "D": FixQuality.DGPS, "P": FixQuality.PPS, "R": FixQuality.RTK_FIXED,
    "F": FixQuality.RTK_FLOAT, "E": FixQuality.ESTIMATED, "M": FixQuality.MANUAL,
    "S": FixQuality.SIMULATION, "N": FixQuality.INVALID,
}


def _float(value: object) -> float | None:
    if value is None or value == "":
        return None
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None


def _field(msg: pynmea2.NMEASentence, name: str) -> object:
    """A field, or ``None`` when empty, missing (older NMEA versions) or unparsable."""
    try:
        value = getattr(msg, name)
    except (AttributeError, ValueError, TypeError, IndexError):
        return None
    return None if value == "" else value


def _time_of_day_ns(value: object) -> int | None:
    if not isinstance(value, dt.time):
        return None
    return ((value.hour * 60 + value.minute) * 60 + value.second) * _NS_PER_S + \
        value.microsecond * 1000


def _same_time(a: int | None, b: int | None) -> bool:
    """One epoch: some receivers stamp GLL a few ms off GGA (…22.305 vs …22.31)."""
    return a is not None and b is not None and abs(a - b) <= _SAME_EPOCH_NS


def _lat_lon(msg: pynmea2.NMEASentence) -> tuple[float, float] | None:
    if not (_field(msg, "lat") and _field(msg, "lon")):
        return None
    try:
        lat, lon = float(msg.latitude), float(msg.longitude)
    except (ValueError, TypeError, AttributeError):
        return None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return None
    return lat, lon


@dataclass
class _Epoch:
    """What one epoch's sentences said so far (``None`` = not reported)."""

    t_ns: int
    tod_ns: int | None = None
    date: dt.date | None = None
    gga_position: tuple[float, float] | None = None
    gga_quality: FixQuality | None = None
    other_position: tuple[float, float] | None = None  # RMC / GNS / GLL
    other_quality: FixQuality | None = None
    satellites: int | None = None
    hdop: float | None = None
    altitude_m: float | None = None
    correction_age_s: float | None = None
    station_id: str | None = None
    speed_mps: float | None = None
    course_deg: float | None = None
    gsa_mode: int | None = None
    has_rmc_or_gns: bool = False


class FixAssembler:
    """Merge one port's sentences, epoch by epoch, into fixes (see the module docstring).

    ``feed`` returns the fixes completed by a sentence (usually zero or one); ``flush`` the
    last one at the end of a stream. Only epochs with a valid position produce a fix; the
    latest quality seen (also "no fix") is kept in :attr:`quality` for status displays.
    """

    def __init__(self, port: str) -> None:
        self.port = port
        self.fixes = 0
        self.rejected = 0  # sentences pynmea2 could not parse (bad checksum, bad fields)
        self.quality: FixQuality | None = None
        self.last_fix: GnssFix | None = None
        self._epoch: _Epoch | None = None
        self._last_date: dt.date | None = None
        self._last_tod_ns: int | None = None
        # cycle end: (sentence type, its count in a row), e.g. ("GSA", 3) for GN receivers
        self._ender: tuple[str | None, int] | None = None
        self._ender_candidate: tuple[str | None, int] | None = None
        self._run = 0
        self._ender_streak = 0
        self._streak_needed = 2
        self._previous_kind: str | None = None
        self._current_tod_ns: int | None = None
        self._closed_tod_ns: int | None = None

    # ----------------------------------------------------------------- public

    def feed(self, sentence: NmeaSentence) -> list[GnssFix]:
        text = sentence.text
        if len(text) < 6 or text[0] != "$" or text[1] == "P":
            return []
        kind = text[3:6].upper()
        if kind not in _WANTED:
            return []
        try:
            msg = pynmea2.parse(text)
        except (pynmea2.ParseError, ValueError, TypeError, IndexError):
            self.rejected += 1
            return []
        out: list[GnssFix] = []
        tod = _time_of_day_ns(_field(msg, "timestamp")) if kind in _TIMED else None
        previous = (self._previous_kind, self._run)
        self._run = self._run + 1 if kind == self._previous_kind else 1
        self._previous_kind = kind
        if tod is not None and _same_time(tod, self._closed_tod_ns):
            # A sentence of an epoch already reported: the cycle end came too early. The fix
            # is out; drop the late sentence and the timeless ones queued before it.
            self._distrust_ender()
            self._epoch = None
            return out
        epoch = self._epoch
        if tod is not None and (epoch is None or not _same_time(tod, epoch.tod_ns)) \
                and not _same_time(tod, self._current_tod_ns):
            self._current_tod_ns = tod
            self._learn_ender(previous)  # a new time begins: what ended the last one?
        if epoch is not None and tod is not None and epoch.tod_ns is not None and \
                not _same_time(tod, epoch.tod_ns):
            self._finish(out)
            epoch = None
        if epoch is None:
            epoch = self._epoch = _Epoch(t_ns=sentence.t_ns)
        if tod is not None and (epoch.tod_ns is None or kind in ("GGA", "RMC")):
            epoch.tod_ns = tod  # GGA/RMC's stamp wins over GLL's or ZDA's few-ms variant
        getattr(self, f"_take_{kind.lower()}")(epoch, msg)
        if (kind, self._run) == self._ender and (epoch.gga_quality is not None or
                                                 epoch.has_rmc_or_gns):
            self._finish(out)  # (an epoch of GLL alone is a multiplexer's stray: wait)
        return out

    def flush(self) -> list[GnssFix]:
        out: list[GnssFix] = []
        self._finish(out)
        return out

    # ----------------------------------------------------------------- epochs

    def _learn_ender(self, kind: tuple[str | None, int]) -> None:
        """``kind``: (type, how many of it in a row) of the sentence before a new time."""
        if kind[0] is None:
            return
        if self._ender is not None and kind != self._ender:
            self._distrust_ender()  # something came after the supposed end of the cycle
        if kind == self._ender_candidate:
            self._ender_streak += 1
        else:
            self._ender_candidate, self._ender_streak = kind, 1
        if self._ender is None and self._ender_streak >= self._streak_needed:
            self._ender = kind

    def _distrust_ender(self) -> None:
        if self._ender is not None:
            self._streak_needed *= 2
        self._ender = self._ender_candidate = None
        self._ender_streak = 0

    def _finish(self, out: list[GnssFix]) -> None:
        epoch, self._epoch = self._epoch, None
        if epoch is None:
            return
        if epoch.tod_ns is not None:
            self._closed_tod_ns = epoch.tod_ns
        if epoch.gga_quality is not None and (epoch.gga_position is not None or
                                              epoch.gga_quality == FixQuality.INVALID):
            quality, position = epoch.gga_quality, epoch.gga_position  # GGA decides
        else:
            quality, position = epoch.other_quality, epoch.other_position
        if quality is None:
            return
        self.quality = quality
        if quality == FixQuality.INVALID or position is None:
            return
        utc_ns, has_date = self._utc(epoch)
        mode = epoch.gsa_mode if epoch.gsa_mode in (2, 3) else (
            3 if epoch.altitude_m is not None else 2)
        fix = GnssFix(
            t_ns=epoch.t_ns, port=self.port, lat=position[0], lon=position[1],
            quality=quality, utc_ns=utc_ns, utc_has_date=has_date,
            altitude_m=epoch.altitude_m, satellites=epoch.satellites, hdop=epoch.hdop,
            correction_age_s=epoch.correction_age_s, station_id=epoch.station_id,
            speed_mps=epoch.speed_mps, course_deg=epoch.course_deg, mode=mode,
        )
        self.fixes += 1
        self.last_fix = fix
        out.append(fix)

    def _utc(self, epoch: _Epoch) -> tuple[int | None, bool]:
        tod = epoch.tod_ns
        if tod is None:
            return None, False
        date = epoch.date
        if date is None and self._last_date is not None:
            date = self._last_date
            if self._last_tod_ns is not None and tod < self._last_tod_ns - _DAY_NS // 2:
                date += dt.timedelta(days=1)  # passed midnight since the last dated epoch
        if date is None:
            return tod, False
        self._last_date, self._last_tod_ns = date, tod
        return (date - _EPOCH_DATE).days * _DAY_NS + tod, True

    # ----------------------------------------------------------------- sentences

    def _take_gga(self, epoch: _Epoch, msg: pynmea2.NMEASentence) -> None:
        qual = _field(msg, "gps_qual")
        try:
            epoch.gga_quality = FixQuality(int(qual)) if qual is not None else FixQuality.INVALID
        except ValueError:
            epoch.gga_quality = FixQuality.INVALID
        epoch.gga_position = _lat_lon(msg)
        sats = _float(_field(msg, "num_sats"))
        epoch.satellites = int(sats) if sats is not None else epoch.satellites
        epoch.hdop = _float(_field(msg, "horizontal_dil")) or epoch.hdop
        epoch.altitude_m = _float(_field(msg, "altitude"))
        epoch.correction_age_s = _float(_field(msg, "age_gps_data"))
        station = _field(msg, "ref_station_id")
        epoch.station_id = str(station).strip() or None if station is not None else None

    def _take_rmc(self, epoch: _Epoch, msg: pynmea2.NMEASentence) -> None:
        epoch.has_rmc_or_gns = True
        if _field(msg, "status") == "A":
            quality = _FAA_QUALITY.get(str(_field(msg, "mode_indicator") or "A")[:1],
                                       FixQuality.GPS)
            position = _lat_lon(msg)
        else:
            quality, position = FixQuality.INVALID, None
        self._other(epoch, quality, position)
        speed = _float(_field(msg, "spd_over_grnd"))
        if speed is not None:
            epoch.speed_mps = speed * KNOT_MPS
        course = _float(_field(msg, "true_course"))
        if course is not None:
            epoch.course_deg = course
        date = _field(msg, "datestamp")
        if isinstance(date, dt.date):
            epoch.date = date

    def _take_vtg(self, epoch: _Epoch, msg: pynmea2.NMEASentence) -> None:
        if epoch.speed_mps is None:
            knots = _float(_field(msg, "spd_over_grnd_kts"))
            kmph = _float(_field(msg, "spd_over_grnd_kmph"))
            if knots is not None:
                epoch.speed_mps = knots * KNOT_MPS
            elif kmph is not None:
                epoch.speed_mps = kmph / 3.6
        if epoch.course_deg is None:
            epoch.course_deg = _float(_field(msg, "true_track"))

    def _take_gsa(self, epoch: _Epoch, msg: pynmea2.NMEASentence) -> None:
        mode = _float(_field(msg, "mode_fix_type"))
        if mode is not None and epoch.gsa_mode is None:
            epoch.gsa_mode = int(mode)
        if epoch.hdop is None:
            epoch.hdop = _float(_field(msg, "hdop"))

    def _take_gll(self, epoch: _Epoch, msg: pynmea2.NMEASentence) -> None:
        if _field(msg, "status") == "A":
            quality = _FAA_QUALITY.get(str(_field(msg, "faa_mode") or "A")[:1], FixQuality.GPS)
            self._other(epoch, quality, _lat_lon(msg))
        else:
            self._other(epoch, FixQuality.INVALID, None)

    def _take_gns(self, epoch: _Epoch, msg: pynmea2.NMEASentence) -> None:
        # GNS mode: one FAA letter per constellation; the best one counts.
        epoch.has_rmc_or_gns = True
        letters = str(_field(msg, "mode_indicator") or "N")
        qualities = [_FAA_QUALITY.get(ch, FixQuality.INVALID) for ch in letters]
        valid = [q for q in qualities if q != FixQuality.INVALID]
        quality = max(valid, key=lambda q: (q.is_corrected, q == FixQuality.GPS), default=(
            FixQuality.INVALID))
        self._other(epoch, quality, _lat_lon(msg) if valid else None)
        if epoch.altitude_m is None:
            epoch.altitude_m = _float(_field(msg, "altitude"))
        if epoch.hdop is None:
            epoch.hdop = _float(_field(msg, "hdop"))
        if epoch.correction_age_s is None:
            epoch.correction_age_s = _float(_field(msg, "age_gps_data"))

    def _take_zda(self, epoch: _Epoch, msg: pynmea2.NMEASentence) -> None:
        with contextlib.suppress(TypeError, ValueError, AttributeError):
            epoch.date = dt.date(int(msg.year), int(msg.month), int(msg.day))

    @staticmethod
    def _other(epoch: _Epoch, quality: FixQuality, position: tuple[float, float] | None
               ) -> None:
        """RMC/GLL/GNS: keep the first valid report of the epoch."""
        if epoch.other_quality in (None, FixQuality.INVALID):
            epoch.other_quality = quality
            epoch.other_position = position


def decode_sentences(sentences: list[NmeaSentence], port: str) -> list[GnssFix]:
    """All fixes of a finished list of sentences (e.g. an imported log)."""
    assembler = FixAssembler(port)
    fixes: list[GnssFix] = []
    for sentence in sentences:
        fixes.extend(assembler.feed(sentence))
    return fixes + assembler.flush()
