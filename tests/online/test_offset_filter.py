"""The uncorrected fixes' offset estimated together with the car's along-track error
(``matcher.online.gnss_offset``): along a straight road the two share the fixes' along-track
residual; the turn onto a road at right angles (whose cross-track is the first road's
along-track) separates them, and so does a placement of the car by a profile fit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from online_synth import branch_scenario, write_drive
from test_engine import _errors

from matcher.online import gnss_offset as go
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording, profile_for
from matcher.online.tuning import EngineTuning
from matcher.roadmap import load_map
from vehicle.records import FixQuality

RATE = 0.38  # SA's offset rate σ (m/s)
WHITE = 1.5 ** 2


def _drive_l(offset: tuple[float, float], along_error: float, seed: int = 3):
    """Fixes at 1 Hz along an L (east 150 m, then north 150 m, 10 m/s) with a constant
    ``offset``; the car's arclength estimate is ``along_error`` ahead of the truth (the
    placement's error) and carried by a perfect odometer. Returns the state and the
    along-track correction applied in total."""
    rng = np.random.default_rng(seed)
    state, e_total = None, 0.0
    for k in range(30):
        s = 10.0 * k
        truth = (s, 0.0) if s < 150.0 else (150.0, s - 150.0)
        est_s = s + along_error + e_total  # where the car is thought to be
        tangent = (1.0, 0.0) if est_s < 150.0 else (0.0, 1.0)
        est = (est_s, 0.0) if est_s < 150.0 else (150.0, est_s - 150.0)
        fix = (truth[0] + offset[0] + rng.normal(0, 0.5), truth[1] + offset[1] + rng.normal(0, 0.5))
        rx, ry = fix[0] - est[0], fix[1] - est[1]
        t_ns = k * 1_000_000_000
        if state is None:
            state = go.initial(rx, ry, t_ns, tangent, 38.0 ** 2, WHITE, RATE)
            continue
        state = go.predict(state, t_ns, float(state.cov[4, 4]) + 0.05 ** 2, RATE, 100.0)
        state, e, _var, _d2 = go.observe_fix(state, rx, ry, tangent, WHITE)
        e_total += e
    return state, e_total


def test_a_turn_separates_the_offset_from_the_along_track_error():
    state, e_total = _drive_l((30.0, -20.0), along_error=15.0)
    # the car, placed 15 m ahead, is moved back by the fixes once the road turned (most of
    # the way: the rest the filter gives the offset's rate, which it cannot tell apart in
    # 15 s of one straight)
    assert abs(e_total + 15.0) < 4.0, e_total
    assert abs(state.x - 30.0) < 5.0 and abs(state.y + 20.0) < 5.0, tuple(state)
    assert math.sqrt(state.cov[4, 4]) < 4.0


def test_on_a_straight_the_fixes_move_the_offset_not_the_car():
    """Before the turn the along-track residual is the offset's as much as the car's: the
    fixes do not pull the car along the road (they would follow the offset's drift)."""
    rng = np.random.default_rng(1)
    state = go.initial(40.0, 5.0, 0, (1.0, 0.0), 38.0 ** 2, WHITE, RATE)
    moved = 0.0
    for k in range(1, 13):
        # the offset drifts along the road at 0.4 m/s, the odometer is good to 5 cm a second
        state = go.predict(state, k * 1_000_000_000, float(state.cov[4, 4]) + 0.05 ** 2, RATE,
                           100.0)
        state, e, _var, _d2 = go.observe_fix(state, 40.0 + 0.4 * k + rng.normal(0, 0.5),
                                             5.0 + rng.normal(0, 0.5), (1.0, 0.0), WHITE)
        moved += e
    assert abs(moved) < 1.0, moved
    assert abs(state.x - (40.0 + 4.8)) < 2.0


def test_a_profile_placement_places_the_offset_too():
    """The car placed 12 m back along the road (a profile fit, σ 0.5 m): the offset's
    along-track part moves 12 m the other way, its cross-track part stays."""
    state = go.initial(40.0, 5.0, 0, (1.0, 0.0), 38.0 ** 2, WHITE, RATE)
    new, e, var = go.observe_along(state, -12.0, 0.5 ** 2)
    assert e == pytest.approx(-12.0, abs=0.1)
    assert math.sqrt(var) < 0.6
    assert new.x == pytest.approx(52.0, abs=0.2) and new.y == pytest.approx(5.0, abs=0.01)
    ox, oy, t_ns = new  # what the engine's other readers take
    assert (ox, oy, t_ns) == (new.x, new.y, 0)


def _offset_drive(tmp_path, offset, tuning=None):
    main, _forward = branch_scenario(tmp_path / "map")
    rec = tmp_path / "drive.mcap"
    truth = write_drive(rec, main, speed=10.0, gyro_bias_dps=0.5, wheel_scale=1.01,
                        gnss_sigma=1.5, gnss_hz=1.0, seed=1, gnss_offset=offset,
                        quality=FixQuality.GPS)
    net = load_map(tmp_path / "map")
    config = EngineConfig(lane_offset_m=0.0, tuning=tuning or EngineTuning())
    engine = OnlineMatcher(net, config)
    decoder = MeasurementDecoder(profile_for(rec, None))
    outs = [out for record in iter_recording(rec) for m in decoder.decode(record)
            for out in engine.feed(m)]
    return net, engine, outs, truth


def test_an_along_track_offset_is_removed_after_the_bends(tmp_path):
    """Every fix 35 m off along the first road (east): the candidates are placed around the
    biased fix, 35 m ahead. With the filter the bends separate offset and place, and past
    the last 150 m the car is where it drives. Without it (the default, the per-route
    translation) the same holds since the fixes no longer move the car along its road
    (``translation_margin_m`` 0, branch sagps: after 250 m 4.8 m RMS; with 0.5 m per fix
    11.9 m, and the filter's 7.9 m, now 4.8 m); the filter is no worse."""
    rms = {}
    for on in (False, True):
        net, engine, outs, truth = _offset_drive(tmp_path / str(on), (35.0, 0.0),
                                                 EngineTuning(offset_filter=on))
        err = _errors(net, outs, truth)
        later = err[:, 0] > 250.0
        rms[on] = float(np.sqrt(np.mean(err[later, 1] ** 2)))
        end = err[:, 0] > err[:, 0].max() - 150.0
        rms[on, "end"] = float(np.sqrt(np.mean(err[end, 1] ** 2)))
        if on:
            ox, oy, _t = engine.alternatives[0].fix_state
            assert abs(ox - 35.0) <= 5.0 and abs(oy) <= 5.0
    assert rms[True, "end"] <= 3.0, rms
    assert rms[False, "end"] <= 3.0 and rms[False] <= 6.0, rms
    assert rms[True] <= 1.05 * rms[False], rms
