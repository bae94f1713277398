"""`trasse match -o` for Foxglove: ``/match/fix`` (foxglove.LocationFix) for every epoch and
``/match/route`` (foxglove.GeoJSON) at a low rate, read back with the stock ``mcap`` reader
and validated against the schemas stored in the file; the CSV and GeoJSON carry the same
fields with the same values."""

from __future__ import annotations

import csv
import itertools
import json
import math

import jsonschema
import pytest
from mcap.reader import make_reader
from online_synth import branch_scenario, write_drive

from matcher.online.outputs import CROSS_SIGMA_M, CSV_COLUMNS, ROUTE_INTERVAL_S
from trasse.cli import main


@pytest.fixture(scope="module")
def matched(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("foxmatch")
    main_path, forward = branch_scenario(tmp / "map")
    rec = tmp / "drive.mcap"
    write_drive(rec, main_path, speed=10.0, gyro_bias_dps=0.5, wheel_scale=1.01,
                gnss_sigma=1.5, gnss_hz=1.0)
    out = {"mcap": tmp / "m.mcap", "csv": tmp / "m.csv", "geojson": tmp / "m.geojson",
           "route": tmp / "route.txt"}
    assert main(["match", str(rec), "--map", str(tmp / "map"), "-o", str(out["mcap"]),
                 "--csv", str(out["csv"]), "--geojson", str(out["geojson"]),
                 "--route-out", str(out["route"]), "--quiet"]) == 0
    return out, forward


def _messages(path):
    """(topic, schema name, decoded JSON, log_time), each validated against its stored schema."""
    out = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            obj = json.loads(message.data)
            assert schema.encoding == "jsonschema"
            jsonschema.validate(obj, json.loads(schema.data))
            out.append((channel.topic, schema.name, obj, message.log_time))
    return out


def test_match_fix_for_every_epoch_with_the_sigma_as_covariance(matched):
    out, _ = matched
    msgs = _messages(out["mcap"])
    positions = [(o, t) for topic, _n, o, t in msgs if topic == "/match/position"]
    fixes = [(o, t) for topic, n, o, t in msgs if topic == "/match/fix"]
    assert {n for topic, n, _o, _t in msgs if topic == "/match/fix"} == {"foxglove.LocationFix"}
    assert len(fixes) == len(positions) >= 90
    for (pos, tp), (fix, tf) in zip(positions, fixes, strict=True):
        assert tp == tf == pos["t_ns"]
        assert fix["timestamp"] == {"sec": tp // 10**9, "nsec": tp % 10**9}
        assert (fix["latitude"], fix["longitude"]) == (pos["lat"], pos["lon"])
        assert fix["position_covariance_type"] == 1  # APPROXIMATED
        c = fix["position_covariance"]
        # trace = along² + cross² whatever the heading; the rotation keeps it symmetric
        assert c[0] + c[4] == pytest.approx(pos["along_sigma_m"] ** 2 + CROSS_SIGMA_M ** 2)
        assert c[1] == c[3] and c[8] == 0.0
        assert fix["heading"] == pytest.approx(math.radians(pos["heading_deg"] % 360.0))
        meta = {kv["key"]: kv["value"] for kv in fix["metadata"]}
        assert meta["edge_id"] == str(pos["edge_id"])


def test_match_route_is_geojson_of_the_route_and_the_roads_near_the_car(matched):
    out, forward = matched
    msgs = _messages(out["mcap"])
    routes = [(json.loads(o["geojson"]), t) for topic, n, o, t in msgs
              if topic == "/match/route" and n == "foxglove.GeoJSON"]
    positions = [t for topic, _n, _o, t in msgs if topic == "/match/position"]
    span_s = (positions[-1] - positions[0]) / 1e9
    # every 5 s of host time, plus the whole route once more at the end
    assert len(routes) == pytest.approx(span_s / ROUTE_INTERVAL_S + 1, abs=2)
    gaps = [(b - a) / 1e9 for (_g, a), (_h, b) in itertools.pairwise(routes[:-1])]
    assert min(gaps) >= ROUTE_INTERVAL_S
    for geo, _t in routes:
        assert geo["type"] == "FeatureCollection"
        for f in geo["features"]:
            assert f["geometry"]["type"] == "LineString" and len(f["geometry"]["coordinates"]) >= 2
            assert f["properties"]["role"] in ("route", "candidate")
    assert any(f["properties"]["role"] == "candidate" for g, _t in routes[:-1]
               for f in g["features"])
    final, t_end = routes[-1]
    assert t_end == positions[-1]
    edges = [f["properties"]["edge_id"] for f in final["features"]
             if f["properties"]["role"] == "route"]
    file_route = [int(line) for line in out["route"].read_text().split()]
    assert set(edges) <= set(forward[0]) | set(forward[1])
    # the decided epochs' route, gaps joined, is the engine's route from the first decision on
    k = file_route.index(edges[0])
    assert len(edges) > 20 and edges == file_route[k:k + len(edges)]
    # lon first, and on the matched route: the first point of the route is near the first fix
    lon, lat = final["features"][0]["geometry"]["coordinates"][0]
    first = next(o for topic, _n, o, _t in msgs if topic == "/match/fix")
    assert abs(lat - first["latitude"]) < 0.01 and abs(lon - first["longitude"]) < 0.01


def test_csv_and_geojson_carry_the_same_fields_and_values(matched):
    out, _ = matched
    with open(out["csv"], newline="") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == CSV_COLUMNS and CSV_COLUMNS[-2:] == ("edge_id", "heading_deg")
    features = json.loads(out["geojson"].read_text())["features"]
    assert len(features) == len(rows)
    for row, feat in zip(rows, features, strict=True):
        props = feat["properties"]
        assert tuple(props) == CSV_COLUMNS
        for key in CSV_COLUMNS:
            value = props[key]
            if value is None:
                assert row[key] == ""
            elif isinstance(value, bool):
                assert row[key] == str(int(value))
            elif isinstance(value, str):
                assert row[key] == value
            else:
                assert float(row[key]) == value, key
        assert feat["geometry"]["coordinates"] == [props["lon"], props["lat"]]
    assert all(r["edge_id"] != "" and r["heading_deg"] != "" for r in rows)
