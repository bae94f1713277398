"""Metric values on hand-made truth/estimate pairs (matcher.evaluation.metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from matcher.evaluation.metrics import (
    correct_road_rate,
    exclusion_distances,
    route_accuracy,
    summarize,
    track_errors,
)
from matcher.roadmap.projection import LocalProjection

LAT0, LON0 = 48.78, 9.18  # Stuttgart


def _truth_east(n: int = 101, speed: float = 10.0):
    """Truth driving due east at ``speed`` m/s, 10 Hz, as lat/lon."""
    frame = LocalProjection(LON0, LAT0)
    t = np.arange(n) * 100_000_000  # 0.1 s
    x = speed * t / 1e9
    lon, lat = frame.to_lonlat(x, np.zeros(n))
    return frame, t, lat, lon, np.full(n, 90.0), x


def test_local_frame_round_trip_is_exact_to_a_millimetre() -> None:
    frame = LocalProjection(LON0, LAT0)
    lon, lat = frame.to_lonlat([0.0, 1000.0, -2500.0], [0.0, 500.0, 3000.0])
    x, y = frame.to_xy(lon, lat)
    np.testing.assert_allclose(x, [0.0, 1000.0, -2500.0], atol=1e-3)
    np.testing.assert_allclose(y, [0.0, 500.0, 3000.0], atol=1e-3)


def test_estimate_ahead_and_left_of_truth_gives_positive_along_and_cross() -> None:
    frame, t, lat, lon, heading, _x = _truth_east()
    # estimates at t = 5 s: truth at x = 50; estimate 2 m ahead (east) and 1.5 m left (north)
    est_t = np.array([5_000_000_000])
    elon, elat = frame.to_lonlat([52.0], [1.5])
    err = track_errors(t, lat, lon, heading, est_t, elat, elon)
    assert err.along_m[0] == pytest.approx(2.0, abs=1e-3)
    assert err.cross_m[0] == pytest.approx(1.5, abs=1e-3)
    assert err.s_true_m[0] == pytest.approx(50.0, abs=1e-3)


def test_heading_north_rotates_the_axes() -> None:
    frame = LocalProjection(LON0, LAT0)
    t = np.arange(11) * 1_000_000_000
    lon, lat = frame.to_lonlat(np.zeros(11), np.arange(11) * 10.0)
    est_lon, est_lat = frame.to_lonlat([3.0], [47.0])  # 3 m east = right, 3 m behind truth at 50
    err = track_errors(t, lat, lon, np.zeros(11), [5_000_000_000], est_lat, est_lon)
    assert err.along_m[0] == pytest.approx(-3.0, abs=1e-3)
    assert err.cross_m[0] == pytest.approx(-3.0, abs=1e-3)


def test_estimates_outside_the_truth_span_are_nan_not_extrapolated() -> None:
    frame, t, lat, lon, heading, _ = _truth_east()
    elon, elat = frame.to_lonlat([0.0], [0.0])
    err = track_errors(t, lat, lon, heading, [t[-1] + 10**9], elat, elon)
    assert math.isnan(err.along_m[0]) and math.isnan(err.cross_m[0])


def test_summarize_ignores_nan_and_reports_rms_and_percentiles() -> None:
    s = summarize([3.0, -4.0, float("nan")])
    assert s.n == 2
    assert s.mean == pytest.approx(-0.5)
    assert s.rms == pytest.approx(math.sqrt(12.5))
    assert s.max_abs == 4.0
    assert math.isnan(summarize([]).rms)


def test_correct_road_rate_counts_none_as_wrong_and_can_skip_junctions() -> None:
    truth_t = np.arange(10) * 10**9
    truth_way = np.array([1] * 5 + [2] * 5)  # way change at t = 5 s
    est_t = truth_t.copy()  # epochs at the truth instants
    est_way = [1, 1, 1, 1, 1, 1, 2, 2, None, 2]  # epoch 5 late, epoch 8 missing
    assert correct_road_rate(truth_t, truth_way, est_t, est_way) == pytest.approx(0.8)
    # skipping 1.5 s around the change drops epochs 4, 5, 6 (4 and 6 were right, 5 wrong)
    assert correct_road_rate(truth_t, truth_way, est_t, est_way,
                             near_change_s=1.5) == pytest.approx(6 / 7)


def test_exclusion_distance_is_from_the_junction_to_lasting_resolution() -> None:
    s = np.arange(0, 400, 10.0)
    resolved = np.ones(s.size, bool)
    resolved[(s > 100) & (s < 190)] = False  # junction at 100, resolved from 190
    resolved[s == 230] = False               # a relapse after it: resolution starts at 240
    resolved[(s > 300)] = False              # second junction at 300, never resolved
    d = exclusion_distances(s, resolved, [100.0, 300.0])
    assert d[0] == pytest.approx(140.0)
    assert math.isnan(d[1])


def test_route_accuracy_newson_krumm_counts_added_and_removed_length() -> None:
    lengths = {"a": 100.0, "b": 50.0, "c": 150.0, "x": 30.0}
    perfect = route_accuracy(["a", "b", "c"], ["a", "b", "c"], lengths)
    assert perfect.accuracy == 1.0 and perfect.correct_fraction == 1.0
    # 'b' missed (50 m removed), 'x' added (30 m): 1 − 80/300
    r = route_accuracy(["a", "b", "c"], ["a", "x", "c"], lengths)
    assert r.accuracy == pytest.approx(1 - 80 / 300)
    assert r.correct_fraction == pytest.approx(250 / 300)
    # a loop driven twice in truth but once in the match: one copy removed
    r2 = route_accuracy(["a", "b", "a"], ["a", "b"], lengths)
    assert r2.removed_m == 100.0 and r2.added_m == 0.0
    pooled = r + perfect
    assert pooled.accuracy == pytest.approx(1 - 80 / 600)
