"""The branch test's compiled heading misfit (``_kernels.branch_misfit`` behind
:meth:`Decision._misfit_of_sliced`) against its numpy form (tests/oracles/branch.py), bit for
bit: on random routes and stretches (short ones and ones long enough for numpy's pairwise
sum to split, arclengths before, on and beyond the route) and at every call on a real
Monaco drive without GNSS from a start 15 m off."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matcher.online._kernels import branch_misfit

from tests.oracles import branch as oracle


def same(a: float, b: float) -> bool:
    return (a == b and math.copysign(1.0, a) == math.copysign(1.0, b)) or (
        math.isnan(a) and math.isnan(b))


def test_compiled_misfit_is_the_numpy_one_to_the_bit():
    rng = np.random.default_rng(5)
    slack_sets = [np.array([0.0, -5.0, 5.0, -10.0, 10.0]), np.array([0.0]),
                  np.array([3.0, -2.5])]
    checked = 0
    for trial in range(400):
        sides = int(rng.integers(1, 40))
        starts = np.cumsum(rng.uniform(0.5, 30.0, sides)) - rng.uniform(0, 200)
        heading = np.cumsum(rng.normal(0.0, 0.8, sides))  # unwrapped, beyond ±π
        n_pre, n_post = int(rng.integers(1, 300)), int(rng.integers(0, 400))
        s = float(rng.uniform(starts[0] - 20, starts[-1] + 40))
        back_pre = np.sort(rng.uniform(0, 150, n_pre))[::-1].copy()
        back_post = np.sort(rng.uniform(0, 60, n_post))[::-1].copy()
        phi_pre = rng.normal(0.0, 4.0, n_pre)
        phi_post = rng.normal(0.0, 4.0, n_post)
        w = rng.uniform(0.0, 1.5, n_post)
        if trial % 50 == 0:  # a sample exactly at a side's start
            back_post[: min(n_post, 1)] = s - starts[sides // 2]
        slacks = slack_sets[trial % len(slack_sets)]
        got = branch_misfit(heading, starts, s, phi_pre, back_pre, phi_post, back_post, w,
                            slacks, np.arctan2)
        ref = oracle.branch_misfit(heading, starts, s, phi_pre, back_pre, phi_post,
                                   back_post, w, slacks)
        assert same(got, ref), (trial, got, ref)
        checked += 1
    assert checked == 400


def test_compiled_misfit_refuses_what_it_cannot_read():
    a = np.zeros(3)
    with pytest.raises(TypeError):
        branch_misfit(a, a, 0.0, a, a, a, a, a, np.zeros(3, dtype=np.float32), np.arctan2)
    with pytest.raises(ValueError):
        branch_misfit(a, a, 0.0, a[:0], a[:0], a, a, a, a, np.arctan2)


@pytest.mark.shared
def test_misfit_equals_its_numpy_form_on_a_drive_without_gnss(shared_data, tmp_path):
    from matcher.roadmap import load_map
    from tests.online.monaco_start import MAP, started_drive

    path = shared_data / "osm" / MAP
    engine, drive = started_drive(path, load_map(path), tmp_path)
    decide = engine.decide
    fast = decide._misfit_of_sliced
    compared: list[float] = []

    def misfit(alt, route, *sliced):
        got = fast(alt, route, *sliced)
        if route is not None:
            ref = oracle.branch_misfit(route[0], route[1], alt.s, *sliced, decide._slacks())
            assert same(got, ref)
            compared.append(got)
        return got

    decide._misfit_of_sliced = misfit
    epochs = sum(len(engine.feed(m)) for m in drive)
    assert epochs > 50
    assert len(compared) > 100 and len(set(compared)) > 50
