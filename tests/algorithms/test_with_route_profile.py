"""The core's profile fit and coordinate methods fed by the map layer's route profiles
(:mod:`matcher.roadmap.route_profile`)."""

from __future__ import annotations

import numpy as np

from matcher.algorithms import match_similarity, resample_polyline
from matcher.online.profilefit import correlation_shifts, derivative_reference, fit_profile
from matcher.roadmap.route_profile import RouteProfile


def winding_polyline(seed: int, length: float = 2500.0) -> np.ndarray:
    """A road digitised every ~12 m with a few bends, as a map polygon would be."""
    rng = np.random.default_rng(seed)
    s = np.arange(0.0, length, 12.0)
    centres = np.sort(rng.uniform(100, length - 100, 7))
    kappa = sum(rng.choice([-1, 1]) / rng.uniform(40, 120)
                * np.exp(-0.5 * ((s - c) / 25.0) ** 2) for c in centres)
    heading = np.cumsum(kappa) * 12.0
    return np.column_stack((np.cumsum(12.0 * np.cos(heading)), np.cumsum(12.0 * np.sin(heading))))


def test_curvature_and_heading_image_on_route_profiles() -> None:
    route = RouteProfile.from_polyline(winding_polyline(1), step_m=1.0)
    a, b, m, u = 1.02, -1.3, 1.015, -420.0
    x = np.arange(0.0, 1200.0, 1.0)
    rng = np.random.default_rng(2)
    heading = a * route.heading_at(m * x - u) + b + rng.normal(0, 0.005, x.size)
    kappa = a * route.curvature_at(m * x - u) + 0.0003 + rng.normal(0, 3e-4, x.size)
    (u0, _rho), *_ = correlation_shifts(kappa, route.curvature, 1.0, min_overlap=1.0)
    assert abs(u0 - u) < 25.0
    fk = fit_profile(x, kappa, derivative_reference(route.fit), shift=u0)
    fh = fit_profile(x, heading, route.fit, shift=u0)
    for fit in (fk, fh):
        assert fit.converged, fit.message
        z = (fit.estimate[[0, 2, 3]] - [a, m, u]) / fit.sigma[[0, 2, 3]]
        assert np.all(np.abs(z) < 3.5), z
    assert abs(fh.offset - b) < 3.5 * fh.sigma[1]


def test_derivative_reference_is_the_route_curvature() -> None:
    route = RouteProfile.from_polyline(winding_polyline(1), step_m=1.0)
    s = np.linspace(50.0, 2000.0, 777)
    ref = derivative_reference(route.fit)
    np.testing.assert_allclose(ref.value(s), route.curvature_at(s), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.derivative(s), route.curvature_derivative_at(s), atol=1e-12)


def test_the_right_route_fits_better_than_a_wrong_one() -> None:
    right = RouteProfile.from_polyline(winding_polyline(1), step_m=1.0)
    wrong = RouteProfile.from_polyline(winding_polyline(7), step_m=1.0)
    x = np.arange(0.0, 900.0, 1.0)
    kappa = right.curvature_at(x + 300.0) + np.random.default_rng(3).normal(0, 3e-4, x.size)
    sigma0 = {}
    for name, route in (("right", right), ("wrong", wrong)):
        fits = [fit_profile(x, kappa, derivative_reference(route.fit), shift=u0)
                for u0, _ in correlation_shifts(kappa, route.curvature, 1.0, min_overlap=1.0)]
        sigma0[name] = min((f.sigma0 for f in fits if f.converged), default=np.inf)
    assert sigma0["right"] < 4e-4
    # p of the wrong route far above the profile threshold (8.4.3: 50 %)
    assert (sigma0["wrong"] - sigma0["right"]) / sigma0["right"] > 0.5


def test_similarity_on_resampled_route_polygon() -> None:
    route = RouteProfile.from_polyline(winding_polyline(4), step_m=1.0)
    pts = resample_polyline(route.vertices_xy, 5.0)
    rot = np.deg2rad(3.0)
    lin = 0.99 * np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
    measured = (pts[80:200] - [40.0, 15.0]) @ np.linalg.inv(lin).T
    r = match_similarity(measured, pts)
    assert r.offset == 80 and r.point_error < 1e-6
    assert abs(np.rad2deg(r.rotation) - 3.0) < 1e-6 and abs(r.scale_x - 0.99) < 1e-9
