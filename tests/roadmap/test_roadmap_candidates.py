"""Candidate routes (§6.3) as the engine builds them: start positions every 5 m in the capture
circle (:func:`matcher.online.start.start_alternatives`) and growth along the topology with
turn restrictions, dead-end U-turns and a bound (:func:`matcher.online.alternatives.
extend_alternatives`), each pinned on the hand-made town of ``roadmap_town``."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from roadmap_town import edge_between, node_index, write_town

from matcher.online.alternatives import Alternative, RouteLink, extend_alternatives, route_edges
from matcher.online.start import start_alternatives
from matcher.roadmap import heading_from_compass, load_map


@pytest.fixture(scope="module")
def town(tmp_path_factory):
    return load_map(write_town(tmp_path_factory.mktemp("town")))


def point_on(net, a, b, offset):
    e = edge_between(net, a, b)
    x, y, _ = net.position(e, offset)
    return e, float(x[0]), float(y[0])


def on_edge(net, e: int, s: float) -> Alternative:
    return Alternative(RouteLink(e, 0.0, float(net.edge_length[e]), None), s)


def routes(alts: list[Alternative]) -> set[tuple[int, ...]]:
    return {tuple(route_edges(a.link)) for a in alts}


def test_start_positions_every_5_m_in_the_capture_circle(town):
    ab, x, y = point_on(town, "A", "B", 30.0)
    starts = start_alternatives(town, x, y, 15.0)
    assert {a.link.edge for a in starts} == {ab, town.reverse_edge(ab)}
    on_ab = sorted(a.s for a in starts if a.link.edge == ab)
    # worked example: the marks 0, 5, 10, … m of A→B within 15 m of the point at 30 m
    np.testing.assert_allclose(on_ab, [15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0], atol=1e-6)
    east = start_alternatives(town, x, y, 15.0, heading=0.0)
    assert {a.link.edge for a in east} == {ab}
    west = start_alternatives(town, x, y, 15.0, heading=heading_from_compass(270.0))
    assert {a.link.edge for a in west} == {town.reverse_edge(ab)}


def test_short_edge_contributes_its_nearest_point(town):
    c = town.node_xy[node_index(town, "C")]
    starts = start_alternatives(town, c[0] + 1.0, c[1] + 3.0, 4.0, step_m=500.0)
    assert len({a.link.edge for a in starts}) >= 4  # every edge at C, no 500 m mark inside


def test_growth_branches_at_junctions_with_restrictions(town):
    ab, bc, be, cj, ch = (edge_between(town, *p) for p in (
        ("A", "B"), ("B", "C"), ("B", "E"), ("C", "J"), ("C", "H")))
    grown = extend_alternatives(town, [on_edge(town, ab, 10.0)], reach=150.0)
    # no_left_turn forbids B→D; B→C is ~71 m so it branches again at C (not into the footway)
    assert routes(grown) == {(ab, bc, cj), (ab, bc, ch), (ab, be)}
    assert all(a.link.end_s >= a.s + 150.0 or a.link.edge == be for a in grown)
    # the evidence of a branch starts at its junction, still ahead of the car
    to_b = float(town.edge_length[ab]) - 10.0
    to_c = to_b + float(town.edge_length[bc])
    evidence = {route_edges(a.link)[-1]: a.evidence_m for a in grown}
    assert evidence == pytest.approx({be: -to_b, cj: -to_c, ch: -to_c})
    # routes already long enough are not touched
    assert routes(extend_alternatives(town, grown, reach=20.0)) == routes(grown)


def test_u_turns_at_dead_ends_and_where_asked(town):
    ch, hc, cb = (edge_between(town, *p) for p in (("C", "H"), ("H", "C"), ("C", "B")))
    grown = extend_alternatives(town, [on_edge(town, ch, 30.0)], reach=150.0)
    # H is a dead end: the only way on is back; only_straight_on at C allows only C→B
    assert {r[:3] for r in routes(grown)} == {(ch, hc, cb)}
    ab = edge_between(town, "A", "B")
    with_u = extend_alternatives(town, [on_edge(town, ab, 60.0)], reach=30.0, u_turns=True)
    assert (ab, town.reverse_edge(ab)) in {r[:2] for r in routes(with_u)}
    without = extend_alternatives(town, [on_edge(town, ab, 60.0)], reach=30.0)
    assert (ab, town.reverse_edge(ab)) not in {r[:2] for r in routes(without)}


def test_bounded_set(shared_data):
    net = load_map(shared_data / "osm" / "monaco.osm.gz")
    x, y = net.node_xy[net.num_nodes // 2]
    starts = start_alternatives(net, float(x), float(y), 20.0, limit=3)
    grown = extend_alternatives(net, starts, reach=400.0, cap=12)
    assert 3 < len(grown) <= 4 * 12 + 64  # stops branching past 4·cap
    for alt in grown:
        edges = route_edges(alt.link)
        assert net.route_is_connected(edges)
        for a, b in itertools.pairwise(edges):
            assert b in net.successors(a)
