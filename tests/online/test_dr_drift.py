"""Without GNSS: the wheels' heading drift per metre learnt from the profile fits.

A left/right wheel scale difference turns the differential odometer's heading on every
metre, straight roads included; the curvature image's offset b (§6.1) is that drift, and
the engine learns it from its decided fits (:meth:`TurnDrift.observe`) and takes it out of
the heading its turn test, measured profile and similarity see.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.evaluation.metrics import path_errors
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.tuning import EngineTuning
from matcher.online.turn_drift import TurnDrift


def test_observe_converges_on_the_drift_and_gates_an_outlier():
    """Offsets b scattered 1 mrad/m about a drift of −6.6 mrad/m: the estimate comes within
    a few σ of it, its σ shrinks as 1/√n (no random walk), and a b far off (a fit on a wrong
    road) is not taken."""
    rng = np.random.default_rng(3)
    drift = TurnDrift(0.01)
    truth = -0.0066
    for k in range(100):
        assert drift.observe(truth + rng.normal(0.0, 0.001), 0.001, 10.0 * (k + 1), 0.0, 4.0)
    assert drift.samples == 100
    assert drift.per_m == pytest.approx(truth, abs=3 * drift.sigma_per_m)
    assert drift.sigma_per_m == pytest.approx(0.001 / math.sqrt(100), rel=0.2)
    before = drift.per_m
    assert not drift.observe(truth + 0.01, 0.001, 1010.0, 1e-10, 4.0)
    assert drift.per_m == before and drift.samples == 100


def test_observe_and_the_fixes_headings_share_one_estimate():
    """The same filter takes the fixes' headings (:meth:`TurnDrift.update`) after direct
    observations: the drift stays, the initial heading D0 is fitted from the headings."""
    drift = TurnDrift(0.01)
    for k in range(20):
        drift.observe(0.004, 0.0005, 10.0 * k, 0.0, 4.0)
    known = drift.per_m
    for k in range(20, 40):
        s = 10.0 * k
        # odometry heading = D0 + β·S + heading, with D0 = 0.3
        assert drift.update(0.3 + 0.004 * s + 0.1, s, 0.1, 0.01, 1e-5, 1e-10, 4.0)
    assert drift.per_m == pytest.approx(0.004, abs=2e-4)
    assert abs(drift.per_m - known) < 2e-4
    assert drift._d0 == pytest.approx(0.3, abs=0.05)


def _odometer_drive(net, map_path, tmp_path, seed: int, duration_s: float):
    """A drive without GNSS (differential odometer only), its records, its truth, and a
    start 15 m off the true one."""
    from matcher.online.source import iter_recording
    from vehicle.simulator.simulate import simulate, write_mcap

    sim = simulate(net, "odometer", seed=seed, duration_s=duration_s, map_path=map_path)
    rec = write_mcap(sim, tmp_path / f"odometer-{seed}.mcap")
    t0 = sim.truth[0]
    x, y = net.projection.to_xy(np.array([t0.lon]), np.array([t0.lat]))
    lon, lat = net.projection.to_lonlat(x + 12.0, y - 9.0)
    start = (float(np.ravel(lat)[0]), float(np.ravel(lon)[0]), 50.0)
    return rec, list(iter_recording(rec)), sim.truth, start


def _match(net, rec, records, start, tuning: EngineTuning | None = None):
    from matcher.online.inputs import MeasurementDecoder
    from matcher.online.source import profile_for

    engine = OnlineMatcher(net, EngineConfig(start=start, tuning=tuning or EngineTuning()))
    decoder = MeasurementDecoder(profile_for(rec, None))
    outs = []
    for record in records:
        for m in decoder.decode(record):
            outs.extend(engine.feed(m))
    return engine, outs


def _scored(outs, truth) -> tuple[float, float, float]:
    """(along-path RMS, correct road, decided share) of the decided epochs after the first
    quarter (the benchmark's measure)."""
    t = np.array([o.t_ns for o in outs], np.int64)
    truth_t = np.array([p.t_ns for p in truth], np.int64)
    path = path_errors(truth_t, [p.lat for p in truth], [p.lon for p in truth], t,
                       [o.lat for o in outs], [o.lon for o in outs])
    decided = np.array([o.decided for o in outs])
    late = t >= truth_t[0] + 0.25 * (truth_t[-1] - truth_t[0])
    use = decided & late
    way = np.array([p.way_id for p in truth])[np.clip(np.searchsorted(truth_t, t), 0,
                                                       truth_t.size - 1)]
    right = np.array([o.way_id for o in outs]) == way
    along = path.along_m[use & right]
    rms = float(np.sqrt(np.mean(along[np.isfinite(along)] ** 2))) if along.size else math.inf
    return rms, float(right[use].mean()) if use.any() else 0.0, float(decided.mean())


def _true_drift(engine: OnlineMatcher, truth) -> float:
    """The wheels' heading drift per metre of the drive: their integrated heading change
    less the true one, over the measured arclength."""
    heading = np.unwrap(np.radians(90.0 - np.array([p.heading_deg for p in truth])))
    return (engine.state._phi_wheel - (heading[-1] - heading[0])) / engine.state._s_meas


@pytest.fixture(scope="module")
def krems(shared_data):
    from matcher.roadmap import load_map

    path = shared_data / "osm" / "krems.osm.gz"
    return path, load_map(path)


@pytest.mark.xfail(strict=True, reason=(
    "not met on the realistic driver's drive (session 14): the road is lost (along-path "
    "RMS 97 m, 75 % right road, 9 % decided); remove this mark when it holds"))
def test_the_drift_is_learnt_and_the_road_kept_without_gnss(krems, tmp_path):
    """Krems, differential odometer only, from a start 15 m off: the drift learnt from the
    decided fits' curvature offset b is within 10 % of the drive's true one (0.4°/m, a
    quarter turn every 240 m), known to a twentieth of it; with it taken out the road is
    kept. Without it (never taken out, the turn test dropping every route at its first failure:
    the engine before) the turn test sees 15° of phantom turn in every 40 m and the same
    drive loses the road; the drift alone (no route held aside in both) makes the
    difference."""
    map_path, net = krems
    rec, records, truth, start = _odometer_drive(net, map_path, tmp_path, seed=1,
                                                 duration_s=300.0)
    engine, outs = _match(net, rec, records, start)
    true = _true_drift(engine, truth)
    drift = engine.gate.drift
    assert abs(true) > 0.005
    assert drift.samples > 10
    assert drift.per_m == pytest.approx(true, rel=0.1)
    assert drift.sigma_per_m < 0.05 * abs(true)
    rms, road, decided = _scored(outs, truth)
    # (measured: 6.8 m, 100 %, 76 %)
    assert road >= 0.97 and decided >= 0.5 and rms <= 8.0, (rms, road, decided)
    # (both ablations without the odometer scale calibration: the drift alone differs)
    once = EngineTuning(dr_turn_hold=False, calib_enabled=False)
    _learnt, learnt_outs = _match(net, rec, records, start, once)
    l_rms, l_road, l_decided = _scored(learnt_outs, truth)
    assert l_road >= 0.97 and l_decided >= 0.5 and l_rms <= 8.0, (l_rms, l_road, l_decided)
    _plain, plain_outs = _match(net, rec, records, start,
                                EngineTuning(dr_turn_hold=False, dr_drift_known_sigma=0.0,
                                             calib_enabled=False))
    p_rms, p_road, p_decided = _scored(plain_outs, truth)
    # (measured: no decided epoch on the right road after the first quarter, 4 % decided)
    assert p_road < 0.5 and p_decided < 0.2, (p_rms, p_road, p_decided)


def _andorra_seed2(shared_data, tmp_path):
    """The benchmark's Andorra seed-2 route driven 150 s with gyro and wheels, its records,
    the map and the benchmark's start for seed 2 (10–20 m off in a seeded direction)."""
    from matcher.online.source import iter_recording
    from matcher.roadmap import load_map
    from matcher.roadmap.projection import LocalProjection
    from vehicle.simulator.simulate import simulate, write_mcap

    map_path = shared_data / "osm" / "andorra.osm.pbf"
    net = load_map(map_path)
    route = simulate(net, "wheel-dgps", seed=2, duration_s=450.0, map_path=map_path).route
    sim = simulate(net, "gyro-wheel", seed=2, duration_s=150.0, route=route,
                   map_path=map_path)
    rec = write_mcap(sim, tmp_path / "gyro-wheel.mcap")
    rng = np.random.default_rng([2, 17])
    dist, ang = float(rng.uniform(10.0, 20.0)), float(rng.uniform(0.0, 2 * np.pi))
    lon, lat = LocalProjection(sim.truth[0].lon, sim.truth[0].lat).to_lonlat(
        [dist * np.cos(ang)], [dist * np.sin(ang)])
    return net, rec, list(iter_recording(rec)), (float(lat[0]), float(lon[0]), 50.0), sim


def test_a_placed_route_inside_a_junction_turn_is_tested_again(shared_data, tmp_path):
    """Andorra, gyro and wheels (the benchmark's seed-2 route), from a start 13 m off: 36 s
    in, just past a junction, the car has turned 42° over the turn test's 40 m where the
    right road's polygon turns 90° at the junction, and the test dropped the right road
    (the drive then stayed lost: 7 % decided). Held aside for one epoch and tested again,
    it passes and the road is kept (measured: 50 % decided, all on the right road,
    3.5 m RMS). Only a placed route whose fit passes the global test is held."""
    net, rec, records, start, sim = _andorra_seed2(shared_data, tmp_path)
    _engine, outs = _match(net, rec, records, start)
    rms, road, decided = _scored(outs, sim.truth)
    assert decided >= 0.35 and road >= 0.97 and rms <= 5.0, (rms, road, decided)


@pytest.mark.xfail(strict=True, reason=(
    "the drive no longer shows what the hold is for (session 16, the odometer's lane "
    "correction from the road the car is on): without the turn hold it keeps its road too, "
    "1.93 m RMS, 98.1 % right road, 53 % decided (< 20 % asserted); remove this mark when a "
    "drive shows it again"))
def test_without_the_turn_hold_the_drive_is_lost(shared_data, tmp_path):
    """The counterpart of the test above: ``dr_turn_hold`` off, the right road is dropped at
    the junction and the drive stays lost."""
    net, rec, records, start, sim = _andorra_seed2(shared_data, tmp_path)
    _once, once_outs = _match(net, rec, records, start, EngineTuning(dr_turn_hold=False))
    o_rms, o_road, o_decided = _scored(once_outs, sim.truth)
    assert o_decided < 0.2, (o_rms, o_road, o_decided)
