"""The driven path of a route polygon: corners rounded or shortened as the car drives them,
and the corner's saving measured from the car's own heading and arclength (diss. §6.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.roadmap.route_profile import (
    corner_saving_from_turn,
    driven_path,
    measured_corner_savings,
)


def _polyline(points):
    pts = np.asarray(points, float)
    return pts, np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])


def _arc_turn(radius: float, dpsi: float, leg: float, step: float = 0.25):
    """(arclength, heading) of a car on leg, an arc of ``radius`` turning ``dpsi``, leg."""
    arc = radius * abs(dpsi)
    s = np.arange(0.0, 2 * leg + arc + 1e-9, step)
    phi = np.clip((s - leg) / arc, 0.0, 1.0) * dpsi
    return s, phi


@pytest.mark.parametrize("dpsi", [math.pi / 2, -math.pi / 2, math.radians(60)])
def test_one_vertex_corner_saves_the_tangents_minus_the_arc(dpsi):
    pts, ss = _polyline([(0, 0), (100, 0), (100 + 100 * math.cos(dpsi), 100 * math.sin(dpsi))])
    path = driven_path(pts, ss, 10.0)
    t = 10.0 * math.tan(abs(dpsi) / 2)
    saving = 2 * t - 10.0 * abs(dpsi)
    assert path.corner_saving == pytest.approx([saving])
    assert path.corner_in == pytest.approx([100 - t])
    assert path.corner_out == pytest.approx([100 + t])
    assert path.driven_at(200.0) == pytest.approx(200.0 - saving)
    # heading linear over the driven arc, half-way at its middle
    mid = float(path.driven_at(100 - t)) + 5.0 * abs(dpsi)
    assert path.heading_at_driven(mid) == pytest.approx(dpsi / 2)


def test_a_chord_polygon_of_a_wide_curve_is_driven_as_it_is():
    th = np.radians(np.arange(0, 91, 2.0))
    pts, ss = _polyline(np.vstack([[-50, 0], np.column_stack([50 * np.sin(th),
                                                              50 - 50 * np.cos(th)]), [50, 150]]))
    path = driven_path(pts, ss, 10.0)
    assert path.driven_at(ss[-1]) == pytest.approx(ss[-1], abs=0.01)


def test_two_close_vertices_are_rounded_as_one_corner():
    h = 3 / math.sqrt(2)
    pts, ss = _polyline([(0, 0), (100, 0), (100 + h, h), (100 + h, 100)])
    path = driven_path(pts, ss, 10.0)
    assert path.corner_deflection == pytest.approx([math.pi / 2])
    # onto the sides' intersection (100 + h, 0): the polygon is 2h − 3 shorter than through it
    assert path.corner_excess == pytest.approx([2 * h - 3])
    assert path.corner_saving == pytest.approx([10 * (2 - math.pi / 2) - (2 * h - 3)])


def test_a_measured_saving_replaces_the_radius_model_either_sign():
    pts, ss = _polyline([(0, 0), (100, 0), (100, 100)])
    for measured in (2.5, -3.0):
        path = driven_path(pts, ss, 10.0, savings=lambda first, last, m=measured: m)
        assert path.driven_at(200.0) == pytest.approx(200.0 - measured)


@pytest.mark.parametrize("radius", [4.0, 9.0, 15.0])
@pytest.mark.parametrize("dpsi", [math.pi / 2, -math.pi / 2, math.radians(70)])
def test_the_saving_of_a_measured_arc(radius, dpsi):
    s, phi = _arc_turn(radius, dpsi, 30.0)
    got = corner_saving_from_turn(s, phi + 0.3, 0.3, 0.3 + dpsi)
    assert got == pytest.approx(radius * (2 * math.tan(abs(dpsi) / 2) - abs(dpsi)), abs=0.01)
    # a gyro reading 3 % high and off by a constant is the fit's a and b, not the corner's
    got = corner_saving_from_turn(s, 1.03 * phi - 0.2, 0.0, dpsi)
    assert got == pytest.approx(radius * (2 * math.tan(abs(dpsi) / 2) - abs(dpsi)), abs=0.01)


def test_a_wide_swing_saves_negative_and_a_wrong_turn_is_no_measurement():
    # the car overshoots by 20° and comes back: it drives further than the polygon
    s = np.arange(0.0, 80.0, 0.25)
    phi = np.interp(s, [0, 35, 45, 52, 60, 80], [0, 0, math.pi / 2 + 0.35, math.pi / 2 + 0.35,
                                                 math.pi / 2, math.pi / 2])
    assert corner_saving_from_turn(s, phi, 0.0, math.pi / 2) < 0.0
    assert corner_saving_from_turn(s, phi, 0.0, -math.pi / 2) is None


def test_measured_corner_savings_from_the_car_behind_and_the_habit():
    # a right-angle right turn; the car is 120 m past it
    pts, ss = _polyline([(0, 0), (200, 0), (200, -300)])
    path = driven_path(pts, ss, 0.0)
    r = 8.0
    saving = r * (2 - math.pi / 2)
    # the car's heading over the whole route: arcs of 8 m at both corners
    meas_s, meas_phi = _arc_turn(r, -math.pi / 2, 200 - r, 0.5)
    keep = meas_s <= 200 - r + r * math.pi / 2 + 120 - r  # up to 120 m past the vertex
    meas_s, meas_phi = meas_s[keep], meas_phi[keep]
    now = float(meas_s[-1])
    s_now = 200.0 + (now - (200 - r + r * math.pi / 2)) + r  # the car's true route arclength
    out, pending = measured_corner_savings(path, s_now, meas_s, meas_phi, now, 50.0,
                                           math.radians(30), 10.0)
    assert out[(200.0, 200.0)] == pytest.approx(saving, abs=0.05)
    assert not pending
    # a second right turn ahead is not driven yet: it gets the first one's saving (same
    # sense), and is measurable once the car is 50 m past its arc
    pts2, ss2 = _polyline([(0, 0), (200, 0), (200, -300), (-100, -300)])
    out2, pending2 = measured_corner_savings(driven_path(pts2, ss2, 0.0), s_now, meas_s,
                                             meas_phi, now, 50.0, math.radians(30), 10.0)
    assert out2[(200.0, 200.0)] == pytest.approx(saving, abs=0.05)
    assert out2[(500.0, 500.0)] == pytest.approx(saving, abs=0.05)
    assert pending2 == [pytest.approx(550.0)]
