"""Uncorrected (SA) fixes with wheel odometry: a constellation change's step is the jump
itself and moves every route's offset; an SA fix's course weighs as much as SA's Doppler
noise allows; a relocalisation does not only trust the offset of the route that failed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from matcher.evaluation.drives import drive_from_recording
from matcher.evaluation.metrics import path_errors
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.gating import GateConfig, GnssGate
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording
from matcher.online.tuning import EngineTuning
from matcher.roadmap import load_map
from tests.online.test_gating import fix_at, to_xy
from vehicle.records import FixQuality, GnssFix
from vehicle.simulator.scenarios import get_scenario
from vehicle.simulator.simulate import simulate, write_mcap


def sa_fix(t_s: float, x: float, y: float, **kw) -> GnssFix:
    """An uncorrected fix (SA on) at (x, y) of the plane of ``to_xy``."""
    return fix_at(t_s, x, y, **({"quality": FixQuality.GPS, "satellites": 7, "hdop": 1.2} | kw))


def _real_map(shared_data: Path, name: str) -> tuple[Path, object]:
    path = shared_data / "osm" / f"{name}.osm.gz"
    if not path.is_file():
        pytest.skip(f"real map not available: {path} is absent")
    return path, load_map(path)


def test_the_offset_step_is_the_jump_not_the_drift_of_the_bridge():
    """SA fixes 30 m off jump by (25, −15) m and stay: the gate bridges on its dead
    reckoning, whose wheel heading turns away by 1°/s meanwhile, then re-anchors. The step
    it reports is the jump (measured against a dead reckoning 1 s old), not the re-anchoring
    fix less the bridged dead reckoning (several metres further off)."""
    gate = GnssGate(to_xy, GateConfig(drift_prior_per_m=1e-9))  # no drift learnt
    x, offset = 0.0, np.array([30.0, 10.0])
    bridged_error = math.nan
    for k in range(40):
        if k:
            for _ in range(10):  # 10 m/s east; the wheels turn away while the gate bridges
                gate.odometry(1.0, math.radians(0.1) if k > 10 else 0.0)
                x += 1.0
        if k == 10:
            offset = offset + np.array([25.0, -15.0])
        dr = np.array(gate.dead_reckoned[:2])
        gate.fix(sa_fix(k, x + offset[0], offset[1]))
        if gate.offset_steps:
            bridged_error = math.hypot(*(np.array([x, 0.0]) + offset - dr - (25.0, -15.0)))
            break
    assert gate.offset_steps == 1
    assert gate.offset_step_xy == pytest.approx((25.0, -15.0), abs=1.0)
    assert bridged_error > 3.0  # what the step would have been off by, taken at the end


def test_an_uncorrected_course_weighs_less_in_the_fused_heading():
    """The same chord (due east) and course (10° off it) at 8 m/s: the fused heading of a DGPS
    fix leans towards the course, an SA fix's less (its Doppler has SA's clock dither)."""
    headings = {}
    for quality in (FixQuality.DGPS, FixQuality.GPS):
        gate = GnssGate(to_xy)
        for k in range(3):
            if k:
                for _ in range(10):
                    gate.odometry(0.8, 0.0)
            gated = gate.fix(sa_fix(k, 8.0 * k, 0.0, quality=quality, speed_mps=8.0,
                                    course_deg=80.0))
        headings[quality] = math.degrees(gated.heading)
    assert 0.0 < headings[FixQuality.GPS] < headings[FixQuality.DGPS] < 10.0
    assert headings[FixQuality.DGPS] - headings[FixQuality.GPS] > 1.0


@pytest.fixture(scope="module")
def monaco(shared_data) -> tuple[Path, object]:
    return _real_map(shared_data, "monaco")


@pytest.mark.parametrize("shift", [True, False])
def test_a_constellation_change_moves_every_routes_offset(monaco, shift, tmp_path):
    """A simulated SA drive through Monaco whose fixes jump twice (constellation changes, the
    gate re-anchors on them after 10 s): with each route's offset moved by the step the
    matching goes on where the odometer has the car; without (the old route offsets, and a
    fix-to-fix displacement across the jump) every route fails the re-anchoring fix and the
    candidate set is placed afresh around it, tens of metres off."""
    path, net = monaco
    sim = simulate(net, get_scenario("wheel-gps"), seed=0, duration_s=300.0, map_path=path)
    recording = write_mcap(sim, tmp_path / "sa.mcap")
    engine = OnlineMatcher(net, EngineConfig(tuning=EngineTuning(offset_step_shift=shift)))
    decoder = MeasurementDecoder(sim.profile, speeds=False)
    for r in iter_recording(recording):
        for m in decoder.decode(r):
            engine.feed(m)
    d = engine.diagnostics
    steps = [x.t_ns for x in d if x.kind == "gnss_reanchor" and "consistent" in x.message]
    relocalised = sum(any(y.kind == "relocalise" and 0 <= y.t_ns - t < 2e9 for y in d)
                      for t in steps)
    assert engine.state.gate.offset_steps == len(steps) == 2
    # (without the shift one of the two jumps relocalised on the old driver's drive, both
    # on the driver that keeps its lane at dead-end U-turns: session 16)
    assert relocalised == 0 if shift else relocalised >= 1


@pytest.fixture(scope="module")
def krems(shared_data) -> tuple[Path, object]:
    return _real_map(shared_data, "krems")


@pytest.mark.parametrize("both", [True, False])
def test_a_relocalisation_does_not_only_trust_the_failed_routes_offset(krems, both, tmp_path):
    """A simulated SA drive on Krems's long straight roads: the first fixes place the car
    with an offset 45–70 m wrong along the road, and when no route fits a later fix, placing
    the routes afresh around the fix less that same offset repeats the error. With the roads
    around the fix itself (offset unknown) among the candidates too, the decided outputs
    after the first quarter are within a few metres along the road (measured: 4.1 m RMS
    against 14.7 m)."""
    path, net = krems
    sim = simulate(net, get_scenario("wheel-gps"), seed=0, duration_s=300.0, map_path=path)
    recording = write_mcap(sim, tmp_path / "sa.mcap")
    d = drive_from_recording(recording, net, "krems")
    # (without the change the σ bound leaves most of the misplaced epochs undecided, which
    # would hide what this measures: off for the counterfactual)
    unbounded = {} if both else {"decided_max_sigma_m": math.inf}
    engine = OnlineMatcher(net, EngineConfig(
        tuning=EngineTuning(relocalise_offset_unknown=both, **unbounded)))
    decoder = MeasurementDecoder(sim.profile, speeds=False)
    outs = [o for r in iter_recording(recording) for m in decoder.decode(r)
            for o in engine.feed(m)]
    truth_t = np.round(d.truth_t_s * 1e9).astype(np.int64) + d.t0_ns
    t = np.array([o.t_ns for o in outs])
    errors = path_errors(truth_t, d.truth_lat, d.truth_lon, t, np.array([o.lat for o in outs]),
                         np.array([o.lon for o in outs]))
    late = np.array([o.decided for o in outs]) & (t > t[0] + 75e9)
    along = errors.along_m[late]
    rms = float(np.sqrt(np.mean(along[np.isfinite(along)] ** 2)))
    assert (rms < 8.0) if both else (rms > 10.0), rms
