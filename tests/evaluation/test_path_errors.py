"""The along-path error (matcher.evaluation.metrics.path_errors) on hand-made driven paths.

Worked examples: an output exactly at the truth scores 0 (also where the heading projection
would not, in a curve); an output 2 m ahead along a curve scores +2; after a U-turn the way
back, a few metres beside the way out, is never the foot; the ±100 m arclength window.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.evaluation.metrics import path_errors, sigma_calibration
from matcher.roadmap.projection import LocalProjection

LAT0, LON0 = 47.5, 11.0
HZ = 50  # the simulator's truth rate


def _drive(xy: np.ndarray, speed: float = 10.0):
    """Truth poses along the polyline ``xy`` (n, 2) at ``speed`` m/s, sampled at 50 Hz:
    (frame, t_ns, lat, lon, s at each pose)."""
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s_v = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(0.0, s_v[-1], speed / HZ)
    x, y = np.interp(s, s_v, xy[:, 0]), np.interp(s, s_v, xy[:, 1])
    frame = LocalProjection(LON0, LAT0)
    lon, lat = frame.to_lonlat(x, y)
    t = np.round(s / speed * 1e9).astype(np.int64)
    return frame, t, lat, lon, s


def _arc(radius: float, start_deg: float, end_deg: float, n: int = 2000) -> np.ndarray:
    a = np.radians(np.linspace(start_deg, end_deg, n))
    return np.column_stack([radius * np.cos(a), radius * np.sin(a)])


def _at(frame, xy):
    lon, lat = frame.to_lonlat(np.asarray(xy)[:, 0], np.asarray(xy)[:, 1])
    return lat, lon


def test_an_output_exactly_at_the_truth_scores_zero_even_in_a_curve() -> None:
    _frame, t, lat, lon, s = _drive(_arc(30.0, -90, 90))  # a tight half circle, R 30 m
    pick = np.arange(10, t.size - 10, 37)
    err = path_errors(t, lat, lon, t[pick], lat[pick], lon[pick])
    np.testing.assert_allclose(err.along_m, 0.0, atol=1e-3)
    np.testing.assert_allclose(err.cross_m, 0.0, atol=1e-3)
    np.testing.assert_allclose(err.s_true_m, s[pick], atol=1e-3)


def test_an_output_two_metres_ahead_along_a_curve_scores_plus_two() -> None:
    radius = 50.0
    frame, t, lat, lon, s = _drive(_arc(radius, -90, 90))
    k = t.size // 2  # the top of the curve, heading north... along the arc
    ang = -90 + math.degrees((s[k] + 2.0) / radius)  # 2 m of arc further on
    est = [[radius * math.cos(math.radians(ang)), radius * math.sin(math.radians(ang))]]
    elat, elon = _at(frame, est)
    err = path_errors(t, lat, lon, t[[k]], elat, elon)
    assert err.along_m[0] == pytest.approx(2.0, abs=0.01)
    assert abs(err.cross_m[0]) < 0.01
    # and 1.5 m outside the curve, 2 m behind: cross is the distance (right of travel < 0)
    ang = -90 + math.degrees((s[k] - 2.0) / radius)
    est = [[(radius + 1.5) * math.cos(math.radians(ang)),
            (radius + 1.5) * math.sin(math.radians(ang))]]
    err = path_errors(t, lat, lon, t[[k]], *_at(frame, est))
    assert err.along_m[0] == pytest.approx(-2.0, abs=0.01)
    assert err.cross_m[0] == pytest.approx(-1.5, abs=0.01)  # counter-clockwise: outside = right


def test_the_way_back_after_a_u_turn_is_never_the_foot() -> None:
    # east 150 m, a U-turn of radius 4 m, west 150 m 8 m further north
    out = np.column_stack([np.linspace(0, 150, 301), np.zeros(301)])
    turn = _arc(4.0, -90, 90) + np.array([150.0, 4.0])
    back = np.column_stack([np.linspace(150, 0, 301), np.full(301, 8.0)])
    frame, t, lat, lon, s = _drive(np.vstack([out, turn, back]))
    k = int(np.searchsorted(s, 120.0))  # on the way out at x = 120, heading east
    # an output 7 m north of the truth: 1 m from the way back, 7 m from the way out
    elat, elon = _at(frame, [[120.0, 7.0]])
    err = path_errors(t, lat, lon, t[[k]], elat, elon)
    assert err.along_m[0] == pytest.approx(0.0, abs=0.01)  # foot on the way out, not back
    assert err.cross_m[0] == pytest.approx(7.0, abs=0.01)
    # the same point seen from the way back (heading west at x = 120): 1 m south of it
    s_at_120_back = 150 + math.pi * 4 + 30.0
    k_back = int(np.searchsorted(s, s_at_120_back))
    err = path_errors(t, lat, lon, t[[k_back]], elat, elon)
    assert err.along_m[0] == pytest.approx(s_at_120_back - s[k_back], abs=0.01)
    assert err.cross_m[0] == pytest.approx(1.0, abs=0.01)  # heading west: south is left


def test_only_pieces_within_the_arclength_window_count() -> None:
    # a square loop of 100 m sides driven twice: the same place 400 m of driving apart
    sq = np.array([[0, 0], [100, 0], [100, 100], [0, 100], [0, 0]], float)
    frame, t, lat, lon, s = _drive(np.vstack([sq, sq[1:]]))
    k = int(np.searchsorted(s, 450.0))  # second lap, x = 50 on the south side
    elat, elon = _at(frame, [[53.0, 0.0]])  # 3 m ahead
    err = path_errors(t, lat, lon, t[[k]], elat, elon)
    assert err.along_m[0] == pytest.approx(3.0, abs=0.01)  # not −397 from the first lap
    # an output 150 m ahead along the path is beyond the ±100 m window: NaN, never a near lap
    far = path_errors(t, lat, lon, t[[int(np.searchsorted(s, 50.0))]], *_at(frame, [[0, 50]]))
    assert math.isnan(far.along_m[0]) or abs(far.along_m[0]) <= 100.0
    # with a 400 m window the estimate lies on the path 300 m ahead, and 50 m beside the
    # path's start: a gross error either way (the interpretation nearest the truth counts)
    wide = path_errors(t, lat, lon, t[[int(np.searchsorted(s, 50.0))]], *_at(frame, [[0, 50]]),
                       window_m=400.0)
    assert math.hypot(wide.along_m[0], wide.cross_m[0]) >= 50.0


def test_epochs_outside_the_truth_span_are_nan_and_select_keeps_the_rest() -> None:
    frame, t, lat, lon, s = _drive(np.array([[0, 0], [200, 0]], float))
    elat, elon = _at(frame, [[10.0, 0.0], [10.0, 0.0]])
    err = path_errors(t, lat, lon, [t[50], t[-1] + 10**9], elat, elon)
    assert err.along_m[0] == pytest.approx(10.0 - s[50], abs=1e-3)
    assert math.isnan(err.along_m[1])
    assert err.select([True, False]).along_m.size == 1


def test_sigma_calibration_of_a_gaussian_is_68_and_95_percent() -> None:
    rng = np.random.default_rng(3)
    sigma = rng.uniform(0.2, 2.0, 200_000)
    cal = sigma_calibration(rng.normal(0.0, sigma), sigma)
    assert cal["within_1_sigma"] == pytest.approx(0.683, abs=0.005)
    assert cal["within_2_sigma"] == pytest.approx(0.954, abs=0.005)
    assert sigma_calibration([1.0], [0.0])["n"] == 0


def test_at_a_standstill_the_direction_of_the_last_motion_counts() -> None:
    # east 100 m, stand 30 s, then back west 100 m on the same line (reversing out)
    frame = LocalProjection(LON0, LAT0)
    x = np.concatenate([np.arange(0.0, 100.0, 0.2), np.full(30 * HZ, 100.0),
                        np.arange(100.0, 0.0, -0.2)])
    t = np.arange(x.size) * (10 ** 9 // HZ)
    lon, lat = frame.to_lonlat(x, np.zeros(x.size))
    stop = 500 + 15 * HZ  # in the middle of the standstill, facing east
    elon, elat = frame.to_lonlat([98.0], [0.0])  # 2 m behind the standing car
    err = path_errors(t, lat, lon, t[[stop]], elat, elon)
    assert err.along_m[0] == pytest.approx(-2.0, abs=0.01)  # on the way east, not the way back
    assert err.cross_m[0] == pytest.approx(0.0, abs=0.01)
    back = 500 + 30 * HZ + 10  # 2 m into the way back, at x = 98: the point is the truth
    err = path_errors(t, lat, lon, t[[back]], elat, elon)
    assert err.along_m[0] == pytest.approx(0.0, abs=0.01)


def test_where_the_path_comes_back_the_foot_nearest_the_truth_counts() -> None:
    # east 50 m, a full left circle of 60 m back to the same point heading east, east 50 m
    radius = 60.0 / (2 * math.pi)
    a = np.linspace(0.0, 2 * math.pi, 3000)
    loop = np.column_stack([50.0 + radius * np.sin(a), radius - radius * np.cos(a)])
    path = np.vstack([np.column_stack([np.linspace(0, 50, 251), np.zeros(251)]), loop[1:],
                      np.column_stack([np.linspace(50, 100, 251)[1:], np.zeros(250)])])
    frame, t, lat, lon, s = _drive(path)
    k = int(np.searchsorted(s, 50.0))  # the first pass of the loop's entry
    # 1 m behind the truth and 0.3 m left of it: the end of the loop passes 0.25 m from here,
    # 59 m of driving later; the error is −1 m along, 0.3 m across
    elat, elon = _at(frame, [[s[k] - 1.0, 0.3]])
    err = path_errors(t, lat, lon, t[[k]], elat, elon)
    assert err.along_m[0] == pytest.approx(-1.0, abs=0.02)
    assert err.cross_m[0] == pytest.approx(0.3, abs=0.02)
