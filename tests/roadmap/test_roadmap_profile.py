"""Route profiles (Czommer 2000 §3.4): arclength as the sum of polygon sides, the heading step
function, and heading/curvature from local cubic fits in ±30 m — exact on straights and circles."""

from __future__ import annotations

import numpy as np
import pytest
from roadmap_town import edge_between, write_town

from matcher.roadmap import load_map
from matcher.roadmap.route_profile import RouteProfile


def circle(radius: float, start_deg: float, stop_deg: float, step_deg: float, left: bool = True):
    """Chord polygon with vertices on a circle about the origin (counter-clockwise if left)."""
    theta = np.radians(np.arange(start_deg, stop_deg + 1e-9, step_deg))
    if not left:
        theta = -theta
    return np.column_stack([radius * np.cos(theta), radius * np.sin(theta)])


def chord_factor(step_deg: float) -> float:
    """Heading change per polygon side over the side length, times R: θ / (2 sin(θ/2))."""
    t = np.radians(step_deg)
    return t / (2 * np.sin(t / 2))


def test_straight_has_zero_curvature_and_constant_heading():
    rng = np.random.default_rng(3)
    s = np.sort(np.r_[0.0, rng.uniform(0, 400, 30), 400.0])  # uneven shape points
    direction = np.radians(-135.0)
    xy = np.column_stack([s * np.cos(direction), s * np.sin(direction)]) + np.array([100.0, 50.0])
    p = RouteProfile.from_polyline(xy)
    assert p.length == pytest.approx(400.0)
    assert p.s[0] == 0.0 and p.s[1] == 1.0 and p.s[-1] >= p.length
    np.testing.assert_allclose(p.curvature, 0.0, atol=1e-12)
    np.testing.assert_allclose(p.heading, direction, atol=1e-12)
    query = np.linspace(0, 400, 77)
    np.testing.assert_allclose(p.heading_at(query), direction, atol=1e-12)
    np.testing.assert_allclose(p.curvature_at(query), 0.0, atol=1e-12)


@pytest.mark.parametrize(("radius", "step_deg", "left"),
                         [(100.0, 2.0, True), (60.0, 5.0, False), (400.0, 1.0, True)])
def test_circle_has_curvature_one_over_radius_away_from_ends(radius, step_deg, left):
    p = RouteProfile.from_polyline(circle(radius, 0.0, 300.0, step_deg, left))
    # a full window plus one polygon side away from the ends (the first and last half sides
    # carry the end headings unchanged)
    margin = 30.0 + p.arclength[1]
    inner = (p.s >= margin) & (p.s <= p.length - margin)
    sign = 1.0 if left else -1.0
    expected = sign * chord_factor(step_deg) / radius  # ≤ 3e-4 above 1/R (polygon arclength)
    np.testing.assert_allclose(p.curvature[inner], expected, rtol=1e-9)
    np.testing.assert_allclose(p.curvature[inner], sign / radius, rtol=4e-4)
    s = np.linspace(margin, p.length - margin, 101)
    heading, slope = p.heading_derivative_at(s)
    np.testing.assert_allclose(slope, expected, rtol=1e-9)
    np.testing.assert_allclose(np.diff(heading) / np.diff(s), expected, rtol=1e-9)
    # heading unwrapped: a continuous 300° turn, no ±2π jumps
    assert abs(p.heading[-1] - p.heading[0]) == pytest.approx(np.radians(300.0), rel=0.02)
    assert np.max(np.abs(np.diff(p.heading))) < 2 * p.step_m / radius


def test_heading_is_unwrapped_across_west():
    # a left turn through heading ±π (driving west), where atan2 would jump by 2π
    p = RouteProfile.from_polyline(circle(80.0, 45.0, 225.0, 3.0))
    assert np.all(np.diff(p.heading_steps) > 0)
    assert np.all(np.abs(np.diff(p.heading)) < 0.05)
    assert p.heading[-1] > np.pi


def test_step_function_arclength_and_positions():
    xy = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 40.0], [30.0, 40.0], [0.0, 80.0]])
    p = RouteProfile.from_polyline(xy)
    np.testing.assert_allclose(p.arclength, [0.0, 30.0, 70.0, 120.0])  # repeated point dropped
    np.testing.assert_allclose(p.heading_steps, [0.0, np.pi / 2, np.pi - np.arctan2(40, 30)])
    assert p.heading_step_at(10.0) == 0.0 and p.heading_step_at(50.0) == pytest.approx(np.pi / 2)
    assert p.xy_at(50.0) == pytest.approx((30.0, 20.0))
    np.testing.assert_allclose(p.xy_at(np.array([0.0, 95.0])), [[0.0, 0.0], [15.0, 60.0]])
    # the kink at s = 30 m gives a left curvature bump there, none far from it
    assert p.curvature_at(30.0) > 0.01
    assert abs(p.curvature_at(p.length)) < abs(p.curvature_at(30.0))


def test_lookup_outside_the_route_is_nan_and_vectorised_shapes():
    p = RouteProfile.from_polyline(circle(100.0, 0.0, 90.0, 2.0))
    assert np.isnan(p.heading_at(-5.0)) and np.isnan(p.curvature_at(p.s[-1] + 5.0))
    h, k = p.heading_derivative_at(np.array([[1.0, 2.0], [3.0, 4.0]]).ravel())
    assert h.shape == (4,) and k.shape == (4,)
    assert isinstance(p.heading_at(10.0), float)


def test_resample_keeps_the_route_and_changes_the_step():
    p = RouteProfile.from_polyline(circle(100.0, 0.0, 180.0, 2.0))
    q = p.resample(5.0)
    assert q.step_m == 5.0 and q.length == p.length
    np.testing.assert_allclose(np.diff(q.s), 5.0)
    inner = (q.s >= 35) & (q.s <= q.length - 35)
    np.testing.assert_allclose(q.curvature[inner], chord_factor(2.0) / 100.0, rtol=1e-9)
    np.testing.assert_allclose(q.heading[inner], p.heading_at(q.s[inner]), atol=1e-9)


def test_short_route_still_has_a_profile():
    p = RouteProfile.from_polyline([[0.0, 0.0], [3.0, 0.0], [6.0, 1.0]])
    assert np.all(np.isfinite(p.heading)) and np.all(np.isfinite(p.curvature))


def test_from_edges_on_a_network(tmp_path):
    net = load_map(write_town(tmp_path))
    route = [edge_between(net, "A", "B"), edge_between(net, "B", "C"),
             edge_between(net, "C", "J")]
    p = RouteProfile.from_edges(net, route)
    assert p.length == pytest.approx(float(net.edge_length[route].sum()))
    assert p.edge_ids == tuple(route)
    np.testing.assert_allclose(p.vertices_xy[0], net.edge_geometry(route[0])[0])
    np.testing.assert_allclose(p.vertices_xy[-1], net.edge_geometry(route[-1])[-1])
    s_c = float(net.edge_length[route[:2]].sum())
    assert p.locate(s_c + 5.0) == (route[2], pytest.approx(5.0))
    assert p.locate(1.0) == (route[0], pytest.approx(1.0))
    assert p.curvature_at(s_c) > 0  # left turn from east to north at C
    with pytest.raises(ValueError, match="not connected"):
        RouteProfile.from_edges(net, [route[0], route[2]])


def test_profile_of_a_real_route(shared_data):
    # the hand-corrected ground truth of Kubicka track 00000017 (Stuttgart), 795 arcs
    from matcher.roadmap.kubicka import load_kubicka_track

    folder = shared_data / "kubicka" / "00000017"
    net = load_map(folder)
    route = load_kubicka_track(folder).route
    p = RouteProfile.from_edges(net, route)
    assert p.length == pytest.approx(float(net.edge_length[route].sum()))
    assert np.all(np.isfinite(p.heading)) and np.all(np.isfinite(p.curvature))
    assert np.max(np.abs(np.diff(p.heading))) < 0.2  # unwrapped: no 2π jumps on a 1 m grid
    assert np.max(np.abs(p.curvature)) < 1 / 8.0  # smoothed over ±30 m: no kink spikes
    # the smoothed heading follows the polygon: within a few degrees on long straights
    s_mid = 0.5 * (p.arclength[:-1] + p.arclength[1:])
    long_sides = np.diff(p.arclength) > 100.0
    np.testing.assert_allclose(p.heading_at(s_mid[long_sides]), p.heading_steps[long_sides],
                               atol=np.radians(3.0))
    xy = p.xy_at(p.edge_start_s)
    np.testing.assert_allclose(xy, net.node_xy[net.edge_from[route]], atol=1e-6)
