"""GNSS-only matching on real tracks of the Kubicka et al. 2015 map-matching benchmark
(IEEE IV 2015, Zenodo 57731; road networks from OpenStreetMap, ODbL): the track is written
into a trasse recording as fixes, matched with ``trasse match --route-out``, and the route
compared with the hand-corrected ground truth by length-weighted route accuracy."""

from __future__ import annotations

import pytest

from matcher.roadmap import load_map
from matcher.roadmap.kubicka import load_kubicka_track
from trasse.cli import main
from vehicle.recording import RecordingMetadata, RecordingWriter
from vehicle.records import FixQuality, GnssFix


def route_accuracy(net, truth: list[int], got: list[int]) -> float:
    """1 − (length wrongly added + length missed) / ground-truth length."""
    length = net.edge_length
    t, g = set(truth), set(got)
    added = sum(float(length[e]) for e in g - t)
    missed = sum(float(length[e]) for e in t - g)
    return 1.0 - (added + missed) / sum(float(length[e]) for e in t)


def _route_links(net, route: list[int]) -> list:
    """The engine's linked route (RouteLink per edge, arclength from 0) along ``route``."""
    from matcher.online.alternatives import RouteLink

    links, s = [], 0.0
    for e in route:
        links.append(RouteLink(e, s, float(net.edge_length[e]), links[-1] if links else None))
        s += float(net.edge_length[e])
    return links


@pytest.mark.shared
@pytest.mark.parametrize("track", ["00000017", "00000003", "00000022"])
def test_kubicka_route_through_the_cli(shared_data, tmp_path, track):
    folder = shared_data / "kubicka" / track
    tr = load_kubicka_track(folder)
    rec = tmp_path / "track.mcap"
    with RecordingWriter(rec, RecordingMetadata(source="import:kubicka")) as w:
        for lon, lat, t in zip(tr.lon, tr.lat, tr.t, strict=True):
            w.write_fix(GnssFix(round(t * 1e9), "gps", float(lat), float(lon), FixQuality.GPS))
    out = tmp_path / "route.txt"
    assert main(["match", str(rec), "--map", str(folder), "--route-out", str(out),
                 "--quiet"]) == 0
    got = [int(line) for line in out.read_text().split()]
    net = load_map(folder)
    assert net.route_is_connected(got)
    assert route_accuracy(net, tr.route.tolist(), got) >= 0.98


@pytest.mark.shared
def test_projection_on_a_true_route_agrees_with_shapely(shared_data):
    """The engine's per-fix projection (per-edge sides computed once) finds the nearest point
    of the route, its arclength and the side's heading, as shapely does on the same polyline,
    for the track's own fixes (restricted to the whole route: no arclength window)."""
    import math

    import numpy as np
    from shapely import LineString, Point

    from matcher.online.alternatives import EdgeGeometryCache, project_on_links
    from matcher.roadmap.projection import LinearisedProjection

    folder = shared_data / "kubicka" / "00000005"
    net = load_map(folder)
    route = load_kubicka_track(folder).route[:80].tolist()
    links = _route_links(net, route)
    pts = np.concatenate([net.edge_geometry(e)[: -1] for e in route]
                         + [net.edge_geometry(route[-1])[-1:]])
    line = LineString(pts)
    plane = LinearisedProjection(net.projection)
    tr = load_kubicka_track(folder)
    cache = EdgeGeometryCache(net)
    checked = 0
    for lon, lat in zip(tr.lon[:300], tr.lat[:300], strict=True):
        x, y = plane.to_xy(float(lon), float(lat))
        got_s, got_d, got_h = project_on_links(cache, links, x, y, -math.inf, math.inf)
        p = Point(x, y)
        assert got_d == pytest.approx(line.distance(p), abs=1e-6)
        assert got_s == pytest.approx(line.project(p), abs=1e-3)
        k = int(np.searchsorted(np.cumsum(net.edge_length[route]), got_s - 1e-9))
        gx, gy = net.edge_geometry(route[min(k, len(route) - 1)])[[0, -1]].T
        assert math.cos(got_h - math.atan2(gy[1] - gy[0], gx[1] - gx[0])) > 0.999
        checked += 1
    assert checked == 300


@pytest.mark.shared
def test_compiled_projection_is_the_python_loop_to_the_bit(shared_data):
    """``project_on_links`` runs the compiled loop (``_kernels.project_links``); on a real
    route, for fixes on and off it and arclength windows that cut edges, start before the
    route or lie beyond it, it returns exactly the Python loop's numbers (no tolerance)."""
    import math
    import random

    from matcher.online._kernels import project_links

    from matcher.online.alternatives import (
        EdgeGeometryCache,
        project_on_links,
        project_on_links_py,
    )

    folder = shared_data / "kubicka" / "00000017"
    net = load_map(folder)
    links = _route_links(net, load_kubicka_track(folder).route[:60].tolist())
    s = links[-1].end_s
    cache = EdgeGeometryCache(net)
    rng = random.Random(7)
    x0, y0 = (float(v) for v in net.edge_geometry(links[0].edge)[0])
    assert project_links(cache._segments, links, x0, y0, 0.0, 10.0) is None  # not cached yet
    compiled = 0
    for _ in range(2000):
        k = rng.randrange(len(links))
        part = links[max(k - 3, 0):k + 1]
        lo = part[0].start_s + rng.uniform(-30.0, 60.0) if rng.random() < 0.9 else \
            rng.uniform(-50.0, s + 20.0)
        hi = lo + rng.choice([0.0, 5.0, 40.0, math.inf])
        if rng.random() < 0.1:
            lo = -math.inf
        x, y = x0 + rng.uniform(-800, 800), y0 + rng.uniform(-800, 800)
        want = project_on_links_py(cache, part, x, y, lo, hi)
        compiled += project_links(cache._segments, part, x, y, lo, hi) is not None
        assert project_on_links(cache, part, x, y, lo, hi) == want
    assert compiled > 1000  # the compiled loop, not the fallback, answered most


@pytest.mark.shared
@pytest.mark.parametrize("track", ["00000033", "00000008", "00000015"])
def test_gnss_only_light_epoch_is_the_full_epoch_to_the_bit(shared_data, track):
    """The GNSS-only light epoch (one alternative, no branch ahead) gives exactly the outputs,
    diagnostics and route of the full epoch for every fix: on real tracks with
    re-initialisations (00000033, 00000008) and a long one with a stop (00000015), and it
    takes some of the fixes (else it would test nothing)."""
    from dataclasses import replace

    from matcher.online.engine import EngineConfig, OnlineMatcher
    from matcher.online.tuning import EngineTuning

    folder = shared_data / "kubicka" / track
    net = load_map(folder)
    tr = load_kubicka_track(folder)
    fixes = [GnssFix(round(t * 1e9), "gps", float(lat), float(lon), FixQuality.GPS)
             for lon, lat, t in zip(tr.lon, tr.lat, tr.t, strict=True)]
    full = OnlineMatcher(net, EngineConfig(tuning=replace(EngineTuning(),
                                                          gnss_only_light_epoch=False)))
    light = OnlineMatcher(net)
    assert light.config.tuning.gnss_only_light_epoch
    full_epochs = []
    epoch = light._epoch
    light._epoch = lambda t_ns, g: full_epochs.append(t_ns) or epoch(t_ns, g)  # counted
    for fix in fixes:
        assert light.feed(fix) == full.feed(fix)
    assert [(d.t_ns, d.kind) for d in light.diagnostics] == \
        [(d.t_ns, d.kind) for d in full.diagnostics]
    assert light.route() == full.route()
    assert light.epochs == full.epochs
    assert light.epochs - len(full_epochs) > 100  # the short path ran
