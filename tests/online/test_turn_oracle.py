"""The turn test's compiled loop (``_kernels.turns_like`` behind
:meth:`EdgeGeometryCache.turns_like` and :meth:`Hypotheses._turns_like_near`) against its
Python form (tests/oracles/turns.py), bit for bit: on random routes of a real network (bases
short and long, below zero, positions before and beyond the route, with and without a
dead-reckoned heading, NaN turns), its errors where math.remainder raises, and at every call
on a real Monaco drive without GNSS from a start 15 m off."""

from __future__ import annotations

import math
import random

import pytest

from matcher.online.alternatives import (
    Alternative,
    EdgeGeometryCache,
    RouteLink,
    edge_lengths,
    successors,
)
from tests.oracles import turns as oracle

SLACKS = (0.0, -5.0, 5.0, -10.0, 10.0)


@pytest.fixture(scope="module")
def monaco(shared_data):
    from matcher.roadmap import load_map
    from tests.online.monaco_start import MAP

    path = shared_data / "osm" / MAP
    return path, load_map(path)


def random_route(net, rng: random.Random) -> Alternative:
    """An alternative on a random chain of up to six successive edges."""
    lengths, succ = edge_lengths(net), successors(net, False)
    e = rng.randrange(len(lengths))
    link = RouteLink(e, rng.uniform(-50.0, 50.0), lengths[e], None)
    for _ in range(rng.randrange(6)):
        nxt = succ.get(link.edge)
        if nxt is None:
            nxt = succ[link.edge] = net.successors(link.edge, u_turn=False)
        if not nxt:
            break
        e = int(rng.choice(nxt))
        link = RouteLink(e, link.end_s, lengths[e], link)
    first = link
    while first.parent is not None:
        first = first.parent
    return Alternative(link, rng.uniform(first.start_s - 30.0, link.end_s + 30.0))


@pytest.mark.shared
def test_compiled_turn_test_is_the_python_one_to_the_bit(monaco):
    _path, net = monaco
    rng = random.Random(7)
    fast, slow = EdgeGeometryCache(net), EdgeGeometryCache(net)
    verdicts = []
    for trial in range(3000):
        alt = random_route(net, rng)
        base = rng.choice([rng.uniform(0.0, 80.0), rng.uniform(-20.0, 0.0), 300.0])
        turned = rng.uniform(-4.0, 4.0) if trial % 97 else math.nan
        dr = None if trial % 3 else rng.uniform(-math.pi, math.pi)
        slacks = SLACKS if trial % 5 else (rng.uniform(-10, 10),)
        limit = rng.choice([math.radians(45.0), math.radians(60.0), 3.0])
        got = fast.turns_like(alt, base, turned, dr, slacks, limit, math.radians(90.0))
        ref = oracle.turns_like_near(slow, alt, base, turned, dr, slacks, limit,
                                     math.radians(90.0))
        assert got is ref, trial
        verdicts.append(got)
    assert 300 < sum(verdicts) < 2700  # both verdicts, often


@pytest.mark.shared
def test_compiled_turn_test_raises_where_the_python_one_does(monaco):
    _path, net = monaco
    alt = random_route(net, random.Random(3))
    geo = EdgeGeometryCache(net)
    with pytest.raises(ValueError, match="math domain error"):
        geo.turns_like(alt, 20.0, math.inf, None, SLACKS, 1.0, 1.0)
    with pytest.raises(ValueError, match="math domain error"):
        oracle.turns_like_near(geo, alt, 20.0, math.inf, None, SLACKS, 1.0, 1.0)
    with pytest.raises(TypeError):
        geo.turns_like(alt, 20.0, 0.0, None, "no slacks", 1.0, 1.0)


@pytest.mark.shared
def test_turn_test_equals_its_python_form_on_a_drive_without_gnss(monaco, tmp_path):
    from tests.online.monaco_start import started_drive

    engine, drive = started_drive(*monaco, tmp_path)
    hyp = engine.hyp
    fast = hyp._turns_like_near
    reference = EdgeGeometryCache(engine.state.net)
    outcomes: list[bool] = []

    def turn(alt, base, turned, dr_heading):
        tuning = hyp.state._tuning
        limit = tuning.max_turn_mismatch_dr if hyp.state.dead_reckoning_only \
            else tuning.max_turn_mismatch
        got = fast(alt, base, turned, dr_heading)
        assert got is oracle.turns_like_near(reference, alt, base, turned, dr_heading,
                                             tuning.turn_slacks_m, limit,
                                             tuning.max_heading_mismatch)
        outcomes.append(got)
        return got

    hyp._turns_like_near = turn
    assert sum(len(engine.feed(m)) for m in drive) > 50
    assert len(outcomes) > 500 and any(outcomes) and not all(outcomes)
