"""GPX 1.0/1.1 tracks (gpxpy) → decoded fixes on ``/gnss/<port>/fix``, as the NMEA importer
writes them.

* Every track point becomes a :class:`~vehicle.records.GnssFix` with its latitude, longitude and
  elevation (``altitude_m``), and what the point carries of satellites, HDOP, DGPS age and
  station, fix type, speed and course (GPX 1.0 ``<speed>``/``<course>``, or the common
  ``speed``/``course`` extensions).
* Host time ``t_ns`` is the point's ``<time>`` (UTC, to the microsecond; GPX has no other
  clock), so ``utc_ns`` is the same instant with ``utc_has_date``.
* Segments: all segments of one track share the port; each new segment after the first is a
  ``gap`` diagnostic (a GPX segment break means the recorder lost its fix or was paused).
* Tracks: a file with one track writes ``/gnss/<port>/fix``; with several, track *k* is
  ``<port>-k`` (so overlapping tracks never interleave on one topic).
* Points without a time cannot be placed on the clock: they take the previous point's time
  plus :data:`UNTIMED_SPACING_S`, or the file's ``<metadata><time>`` (else ``--date``, else
  the Unix epoch) for the first point, and each such run is reported. Times that do not
  increase are kept as the file has them and counted in a note.

Routes (``<rte>``) and waypoints (``<wpt>``) are planned, not driven, so they are counted in a
note and not imported.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import gpxpy
import gpxpy.gpx

from replay.importers import ImportOptions, anchor_ns, rejected
from vehicle.errors import TrasseError
from vehicle.records import Diagnostic, FixQuality, GnssFix

_NS = 1_000_000_000
#: GPX <fix> → GGA quality and gpsd mode
_FIX = {"2d": (FixQuality.GPS, 2), "3d": (FixQuality.GPS, 3), "dgps": (FixQuality.DGPS, 3),
        "pps": (FixQuality.PPS, 3), "none": (FixQuality.INVALID, 1)}
#: seconds between consecutive points that have no ``<time>``
UNTIMED_SPACING_S = 1.0


def _ns(when: datetime) -> int:
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)  # GPX times are UTC by definition
    return round(when.timestamp() * 1e6) * 1000


def _parse(source: Path) -> gpxpy.gpx.GPX:
    try:
        with open(source, encoding="utf-8", errors="replace") as f:
            return gpxpy.parse(f)
    except gpxpy.gpx.GPXException as exc:
        raise TrasseError(f"{source}: not a readable GPX file: {exc}") from None


def _extension_value(point: gpxpy.gpx.GPXTrackPoint, name: str) -> float | None:
    """``speed``/``course`` from the point's extensions (Garmin TrackPointExtension, OsmAnd,
    gpxpy's own 1.0 fields), whatever their namespace."""
    for ext in point.extensions:
        for element in ext.iter():
            tag = element.tag.rsplit("}", 1)[-1].lower()
            if tag == name and element.text:
                try:
                    value = float(element.text)
                except ValueError:
                    return None
                return value if math.isfinite(value) else None
    return None


def _speed(point: gpxpy.gpx.GPXTrackPoint) -> float | None:
    if point.speed is not None:
        return float(point.speed)  # GPX 1.0 <speed> is metres per second
    return _extension_value(point, "speed")


def _course(point: gpxpy.gpx.GPXTrackPoint) -> float | None:
    course = getattr(point, "course", None)
    if course is None:
        course = _extension_value(point, "course")
    return None if course is None else float(course) % 360.0


def _fix(point: gpxpy.gpx.GPXTrackPoint, t_ns: int, port: str, timed: bool) -> GnssFix:
    quality, mode = _FIX.get((point.type_of_gpx_fix or "").lower(), (FixQuality.GPS, None))
    if point.age_of_dgps_data is not None and quality is FixQuality.GPS:
        quality = FixQuality.DGPS
    if mode is None:
        mode = 3 if point.elevation is not None else 2
    return GnssFix(
        t_ns, port, float(point.latitude), float(point.longitude), quality,
        utc_ns=t_ns if timed else None, utc_has_date=timed,
        altitude_m=float(point.elevation) if point.elevation is not None else None,
        satellites=int(point.satellites) if point.satellites is not None else None,
        hdop=float(point.horizontal_dilution) if point.horizontal_dilution is not None
        else None,
        correction_age_s=float(point.age_of_dgps_data) if point.age_of_dgps_data is not None
        else None,
        station_id=str(point.dgps_id) if point.dgps_id is not None else None,
        speed_mps=_speed(point), course_deg=_course(point), mode=mode)


def metadata(source: Path, options: ImportOptions) -> dict[str, str]:
    gpx = _parse(source)
    meta = {"clock": "GPX point times (UTC)", "gpx_version": str(gpx.version or ""),
            "gpx_creator": str(gpx.creator or "")}
    if gpx.name:
        meta["gpx_name"] = str(gpx.name)
    return meta


def read(source: Path, options: ImportOptions) -> Iterator[GnssFix | Diagnostic]:
    gpx = _parse(source)
    base_port = options.port or source.stem
    spacing_ns = round(UNTIMED_SPACING_S * _NS)
    fallback = _ns(gpx.time) if gpx.time is not None else anchor_ns(options)
    tracks = [t for t in gpx.tracks if any(s.points for s in t.segments)]
    last_t = fallback
    untimed_total = backwards = 0
    for k, track in enumerate(tracks, 1):
        port = base_port if len(tracks) == 1 else f"{base_port}-{k}"
        prev: int | None = None
        for s, segment in enumerate(track.segments, 1):
            if not segment.points:
                continue
            if s > 1 and prev is not None:
                yield Diagnostic(prev, f"import:{source.name}", "gap",
                                 f"{source}: track {k} segment {s} starts: the GPX recording "
                                 "was interrupted here", {"track": k, "segment": s})
            untimed = 0
            for point in segment.points:
                lat, lon = point.latitude, point.longitude
                if not (math.isfinite(lat) and math.isfinite(lon)
                        and -90 <= lat <= 90 and -180 <= lon <= 180):
                    yield rejected(last_t, source, None, f"track {k} segment {s}: "
                                   f"coordinates out of range ({lat}, {lon})")
                    continue
                timed = point.time is not None
                if timed:
                    t_ns = _ns(point.time)
                else:
                    t_ns = fallback if prev is None else prev + spacing_ns
                    untimed += 1
                if prev is not None and t_ns <= prev and timed:
                    backwards += 1
                prev = last_t = t_ns
                yield _fix(point, t_ns, port, timed)
            if untimed:
                untimed_total += untimed
                yield Diagnostic(last_t, f"import:{source.name}", "import_skipped",
                                 f"{source}: track {k} segment {s}: {untimed} points without a "
                                 f"<time> were placed {spacing_ns / _NS:g} s apart",
                                 {"track": k, "segment": s, "points": untimed})
    if backwards:
        yield Diagnostic(last_t, f"import:{source.name}", "import_skipped",
                         f"{source}: {backwards} points have a time no later than the point "
                         "before them; kept as the file has them",
                         {"points": backwards})
    planned = len(gpx.waypoints) + sum(len(r.points) for r in gpx.routes)
    if planned:
        yield Diagnostic(last_t, f"import:{source.name}", "import_skipped",
                         f"{source}: {len(gpx.waypoints)} waypoints and {len(gpx.routes)} "
                         "routes not imported (planned, not driven)",
                         {"waypoints": len(gpx.waypoints), "routes": len(gpx.routes)})
    if not tracks:
        yield rejected(last_t, source, None, "no track points in this GPX file")
