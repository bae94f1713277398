"""The profile fit's shortcuts give the very bits of the code they replace: the compiled
Gauss-Newton loop against its plain-Python oracle (a sample at a time, in the C's order),
the compiled overlap test against its numpy form, the prefixes of a chain's route profile
against the local cubic fit of each prefix, and, at every route profile the engine makes on
real Monaco drives without GNSS (started 15 m off, heading and curvature image), the profile
and its curvature reference against the engine's former code
(``tests/oracles/route_profile.py``), and every fit's summary against ``fit_profile``'s."""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.online import _kernels
from matcher.online.profilefit import (
    UniformCubicPrefixes,
    fit_profile,
    meets,
    overlaps,
    summary_of,
    uniform_local_cubic,
)
from tests.online.monaco_start import MAP, started_drive
from tests.oracles import kernels as kernel_oracle
from tests.oracles import route_profile as profile_oracle


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def _reference(rng, n: int = 900, step: float = 0.5):
    """A heading-like profile on a uniform grid: turns of random size and place."""
    s = np.arange(n) * step
    heading = np.cumsum(rng.normal(0.0, 0.02, n)) + np.where(s > 150.0, 1.2, 0.0) \
        - np.where(s > 320.0, 2.0, 0.0)
    return uniform_local_cubic(s[0], step, heading, 30.0)


def _gn_args(ref, x, f1, start, free_a, free_m, sigma, max_it=20):
    c0, c1, c2, c3 = np.ascontiguousarray(ref.coeffs.T)
    return [np.ascontiguousarray(x), np.ascontiguousarray(f1), float(ref.grid[0]),
            float(ref.grid[1] - ref.grid[0]), np.isfinite(ref.coeffs).all(axis=1),
            np.ascontiguousarray(ref.grid), c0, c1, c2, c3, np.array(start, dtype=float),
            free_a, free_m, sigma, 1.0, max_it, 0.005, 8, np.zeros((4, 4)),
            np.zeros(len(x))]


@pytest.mark.parametrize("seed", range(12))
def test_gauss_newton_is_its_oracle_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    ref = _reference(rng)
    x = np.arange(-280.0, -30.0, 1.0)
    truth = 200.0 + rng.uniform(-20.0, 20.0)
    f1 = ref.value(1.01 * x + truth) + 0.3 + rng.normal(0.0, 0.01, x.size)
    f1[rng.integers(0, x.size, 5)] = np.nan  # standstill samples
    if seed % 3 == 0:
        # grid rows reached exactly half way between two (round half to even), and at
        # −0.5 (rounds to −0: row 0)
        x = np.concatenate((x, [-200.25, -199.75, -199.25]))
        f1 = np.concatenate((f1, [0.1, 0.2, 0.3]))
    free_a = seed % 4 != 1
    free_m = seed % 4 != 2
    sigma = math.nan if seed % 5 == 0 else 0.003
    start = (1.0, 0.0, 1.0, -(truth + rng.uniform(-8.0, 8.0)))
    if seed == 0:
        start = (1.0, 0.0, 1.0, -200.0)  # y = x + 200: (y − g0)/step −0.5, 0.5, 1.5
    got_args = _gn_args(ref, x, f1, start, free_a, free_m, sigma)
    want_args = _gn_args(ref, x, f1, start, free_a, free_m, sigma)
    got = _kernels.gauss_newton(*got_args)
    want = kernel_oracle.gauss_newton(*want_args)
    assert got[:3] == want[:3]
    assert got[3] == want[3] or (math.isnan(got[3]) and math.isnan(want[3]))
    used = got[4]
    assert used == want[4] and used > 100
    assert _same_bits(got_args[10], want_args[10])  # the parameters
    assert _same_bits(got_args[18], want_args[18])  # N⁻¹
    assert _same_bits(got_args[19][:used], want_args[19][:used])  # the residuals


def test_gauss_newton_statuses_are_its_oracles():
    rng = np.random.default_rng(7)
    ref = _reference(rng)
    x = np.arange(-280.0, -30.0, 1.0)
    flat = np.zeros(x.size)
    for start, f1 in (((1.0, 0.0, 1.0, 5000.0), flat),  # off the reference: too few
                      ((1.0, 0.0, 1.0, -200.0), flat + np.nan)):
        got_args = _gn_args(ref, x, f1, start, True, True, 0.003)
        want_args = _gn_args(ref, x, f1, start, True, True, 0.003)
        got = _kernels.gauss_newton(*got_args)
        assert got[0] == 1 and got[:3] == kernel_oracle.gauss_newton(*want_args)[:3]


@pytest.mark.parametrize("seed", range(6))
def test_prefixes_are_the_local_cubic_of_each_prefix(seed):
    rng = np.random.default_rng(seed)
    step, hw = 0.5, 30.0 if seed % 2 else 2.0
    values = np.cumsum(rng.normal(0.0, 0.05, 700))
    if seed == 4:
        values[650] = np.nan  # the whole fit is made over the finite prefix
    chain = UniformCubicPrefixes(12.25, step, values, hw)
    # (asked in both orders: the shared fit is made as far as asked, and again further)
    for n in (2, 8, 100, 120, 121, 122, 200, 333, 649, 650, 651, 699, 700, 400, 150, 122):
        got = chain.prefix(n)
        want = uniform_local_cubic(12.25, step, values[:n], hw)
        assert _same_bits(got.grid, want.grid) and _same_bits(got.coeffs, want.coeffs), n
        assert _same_bits(got.count, want.count) and got.half_window == want.half_window
        # a sequence that agrees with the chain's up to a point and then goes its own way
        for agree in sorted({0, 1, min(5, n), n // 2, n}):
            own = values[:n].copy()
            own[agree:] += rng.normal(0.0, 0.1, n - agree)
            got = chain.prefix(n, own, agree)
            want = uniform_local_cubic(12.25, step, own, hw)
            assert _same_bits(got.coeffs, want.coeffs), (n, agree)
            assert _same_bits(got.grid, want.grid), (n, agree)


def test_meets_is_overlaps_of_the_shifted_profile():
    from dataclasses import replace

    rng = np.random.default_rng(3)
    route = _reference(rng)
    holes = replace(route, coeffs=route.coeffs.copy())
    holes.coeffs[100:700] = np.nan
    x = np.arange(-280.0, -30.0, 1.0)
    seen = set()
    for reference in (route, holes):
        for shift in np.concatenate((rng.uniform(-100.0, 800.0, 300),
                                     [-0.25 + 30.0, 280.0 + 449.75, 280.0 + 449.5])):
            want = overlaps(reference, shift + x)
            assert meets(reference, x, float(shift)) is want, shift
            seen.add(want)
    assert seen == {True, False}


@pytest.fixture(scope="module")
def monaco(shared_data):
    from matcher.roadmap import load_map

    path = shared_data / "osm" / MAP
    return path, load_map(path)


@pytest.mark.parametrize("scenario", ["gyro-wheel", "odometer"])
def test_route_profiles_are_the_former_code_on_a_drive(monaco, tmp_path, scenario,
                                                       monkeypatch):
    from matcher.online import fitting

    engine, drive = started_drive(*monaco, tmp_path, scenario)
    fit = engine.fit
    fast_profile, fast_curvature = fit._route_profile, fit._route_curvature
    counts = {"profiles": 0, "prefixes": 0, "curvatures": 0, "curvature prefixes": 0}

    def same(got, want):
        assert (got is None) == (want is None)
        if got is not None:
            assert _same_bits(got.grid, want.grid) and _same_bits(got.coeffs, want.coeffs)
            assert _same_bits(got.count, want.count) and got.half_window == want.half_window

    def profile(alt):
        before = alt.route_cache
        got = fast_profile(alt)
        if alt.route_cache is not before:  # made afresh
            same(got, profile_oracle.route_profile(fit, alt))
            counts["profiles"] += 1
            counts["prefixes"] += alt.route_cache[3] is not None
        return got

    def curvature(alt, route):
        fresh = alt.route_cache[2] is None
        got = fast_curvature(alt, route)
        if fresh:
            same(got, profile_oracle.route_curvature(fit, route))
            counts["curvatures"] += 1
            counts["curvature prefixes"] += alt.route_cache[3] is not None
        return got

    fast_summary = fitting.fit_summary

    def summary(x, f1, reference, shift, offset, amplitude, scale, scale_sigma, tolerance):
        got = fast_summary(x, f1, reference, shift, offset, amplitude, scale, scale_sigma,
                           tolerance)
        want = summary_of(fit_profile(x, f1, reference, shift=shift, offset=offset,
                                      amplitude=amplitude, scale=scale,
                                      scale_sigma=scale_sigma, tolerance=tolerance))
        assert _same_bits(got, want)
        counts["fits"] += 1
        return got

    counts["fits"] = 0
    monkeypatch.setattr(fitting, "fit_summary", summary)
    fit._route_profile, fit._route_curvature = profile, curvature
    epochs = sum(len(engine.feed(m)) for m in drive)
    assert epochs > 50
    # both paths compared, the chains' prefixes many times
    assert counts["prefixes"] > 30 and counts["profiles"] > counts["prefixes"], counts
    assert counts["fits"] > 100, counts["fits"]  # every fit compared
    if scenario == "odometer":  # no gyro: the curvature image
        assert counts["curvature prefixes"] > 20, counts
