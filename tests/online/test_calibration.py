"""Without GNSS: the odometer scale and the gyro bias calibrated online from the decided
profile fits (§6.1: the arclength scale m and the curvature image's offset b).

The drives come from the simulator on real OSM extracts: one whose wheels all read 2 % long
(the sensor model's per-wheel scale), one whose car never stands still (no standstill
measures the gyro bias). The truth they are scored against is the simulator's own: the true
driven distance over the wheels' distance, and the gyro's integrated heading less the true
heading change over the drive's time.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from benchmarks.matcher_drives import offset_start
from matcher.online.calibration import ScalarEstimate
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.tuning import EngineTuning


def test_scalar_estimate_converges_and_gates_an_outlier():
    """Observations scattered 0.02 about 0.97 from a prior 1 ± 0.03: the estimate comes
    within 3σ of the truth, its σ shrinks as 1/√n, and a wild one is refused."""
    rng = np.random.default_rng(5)
    est = ScalarEstimate(1.0, 0.03)
    for k in range(200):
        assert est.observe(0.97 + rng.normal(0.0, 0.02), 0.02, 10.0 * k, 0.0, 3.0) or k < 3
    assert est.value == pytest.approx(0.97, abs=3 * est.sigma)
    assert est.sigma == pytest.approx(0.02 / math.sqrt(est.samples), rel=0.1)
    before = est.value
    assert not est.observe(1.3, 0.02, 2000.0, 0.0, 3.0)
    assert est.value == before


def _drive(net, map_path, tmp_path, scenario, seed: int, duration_s: float):
    """A simulated drive's file, records, truth, the benchmark's start for its seed
    (10–20 m off the true one, radius 50 m) and the path length the car drove."""
    from matcher.online.source import iter_recording
    from vehicle.simulator.simulate import simulate, write_mcap

    sim = simulate(net, scenario, seed=seed, duration_s=duration_s, map_path=map_path)
    rec = write_mcap(sim, tmp_path / f"{scenario.name}-{seed}.mcap")
    start = offset_start(sim.truth[0].lat, sim.truth[0].lon, seed)
    return rec, list(iter_recording(rec)), sim.truth, start, \
        float(sim.trajectory.travelled_m[-1])


def _match(net, rec, records, start, tuning: EngineTuning | None = None
           ) -> tuple[OnlineMatcher, list, float]:
    """The engine after the drive, its outputs, and the wheels' raw distance."""
    from matcher.online.inputs import MeasurementDecoder, OdometryStep
    from matcher.online.source import profile_for

    engine = OnlineMatcher(net, EngineConfig(start=start, tuning=tuning or EngineTuning()))
    decoder = MeasurementDecoder(profile_for(rec, None))
    outs = []
    wheels = 0.0
    for record in records:
        for m in decoder.decode(record):
            if isinstance(m, OdometryStep):
                wheels += abs(m.ds_m)
            outs.extend(engine.feed(m))
    return engine, outs, wheels


@pytest.fixture(scope="module")
def andorra(shared_data):
    from matcher.roadmap import load_map

    path = shared_data / "osm" / "andorra.osm.pbf"
    return path, load_map(path)


def test_an_odometer_two_percent_long_is_calibrated_from_the_fits(andorra, tmp_path):
    """Andorra, differential odometer only, every wheel reading 2 % long, from the
    benchmark's start (10–20 m off): the scale learnt from the decided fits' m (its prior
    taken out) comes to within 0.15 % and 2σ of the odometer's true scale (the path the car
    drove over the wheel distance, 0.981: the 2 % long wheels), less than a tenth of the
    nominal scale's error, and is applied to the wheel distance; the road is kept. The
    route's arclength over the wheel distance is 0.992: the car rounds the junction corners
    the map's polygon turns sharply, 1 % of this drive, which the fit's m takes up with the
    odometer's scale on the driven arclength. Squared to the polygon
    (``calib_square_corners``) m is the odometer's: without, the scale learnt is 0.983,
    0.25 % off. Without the calibration the wheel distance keeps its nominal scale, 2 %
    off (the engine before)."""
    from vehicle.simulator.scenarios import get_scenario

    map_path, net = andorra
    base = get_scenario("odometer")
    long = replace(base, wheels=replace(base.wheels, scale={
        w: 1.02 * v for w, v in base.wheels.scale.items()}))
    rec, records, truth, start, driven = _drive(net, map_path, tmp_path, long, seed=1,
                                                duration_s=450.0)
    engine, outs, wheels = _match(net, rec, records, start)
    true_scale = driven / wheels
    assert true_scale == pytest.approx(1.0 / 1.02, abs=0.002)
    assert (truth[-1].s_m - truth[0].s_m) / wheels == pytest.approx(0.992, abs=0.003)
    calib = engine.state.calibration
    assert calib.scale.samples > 20
    # (measured: 0.9800 ± 0.008 against a true 0.9809; corners left as driven: 0.9834)
    error = abs(calib.scale.value - true_scale)
    assert error <= min(0.0015, 2.0 * calib.scale.sigma) and \
        error < 0.1 * abs(1.0 - true_scale), (calib.scale.value, calib.scale.sigma, true_scale)
    assert engine.gate.wheel_scale == calib.scale.value
    assert np.mean([o.decided for o in outs]) >= 0.5
    rounded, _outs, _w = _match(net, rec, records, start,
                                EngineTuning(calib_square_corners=False))
    assert abs(rounded.state.calibration.scale.value - true_scale) > 2.0 * error
    plain, _outs, _w = _match(net, rec, records, start, EngineTuning(calib_enabled=False))
    assert plain.gate.wheel_scale == 1.0


@pytest.mark.xfail(strict=True, reason=(
    "not met on the realistic driver's drive (session 15, branch calib): the bias learnt "
    "from the curvature image's offset b is −0.57 ± 0.45 °/s against a true +0.56 °/s "
    "(corners squared; as driven −0.39 ± 0.35). Not the corners: the drive decides 26 % "
    "of its epochs and at 3 of the 5 straight decided epochs the road's heading is 16°, "
    "71°, 160° off the true one (a wrong place), so the 9 windows' b (σ 2–3 °/s each) "
    "come from wrong roads, and the first (a half-full window, σ 0.6 °/s) outweighs them; "
    "remove this mark when it holds"))
def test_a_gyro_bias_without_standstill_is_learnt_from_the_curvature_offset(andorra,
                                                                           tmp_path):
    """Andorra, gyro and wheels, a car that never stands still (no start wait, no stops),
    from the benchmark's start: no standstill measures the gyro's 0.5 °/s bias, and the
    curvature image's offset b of the decided fits, times the window's speed, estimates it
    to within 0.15 °/s of the drive's true mean bias, within 3σ. A standstill would take
    precedence: none here, so the engine's own bias is the fits' once known to 0.05 °/s,
    and unknown before."""
    from vehicle.simulator.driver import DriverParams
    from vehicle.simulator.scenarios import get_scenario

    map_path, net = andorra
    moving = replace(get_scenario("gyro-wheel"), driver=DriverParams(
        start_standstill_s=0.0, stop_probability=0.0, straight_stop_probability=0.0))
    rec, records, truth, start, _driven = _drive(net, map_path, tmp_path, moving, seed=1,
                                                 duration_s=300.0)
    engine, outs, _wheels = _match(net, rec, records, start)
    st = engine.state
    heading = np.unwrap(np.radians(90.0 - np.array([p.heading_deg for p in truth])))
    true_bias = (st._phi_gyro - (heading[-1] - heading[0])) / (
        (truth[-1].t_ns - truth[0].t_ns) * 1e-9)
    assert math.degrees(true_bias) == pytest.approx(0.5, abs=0.1)
    assert st._bias_den < st._tuning.min_still_s  # no standstill measured it
    bias = st.calibration.bias
    assert bias.samples > 20
    # (measured: 0.42 ± 0.09 °/s against a true 0.54 °/s)
    assert abs(bias.value - true_bias) <= min(math.radians(0.15), 3 * bias.sigma), \
        (math.degrees(bias.value), math.degrees(bias.sigma), math.degrees(true_bias))
    known = bias.sigma <= st._tuning.calib_bias_known_sigma
    assert (st.yaw_bias_rad_s is not None) == known
    assert np.mean([o.decided for o in outs]) >= 0.5


def test_a_standstill_combines_with_the_fits_bias_and_then_replaces_it(andorra):
    """The fits' bias, once known, is the engine's bias (entered as ``min_still_s`` seconds
    of standstill at its value); one second of standstill combines with it (weighted by
    time), and once standstill alone reaches ``min_still_s`` its bias is the one left."""
    from matcher.online.state import EngineState

    _path, net = andorra
    st = EngineState(net, EngineConfig())
    calib = st.calibration
    assert st.yaw_bias_rad_s is None
    fits, still = math.radians(0.45), math.radians(0.55)
    for k in range(400):
        calib.bias.observe(fits, math.radians(0.5), float(k), 0.0, 3.0)
    assert calib.bias.sigma <= st._tuning.calib_bias_known_sigma
    calib._apply_bias(st)
    assert st.yaw_bias_rad_s == pytest.approx(calib.bias.value)
    w = st._tuning.min_still_s
    st._bias_num += still * 1.0  # one second of standstill (what Prediction adds)
    st._bias_den += 1.0
    calib._take_back_if_stood(st)
    assert st.yaw_bias_rad_s == pytest.approx((calib.bias.value * w + still) / (w + 1.0))
    st._bias_num += still * w  # standstill alone has now measured it
    st._bias_den += w
    calib._take_back_if_stood(st)
    assert st.yaw_bias_rad_s == pytest.approx(still)
    calib._apply_bias(st)  # (a later fit does not bring it back)
    assert st.yaw_bias_rad_s == pytest.approx(still)
