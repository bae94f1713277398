"""A junction drive where the car cuts the corner: the along-path error at the curve.

The car is simulated through the synthetic town's blocks (junction turns of 90°, every
sensor: wheels, gyro, DGPS) and drives the path a car drives, its lane and the rounded corner,
not the map's centreline; the map's arclength through each turn is therefore not the driven
one (metres: the outside of a left turn is longer, the inside of a right turn shorter). The
measure is the evaluation's along-path error (the foot on the true driven path,
:func:`matcher.evaluation.metrics.path_errors`), on the decided epochs whose true position is
inside a turn (heading change over ±10 m of true arclength above 45°).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from matcher.evaluation.batch import engine_config
from matcher.evaluation.drives import drive_from_simulation
from matcher.evaluation.metrics import path_errors
from matcher.online.engine import OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.tuning import EngineTuning
from vehicle.simulator.scenarios import get_scenario
from vehicle.simulator.simulate import simulate

pytestmark = pytest.mark.slow

#: a true position is in a turn when its heading changes by more than this over ±10 m
TURN_RAD = math.radians(45.0)


@pytest.fixture(scope="module")
def blocks_drive(town):
    """The blocks route with every sensor (the simulated drive)."""
    path, net = town
    scenario = dataclasses.replace(get_scenario("city"), route="blocks")
    sim = simulate(net, scenario, seed=0, map_path=path)
    return drive_from_simulation(sim, net, "city")


@pytest.fixture(scope="module")
def corner_drive(blocks_drive):
    """The blocks route matched by the engine fed record by record; per epoch: decided, in a
    turn, the along-path error; and per turn of the route the driven arclength against the
    map's over the same ±20 m of map arclength."""
    return _matched(blocks_drive, EngineTuning())


def _matched(d, tuning: EngineTuning):
    net = d.net
    engine = OnlineMatcher(net, engine_config(d, "city", "auto", tuning=tuning))
    decoder = MeasurementDecoder(d.profile)
    outs = [o for r in d.records for m in decoder.decode(r) for o in engine.feed(m)]
    truth_t = np.round(d.truth_t_s * 1e9).astype(np.int64) + d.t0_ns
    t = np.array([o.t_ns for o in outs], dtype=np.int64)
    err = path_errors(truth_t, d.truth_lat, d.truth_lon, t, np.array([o.lat for o in outs]),
                      np.array([o.lon for o in outs]))
    moving = np.r_[True, np.diff(d.truth_s) > 1e-3]
    s_map, heading = d.truth_s[moving], np.unwrap(d.truth_heading[moving])
    s_now = np.interp(t, truth_t, d.truth_s)
    turned = np.abs(np.interp(s_now + 10.0, s_map, heading) -
                    np.interp(s_now - 10.0, s_map, heading))
    decided = np.array([o.decided for o in outs], dtype=bool)
    in_turn = decided & (turned > TURN_RAD) & np.isfinite(err.along_m)
    # the route's turns: centreline heading change over ±10 m above 45°, one per run
    route = d.route
    grid = np.arange(20.0, route.length - 20.0, 1.0)
    sharp = np.abs(np.interp(grid + 10.0, route.s, route.heading) -
                   np.interp(grid - 10.0, route.s, route.heading)) > TURN_RAD
    runs = np.flatnonzero(np.diff(np.r_[0, sharp.astype(int), 0]))
    driven = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(d.truth_x),
                                                       np.diff(d.truth_y)))])
    cut = []
    for a, b in zip(runs[::2], runs[1::2], strict=True):
        s_v = 0.5 * (grid[a] + grid[b - 1])
        if s_v - 20.0 < s_map[0] or s_v + 20.0 > s_map[-1]:
            continue
        t_in, t_out = np.interp([s_v - 20.0, s_v + 20.0], s_map, d.truth_t_s[moving])
        cut.append(40.0 - float(np.diff(np.interp([t_in, t_out], d.truth_t_s, driven))[0]))
    return err.along_m[in_turn], np.array(cut), int(decided.sum()), len(outs), err.along_m


def test_the_car_cuts_the_corners_the_map_does_not(corner_drive):
    """The drive is what the test is about: through each turn the car drives a different
    arclength than the centreline's 40 m (the inside lane and the rounded corner)."""
    _along, cut, _decided, _n, _all = corner_drive
    assert cut.size >= 4, "the blocks route turns at junctions and in curved streets"
    # the outside of a left turn is metres longer than the centreline, the inside of a
    # right turn shorter, and the rounded corner shortens both (measured: 0.7 to 6.4 m per turn)
    assert np.sum(np.abs(cut) > 2.0) >= 4, f"map minus driven arclength per turn: {cut}"


def test_along_path_error_in_the_turns_stays_near_a_metre(corner_drive):
    """What the matcher gives today at the curves (a guard: the corner must not cost the
    metres a centreline-only profile would)."""
    along, _cut, decided, n, _all = corner_drive
    assert decided / n > 0.7
    assert along.size >= 10
    assert float(np.median(np.abs(along))) < 1.0
    assert math.sqrt(float(np.mean(along ** 2))) < 2.5


@pytest.mark.xfail(strict=True, reason="not met yet: measured on this drive, the along-path "
                   "error at the turns is 1.0 m RMS, 0.94 m median (24 epochs; most turns "
                   "output by the coordinates, the heading image only where its σ is below "
                   "the coordinates'): the map profile is the centreline, not the path driven; "
                   "remove this mark when it holds")
def test_along_path_error_at_the_curve_is_decimetres(corner_drive):
    along, _cut, _decided, _n, _all = corner_drive
    assert math.sqrt(float(np.mean(along ** 2))) <= 0.3


def test_the_corner_options_match_the_drive_as_well(blocks_drive, corner_drive):
    """The measured corners squared and the route on the lane's arclength (options, off by
    default: not better on the benchmark table) still match the drive: a guard that they
    work, and that they change what the fit sees (not the same outputs)."""
    along, _cut, decided, n, every = _matched(
        blocks_drive, EngineTuning(square_corners=True, lane_arclength=True))
    *_, base = corner_drive
    assert decided / n > 0.7
    assert along.size >= 10
    assert float(np.median(np.abs(along))) < 1.0
    assert every.size != base.size or not np.array_equal(every, base, equal_nan=True)
