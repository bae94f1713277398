"""Profile preparation (§3, 5.2): headings from positions picked by distance, and the heading
profile on the arclength grid whose derivative is the curvature."""

from __future__ import annotations

import numpy as np

from matcher.evaluation.batch import heading_from_positions
from matcher.localfit import fit_local_cubic, grid_over


def circle_drive(radius=60.0, dt=0.02, duration=60.0):
    """A car accelerating from rest on a left circle: time series of speed, yaw rate, pose."""
    t = np.arange(0.0, duration, dt)
    v = np.minimum(t, 10.0) * 1.2                     # 0 → 12 m/s over 10 s
    s = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)))
    heading = s / radius
    x = radius * np.sin(heading)
    y = radius * (1 - np.cos(heading))
    return t, v, v / radius, s, heading, x, y


def chord_arclength(x, y):
    return np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))


def test_heading_from_positions_by_distance_handles_acceleration_and_standstill() -> None:
    # 1 Hz DGPS while accelerating: a fixed sample count would be asymmetric in distance
    t, _, _, _, heading, x, y = circle_drive(dt=1.0)
    est = heading_from_positions(x, y, chord_arclength(x, y), half_base=8.0)
    ok = np.isfinite(est)
    assert ok.sum() > 0.8 * t.size and np.isnan(est[0]) and np.isnan(est[-1])
    # a symmetric chord is parallel to the tangent at its midpoint; the error stays small
    assert np.nanmax(np.abs(est - heading)) < np.deg2rad(1.5)
    # standstill: repeated positions give a fixed-count chord of zero length (heading garbage),
    # the distance-chosen base still reaches moving epochs on both sides
    stop = 30
    xs = np.concatenate((x[:stop], np.repeat(x[stop], 10), x[stop + 1:]))
    ys = np.concatenate((y[:stop], np.repeat(y[stop], 10), y[stop + 1:]))
    hs = np.concatenate((heading[:stop], np.repeat(heading[stop], 10), heading[stop + 1:]))
    est_stop = heading_from_positions(xs, ys, chord_arclength(xs, ys), half_base=8.0)
    assert np.nanmax(np.abs(est_stop - hs)) < np.deg2rad(1.5)
    naive = np.arctan2(ys[2:] - ys[:-2], xs[2:] - xs[:-2])
    assert np.abs(naive[stop + 2] - hs[stop + 3]) > 1.0      # atan2(0, 0) during the stop
    # heading from positions is unwrapped past 2π on the circle
    assert np.nanmax(est) > 2 * np.pi


def test_heading_profile_derivative_gives_curvature() -> None:
    *_, s, heading, _x, _y = circle_drive(dt=0.1)
    prof = fit_local_cubic(s, heading, grid_over(s[0], s[-1], 1.0), half_window=30.0)
    inner = prof.valid & (prof.grid > 40) & (prof.grid < s[-1] - 40)
    np.testing.assert_allclose(prof.derivatives[inner], 1 / 60.0, rtol=1e-6)
