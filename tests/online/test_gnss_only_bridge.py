"""GNSS only, the route across a fresh candidate set: the way from the route given up to the
new one, a U-turn on the road included (:meth:`RoadNetwork.paths_from`,
``Hypotheses._bridged``), on a hand-made Kubicka-format map read by the real map loader. (The
real Kubicka tracks it changes: ``test_gnss_only_still.test_kubicka_tracks_matched_better``.)"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from online_synth import T0_NS, to_lonlat, write_network

from matcher.evaluation.metrics import route_accuracy
from matcher.online.engine import EngineConfig, OnlineMatcher
from matcher.online.tuning import EngineTuning
from matcher.roadmap import load_map
from vehicle.records import FixQuality, GnssFix


def _config(**tuning) -> EngineConfig:
    return EngineConfig(tuning=replace(EngineTuning(), **tuning))


def _road(tmp_path):
    """One straight two-way road 1,000 m east, an arc every 10 m: (network, forward arcs,
    reverse arcs in the same order, west to east)."""
    along = np.linspace(0.0, 1.0, 101)[:, None]
    forward = write_network(tmp_path / "map", [along * [1000.0, 0.0]])[0]
    net = load_map(tmp_path / "map")
    return net, forward, [int(net.edge_reverse[e]) for e in forward]


def test_paths_from_turns_back_only_where_the_way_round_is_longer(tmp_path):
    net, forward, reverse = _road(tmp_path)
    # on along the road: the arcs strictly between; the next arc: nothing between
    assert net.paths_from(forward[10], [forward[15]], 600.0, 50.0) == {
        forward[15]: forward[11:15]}
    assert net.paths_from(forward[10], [forward[11]], 600.0, 50.0) == {forward[11]: []}
    # back: a U-turn at the end of the arc, then west (the dead end at 1,000 m is too far)
    assert net.paths_from(forward[10], [reverse[5]], 600.0, 50.0) == {
        reverse[5]: reverse[10:5:-1]}
    assert net.paths_from(forward[10], [reverse[5]], 600.0, math.inf) == {}
    # beyond max_m: absent; the way round by the dead end (U-turn there) within it: found
    assert net.paths_from(forward[10], [reverse[5]], 40.0, 50.0) == {}
    assert net.paths_from(forward[95], [reverse[90]], 600.0, math.inf) == {
        reverse[90]: [*forward[96:], *reverse[:90:-1]]}


def _fix(k: int, x: float) -> GnssFix:
    lon, lat = to_lonlat(np.array(x), np.array(0.0))
    return GnssFix(T0_NS + k * 1_000_000_000, "gps", float(lat), float(lon), FixQuality.GPS)


def test_a_car_turning_back_on_the_road_drives_the_way_back(tmp_path):
    """The car drives 400 m east at 10 m/s and turns back on the road to the start. The
    routes never go back (a fix is searched ahead of them only), so the eastward one is lost
    and the candidate set started afresh on the westward arcs, metres behind the turn. The
    route reported holds the way back from the turn: the bridge from the route given up
    turns back on its last arc. Without it, the shortest connection without a U-turn is the
    way round by the dead end 600 m further east, beyond its reach: the arcs between the
    turn and the fresh set are missing."""
    net, forward, reverse = _road(tmp_path)
    xs = [*np.arange(0.0, 401.0, 10.0), *np.arange(395.0, -1.0, -10.0)]
    truth = [*forward[:40], *reverse[39::-1]]
    length = dict(enumerate(net.edge_length.tolist()))

    def run(config: EngineConfig) -> tuple[OnlineMatcher, float]:
        engine = OnlineMatcher(net, config)
        for k, x in enumerate(xs):
            engine.feed(_fix(k, float(x)))
        return engine, route_accuracy(truth, engine.route(), length).accuracy

    engine, accuracy = run(EngineConfig())
    assert any(d.kind == "relocalise" for d in engine.diagnostics)
    assert accuracy >= 0.97, accuracy
    _engine, without = run(_config(gnss_only_bridge_m=0.0))
    assert without < accuracy - 0.05, without
