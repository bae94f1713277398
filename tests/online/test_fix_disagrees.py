"""A corrected fix several σ off the route makes the position undecided until one agrees.

North Bayreuth 2 of set B (``wheel-dgps``): after a turn the best route was 45 m behind the
car while the DGPS fixes, 15 m from it, were accepted; the output stayed decided until the
next fix relocalised. The route's residual to the last accepted corrected fix is now part of
the verdict (``EngineTuning.decided_fix_residual_sigmas``, 3σ of the fix).

One straight road (600 m), exact wheels and gyro, 1 Hz DGPS fixes (σ 0.3 m, HDOP 0.9, so
σ = 1.35 m as the gate assumes) that lie 8 m beside the road from 20 s to 30 s (multipath).
The gate rejects them until its dead-reckoning tolerance has grown past 8 m, accepts the last
two, and then rejects the good fixes after the window for a while the same way: from the first
accepted off-road fix until a good one is accepted again the route's residual is 7–9 m against
a bound of 4 m.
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

WINDOW_S = (20.0, 30.0)


def _drive(tmp_path, tuning: EngineTuning) -> tuple[OnlineMatcher, np.ndarray, np.ndarray]:
    road = path_from_curvature([(600, 0)])
    write_network(tmp_path / "map", [np.column_stack((road.x, road.y))], node_step=20.0)
    rec = tmp_path / "drive.mcap"
    write_drive(rec, road, speed=10.0, gnss_sigma=0.3, gnss_hz=1.0, seed=2,
                gnss_offset=(0.0, 8.0), offset_s=WINDOW_S)
    engine = OnlineMatcher(load_map(tmp_path / "map"),
                           EngineConfig(lane_offset_m=0.0, tuning=tuning))
    decoder = MeasurementDecoder(profile_for(rec, None))
    outs = [out for record in iter_recording(rec) for m in decoder.decode(record)
            for out in engine.feed(m)]
    t = np.array([(o.t_ns - outs[0].t_ns) * 1e-9 for o in outs])
    return engine, t, np.array([o.decided for o in outs])


def test_the_position_is_not_decided_while_corrected_fixes_lie_off_the_route(tmp_path):
    engine, t, decided = _drive(tmp_path, EngineTuning())
    rejected = [d for d in engine.diagnostics if d.kind.startswith("gnss_")]
    assert 5 < len(rejected) < 25  # the gate let some of the offset fixes through
    doubt = (t > WINDOW_S[0]) & (t < WINDOW_S[1] + 10.0)
    assert (doubt & ~decided).sum() >= 5
    assert decided[(t > 10.0) & (t < WINDOW_S[0])].all()
    assert decided[t > WINDOW_S[1] + 10.0].all()
    # the reason is on /diagnostics, once for the stretch
    said = [d for d in engine.diagnostics if d.kind == "fix_disagrees"]
    assert len(said) == 1 and "against the matched route" in said[0].message, said


def test_without_the_bound_the_off_route_fixes_leave_it_decided(tmp_path):
    """What the bound changes: the same drive with it off."""
    tuning = dataclasses.replace(EngineTuning(), decided_fix_residual_sigmas=math.inf)
    _engine, t, decided = _drive(tmp_path, tuning)
    assert decided[t > 10.0].all()
