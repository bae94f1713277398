"""foxglove.LocationFix and foxglove.GeoJSON builders: valid against the schema the recording
stores (jsonschema) and against the official Foxglove SDK's own message types (every field
name, type and enum value goes through ``foxglove.messages`` and back out of its protobuf
schema), with the covariance the along/cross-track σ imply."""

from __future__ import annotations

import json
import math

import foxglove.messages as fm
import jsonschema
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from vehicle import layout
from vehicle.foxglove_messages import (
    APPROXIMATED,
    KNOWN,
    RoadLine,
    enu_covariance,
    matched_fix,
    route_geojson,
    truth_fix,
)
from vehicle.recording import RecordingMetadata, RecordingWriter
from vehicle.records import MatchedPosition, TruthPose

MATCH = MatchedPosition(1_700_000_000_123_456_789, 48.2, 15.6, 42, 123.4, 2.5, "heading", 0.0,
                        0.9, True, edge_id=7, heading_deg=45.0, alternatives=2)
TRUTH = TruthPose(1_700_000_000_500_000_000, 48.2001, 15.6001, 90.0, 13.9, 42, 120.0)


def _sdk_round_trip(msg: dict) -> dict:
    """The message through the SDK's typed LocationFix, encoded and decoded by its schema."""
    kwargs = dict(msg)
    kwargs["timestamp"] = fm.Timestamp(**msg["timestamp"])
    kwargs["position_covariance_type"] = {
        0: fm.LocationFixPositionCovarianceType.Unknown,
        1: fm.LocationFixPositionCovarianceType.Approximated,
        2: fm.LocationFixPositionCovarianceType.DiagonalKnown,
        3: fm.LocationFixPositionCovarianceType.Known}[msg["position_covariance_type"]]
    if "velocity" in msg:
        kwargs["velocity"] = fm.Vector3(**msg["velocity"])
    if "color" in msg:
        kwargs["color"] = fm.Color(**msg["color"])
    if "metadata" in msg:
        kwargs["metadata"] = [fm.KeyValuePair(**kv) for kv in msg["metadata"]]
    sdk = fm.LocationFix(**kwargs)  # raises on an unknown field or a wrong type
    schema = fm.LocationFix.get_schema()
    assert schema.name == "foxglove.LocationFix"
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    decoded = cls.FromString(sdk.encode())
    out = {f.name: v for f, v in decoded.ListFields()}
    out["timestamp"] = {"sec": decoded.timestamp.seconds, "nsec": decoded.timestamp.nanos}
    return out


def test_matched_fix_is_a_valid_location_fix():
    msg = matched_fix(MATCH, cross_sigma_m=0.8)
    jsonschema.validate(msg, layout.JSON_SCHEMAS["foxglove.LocationFix"])
    assert msg["timestamp"] == {"sec": 1_700_000_000, "nsec": 123_456_789}
    assert msg["position_covariance_type"] == APPROXIMATED
    assert msg["heading"] == pytest.approx(math.pi / 4)
    back = _sdk_round_trip(msg)
    assert back["timestamp"] == msg["timestamp"]
    assert (back["latitude"], back["longitude"], back["frame_id"]) == (48.2, 15.6, "match")
    assert list(back["position_covariance"]) == msg["position_covariance"]
    assert back["position_covariance_type"] == APPROXIMATED
    assert back["heading"] == pytest.approx(math.pi / 4)
    meta = {kv.key: kv.value for kv in back["metadata"]}
    assert meta["way_id"] == "42" and meta["edge_id"] == "7" and meta["decided"] == "true"
    assert meta["along_sigma_m"] == "2.500" and meta["cross_sigma_m"] == "0.800"


def test_truth_fix_has_velocity_and_exact_covariance():
    msg = truth_fix(TRUTH)
    jsonschema.validate(msg, layout.JSON_SCHEMAS["foxglove.LocationFix"])
    assert msg["position_covariance"] == [0.0] * 9 and msg["position_covariance_type"] == KNOWN
    assert msg["velocity"]["x"] == pytest.approx(13.9) and abs(msg["velocity"]["y"]) < 1e-12
    back = _sdk_round_trip(msg)
    assert back["velocity"].x == pytest.approx(13.9) and back["color"].b == 1.0


def test_covariance_is_the_along_and_cross_sigma_rotated_by_the_heading():
    for heading in (0.0, 30.0, 90.0, 200.0):
        cov = np.array(enu_covariance(heading, 2.0, 0.5)).reshape(3, 3)
        values, vectors = np.linalg.eigh(cov[:2, :2])
        assert values == pytest.approx([0.25, 4.0])
        along = vectors[:, 1]  # the larger σ lies along the road
        h = math.radians(heading)
        assert abs(abs(along @ [math.sin(h), math.cos(h)]) - 1) < 1e-12
        assert cov[2, 2] == 0.0
    assert enu_covariance(None, 2.0, 0.5)[:5] == [4.0, 0.0, 0.0, 0.0, 4.0]


def test_route_geojson_is_a_valid_feature_collection():
    route = [RoadLine([(48.0, 15.0), (48.001, 15.001)], edge_id=1, way_id=10),
             RoadLine([(48.001, 15.001), (48.002, 15.0)], edge_id=2, way_id=11)]
    near = [RoadLine([(48.001, 15.001), (48.001, 15.003)], edge_id=5, way_id=12)]
    msg = route_geojson(route, near)
    jsonschema.validate(msg, layout.JSON_SCHEMAS["foxglove.GeoJSON"])
    fm.GeoJson(**msg)  # the SDK's own type accepts it
    geo = json.loads(msg["geojson"])
    assert geo["type"] == "FeatureCollection"
    assert [f["properties"]["role"] for f in geo["features"]] == ["route", "route", "candidate"]
    assert geo["features"][0]["geometry"] == {
        "type": "LineString", "coordinates": [[15.0, 48.0], [15.001, 48.001]]}  # lon first
    with pytest.raises(ValueError):
        route_geojson([RoadLine([(48.0, 15.0)])])


def test_recorded_with_foxglove_schema_names(tmp_path):
    path = tmp_path / "fox.mcap"
    with RecordingWriter(path, RecordingMetadata(source="test")) as w:
        w.write_json(layout.MATCH_FIX_TOPIC, matched_fix(MATCH, 0.8), MATCH.t_ns)
        w.write_json(layout.TRUTH_FIX_TOPIC, truth_fix(TRUTH), TRUTH.t_ns)
        w.write_json(layout.MATCH_ROUTE_TOPIC, route_geojson(
            [RoadLine([(48.0, 15.0), (48.001, 15.001)])]), MATCH.t_ns)
    seen = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            obj = json.loads(message.data)
            jsonschema.validate(obj, json.loads(schema.data))
            seen[channel.topic] = (schema.name, channel.message_encoding)
    assert seen == {"/match/fix": ("foxglove.LocationFix", "json"),
                    "/truth/fix": ("foxglove.LocationFix", "json"),
                    "/match/route": ("foxglove.GeoJSON", "json")}
