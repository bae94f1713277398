"""GPX import (gpxpy): times, elevation, segments and tracks become fixes as NMEA imports write
them, and GraphHopper's map-matching regression track (its test files issue-70.gpx/.osm.gz,
Apache-2.0, map data © OpenStreetMap contributors, ODbL) matches to the streets GraphHopper's
own test expects."""

from __future__ import annotations

import csv
from datetime import UTC, datetime
from itertools import pairwise
from pathlib import Path

import gpxpy.gpx
import osmium
import pytest

from replay.importers import import_log
from replay.reader import iter_timed
from trasse.cli import main
from vehicle.errors import TrasseError
from vehicle.records import Diagnostic, FixQuality, GnssFix


def _records(path: Path) -> list[tuple[int, str, object]]:
    return list(iter_timed(path))


def test_tracks_segments_times_and_elevation(tmp_path):
    gpx = gpxpy.gpx.GPX()
    t0 = 1_700_000_000

    def point(k: int, lat: float, timed: bool = True, **kw) -> gpxpy.gpx.GPXTrackPoint:
        when = datetime.fromtimestamp(t0 + k + 0.25, UTC) if timed else None
        p = gpxpy.gpx.GPXTrackPoint(lat, 9.0, elevation=400.0 + k, time=when)
        for name, value in kw.items():
            setattr(p, name, value)
        return p

    first = gpxpy.gpx.GPXTrack(name="morning")
    a, b = gpxpy.gpx.GPXTrackSegment(), gpxpy.gpx.GPXTrackSegment()
    a.points = [point(k, 48.0 + k * 1e-4, horizontal_dilution=0.9, satellites=9)
                for k in range(3)]
    b.points = [point(10 + k, 48.1 + k * 1e-4) for k in range(2)]
    b.points.append(point(0, 48.2, timed=False))  # no <time>: placed 1 s after the last
    first.segments = [a, b]
    second = gpxpy.gpx.GPXTrack(name="evening")
    c = gpxpy.gpx.GPXTrackSegment()
    c.points = [point(100 + k, 47.0, type_of_gpx_fix="dgps") for k in range(4)]
    second.segments = [c]
    gpx.tracks = [first, second]
    gpx.waypoints = [gpxpy.gpx.GPXWaypoint(48.0, 9.0, name="home")]
    source = tmp_path / "two-drives.gpx"
    source.write_text(gpx.to_xml(version="1.1"))

    result = import_log("gpx", source, tmp_path / "out.mcap")
    assert result.counts["fixes"] == 10
    records = _records(tmp_path / "out.mcap")
    fixes = [(topic, r) for _t, topic, r in records if isinstance(r, GnssFix)]
    assert {topic for topic, _r in fixes} == {"/gnss/two-drives-1/fix", "/gnss/two-drives-2/fix"}
    morning = [r for topic, r in fixes if topic.endswith("-1/fix")]
    assert [f.t_ns for f in morning[:5]] == [(t0 + k) * 10**9 + 250_000_000
                                             for k in (0, 1, 2, 10, 11)]
    assert morning[5].t_ns == morning[4].t_ns + 10**9 and morning[5].utc_ns is None
    assert all(f.utc_ns == f.t_ns and f.utc_has_date for f in morning[:5])
    assert [f.altitude_m for f in morning[:3]] == [400.0, 401.0, 402.0]
    assert morning[0].hdop == 0.9 and morning[0].satellites == 9 and morning[0].mode == 3
    evening = [r for topic, r in fixes if topic.endswith("-2/fix")]
    assert all(f.quality is FixQuality.DGPS for f in evening) and len(evening) == 4
    diags = [r for _t, _topic, r in records if isinstance(r, Diagnostic)]
    gaps = [d for d in diags if d.kind == "gap"]
    assert len(gaps) == 1 and "track 1 segment 2" in gaps[0].message
    assert gaps[0].t_ns == morning[2].t_ns
    assert any("1 points without a <time>" in n for n in result.notes)
    assert any("1 waypoints" in n for n in result.notes)


def test_gpx_speed_and_course_extensions(tmp_path):
    source = tmp_path / "ext.gpx"
    source.write_text(
        '<?xml version="1.0"?><gpx version="1.1" creator="t" '
        'xmlns="http://www.topografix.com/GPX/1/1" '
        'xmlns:gpxtpx="http://www.garmin.com/xmlschemas/TrackPointExtension/v2">'
        '<trk><trkseg><trkpt lat="48.1" lon="9.2"><ele>300.5</ele>'
        '<time>2024-05-01T10:00:00.5Z</time><extensions><gpxtpx:TrackPointExtension>'
        '<gpxtpx:speed>13.5</gpxtpx:speed><gpxtpx:course>370</gpxtpx:course>'
        '</gpxtpx:TrackPointExtension></extensions></trkpt></trkseg></trk></gpx>')
    import_log("gpx", source, tmp_path / "out.mcap")
    (fix,) = [r for _t, _tp, r in _records(tmp_path / "out.mcap") if isinstance(r, GnssFix)]
    assert fix.speed_mps == 13.5 and fix.course_deg == 10.0 and fix.altitude_m == 300.5
    assert fix.t_ns == 1714557600_500_000_000


def test_broken_gpx_is_one_error(tmp_path):
    source = tmp_path / "broken.gpx"
    source.write_text("<gpx><trk><trkseg><trkpt lat='1' lon=")
    with pytest.raises(TrasseError, match=r"broken\.gpx: not a readable GPX file"):
        import_log("gpx", source, tmp_path / "out.mcap")


@pytest.mark.shared
def test_issue13_times_that_do_not_increase_are_kept_and_noted(shared_data, tmp_path):
    result = import_log("gpx", shared_data / "osm/issue-13.gpx", tmp_path / "13.mcap")
    assert result.counts["fixes"] == 29 and result.start_ns == result.end_ns
    assert any("28 points have a time no later" in n for n in result.notes)


def _way_names(osm: Path) -> dict[int, str]:
    names: dict[int, str] = {}

    class Ways(osmium.SimpleHandler):
        def way(self, w) -> None:
            names[w.id] = w.tags.get("name", "")

    Ways().apply_file(str(osm))
    return names


@pytest.mark.shared
def test_graphhopper_issue70_matches_the_streets_graphhopper_expects(shared_data, tmp_path,
                                                                     capsys):
    gpx_file, osm = shared_data / "osm/issue-70.gpx", shared_data / "osm/issue-70.osm.gz"
    mcap = tmp_path / "issue-70.mcap"
    assert main(["import", "gpx", str(gpx_file), "-o", str(mcap)]) == 0
    fixes = [r for _t, _tp, r in _records(mcap) if isinstance(r, GnssFix)]
    assert len(fixes) == 17 and all(f.altitude_m == 382.0 for f in fixes)
    assert fixes[0].t_ns == 1262307653 * 10**9  # 2010-01-01T01:00:53Z
    assert {b.t_ns - a.t_ns for a, b in pairwise(fixes)} == {60 * 10**9}
    out = tmp_path / "matched.csv"
    assert main(["match", str(mcap), "--map", str(osm), "--csv", str(out)]) == 0
    names = _way_names(osm)
    streets: list[str] = []
    with open(out, newline="") as f:
        for row in csv.DictReader(f):
            name = names[int(row["way_id"])]
            if not streets or streets[-1] != name:
                streets.append(name)
    # GraphHopper map-matching's MapMatchingTest.testIssue70 asserts this street sequence
    assert streets == ["Милана Видака", "Бранка Радичевића", "Здравка Челара"]
