"""The first fix after an outage through a hairpin (Monaco 1 and Krems 1 of set B,
``wheel-gps``): the fix-to-fix displacement spans the bend, so it is compared with the route's
own chord over the bridged road (``GnssGate.bridged_m``), not with the road's direction at the
fix times its length. Against the direction it points 90° off on the one road there is, and
its residual alone excluded the road held through the outage: the candidate set was placed
afresh around the SA-biased fix, onto another road.

A single road (300 m, a 180° hairpin of radius 40 m, 200 m), exact wheels and gyro, 1 Hz
uncorrected fixes 15 m north of the truth (across the first straight), none for 16 s
through the hairpin (the dead reckoning bridges it; only the displacement is tested).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from online_synth import path_from_curvature, write_drive, write_network

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording, profile_for
from matcher.online.tuning import EngineTuning
from matcher.roadmap import load_map
from vehicle.records import FixQuality


def _hairpin_drive(tmp_path, tuning: EngineTuning):
    road = path_from_curvature([(300, 0), (math.pi * 40, 1 / 40), (200, 0)])
    write_network(tmp_path / "map", [np.column_stack((road.x, road.y))], node_step=10.0)
    rec = tmp_path / "drive.mcap"
    write_drive(rec, road, speed=10.0, gyro_bias_dps=0.0, wheel_scale=1.0, gnss_sigma=1.5,
                gnss_hz=1.0, seed=1, gnss_offset=(0.0, 15.0), quality=FixQuality.GPS,
                outage_s=(28.0, 44.0))
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net, EngineConfig(lane_offset_m=0.0, tuning=tuning))
    decoder = MeasurementDecoder(profile_for(rec, None))
    outs = [out for record in iter_recording(rec) for m in decoder.decode(record)
            for out in engine.feed(m)]
    return engine, outs


def test_the_road_held_through_an_outage_in_a_hairpin_is_kept(tmp_path):
    engine, outs = _hairpin_drive(tmp_path, EngineTuning())
    relocalised = [d for d in engine.diagnostics if d.kind == "relocalise"]
    assert not relocalised, [d.message for d in relocalised]
    assert engine.state.gate.bridged_m < 15.0  # the last fix 1 s after the one before it
    after = [o for o in outs if (o.t_ns - outs[0].t_ns) * 1e-9 > 46.0]
    assert len(after) > 20


def test_against_the_road_direction_the_displacement_excluded_it(tmp_path):
    """The same drive with the chord never used: the first fix after the outage finds no
    route and the candidate set starts afresh (what the change removes)."""
    tuning = dataclasses.replace(EngineTuning(), displacement_chord_m=math.inf)
    engine, _outs = _hairpin_drive(tmp_path, tuning)
    assert [d for d in engine.diagnostics if d.kind == "relocalise"]
