"""The branch test's compiled heading misfits (``_kernels.branch_misfits`` behind
:meth:`Decision._misfits_of_sliced`) against their numpy form (tests/oracles/branch.py), bit
for bit: on random routes and stretches (short ones and ones long enough for numpy's
pairwise sum to split, arclengths before, on and beyond the route, several routes over one
stretch) and at every call on a real Monaco drive without GNSS from a start 15 m off."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matcher.online._kernels import branch_misfits

from tests.oracles import branch as oracle


def same(a: float, b: float) -> bool:
    return (a == b and math.copysign(1.0, a) == math.copysign(1.0, b)) or (
        math.isnan(a) and math.isnan(b))


def random_route(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    sides = int(rng.integers(1, 40))
    starts = np.cumsum(rng.uniform(0.5, 30.0, sides)) - rng.uniform(0, 200)
    return np.cumsum(rng.normal(0.0, 0.8, sides)), starts  # unwrapped: beyond ±π


def test_compiled_misfits_are_the_numpy_ones_to_the_bit():
    rng = np.random.default_rng(5)
    slack_sets = [np.array([0.0, -5.0, 5.0, -10.0, 10.0]), np.array([0.0]),
                  np.array([3.0, -2.5])]
    checked = 0
    for trial in range(300):
        routes = [random_route(rng) for _ in range(int(rng.integers(1, 6)))]
        s = [float(rng.uniform(st[0] - 20, st[-1] + 40)) for _h, st in routes]
        n_pre, n_post = int(rng.integers(1, 300)), int(rng.integers(0, 400))
        back_pre = np.sort(rng.uniform(0, 150, n_pre))[::-1].copy()
        back_post = np.sort(rng.uniform(0, 60, n_post))[::-1].copy()
        if trial % 7 == 0:  # (out of order: the side lookups walk both ways)
            rng.shuffle(back_post)
        phi_pre = rng.normal(0.0, 4.0, n_pre)
        phi_post = rng.normal(0.0, 4.0, n_post)
        w = rng.uniform(0.0, 1.5, n_post)
        if trial % 50 == 0 and n_post:  # a sample exactly at a side's start
            starts = routes[0][1]
            back_post[0] = s[0] - starts[starts.size // 2]
        slacks = slack_sets[trial % len(slack_sets)]
        got = branch_misfits(routes, s, phi_pre, back_pre, phi_post, back_post, w, slacks,
                             np.arctan2)
        assert len(got) == len(routes)
        for (heading, starts), s_j, v in zip(routes, s, got, strict=True):
            ref = oracle.branch_misfit(heading, starts, s_j, phi_pre, back_pre, phi_post,
                                       back_post, w, slacks)
            assert same(v, ref), (trial, v, ref)
            checked += 1
    assert checked > 600


def test_compiled_misfits_refuse_what_they_cannot_read():
    a = np.zeros(3)
    with pytest.raises(TypeError):
        branch_misfits([(a, a)], [0.0], a, a, a, a, a, np.zeros(3, dtype=np.float32),
                       np.arctan2)
    with pytest.raises(TypeError):
        branch_misfits([(a, a)], [0.0, 1.0], a, a, a, a, a, a, np.arctan2)
    with pytest.raises(ValueError):
        branch_misfits([(a, a)], [0.0], a[:0], a[:0], a, a, a, a, np.arctan2)
    with pytest.raises(ValueError):
        branch_misfits([(a[:0], a[:0])], [0.0], a, a, a, a, a, a, np.arctan2)
    assert branch_misfits([], [], a, a, a, a, a, a, np.arctan2) == []


@pytest.mark.shared
def test_misfit_equals_its_numpy_form_on_a_drive_without_gnss(shared_data, tmp_path):
    from matcher.roadmap import load_map
    from tests.online.monaco_start import MAP, started_drive

    path = shared_data / "osm" / MAP
    engine, drive = started_drive(path, load_map(path), tmp_path)
    decide = engine.decide
    fast = decide._misfits_of_sliced
    compared: list[float] = []

    tuning = engine.state._tuning

    def misfits(alts, *sliced):
        got = fast(alts, *sliced)
        for alt, v in zip(alts, got, strict=True):
            # the route's sides made afresh (not the branch test's memo of them)
            links = alt.tail_edges(alt.s - tuning.branch_max_m - 2 * tuning.branch_offset_m)
            _ss, heading, starts = engine.fit._route_headings(links)
            if heading is None or heading.size == 0:
                assert math.isnan(v)
                continue
            ref = oracle.branch_misfit(heading, starts, alt.s, *sliced, decide._slacks())
            assert same(v, ref)
            compared.append(v)
        return got

    decide._misfits_of_sliced = misfits
    epochs = sum(len(engine.feed(m)) for m in drive)
    assert epochs > 50
    # (73 branch tests, 66 distinct misfits on this drive since the driver keeps its lane at
    # dead-end U-turns: session 16)
    assert len(compared) > 60 and len(set(compared)) > 50
