"""The compiled GNSS gate (``_kernels.gate_gnss_only``, ``gate_receiver_checks``,
``gate_heading`` behind :class:`~matcher.online.gating.GnssGate`) against its Python form
(tests/oracles/gnss_gate.py), bit for bit: the verdict, the gated fix and the whole state of
the gate (the drift it learns, the dead reckoning it anchors, every diagnostic), for random
receiver output of every quality, with and without HDOP, satellites, correction age, Doppler
speed and course, jumps, repeated and backward times; projected by the engine's linearised
projection and by a plain function."""

from __future__ import annotations

import copy
import math
import random

import pytest

from matcher.online.gating import GateConfig, GnssGate, _Interval
from matcher.roadmap.projection import LinearisedProjection, LocalProjection
from tests.oracles import gnss_gate as oracle
from vehicle.records import FixQuality, GnssFix

LAT0, LON0 = 50.08, 14.42


def plain_xy(lon: float, lat: float) -> tuple[float, float]:
    return (lon - LON0) * 71_500.0, (lat - LAT0) * 111_320.0


def gate_state(gate: GnssGate) -> dict:
    state = {k: v for k, v in vars(gate).items()
             if k not in ("to_xy", "diagnostics", "_params", "_params_of",
                          "_uncorrected_params", "drift", "_dr",
                          "_increment_noise")}
    state["diagnostics"] = [(d.t_ns, d.kind, d.message, d.detail) for d in gate.diagnostics]
    drift = gate.drift
    state["drift"] = {k: getattr(drift, k) for k in type(drift).__slots__}
    state["dr"] = (gate._dr.x, gate._dr.y, gate._dr.phi, gate._dr.distance)
    state["noise"] = list(gate._increment_noise)
    return state


def random_fixes(rng: random.Random, n: int) -> list[GnssFix]:
    out, t, x, y = [], 10**9, 0.0, 0.0
    heading = rng.uniform(-math.pi, math.pi)
    for _ in range(n):
        t += rng.choice([10**9] * 8 + [10**8, 0, -10**9, 5 * 10**9])
        heading += rng.gauss(0.0, 0.2)
        step = rng.choice([12.0] * 6 + [0.5, 0.0])
        x, y = x + step * math.cos(heading), y + step * math.sin(heading)
        jump = rng.choice([0.0] * 12 + [150.0, 600.0])  # an outlier, this fix only
        lat, lon = LAT0 + (y + jump) / 111_320.0, LON0 + x / 71_500.0
        if rng.random() < 0.03:
            lat = math.nan
        if rng.random() < 0.01:
            lon, lat = lon + 0.02, lat  # beyond the linearised projection's span
        out.append(GnssFix(
            t, "gps", lat, lon, rng.choice(list(FixQuality) + [FixQuality.GPS] * 20),
            satellites=rng.choice([None] * 8 + [3, 8]),
            hdop=rng.choice([None] * 8 + [0.0, 1.2, 2.5, 9.0]),
            correction_age_s=rng.choice([None, 5.0, 90.0]),
            speed_mps=rng.choice([None] * 6 + [0.0, 2.0, 12.0, 12.0 * rng.uniform(0.5, 2)]),
            course_deg=rng.choice([None, (90.0 - math.degrees(heading)) % 360.0,
                                   rng.uniform(0, 360)]),
            mode=rng.choice([None] * 8 + [1, 2, 3])))
    return out


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
@pytest.mark.parametrize("projection", ["linearised", "plain"])
def test_compiled_gnss_only_gate_is_the_python_one_to_the_bit(seed, projection):
    rng = random.Random(seed)
    config = GateConfig(require_correction=seed == 4, max_speed_mps=rng.choice([70.0, 30.0]))

    def make() -> GnssGate:
        to_xy = LinearisedProjection(LocalProjection(LAT0, LON0)).to_xy \
            if projection == "linearised" else plain_xy
        return GnssGate(to_xy, config)

    compiled, python = make(), make()
    accepted = 0
    for fix in random_fixes(rng, 600):
        if rng.random() < 0.05:
            compiled.learn_drift = python.learn_drift = not compiled.learn_drift
        compiled.heading_rate_sigma = python.heading_rate_sigma = rng.choice(
            [math.radians(0.5), math.radians(0.05)])
        got, want = compiled.fix(fix), oracle.fix_gnss_only(python, fix)
        assert got == want
        assert gate_state(compiled) == gate_state(python)
        accepted += got is not None
    assert (20 if config.require_correction else 150) < accepted < 590  # both verdicts
    assert compiled.drift.samples > 0  # the drift was learnt


@pytest.mark.parametrize("seed", [5, 6])
def test_compiled_heading_is_the_python_one_to_the_bit(seed):
    """The heading with odometry (a chord plus half the turn, standstill, the increment
    noise as the chord's σ), on copies of gates in the states a random drive leaves."""
    rng = random.Random(seed)
    gate = GnssGate(plain_xy)
    checked = 0
    for fix in random_fixes(rng, 300):
        if rng.random() < 0.3:
            gate._add_increment_noise(abs(rng.gauss(0.0, 0.4)))
        gate._dr_heading_known = rng.random() < 0.7
        gate.learn_drift = rng.random() < 0.7
        x, y = plain_xy(fix.lon, fix.lat)
        if not math.isfinite(x + y):
            continue
        prev = gate._prev_fix if rng.random() < 0.8 else None
        step = _Interval(rng.uniform(0, 15), rng.gauss(0.0, 0.1), rng.choice([0, 0, 5]))
        standstill = rng.random() < 0.1
        twin = copy.deepcopy(gate)
        got = gate._heading(fix, x, y, prev, step, standstill)
        want = oracle.fused_heading(twin, fix, x, y, prev, step, standstill)
        assert got == want
        assert gate_state(gate) == gate_state(twin)
        checked += got is not None
        oracle.fix_gnss_only(gate, fix)  # move on
    assert checked > 100
