"""`trasse match` end to end: recording in, MCAP / CSV / GeoJSON / route list out."""

from __future__ import annotations

import csv
import json

import pytest
from mcap.reader import make_reader
from online_synth import T0_NS, branch_scenario, write_drive

from matcher.online.outputs import CSV_COLUMNS
from trasse.cli import main
from vehicle.errors import TrasseError
from vehicle.recording import RecordingMetadata, RecordingWriter, read_records
from vehicle.records import Diagnostic, FixQuality, GnssFix, MatchedPosition


@pytest.fixture
def drive(tmp_path):
    main_path, forward = branch_scenario(tmp_path / "map")
    rec = tmp_path / "drive.mcap"
    write_drive(rec, main_path, speed=10.0, gyro_bias_dps=0.5, wheel_scale=1.01,
                gnss_sigma=1.5, gnss_hz=1.0)
    return rec, tmp_path / "map", forward


def test_match_writes_every_output(drive, tmp_path, capsys):
    rec, map_dir, forward = drive
    out_mcap, out_csv = tmp_path / "m.mcap", tmp_path / "m.csv"
    out_geo, out_route = tmp_path / "m.geojson", tmp_path / "route.txt"
    assert main(["match", str(rec), "--map", str(map_dir), "-o", str(out_mcap), "--csv",
                 str(out_csv), "--geojson", str(out_geo), "--route-out", str(out_route)]) == 0
    err = capsys.readouterr().err
    assert "epochs" in err and "x real time" in err

    with open(out_csv, newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert ",".join(rows[0]) == ("t_ns,lat,lon,way_id,s_m,along_sigma_m,method,p,confidence,"
                                 "decided,edge_id,heading_deg")
    body = rows[1:]
    assert len(body) >= 90
    assert {r[9] for r in body} <= {"0", "1"} and "1" in {r[9] for r in body}
    assert {r[6] for r in body} >= {"coordinates", "curvature_image"}

    geo = json.loads(out_geo.read_text())
    assert geo["type"] == "FeatureCollection" and len(geo["features"]) == len(body)
    assert geo["features"][0]["geometry"]["type"] == "Point"

    # read back with the stock mcap reader: one /match/position per CSV row
    with open(out_mcap, "rb") as f:
        topics = [ch.topic for _s, ch, _m in make_reader(f).iter_messages()]
    assert topics.count("/match/position") == len(body)
    matches = [r for r in read_records(out_mcap) if isinstance(r, MatchedPosition)]
    assert [m.t_ns for m in matches] == [int(r[0]) for r in body]

    route = [int(line) for line in out_route.read_text().split()]
    assert route[: len(forward[0])] == forward[0]
    assert set(route) <= set(forward[0]) | set(forward[1])


def test_rejected_fixes_land_in_diagnostics(tmp_path):
    main_path, _ = branch_scenario(tmp_path / "map")
    rec = tmp_path / "drive.mcap"
    write_drive(rec, main_path, speed=10.0, gnss_hz=1.0)
    # add a fix 300 m off the road and one with too few satellites
    jumped = tmp_path / "jumped.mcap"
    with RecordingWriter(jumped, RecordingMetadata(source="test")) as w:
        injected = False
        for r in read_records(rec):
            w.write(r)
            if isinstance(r, GnssFix) and not injected and r.t_ns > T0_NS + 40 * 10**9:
                injected = True
                w.write(GnssFix(r.t_ns + 1, r.port, r.lat + 0.003, r.lon, FixQuality.DGPS,
                                satellites=9, hdop=0.9))
                w.write(GnssFix(r.t_ns + 2, r.port, r.lat, r.lon, FixQuality.DGPS,
                                satellites=2, hdop=0.9))
    out = tmp_path / "m.mcap"
    assert main(["match", str(jumped), "--map", str(tmp_path / "map"), "--profile",
                 "vehicle/profiles/bench.toml", "-o", str(out), "--quiet"]) == 0
    diags = [r for r in read_records(out) if isinstance(r, Diagnostic)]
    kinds = {d.kind for d in diags}
    assert "gnss_satellites" in kinds
    assert kinds & {"gnss_increment", "gnss_dr_inconsistent"}
    assert all(d.source == "matcher" for d in diags)


def test_missing_map_is_a_clear_error(drive, tmp_path, capsys):
    rec, _map, _ = drive
    assert main(["match", str(rec), "--map", str(tmp_path / "nope.osm")]) == 1
    assert "nope.osm: no such map" in capsys.readouterr().err
    with pytest.raises(TrasseError, match="no such file"):
        from matcher.online.source import iter_recording
        next(iter_recording(tmp_path / "absent.mcap"))
