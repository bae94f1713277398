"""Dead reckoning only, a route a relocalisation placed is not a known road until driven.

A relocalisation's candidate is fitted against the stretch of its own route behind the
car only, metres at first; short stretches of town look alike, and a relocalisation had called
a wrong road decided 10 m after placing it (Monaco seed 2, north Bayreuth seed 2 of the
sensor-scenario table: 100 m off for a dozen epochs). ``dr_decided_min_driven_m``
(:meth:`Decision._dr_fits`); the online calibration still learns from such a fit (the odometer
drives' scale comes from their first curves)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.fitting import _ProfileResult


@pytest.fixture(scope="module")
def monaco_net(shared_data):
    from matcher.roadmap import load_map

    return load_map(shared_data / "osm" / "monaco.osm.gz")


def _decided_after(net, driven_m: float, relocalised: int = 1) -> bool:
    x, y = float(net.node_xy[100, 0]), float(net.node_xy[100, 1])
    lon, lat = (float(np.ravel(v)[0]) for v in net.projection.to_lonlat(x, y))
    engine = OnlineMatcher(net, EngineConfig(start=(lat, lon, 30.0)))
    engine.state.relocalisations = relocalised
    best = engine.alternatives[0]
    best.along_sigma, best.profile_rank = 1.0, 0.0  # placed by a fit that fits closely
    best.s = best.origin_s + driven_m
    fit = _ProfileResult(s=best.s, sigma_s=1.0, sigma0=0.0, plausible=True, converged=True)
    return engine.decide._dr_fits(best, "heading", fit, 0)


def test_a_route_placed_afresh_is_decided_only_once_driven(monaco_net):
    need = OnlineMatcher(monaco_net, EngineConfig()).state._tuning.dr_decided_min_driven_m
    assert need > 0 and math.isfinite(need)
    assert not _decided_after(monaco_net, 10.0)
    assert not _decided_after(monaco_net, need - 1.0)
    assert _decided_after(monaco_net, need + 1.0)
    # the start's own candidates (and a resumed start's) are not held back
    assert _decided_after(monaco_net, 10.0, relocalised=0)


def test_the_distance_grows_with_each_relocalisation(monaco_net):
    """The n-th relocalisation's road waits n × ``dr_decided_min_driven_m``
    (``dr_decided_driven_per_relocalisation``): look-alike streets that fitted a lost car
    once are likely to fit it again."""
    need = OnlineMatcher(monaco_net, EngineConfig()).state._tuning.dr_decided_min_driven_m
    assert _decided_after(monaco_net, need + 1.0, relocalised=1)
    assert not _decided_after(monaco_net, 3 * need - 1.0, relocalised=3)
    assert _decided_after(monaco_net, 3 * need + 1.0, relocalised=3)
