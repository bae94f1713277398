"""The one 4-parameter profile fit (6.1.2, :func:`matcher.online.profilefit.fit_profile`) and
its recursive form (6.1.3, :func:`~matcher.online.profilefit.update_profile_fit`) on a
synthetic road whose map polynomial generates the measurements, so every parameter is known."""

from __future__ import annotations

import numpy as np
import pytest

from matcher.online.profilefit import correlation_shifts, fit_profile, update_profile_fit

TRUE = np.array([1.05, 0.0012, 1.012, -153.3])       # a, b, m, u


def measured_curvature(route, x, noise, seed=0, true=TRUE):
    a, b, m, u = true
    rng = np.random.default_rng(seed)
    return a * route.curvature.value(m * x - u) + b + rng.normal(0.0, noise, x.size)


def test_curvature_image_recovers_shift_scales_offset_within_sigma(synthetic_route) -> None:
    x = np.arange(0.0, 900.0, 1.0)
    f1 = measured_curvature(synthetic_route, x, noise=5e-4)
    r = fit_profile(x, f1, synthetic_route.curvature, shift=-147.0)
    assert r.converged, r.message
    z = (r.estimate - TRUE) / r.sigma
    assert np.all(np.abs(z) < 3.5), z
    assert r.sigma0 == pytest.approx(5e-4, rel=0.1)
    assert r.sigma[3] < 0.5                        # sub-metre like the dissertation's 0.3–0.5 m


def test_noise_free_fit_is_exact(synthetic_route) -> None:
    x = np.arange(0.0, 900.0, 1.0)
    f1 = measured_curvature(synthetic_route, x, noise=0.0)
    r = fit_profile(x, f1, synthetic_route.curvature, shift=-150.0, tolerance=1e-6)
    assert r.converged
    np.testing.assert_allclose(r.estimate, TRUE, rtol=1e-7, atol=1e-7)


def test_heading_image_with_unknown_initial_heading(synthetic_route) -> None:
    # heading summed from 0: b is the unknown initial heading (linear: no start needed),
    # a the gyro scale
    a, b, m, u = 0.97, -2.4, 0.985, 212.0
    x = np.arange(0.0, 800.0, 1.0)
    rng = np.random.default_rng(3)
    f1 = a * synthetic_route.heading.value(m * x - u) + b + rng.normal(0, 0.01, x.size)
    r = fit_profile(x, f1, synthetic_route.heading, shift=205.0)
    assert r.converged, r.message
    assert np.all(np.abs((r.estimate - [a, b, m, u]) / r.sigma) < 3.5)


def test_start_from_cross_correlation_then_fit(synthetic_route) -> None:
    x = np.arange(0.0, 700.0, 1.0)                         # contains 3 curves
    f1 = measured_curvature(synthetic_route, x, noise=3e-4, true=[1.0, 0.0, 1.0, -300.0])
    (u0, rho), *_ = correlation_shifts(f1, synthetic_route.curvature.values, 1.0)
    assert u0 == -300.0 and rho > 0.95
    r = fit_profile(x, f1, synthetic_route.curvature, shift=u0)
    assert r.converged and abs(r.shift + 300.0) < 3 * r.sigma[3]


def test_failures_are_reported_not_raised(synthetic_route) -> None:
    x = np.arange(0.0, 100.0, 1.0)
    off = fit_profile(x, np.zeros(x.size), synthetic_route.curvature, shift=-5000.0)
    assert not off.converged and "overlap" in off.message
    flat_ref = type(synthetic_route.curvature)(synthetic_route.curvature.grid,
                                               np.zeros_like(synthetic_route.curvature.coeffs),
                                               synthetic_route.curvature.count, 6.0)
    flat = fit_profile(x, np.zeros(x.size), flat_ref, shift=0.0)
    assert not flat.converged and "singular" in flat.message and np.isnan(flat.sigma0)


def test_recursive_profile_fit_matches_batch(synthetic_route) -> None:
    ref = synthetic_route.curvature
    x = np.arange(0.0, 900.0, 1.0)
    f1 = measured_curvature(synthetic_route, x, noise=5e-4, seed=7)
    batch = fit_profile(x, f1, ref, shift=-150.0, tolerance=1e-6)
    rec = fit_profile(x[:300], f1[:300], ref, shift=-150.0, tolerance=1e-6)
    for start in range(300, 900, 50):
        rec = update_profile_fit(rec, x[start:start + 50], f1[start:start + 50], ref,
                                 tolerance=1e-6)
        assert rec.converged, rec.message
    assert rec.n == batch.n == x.size
    np.testing.assert_allclose((rec.estimate - batch.estimate) / batch.sigma, 0.0, atol=0.05)
    np.testing.assert_allclose(rec.sigma / batch.sigma, 1.0, atol=0.02)
    assert rec.sigma0 == pytest.approx(batch.sigma0, rel=1e-3)


def test_recursive_profile_fit_is_exact_on_noise_free_data(synthetic_route) -> None:
    ref = synthetic_route.curvature
    x = np.arange(0.0, 900.0, 1.0)
    f1 = measured_curvature(synthetic_route, x, noise=0.0)
    first = fit_profile(x[:400], f1[:400] + np.random.default_rng(1).normal(0, 1e-9, 400), ref,
                        shift=-150.0, tolerance=1e-7)
    rec = update_profile_fit(first, x[400:], f1[400:], ref, tolerance=1e-7)
    assert rec.converged
    np.testing.assert_allclose(rec.estimate, TRUE, rtol=1e-6, atol=1e-6)


def test_failed_group_keeps_previous_state(synthetic_route) -> None:
    ref = synthetic_route.curvature
    x = np.arange(0.0, 400.0, 1.0)
    prior = fit_profile(x, measured_curvature(synthetic_route, x, 5e-4), ref, shift=-150.0)
    kept = update_profile_fit(prior, np.arange(5000.0, 5050.0), np.zeros(50), ref)
    assert not kept.converged and "overlap" in kept.message
    np.testing.assert_array_equal(kept.estimate, prior.estimate)
    np.testing.assert_array_equal(kept.covariance, prior.covariance)


def test_fixed_scale_stays_fixed_in_batch_and_recursive_form(synthetic_route) -> None:
    ref = synthetic_route.curvature
    x = np.arange(0.0, 900.0, 1.0)
    true = [1.05, 0.0012, 1.0, -153.3]
    f1 = measured_curvature(synthetic_route, x, 5e-4, true=true)
    first = fit_profile(x[:500], f1[:500], ref, shift=-150.0, fix_scale=True)
    assert first.converged and first.scale == 1.0 and first.sigma[2] == 0.0
    rec = update_profile_fit(first, x[500:], f1[500:], ref)
    assert rec.converged and rec.scale == 1.0 and rec.sigma[2] == 0.0
    assert abs(rec.shift + 153.3) < 3 * rec.sigma[3]
