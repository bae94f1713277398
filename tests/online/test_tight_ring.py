"""The no-GNSS matcher round a tight one-way roundabout (Andorra, OSM way 24914563: R 8.6 m,
54 m round; the simulated car drives it 2.5 times and leaves by its third exit).

Why: the lane-offset correction of the odometer (``EngineConfig.lane_offset_m``: on a
two-way road the wheels measure the lane right of the centreline, o·κ longer per metre in a
left turn) must follow the road the car is on. It once followed the route's tail link, the
edge ``lookahead_m`` (55 m) ahead, which on a 54 m ring is already an exit road (two-way):
round the one-way ring the measured arclength came out 1/(1 + 1.75 m / 8.6 m) = 17 % short,
the along-track error grew to 7 m behind the car within two laps and the car was matched
onto the wrong exit (benchmarks/README.md, branch ringfix).
"""

from __future__ import annotations

import numpy as np
import pytest

from matcher.evaluation.metrics import path_errors
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording, profile_for
from vehicle.records import Diagnostic

pytestmark = pytest.mark.shared

RING_WAY = 24914563
#: the benchmark's andorra drive of seed 0 (its route for 450 s), cut after the ring
SEED, ROUTE_S, DRIVE_S = 0, 450.0, 125.0


@pytest.fixture(scope="module")
def ring_drive(shared_data, tmp_path_factory):
    """(truth poses, matched outputs) of the drive from a start 15 m off the true one
    (radius 50 m), gyro and wheels, no GNSS."""
    from matcher.roadmap import load_map
    from vehicle.simulator.scenarios import get_scenario
    from vehicle.simulator.simulate import route_for, simulate, write_mcap

    path = shared_data / "osm" / "andorra.osm.pbf"
    net = load_map(path)
    scenario = get_scenario("gyro-wheel")
    route = route_for(net, scenario, np.random.default_rng([SEED, 0x51A]), ROUTE_S)
    sim = simulate(net, scenario, seed=SEED, duration_s=DRIVE_S, route=route, map_path=path)
    rec = write_mcap(sim, tmp_path_factory.mktemp("ring") / "drive.mcap")
    t0 = sim.truth[0]
    x, y = net.projection.to_xy(np.array([t0.lon]), np.array([t0.lat]))
    lon, lat = net.projection.to_lonlat(x + 12.0, y - 9.0)
    engine = OnlineMatcher(net, EngineConfig(start=(float(np.ravel(lat)[0]),
                                                    float(np.ravel(lon)[0]), 50.0)))
    decoder = MeasurementDecoder(profile_for(rec, None))
    outs = []
    for batch in iter_recording(rec).batches():
        for m in decoder.decode_batch(batch):
            if type(m) is not Diagnostic:
                outs.extend(engine.feed(m))
    return sim.truth, outs


def _errors(truth, outs):
    tt = np.array([p.t_ns for p in truth])
    t = np.array([o.t_ns for o in outs])
    pe = path_errors(tt, np.array([p.lat for p in truth]), np.array([p.lon for p in truth]), t,
                     np.array([o.lat for o in outs]), np.array([o.lon for o in outs]))
    idx = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, tt.size - 1)
    return pe, np.array([truth[i].way_id for i in idx])


def test_the_drive_goes_round_the_ring_twice(ring_drive):
    truth, _outs = ring_drive
    on = [p for p in truth if p.way_id == RING_WAY]
    assert on and on[-1].s_m - on[0].s_m > 2 * 54.0  # (route arclength: the ring twice and more)


def test_round_the_ring_the_along_error_stays_within_metres(ring_drive):
    truth, outs = ring_drive
    pe, way = _errors(truth, outs)
    matched = np.array([o.way_id for o in outs])
    decided = np.array([o.decided for o in outs])
    on = (way == RING_WAY) & (matched == RING_WAY)
    assert on.sum() >= 6
    # without the fix: 3 m behind after one lap, 7–10 m after two (measured 9.7 m)
    assert np.max(np.abs(pe.along_m[on])) < 4.0
    # and no output decided on another road while the car is on the ring
    assert (matched[decided & (way == RING_WAY)] == RING_WAY).all()


def test_the_car_leaves_by_the_right_exit(ring_drive):
    truth, outs = ring_drive
    pe, way = _errors(truth, outs)
    matched = np.array([o.way_id for o in outs])
    decided = np.array([o.decided for o in outs])
    after = np.zeros(len(outs), bool)
    after[np.flatnonzero(way == RING_WAY)[-1] + 1:] = True
    assert (after & decided).sum() >= 2
    # every output decided after the ring on the road the car took, close along it
    # (without the fix the best route left by the exit before, decided 35 m off)
    assert (matched[after & decided] == way[after & decided]).all()
    assert np.max(np.abs(pe.along_m[after & decided])) < 5.0
