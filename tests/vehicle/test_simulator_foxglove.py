"""A simulated recording carries what Foxglove plots and maps: ``/can/<bus>/signals`` decoded
through the profile's DBC (equal to what cantools decodes from the raw frames beside them)
and ``/truth/fix`` (foxglove.LocationFix) for every ``/truth/pose``, both valid against the
schemas stored in the file and read with the stock ``mcap`` reader."""

from __future__ import annotations

import json
import math

import cantools
import jsonschema
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from matcher.roadmap import load_map
from vehicle.profile import load_profile
from vehicle.simulator.simulate import simulate, write_mcap
from vehicle.town import write_town

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("simfox")
    net = load_map(write_town(tmp / "town.osm"))
    return write_mcap(simulate(net, "city", seed=3, duration_s=15), tmp / "sim.mcap")


def test_signals_are_the_dbc_decode_of_the_raw_frames(recording):
    db = cantools.database.load_file(load_profile().can.dbc_path)
    raw, signals = [], []
    with open(recording, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        can = [c.topic for c in reader.get_summary().channels.values()
               if c.topic.startswith("/can/")]
        assert sorted(can) == ["/can/chassis/raw", "/can/chassis/signals"]
        protobuf = DecoderFactory()
        for schema, channel, message in reader.iter_messages(topics=can):
            if channel.topic.endswith("/raw"):
                decoded = protobuf.decoder_for("protobuf", schema)(message.data)
                raw.append((channel.topic, message.log_time, decoded.id, bytes(decoded.data)))
            else:
                obj = json.loads(message.data)
                jsonschema.validate(obj, json.loads(schema.data))
                signals.append((channel.topic, message.log_time, obj))
    assert raw and len(signals) == len(raw)  # every bench frame is in the DBC
    names = set()
    for (rtopic, rt, ident, data), (stopic, st, obj) in zip(raw, signals, strict=True):
        assert stopic == rtopic.replace("/raw", "/signals") and st == rt
        message = db.get_message_by_frame_id(ident)
        assert obj["id"] == ident and obj["message"] == message.name
        assert obj["signals"] == pytest.approx(message.decode(data, decode_choices=False))
        names.add(obj["message"])
    assert {"WHEEL_PULSES", "YAW_RATE"} <= names
    pulses = [o["signals"]["WHL_PUL_FL"] for _t, _s, o in signals
              if o["message"] == "WHEEL_PULSES"]
    assert len(set(pulses)) > 10  # the wheels turn: something to plot


def test_truth_fix_beside_every_truth_pose(recording):
    poses, fixes = [], []
    with open(recording, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(
                topics=["/truth/pose", "/truth/fix"]):
            obj = json.loads(message.data)
            jsonschema.validate(obj, json.loads(schema.data))
            (fixes if channel.topic == "/truth/fix" else poses).append((message.log_time, obj))
            if channel.topic == "/truth/fix":
                assert schema.name == "foxglove.LocationFix"
    assert len(fixes) == len(poses) > 500
    for (tp, pose), (tf, fix) in zip(poses, fixes, strict=True):
        assert tp == tf and fix["timestamp"]["sec"] * 10**9 + fix["timestamp"]["nsec"] == tp
        assert (fix["latitude"], fix["longitude"]) == (pose["lat"], pose["lon"])
        assert fix["position_covariance_type"] == 3  # KNOWN: the truth is exact
        assert fix["heading"] == pytest.approx(math.radians(pose["heading_deg"] % 360.0))
        speed = math.hypot(fix["velocity"]["x"], fix["velocity"]["y"])
        assert speed == pytest.approx(pose["speed_mps"], abs=1e-9)
