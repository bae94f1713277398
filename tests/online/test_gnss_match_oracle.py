"""The compiled GNSS-only match (``_kernels.gnss_match`` behind
``alternatives.match_gnss_only``) against its Python form (tests/oracles/gnss_match.py), bit
for bit, on real road networks: route alternatives grown at every junction of a Kubicka map,
fixes on and off their routes, with and without a displacement and a transition weight, the
light epoch's gates, and an empty geometry cache (the kernel asks for each edge)."""

from __future__ import annotations

import math
import random

import pytest

from matcher.online.alternatives import (
    Alternative,
    EdgeGeometryCache,
    RouteLink,
    extend_alternatives,
    match_gnss_only,
)
from matcher.roadmap import load_map
from matcher.roadmap.kubicka import load_kubicka_track
from matcher.roadmap.projection import LinearisedProjection
from tests.oracles import gnss_match as oracle

SLOTS = ("s", "fitted_s", "evidence_m", "fit_offset", "sigma0", "_sum_r2")


def state(alt: Alternative) -> tuple:
    return (*(getattr(alt, k) for k in SLOTS), list(alt.residuals), alt.link.edge)


def twin(net, edge: int, s: float) -> Alternative:
    alt = Alternative(RouteLink(edge, 0.0, float(net.edge_length[edge]), None), s)
    alt.fit_offset = (1.0, 2.0, 0)  # the match ends the uncorrected regime's offset
    return alt


@pytest.mark.shared
@pytest.mark.parametrize("track", ["00000017", "00000033"])
def test_compiled_gnss_match_is_the_python_one_to_the_bit(shared_data, track):
    folder = shared_data / "kubicka" / track
    net = load_map(folder)
    tr = load_kubicka_track(folder)
    plane = LinearisedProjection(net.projection)
    fixes = [plane.to_xy(float(lon), float(lat)) for lon, lat in zip(tr.lon, tr.lat,
                                                                       strict=True)]
    rng = random.Random(int(track))
    c_cache, py_cache = EdgeGeometryCache(net), EdgeGeometryCache(net)
    first = int(tr.route[0])
    c_alts, py_alts = [twin(net, first, 0.0)], [twin(net, first, 0.0)]
    s_meas, prev, declined, matched = 0.0, fixes[0], 0, 0
    for k, (x, y) in enumerate(fixes[1:400]):
        if rng.random() < 0.1:  # off the road, far off, or on the last one again
            x, y = x + rng.uniform(-80, 80), y + rng.uniform(-80, 80)
        d = math.hypot(x - prev[0], y - prev[1]) * rng.choice([1.0, 1.0, 0.3, 2.5])
        s_meas += d
        disp = (x - prev[0], y - prev[1]) if rng.random() < 0.8 else None
        disp_len = math.hypot(*disp) if disp is not None else 0.0
        prev = (x, y)
        fix = (x, y, d, disp, disp_len, s_meas, rng.choice([300.0, 40.0]),
               rng.choice([0.3, 0.0]), 0.5, 4.0)
        c_alts = extend_alternatives(net, c_alts, d + 55.0, cap=12)[:12]
        py_alts = extend_alternatives(net, py_alts, d + 55.0, cap=12)[:12]
        assert [state(a) for a in c_alts] == [state(a) for a in py_alts]
        if k % 5 == 4:  # the light epoch's form: one alternative and its gates
            c_alts, py_alts = c_alts[:1], py_alts[:1]
            hard2, lost = rng.choice([(70.0 ** 2, 120.0), (25.0, 3.0), (4900.0, math.inf)])
            got = match_gnss_only(c_cache, c_alts, fix, True, hard2, lost)
            assert got == oracle.match_gnss_only(py_cache, py_alts, fix, True, hard2, lost)
            declined += not got
        else:
            evidence = rng.random() < 0.5
            assert match_gnss_only(c_cache, c_alts, fix, evidence)
            assert oracle.match_gnss_only(py_cache, py_alts, fix, evidence)
            matched += len(c_alts)
        assert [state(a) for a in c_alts] == [state(a) for a in py_alts]
        # the worst ones go, as the decision would drop them
        order = sorted(range(len(c_alts)), key=lambda i: c_alts[i].sigma0)[:6]
        c_alts, py_alts = [c_alts[i] for i in order], [py_alts[i] for i in order]
    assert matched > 300 and declined > 5  # both forms were exercised


@pytest.mark.shared
def test_compiled_gnss_match_beyond_the_known_route(shared_data):
    """Nothing of the route in the searched range (the car placed past its known end): the
    nearest end of the route, as the Python form finds it, to the bit."""
    net = load_map(shared_data / "kubicka" / "00000017")
    rng = random.Random(3)
    for edge in rng.sample(range(len(net.edge_length)), 40):
        length = float(net.edge_length[edge])
        x0, y0 = (float(v) for v in net.edge_geometry(edge)[-1])
        for s in (length + 40.0, length + 200.0):
            fix = (x0 + rng.uniform(-30, 30), y0 + rng.uniform(-30, 30), 12.0, (3.0, 4.0),
                   5.0, 100.0, 300.0, 0.3, 0.5, 4.0)
            c_alt, py_alt = twin(net, edge, s), twin(net, edge, s)
            assert match_gnss_only(EdgeGeometryCache(net), [c_alt], fix, True)
            assert oracle.match_gnss_only(EdgeGeometryCache(net), [py_alt], fix, True)
            assert state(c_alt) == state(py_alt)
            assert c_alt.s == length  # the route's end
