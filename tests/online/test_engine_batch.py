"""``OnlineMatcher.feed_batch`` is ``feed`` one by one, to the last bit (it exists for speed).

Simulated drives through the synthetic town (bench profile, cheap sensors): one through the
tunnel (a GNSS outage: dead-reckoning epochs between fixes), one reversing into a parking
space (standstill: the gyro bias is learnt; negative distances), one GNSS only (no CAN). Each
is matched twice from the same decoded measurements, once fed one at a time and once in
batches cut as the file pipeline cuts them (and once cut at random places); outputs,
diagnostics, route, gate counters and the engine's state must be equal, floats bit for bit.
"""

from __future__ import annotations

import itertools
import random
import struct
from dataclasses import fields

import numpy as np
import pytest

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import (
    MeasurementDecoder,
    OdometryStep,
    YawRateSample,
)
from matcher.roadmap import load_map
from vehicle.records import Diagnostic, GnssFix
from vehicle.simulator.simulate import simulate
from vehicle.town import write_town


def _bits(value: object) -> object:
    """Floats by their bits (0.0 != -0.0 and a last-bit difference fails), else as is."""
    if isinstance(value, float):
        return struct.pack("<d", value)
    return value


def _fields(record: object) -> tuple:
    return (type(record).__name__, *(_bits(getattr(record, f.name)) for f in fields(record)))


@pytest.fixture(scope="module")
def town(tmp_path_factory):
    return load_map(write_town(tmp_path_factory.mktemp("town") / "town.osm"))


def _measurements(sim, can: bool) -> list[object]:
    records = sorted([*sim.can_frames, *sim.fixes], key=lambda r: r.t_ns)
    decoder = MeasurementDecoder(sim.profile if can else None)
    out = [m for r in records for m in decoder.decode(r)]
    return [m for m in out if type(m) is not Diagnostic]


def _one_by_one(net, measurements):
    engine = OnlineMatcher(net, EngineConfig())
    outs = [out for m in measurements for out in engine.feed(m)]
    return engine, outs


def _batched(net, measurements, cuts):
    engine = OnlineMatcher(net, EngineConfig())
    outs = []
    for lo, hi in itertools.pairwise(cuts):
        outs.extend(engine.feed_batch(measurements[lo:hi]))
    return engine, outs


def _pipeline_cuts(measurements) -> list[int]:
    """Cut where the file pipeline cuts: around every fix."""
    cuts = [0]
    for k, m in enumerate(measurements):
        if type(m) is GnssFix:
            cuts += [k, k + 1]
    return sorted({*cuts, len(measurements)})


def _random_cuts(n: int, seed: int) -> list[int]:
    rng = random.Random(seed)
    return sorted({0, n, *(rng.randrange(n) for _ in range(n // 40))})


def _assert_same(ref_engine, ref_outs, engine, outs) -> None:
    assert len(outs) == len(ref_outs)
    for k, (a, b) in enumerate(zip(ref_outs, outs, strict=True)):
        assert _fields(a) == _fields(b), f"epoch {k}"
    assert [_fields(d) for d in engine.diagnostics] == \
        [_fields(d) for d in ref_engine.diagnostics]
    assert engine.route() == ref_engine.route()
    assert engine.epochs == ref_engine.epochs
    for name in ("accepted", "rejected", "wheel_scale", "heading_rate_sigma",
                 "dead_reckoned", "heading_known"):
        assert getattr(engine.gate, name) == getattr(ref_engine.gate, name), name
    for name in ("_s_meas", "_s_epoch", "_phi_gyro", "_phi_wheel", "_still_s", "_bias_num",
                 "_bias_den", "_yaw_rate", "_yaw_t", "_next_sample_s"):
        assert _bits(getattr(engine, name)) == _bits(getattr(ref_engine, name)), name
    assert engine._history.queued() == ref_engine._history.queued()
    assert engine._history.recent() == ref_engine._history.recent()
    a, b = ref_engine._samples, engine._samples
    for column in ("s", "t_s", "phi_gyro", "phi_wheel"):
        assert getattr(a, column).tobytes() == getattr(b, column).tobytes(), column


def _check(net, measurements) -> tuple[OnlineMatcher, list]:
    ref_engine, ref_outs = _one_by_one(net, measurements)
    assert ref_outs, "the drive must be matched at all"
    for cuts in (_pipeline_cuts(measurements), _random_cuts(len(measurements), 7),
                 [0, len(measurements)]):
        engine, outs = _batched(net, measurements, cuts)
        _assert_same(ref_engine, ref_outs, engine, outs)
    return ref_engine, ref_outs


def test_tunnel_outage_dead_reckoning_epochs(town):
    sim = simulate(town, "tunnel", seed=1)
    measurements = _measurements(sim, can=True)
    _engine, outs = _check(town, measurements)
    fix_times = {m.t_ns for m in measurements if isinstance(m, GnssFix)}
    dr_epochs = [o for o in outs if o.t_ns not in fix_times]
    # the outage is bridged by dead reckoning: epochs every 10 m without a fix
    assert len(dr_epochs) >= 10


def test_parking_standstill_and_reverse(town):
    sim = simulate(town, "parking", seed=0)
    measurements = _measurements(sim, can=True)
    engine, _outs = _check(town, measurements)
    steps = [m for m in measurements if isinstance(m, OdometryStep)]
    assert any(m.ds_m < 0 for m in steps)
    assert any(m.ds_m == 0.0 for m in steps)
    assert engine.yaw_bias_rad_s is not None  # learnt at standstill, removed from then on


def test_gnss_only(town):
    sim = simulate(town, "city", seed=3, duration_s=90)
    measurements = _measurements(sim, can=False)
    assert measurements and all(isinstance(m, GnssFix) for m in measurements)
    engine, _outs = _check(town, measurements)
    assert not engine._has_can


def test_times_going_backwards_take_the_one_by_one_path(town):
    """Out-of-order host times (no monotonic clock) are not vectorised; same result."""
    sim = simulate(town, "city", seed=4, duration_s=40)
    measurements = _measurements(sim, can=True)
    odometry = [k for k, m in enumerate(measurements) if isinstance(m, OdometryStep)]
    a, b = odometry[300], odometry[301]
    measurements[a], measurements[b] = measurements[b], measurements[a]
    _check(town, measurements)


def test_yaw_rate_only_and_stale_gyro(town):
    """Runs that are yaw rate only, and odometry whose gyro sample is older than 200 ms."""
    sim = simulate(town, "city", seed=5, duration_s=40)
    measurements = _measurements(sim, can=True)
    # drop every yaw sample in one 2 s stretch: the wheels' Δφ stands in there
    t0 = measurements[len(measurements) // 2].t_ns
    kept = [m for m in measurements if not (isinstance(m, YawRateSample)
                                            and t0 <= m.t_ns < t0 + 2_000_000_000)]
    assert len(kept) < len(measurements)
    _check(town, kept)


def test_1hz_gnss_every_fix_gets_a_full_epoch(town, monkeypatch):
    """The light-epoch clock runs on the fixes' epochs, not on their arrival: at 1 Hz with
    the simulated receiver's latency varying by 80–300 ms per fix, a fix arriving 0.8 s after
    the last still gets a full epoch (a light one would not use its position)."""
    full: list[int] = []
    epoch = OnlineMatcher._epoch

    def counted(self, t_ns, g):
        if g is not None:
            full.append(t_ns)
        return epoch(self, t_ns, g)

    monkeypatch.setattr(OnlineMatcher, "_epoch", counted)
    # a receiver whose latency varies over the whole 80–300 ms from fix to fix (the presets'
    # latency is a constant of the receiver with 30 ms of jitter)
    from dataclasses import replace

    import vehicle.sensors.gnss as gnss

    monkeypatch.setitem(gnss._PRESETS, "dgps", replace(gnss._PRESETS["dgps"],
                                                       latency_jitter_s=0.22))
    sim = simulate(town, "city", seed=2, duration_s=120)
    measurements = _measurements(sim, can=True)
    arrivals = np.diff([m.t_ns for m in measurements if isinstance(m, GnssFix)]) * 1e-9
    assert np.sum(arrivals < 0.9) > 10  # the clock that must not be used
    engine, _outs = _one_by_one(town, measurements)
    assert len(full) == engine.gate.accepted > 80
