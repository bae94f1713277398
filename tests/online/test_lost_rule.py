"""The lost-road rule without GNSS (``dr_lost_fits`` implausible fits of the best in a row
start a relocalisation): which of the best's profile fits count against it.

A heading-image fit that did not converge (a straight window: the shift is free) but fits
the road as closely as the global test of §8.4.3 asks is no evidence either way; on Krems
seed 0 such fits along a straight had counted as lost and relocalised a right road
(benchmarks/README.md). Everything else counts as before.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.fitting import _ProfileResult
from matcher.online.tuning import EngineTuning


@pytest.fixture(scope="module")
def monaco_net(shared_data):
    from matcher.roadmap import load_map

    return load_map(shared_data / "osm" / "monaco.osm.gz")


def _engine(net, **tuning) -> OnlineMatcher:
    x, y = float(net.node_xy[100, 0]), float(net.node_xy[100, 1])
    lon, lat = (float(np.ravel(v)[0]) for v in net.projection.to_lonlat(x, y))
    config = EngineConfig(start=(lat, lon, 30.0),
                          tuning=dataclasses.replace(EngineTuning(), **tuning))
    engine = OnlineMatcher(net, config)
    assert engine.alternatives and engine.dead_reckoning_only
    return engine


def _fit(sigma0: float, converged: bool, plausible: bool = False) -> _ProfileResult:
    return _ProfileResult(s=10.0, sigma_s=1.0, sigma0=sigma0, plausible=plausible,
                          converged=converged)


def _bad_after(engine: OnlineMatcher, method: str, prof: _ProfileResult | None) -> int:
    engine.state._dr_bad_fits = 2
    best = engine.alternatives[0]
    best.along_sigma, best.profile_rank = 1.0, math.inf
    engine.decide._dr_fits(best, method, prof, 0)
    return engine.state._dr_bad_fits


def test_an_unconverged_heading_fit_that_fits_the_road_is_no_evidence(monaco_net):
    engine = _engine(monaco_net)
    limit = engine.state._tuning.dr_decided_sigma0_heading
    assert _bad_after(engine, "heading", _fit(0.5 * limit, converged=False)) == 2
    # a plausible fit resets the count, as before
    assert _bad_after(engine, "heading", _fit(0.5 * limit, True, plausible=True)) == 0


@pytest.mark.parametrize("method, prof", [
    ("heading", _fit(0.01, converged=True)),      # converged, implausible parameters
    ("heading", _fit(0.2, converged=False)),      # fails the global test
    ("heading", None),                            # no fit at all
    ("curvature", _fit(0.001, converged=False)),  # the wheels' drifting heading
])
def test_every_other_failed_fit_counts_against_the_best(monaco_net, method, prof):
    assert _bad_after(_engine(monaco_net), method, prof) == 3


def test_the_rule_off_counts_it_as_before(monaco_net):
    engine = _engine(monaco_net, dr_unconverged_neutral=False)
    assert _bad_after(engine, "heading", _fit(0.01, converged=False)) == 3
