"""Uncorrected GNSS (SA on) with odometry on a real map: the fixes lie 40–100 m from every
road for minutes, and the engine removes each route's estimate of their offset (§6.2
translation). Where the fix puts the car is then the fix less that offset: tested against the
roads as such, the fixes would be refused as off the network and the matching would stall,
and a candidate set placed afresh around the dead reckoning (anchored on those fixes) would
start 50 m off along the road."""

from __future__ import annotations

import collections
from pathlib import Path

import numpy as np
import pytest

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.inputs import MeasurementDecoder
from matcher.online.source import iter_recording
from matcher.roadmap import load_map
from vehicle.simulator.scenarios import get_scenario
from vehicle.simulator.simulate import simulate, write_mcap


@pytest.fixture(scope="module")
def bayreuth(shared_data) -> tuple[Path, object]:
    path = shared_data / "osm" / "north-bayreuth.osm.gz"
    if not path.is_file():
        pytest.skip(f"real map not available: {path} is absent")
    return path, load_map(path)


@pytest.mark.parametrize("seed", [1, 2, 4])
def test_sa_fixes_off_every_road_are_matched_less_their_offset(bayreuth, seed, tmp_path):
    path, net = bayreuth
    sim = simulate(net, get_scenario("wheel-gps"), seed=seed, duration_s=300.0, map_path=path)
    recording = write_mcap(sim, tmp_path / "sa.mcap")
    engine = OnlineMatcher(net, EngineConfig())
    decoder = MeasurementDecoder(sim.profile, speeds=False)
    outs = [o for r in iter_recording(recording) for m in decoder.decode(r)
            for o in engine.feed(m)]
    kinds = collections.Counter(d.kind for d in engine.diagnostics)
    t_s = np.array([o.t_ns for o in outs]) * 1e-9
    # before: 66–110 fixes a drive refused as off the road, outputs stalled for 16–42 s
    assert kinds["off_road"] <= 5, kinds
    assert len(outs) > 250 and np.diff(t_s).max() < 12.0
    # a route placed afresh, no residual yet, is no known road: never decided with σ unknown
    assert all(np.isfinite(o.along_sigma_m) for o in outs if o.decided)
