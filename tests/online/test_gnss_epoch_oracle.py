"""The GNSS-only full epoch's compiled steps after the gates (``_kernels.epoch_gnss_only``:
``merge_gnss_only``, ``decide_gnss_only``, ``index_has_road`` and the off-road pre-test)
against their Python forms, the parts' own methods (``Hypotheses._merge``, ``_bury``,
``_near_any_alternative``, ``Decision._coordinate_decide``, ``EdgeIndex.query``), exactly: on
constructed alternatives (ties of σ0 and of rounded offsets, rivals never matched, more than
the cap, rivals buried on the edges kept or not, a full exclusion window, the cases the
compiled steps decline), on places all over a Kubicka map (at its grid's cell borders too),
and on real tracks, where the compiled epoch must not call back into those methods (and with
a start position placed, where it must, with the same outputs as the Python engine). Also
an edge's first touch: its successors (``net_successors`` against RoadNetwork.successors) and
its points (``edge_points`` against the network's arrays)."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from matcher.online._kernels import (
    decide_gnss_only,
    edge_points,
    index_has_road,
    merge_gnss_only,
    net_successors,
)

from matcher.online.alternatives import Alternative, EdgeGeometryCache, RouteLink
from matcher.online.config import EngineConfig
from matcher.online.decision import Decision
from matcher.online.emit import Emit
from matcher.online.engine import OnlineMatcher
from matcher.online.hypotheses import Hypotheses
from matcher.roadmap import load_map
from matcher.roadmap.kubicka import load_kubicka_track
from tests.online.test_gnss_fix_oracle import python_forms
from vehicle.records import FixQuality, GnssFix

TRACK = "00000033"


@pytest.fixture(scope="module")
def net(shared_data):
    return load_map(shared_data / "kubicka" / TRACK)


def fixes_of(folder) -> list[GnssFix]:
    tr = load_kubicka_track(folder)
    return [GnssFix(round(t * 1e9), "kubicka", float(lat), float(lon), FixQuality.GPS)
            for lon, lat, t in zip(tr.lon, tr.lat, tr.t, strict=True)]


def made(net, seed: int, n: int) -> list[Alternative]:
    """n alternatives on a few edges: offsets on and next to .5 (round() ties to even),
    shared parents, σ0 ties and ∞ (never matched), evidence below and above the bar."""
    rng = random.Random(seed)
    edges = [int(e) for e in rng.sample(range(net.num_edges), 4)]
    out = []
    for _ in range(n):
        e = rng.choice(edges)
        length = float(net.edge_length[e])
        parent = RouteLink(rng.choice(edges), -50.0, 50.0, None) if rng.random() < 0.3 \
            else None
        start = 0.0 if parent is None else parent.end_s
        link = RouteLink(e, start, length, parent)
        offset = rng.choice([2.5, 3.5, 3.4999999, 0.5, -0.5, 1.0, rng.uniform(0, 10)])
        a = Alternative(link, start + offset)
        a.sigma0 = rng.choice([math.inf, 4.0, 4.0, 5.5, 7.9, 8.0, 9.0, 20.0,
                               rng.uniform(0, 30)])
        a.evidence_m = rng.choice([0.0, 59.9, 60.0, 200.0])
        out.append(a)
    return out


def order(alts: list[Alternative], of: list[Alternative]) -> list[int]:
    at = {id(a): k for k, a in enumerate(of)}
    return [at[id(a)] for a in alts]


@pytest.mark.shared
@pytest.mark.parametrize("seed", range(40))
def test_merge_is_the_python_one(net, seed):
    engine = OnlineMatcher(net)
    alts = made(net, seed, 1 + seed * 5)
    want = engine.hyp._merge(list(alts))
    got = merge_gnss_only(list(alts))
    assert order(got, alts) == order(want, alts)


@pytest.mark.shared
def test_merge_declines_what_it_cannot_rank(net):
    for change in (lambda a: setattr(a, "sigma0", math.nan),
                   lambda a: setattr(a, "s", math.inf),
                   lambda a: setattr(a, "link", RouteLink(np.int64(a.link.edge), 0.0, 5.0,
                                                          None))):
        alts = made(net, 7, 12)
        change(alts[5])
        assert merge_gnss_only(alts) is None


def decided(engine: OnlineMatcher, alts: list[Alternative], compiled: bool,
            excluded: list[tuple[int, int]]) -> tuple:
    st = engine.state
    st._fix_count = 17
    st._excluded.clear()
    st._excluded.extend((c, alts[k]) for c, k in excluded)
    for a in alts:
        a.profile = "fitted"
    if compiled:
        got = decide_gnss_only(st, alts, engine._gnss_params()[3])
        if got is None:
            return None
    else:
        got = engine.decide._coordinate_decide(alts)
    return (order(got, alts), [(c, order([a], alts)[0]) for c, a in st._excluded],
            [a.profile for a in alts])


@pytest.mark.shared
@pytest.mark.parametrize("seed", range(40))
def test_decision_is_the_python_one(net, seed):
    rng = random.Random(seed)
    n = rng.choice([1, 2, 5, 20, 40, 90])
    excluded = [(k, 0) for k in range(rng.choice([0, 3, 31, 32]))]
    if seed % 5 == 0:  # nothing matched yet: nothing to exclude, the cap only
        alts = made(net, seed, n)
        for a in alts:
            a.sigma0 = math.inf
    else:
        alts = made(net, seed, n)
    engine = OnlineMatcher(net)
    alts = engine.hyp._merge(alts)  # (as the epoch decides: merged, σ0 first)
    want = decided(engine, alts, False, excluded)
    twin = [Alternative(a.link, a.s) for a in alts]
    for a, b in zip(alts, twin, strict=True):
        b.sigma0, b.evidence_m = a.sigma0, a.evidence_m
    got = decided(OnlineMatcher(net), twin, True, excluded)
    assert got == want


@pytest.mark.shared
def test_decision_declines_a_division_by_zero(net):
    engine = OnlineMatcher(net, EngineConfig(gnss_only_sigma_floor_m=0.0))
    alts = made(net, 3, 6)
    for a in alts:
        a.sigma0, a.evidence_m = 0.0, 100.0
    assert decide_gnss_only(engine.state, alts, engine._gnss_params()[3]) is None


@pytest.mark.shared
def test_the_index_answers_as_its_query(net):
    index = net.index
    rng = random.Random(1)
    xy = net.geometry_xy
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    places = []
    for _ in range(3000):  # on the roads, beside them, anywhere, beyond the map
        k = rng.randrange(len(xy))
        places.append((float(xy[k, 0]) + rng.gauss(0, 60), float(xy[k, 1]) + rng.gauss(0, 60)))
        places.append((rng.uniform(lo[0] - 500, hi[0] + 500),
                       rng.uniform(lo[1] - 500, hi[1] + 500)))
    ox, oy = (float(v) for v in index.origin)
    for _ in range(500):  # the query circle's square on a cell border
        r = rng.choice([70.0, 35.0])
        cx = ox + rng.randrange(index.nx) * index.cell_m + rng.choice([r, -r])
        cy = oy + rng.randrange(index.ny) * index.cell_m + rng.choice([r, -r])
        places.append((cx, cy))
    answered = set()
    for x, y in places:
        for radius in (70.0, 35.0, 5.0, 0.0):
            want = index.query(x, y, radius).edge.size != 0
            got = index_has_road(index, x, y, radius)
            assert got is want, (x, y, radius)
            answered.add(want)
    assert answered == {True, False}


@pytest.mark.shared
@pytest.mark.parametrize("track", ["00000033", "00000016", "00000081"])
def test_the_compiled_epoch_calls_no_python_form(shared_data, monkeypatch, track):
    """Plain GNSS-only tracks (a revival in 00000016, fixes off the road in 00000081): the
    full epochs decide without the parts' methods (the revival's own carrying through the
    recent fixes, ``bury=False``, is Python), with the outputs of the Python engine
    (test_gnss_fix_oracle.py compares them bit for bit)."""
    folder = shared_data / "kubicka" / track
    calls: list[str] = []

    def counted(cls, name, label=None):
        real = getattr(cls, name)

        def wrapper(self, *args, **kwargs):
            calls.append(label(args, kwargs) if label else name)
            return real(self, *args, **kwargs)

        monkeypatch.setattr(cls, name, wrapper)

    counted(Hypotheses, "_near_any_alternative")
    counted(Hypotheses, "_merge")
    counted(Hypotheses, "_bury")
    counted(Decision, "_choose_method")
    counted(Decision, "_coordinate_decide",
            lambda args, kwargs: f"decide bury={kwargs.get('bury', True)}")
    counted(Emit, "_output")
    fixes = fixes_of(folder)
    engine = OnlineMatcher(load_map(folder))
    outs = [o for f in fixes for o in engine.feed(f)]
    assert len(outs) > 0.8 * len(fixes)
    assert engine.epochs > 50
    assert set(calls) <= {"_merge", "decide bury=False"}
    if track == "00000016":  # (the revival's own steps)
        assert "decide bury=False" in calls


@pytest.mark.shared
def test_a_placed_start_runs_the_python_forms_alike(shared_data, monkeypatch):
    """A start position given (the candidates from start positions): the compiled epoch
    leaves the steps to the parts' methods, with the outputs of the Python engine."""
    folder = shared_data / "kubicka" / TRACK
    fixes = fixes_of(folder)[:600]
    start = (fixes[0].lat, fixes[0].lon, 60.0)
    config = EngineConfig(start=start)

    def run_with(net):
        engine = OnlineMatcher(net, config)
        outs = [o for f in fixes for o in engine.feed(f)]
        return outs, engine.route(), [(d.t_ns, d.kind, d.message)
                                      for d in engine.diagnostics], engine.epochs

    compiled = run_with(load_map(folder))
    python_forms(monkeypatch)
    python = run_with(load_map(folder))
    assert compiled == python
    assert len(compiled[0]) > 0.5 * len(fixes)


@pytest.mark.shared
@pytest.mark.parametrize("where", ["kubicka/00000033", "osm/krems.osm.gz",
                                   "osm/north-bayreuth.osm.gz"])
def test_successors_are_the_networks(shared_data, where):
    """``_kernels.net_successors`` (extend's, on an edge's first touch) against
    RoadNetwork.successors on every edge, with and without U-turns, on maps with turn
    restrictions (banned turns and only-turns: Krems, north Bayreuth) and without; its memo
    filled as the method fills it."""
    net, ref = load_map(shared_data / where), load_map(shared_data / where)
    for u_turn in (False, True):
        for e in range(net.num_edges):
            got = net_successors(net, e, u_turn)
            assert got == ref.successors(e, u_turn=u_turn)
            assert all(type(v) is int for v in got)
            assert net_successors(net, e, u_turn) is net._successor_cache[(e, u_turn)]
    assert where.startswith("kubicka") or (ref.restrictions.banned and ref.restrictions.only)


@pytest.mark.shared
def test_edge_points_are_the_arrays(net):
    cache = EdgeGeometryCache(net)
    for e in range(net.num_edges):
        xs, ys = net.edge_geometry(e).T.tolist()
        got = cache.get(e)
        assert got == (xs, ys, net.edge_point_offsets(e).tolist())
        assert all(type(v) is float for part in got for v in part)
    arrays = (net.geometry_xy, net.geometry_start, net._point_s)
    for e in (np.int64(3), -1, net.num_edges, 1.0):
        assert edge_points(*arrays, e) is None
    assert cache.get(np.int64(3)) == cache.get(3)  # (the numpy form where it declines)
