"""Start values by cross-correlation of curvature profiles (6.1.1, 6.1.4):
:func:`matcher.online.profilefit.correlation_shifts` and the curvature-change count."""

from __future__ import annotations

import numpy as np

from matcher.online.profilefit import correlation_shifts, count_curvature_changes


def test_finds_the_right_maximum_with_two_or_more_curvature_changes(synthetic_route) -> None:
    ref = synthetic_route.curvature
    true_start = 380.0                                       # measured x=0 is map y=380
    x = np.arange(0.0, 500.0, 1.0)                           # covers curves at 520 and 800
    measured = ref.value(x + true_start) + np.random.default_rng(0).normal(0, 5e-4, x.size)
    assert count_curvature_changes(measured, 1.0) >= 2
    (u, rho), *_ = correlation_shifts(measured, ref.values, 1.0)
    assert u == -true_start                                  # y = x − u  ⇒  u = −380
    assert rho > 0.95


def test_one_curve_offers_every_strong_maximum() -> None:
    # map with three identical left curves; the measured window sees only one of them
    s = np.arange(0.0, 1500.0, 1.0)
    bump = lambda c: np.exp(-0.5 * ((s - c) / 20.0) ** 2) / 80.0  # noqa: E731
    reference = bump(300) + bump(700) + bump(1100)
    measured = reference[650:800]                                # only the curve at 700
    assert count_curvature_changes(measured, 1.0) == 1
    peaks = correlation_shifts(measured, reference, 1.0, n_best=3, min_overlap=1.0)
    assert sorted(u for u, _ in peaks) == [-1050.0, -650.0, -250.0]  # all three offered
    assert all(rho > 0.99 for _, rho in peaks)
    near = correlation_shifts(measured, reference, 1.0, max_shift=700.0, n_best=3,
                              min_overlap=1.0)
    assert sorted(u for u, _ in near) == [-650.0, -250.0]       # limited search range


def test_mean_free_for_heading_profiles(synthetic_route) -> None:
    ref = synthetic_route.heading
    x = np.arange(0.0, 600.0, 1.0)
    measured = ref.value(x + 300.0) - 2.0                        # heading summed from another 0
    (u, rho), *_ = correlation_shifts(measured, ref.values, 1.0, min_overlap=1.0)
    assert u == -300.0 and rho > 0.999


def test_degenerate_inputs_give_no_start() -> None:
    assert correlation_shifts(np.zeros(10), np.ones(50), 1.0) == []
    assert correlation_shifts(np.ones(1), np.ones(50), 1.0) == []


def test_count_curvature_changes_ignores_noise_and_splits_s_bends() -> None:
    s = np.arange(0.0, 600.0, 1.0)
    rng = np.random.default_rng(4)
    k = rng.normal(0, 3e-4, s.size)                              # straight road + noise
    assert count_curvature_changes(k, 1.0) == 0
    k += np.exp(-0.5 * ((s - 200) / 25) ** 2) / 100              # left curve
    assert count_curvature_changes(k, 1.0) == 1
    k -= np.exp(-0.5 * ((s - 280) / 25) ** 2) / 100              # directly followed by a right
    assert count_curvature_changes(k, 1.0) == 2


def test_gaps_in_the_measured_profile_keep_the_maximum(synthetic_route) -> None:
    ref = synthetic_route.curvature
    x = np.arange(0.0, 500.0, 1.0)
    measured = ref.value(x + 380.0)
    measured[120:200] = np.nan                    # standstill / too slow: no curvature
    (u, rho), *_ = correlation_shifts(measured, ref.values, 1.0, min_overlap=1.0)
    assert u == -380.0 and abs(rho - 1.0) < 1e-9  # exact on the valid part
