"""GNSS-only matching of a standing car and the route's advance against the fixes: a
hand-made Kubicka-format map read by the real map loader, and real tracks of the Kubicka et
al. 2015 benchmark (IEEE IV 2015, Zenodo 57731; road networks from OpenStreetMap, ODbL)
scored by length-weighted route accuracy as ``benchmarks/bench_kubicka.py`` scores them."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from online_synth import T0_NS, to_lonlat, write_network

from matcher.evaluation.metrics import route_accuracy
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.tuning import EngineTuning
from matcher.roadmap import load_map
from matcher.roadmap.kubicka import load_kubicka_track
from vehicle.records import FixQuality, GnssFix


def _fix(k: int, x: float, y: float) -> GnssFix:
    lon, lat = to_lonlat(np.array(x), np.array(y))
    return GnssFix(T0_NS + k * 1_000_000_000, "gps", float(lat), float(lon), FixQuality.GPS)


def _config(**tuning) -> EngineConfig:
    return EngineConfig(tuning=replace(EngineTuning(), **tuning))


def _stand(tmp_path, config: EngineConfig):
    """Drive 150 m east on a straight road at 10 m/s, then stand 5 m beside it for 300 s
    with the receiver's jitter (σ 0.6 m a coordinate): (engine, outputs while standing,
    residuals of the best alternative before standing)."""
    write_network(tmp_path / "map", [np.array([[0.0, 0.0], [400.0, 0.0]])])
    engine = OnlineMatcher(load_map(tmp_path / "map"), config)
    k = 0
    for x in np.arange(0.0, 151.0, 10.0):
        engine.feed(_fix(k, float(x), 0.0))
        k += 1
    before = len(engine.alternatives[0].residuals)
    rng = np.random.default_rng(7)
    standing = []
    for dx, dy in rng.normal(0.0, 0.6, size=(300, 2)):
        standing.extend(engine.feed(_fix(k, 150.0 + dx, 5.0 + dy)))
        k += 1
    return engine, standing, before


def test_a_standing_car_is_held(tmp_path):
    """Fixes within ``gnss_only_still_m`` of the last one matched are the receiver's jitter:
    one output each, the last full epoch's place, and no residual added (without the hold
    each of them is matched: the route creeps forward with every fix that projects ahead,
    since a route never goes back, and the window fills with one place)."""
    engine, standing, before = _stand(tmp_path, EngineConfig())
    assert len(standing) == 300
    assert len({round(o.s_m, 6) for o in standing}) == 1
    # (the first fix beside the road is 5 m from the last one driven: matched)
    assert len(engine.alternatives[0].residuals) == before + 1

    engine, standing, before = _stand(tmp_path, _config(gnss_only_still_m=0.0))
    assert max(o.s_m for o in standing) - min(o.s_m for o in standing) > 1.0
    assert len(engine.alternatives[0].residuals) > before + 250


def _accuracy(folder, config: EngineConfig) -> float:
    tr = load_kubicka_track(folder)
    net = load_map(folder)
    engine = OnlineMatcher(net, config)
    for lon, lat, t in zip(tr.lon, tr.lat, tr.t, strict=True):
        engine.feed(GnssFix(round(t * 1e9), "kubicka", float(lat), float(lon), FixQuality.GPS))
    return route_accuracy(tr.route.tolist(), engine.route(),
                          dict(enumerate(net.edge_length.tolist()))).accuracy


@pytest.mark.shared
@pytest.mark.parametrize(("track", "at_least", "without"), [
    # the car stands for minutes at places beside the road: matched, its jitter carried the
    # routes onto the wrong side of a block (measured: 0.960 and 0.965 with the hold, 0.943
    # and 0.943 without)
    ("00000061", 0.95, {"gnss_only_still_m": 0.0}),
    ("00000075", 0.955, {"gnss_only_still_m": 0.0}),
    # a wrong road whose route has to detour while the fixes go straight on (0.995, 0.975
    # without the transition term)
    ("00000026", 0.985, {"gnss_only_transition_weight": 0.0}),
    # the fixes lean 30–40 m towards a parallel road for 300 m (1.5 km wrong without the
    # revival)
    ("00000016", 0.97, {"gnss_only_revive_m": 0.0}),
    # the route across a fresh candidate set (tests/online/test_gnss_only_bridge.py): the car
    # turns back on the road (1.000 with the bridge, 0.979 without); 150 s without fixes,
    # 430 m on, the way between 1.4 times the straight line and beyond the shortest
    # connection's reach (0.993, 0.948 without); fixes that lay on a branch's first metres at
    # a junction (0.987, 0.968 without the cut); a start on a wrong edge and the way on from
    # it (0.961, 0.907 while reported)
    ("00000067", 0.99, {"gnss_only_bridge_m": 0.0}),
    ("00000070", 0.98, {"gnss_only_bridge_detour": 0.0}),
    ("00000095", 0.98, {"gnss_only_fitted_entry_m": 0.0}),
    ("00000061", 0.95, {"gnss_only_drop_first_edge": False}),
])
def test_kubicka_tracks_matched_better(shared_data, track, at_least, without):
    folder = shared_data / "kubicka" / track
    assert _accuracy(folder, EngineConfig()) >= at_least
    assert _accuracy(folder, _config(**without)) < at_least


def _dense(*corners: tuple[float, float], step: float = 5.0) -> np.ndarray:
    """A polyline through the corners with a vertex every ``step`` metres or less."""
    out = [np.array(corners[0], dtype=float)[None]]
    for a, b in itertools.pairwise(corners):
        a, b = np.array(a, dtype=float), np.array(b, dtype=float)
        n = max(int(np.ceil(np.hypot(*(b - a)) / step)), 1)
        out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.concatenate(out)


def test_a_rival_excluded_on_biased_fixes_is_revived(tmp_path):
    """Road A runs east; B leaves it at x = 100 m, runs beside it 30 m north and turns away
    north at x = 600 m. The fixes lean 25 m north between x = 150 and 600 m (5 m from B),
    then follow A again: A is excluded while they lean, B is lost where it turns away, and
    A, carried from its exclusion through the fixes since, fits them and is revived, its
    own history with it: the route reported is A all the way, not B and a bridge back."""
    a1, a2 = _dense((0.0, 0.0), (100.0, 0.0)), _dense((100.0, 0.0), (1000.0, 0.0))
    b = _dense((100.0, 0.0), (130.0, 30.0), (600.0, 30.0), (600.0, 300.0))
    forward = write_network(tmp_path / "map", [a1, a2, b])
    net = load_map(tmp_path / "map")

    def run(config: EngineConfig) -> tuple[OnlineMatcher, list[int]]:
        engine = OnlineMatcher(net, config)
        for k, x in enumerate(np.arange(0.0, 1001.0, 10.0)):
            engine.feed(_fix(k, float(x), 25.0 if 150.0 <= x <= 600.0 else 0.0))
        return engine, engine.route()

    engine, route = run(EngineConfig())
    assert any(d.kind == "revived" for d in engine.diagnostics)
    assert not set(route) & set(forward[2])  # nothing of B
    assert set(forward[0]) | set(forward[1]) <= set(route)  # all of A
    # without: B, up to where the fixes left it (its first arc: they lie 5 m from B, beyond
    # the fit gate); the cut before a branch whose only fitting fix lay near its start
    # (``gnss_only_fitted_entry_m``) drops that arc too
    _engine, route = run(_config(gnss_only_revive_m=0.0, gnss_only_fitted_entry_m=0.0))
    assert set(route) & set(forward[2])


def test_a_fresh_candidate_set_behind_the_route_is_not_a_loop(tmp_path):
    """GNSS only, the candidate set started afresh on an edge the route before it had driven
    already (placed around the fix, behind where the lost alternative had got to): the
    reported route drives that edge once. Bridged by the shortest connection instead, it
    went on to the end and once round the block back to it."""
    from matcher.online.alternatives import Alternative, RouteLink

    square = _dense((0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0), (0.0, 0.0))
    east = write_network(tmp_path / "map", [square])[0]
    net = load_map(tmp_path / "map")
    engine = OnlineMatcher(net)
    engine.state._finished_routes.append(east[:10])  # the lost route: the first 100 m
    e = east[6]  # the fresh set's best: 40 m behind its end
    engine.state.alternatives = [Alternative(RouteLink(e, 0.0, float(net.edge_length[e]),
                                                      None), 5.0)]
    assert engine.route() == east[:7]
