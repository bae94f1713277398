"""The gyro bias at standstill (8.2.3 ZUPT): only a standing car's reading is its bias.

A car that pulls away in a turn moves before its wheels give the first pulse (a pulse wheel
resolves a few centimetres); the wheels still read zero while the gyro reads the turn. Such
samples are not the bias: measured on the benchmark's Krems seed 2 gyro-wheel drive, they
made the bias −0.66 °/s instead of +0.49 °/s and the drive was decided on 9 % of its epochs.
"""

from __future__ import annotations

import math

import pytest
from online_synth import T0_NS, branch_scenario

from matcher.online.engine import OnlineMatcher
from matcher.online.inputs import YawRateSample
from matcher.roadmap import load_map
from vehicle.odometry import OdometryStep

BIAS = math.radians(0.5)
DT_NS = 20_000_000  # 50 Hz wheel frames and yaw samples


def _measurements(creep_rate: float) -> list[object]:
    """3 s standing (the gyro reads its bias), 3 s creeping through a turn at
    ``creep_rate`` with no wheel pulse yet, 3 s standing again."""
    out: list[object] = []
    for k in range(1, 451):
        t = T0_NS + k * DT_NS
        rate = BIAS + (creep_rate if 150 < k <= 300 else 0.0)
        out.append(YawRateSample(t - DT_NS // 2, rate))
        out.append(OdometryStep(t, 0.0, 0.0, DT_NS * 1e-9))
    return out


def _fed(net, ms: list[object], path: str) -> OnlineMatcher:
    """An engine fed ``ms`` one by one (the live path) or as runs (the file path)."""
    engine = OnlineMatcher(net)
    if path == "live":
        for m in ms:
            engine.feed(m)
    else:
        engine.feed_batch(ms)
    return engine


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    folder = tmp_path_factory.mktemp("map")
    branch_scenario(folder)
    return load_map(folder)


@pytest.mark.parametrize("path", ["live", "file"])
def test_a_creeping_turn_without_pulses_is_not_the_bias(net, path):
    engine = _fed(net, _measurements(math.radians(8.0)), path)
    # both standing spells, each less its settle time: the bias itself
    assert engine.yaw_bias_rad_s == pytest.approx(BIAS, abs=math.radians(0.01))


def test_a_reading_near_the_bias_so_far_is_all_bias(net):
    """A reading within ``still_max_yaw_rate`` of the bias measured so far counts: the test is
    on the deviation, not on the rate."""
    engine = _fed(net, _measurements(math.radians(1.0)), "file")
    # one standstill of 9 s (the middle 3 s read 1 °/s more): every sample after the
    # settle time
    counted = 9.0 - engine.state._tuning.still_settle_s
    expected = (BIAS * counted + math.radians(1.0) * 3.0) / counted
    assert engine.yaw_bias_rad_s == pytest.approx(expected, rel=0.02)


@pytest.mark.parametrize("path", ["live", "file"])
def test_a_large_bias_is_learnt_and_a_creep_still_refused(net, path):
    """A gyro whose bias is far beyond any automotive spec (16 °/s, an uncompensated
    vibrating-structure sensor) is learnt all the same, and a creep off it is refused."""
    big = math.radians(16.0)
    ms = [YawRateSample(m.t_ns, m.rate_rad_s + big - BIAS) if type(m) is YawRateSample
          else m for m in _measurements(math.radians(-8.0))]
    engine = _fed(net, ms, path)
    assert engine.yaw_bias_rad_s == pytest.approx(big, abs=math.radians(0.01))
