"""The compiled growth and location of route alternatives (``_kernels.extend``,
``route_position``, ``located_edges`` behind :mod:`matcher.online.alternatives`) against
their Python forms (tests/oracles/alternatives.py), bit for bit, on a real road network:
branching with and without U-turns and a cap, over several epochs, and positions before,
on and beyond each route."""

from __future__ import annotations

import random

import pytest

from matcher.online.alternatives import (
    Alternative,
    EdgeGeometryCache,
    RouteLink,
    extend_alternatives,
    located_edges,
    route_edges,
    route_polyline,
)
from matcher.roadmap import load_map
from tests.oracles import alternatives as oracle


def shape(alts: list[Alternative]) -> list[tuple]:
    return [(route_edges(a.link), a.link.start_s, a.link.length, a.s, a.evidence_m,
             list(a.residuals), a.sigma0) for a in alts]


@pytest.mark.shared
@pytest.mark.parametrize(("u_turns", "cap"), [(False, None), (True, 4), (False, 12)])
def test_compiled_extend_is_the_python_one_to_the_bit(shared_data, u_turns, cap):
    net = load_map(shared_data / "kubicka" / "00000033")
    rng = random.Random(11)
    grown = 0
    for edge in rng.sample(range(len(net.edge_length)), 25):
        length = float(net.edge_length[edge])

        def start(e: int = edge, length: float = length) -> list[Alternative]:
            alt = Alternative(RouteLink(e, 0.0, length, None), 0.3 * length)
            alt.evidence_m = 35.0
            alt.add_residual(0.0, 4.0, 300.0)
            return [alt]

        c_alts, py_alts = start(), start()
        for _ in range(4):
            reach = rng.choice([5.0, 55.0, 150.0])
            c_alts = extend_alternatives(net, c_alts, reach, u_turns, cap)
            py_alts = oracle.extend_alternatives(net, py_alts, reach, u_turns, cap)
            assert shape(c_alts) == shape(py_alts)
            grown += len(c_alts) > 1
            step = rng.uniform(0.0, 60.0)
            for a in c_alts + py_alts:
                a.s += step
    assert grown > 20


@pytest.mark.shared
def test_compiled_route_position_is_the_python_one_to_the_bit(shared_data):
    net = load_map(shared_data / "kubicka" / "00000033")
    rng = random.Random(12)
    cache, py_cache = EdgeGeometryCache(net), EdgeGeometryCache(net)
    alts = [Alternative(RouteLink(e, 0.0, float(net.edge_length[e]), None), 0.0)
            for e in rng.sample(range(len(net.edge_length)), 30)]
    alts = extend_alternatives(net, alts, 400.0)
    assert len(alts) > 30
    for a in alts:
        end = a.link.end_s
        for s in (-10.0, 0.0, rng.uniform(0.0, end), end, end + 25.0):
            assert cache.route_position(a, s) == oracle.route_position(py_cache, a, s)
        a.s = rng.uniform(-5.0, end + 5.0)
    assert located_edges(alts) == [a.locate(a.s)[0] for a in alts]


@pytest.mark.shared
def test_compiled_edge_sides_are_the_python_ones_to_the_bit(shared_data):
    net = load_map(shared_data / "kubicka" / "00000033")
    cache = EdgeGeometryCache(net)
    for e in range(0, len(net.edge_length), 7):
        assert cache.segments(e) == oracle.edge_sides(*cache.get(e))
    assert oracle.edge_sides([0.0, 1.0, 1.0, 4.0], [0.0, 0.0, 0.0, 4.0],
                             [0.0, 1.0, 1.0, 6.0]) == cache_sides([0.0, 1.0, 1.0, 4.0],
                                                                  [0.0, 0.0, 0.0, 4.0],
                                                                  [0.0, 1.0, 1.0, 6.0])


def cache_sides(xs, ys, oo):
    from matcher.online._kernels import edge_sides

    return edge_sides(xs, ys, oo)


@pytest.mark.shared
def test_compiled_edge_position_is_the_python_one_to_the_bit(shared_data):
    """Offsets before, on and past each edge, at its points and between them."""
    net = load_map(shared_data / "kubicka" / "00000033")
    cache = EdgeGeometryCache(net)
    rng = random.Random(13)
    for e in range(0, len(net.edge_length), 5):
        oo = cache.get(e)[2]
        for offset in (-3.0, 0.0, *oo, rng.uniform(0.0, oo[-1]), oo[-1] + 2.0):
            assert cache.position(e, offset) == oracle.position(cache, e, offset)


def test_compiled_branch_is_the_python_one_to_the_bit():
    """Every slot of a branch, the new link and the shared history."""
    parent = Alternative(RouteLink(3, 10.0, 25.5, RouteLink(1, 0.0, 10.0, None)), 31.25)
    parent.add_residual(0.0, 2.0, 300.0)
    parent.add_residual(5.0, 3.5, 300.0)
    parent.evidence_m, parent.fitted_s, parent.profile_rank = 17.0, 30.0, 1.5
    parent.fix_state, parent.fit_offset, parent.fit_start = (1.0, 2.0), (0.5, 0.25, 7), (9,)
    parent.profile, parent.route_cache, parent.last_fit = object(), object(), object()
    got, want = parent.branch(8, 42.0), oracle.branch(parent, 8, 42.0)
    for name in Alternative.__slots__:
        if name == "residuals":
            assert list(got.residuals) == list(want.residuals)
            assert got.residuals is not parent.residuals
        elif name == "link":
            assert got.link == want.link and got.link.parent is parent.link
        else:
            assert getattr(got, name) == getattr(want, name), name


@pytest.mark.shared
def test_route_polyline_is_the_link_by_link_one_to_the_bit(shared_data):
    """Chains of one to fourteen links (starts below and above zero), points and sums."""
    net = load_map(shared_data / "kubicka" / "00000033")
    rng = random.Random(14)
    lengths = net.edge_length
    for _ in range(500):
        link, s = None, rng.uniform(-300.0, 300.0)
        links = []
        for _ in range(rng.randint(1, 14)):
            e = rng.randrange(len(lengths))
            link = RouteLink(e, s, float(lengths[e]), link)
            links.append(link)
            s += float(lengths[e])
        (pts, ss), (want_pts, want_ss) = route_polyline(net, links), \
            oracle.route_polyline(net, links)
        assert pts.shape == want_pts.shape and pts.tobytes() == want_pts.tobytes()
        assert ss.shape == want_ss.shape and ss.tobytes() == want_ss.tobytes()
