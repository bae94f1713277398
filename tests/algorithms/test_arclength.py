"""Profile preparation (diss. 5.1, 5.2): per-epoch observations and the arclength grid."""

from __future__ import annotations

import numpy as np
import pytest

from matcher.algorithms import (
    arclength_from_increments,
    arclength_from_positions,
    curvature_from_gyro,
    curvature_from_odometry,
    dead_reckoning,
    heading_by_summation,
    heading_from_positions,
    profile_on_grid,
)


def circle_drive(radius=60.0, dt=0.02, duration=60.0):
    """A car accelerating from rest on a left circle: time series of speed, yaw rate, pose."""
    t = np.arange(0.0, duration, dt)
    v = np.minimum(t, 10.0) * 1.2                     # 0 → 12 m/s over 10 s
    s = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)))
    heading = s / radius
    x = radius * np.sin(heading)
    y = radius * (1 - np.cos(heading))
    return t, v, v / radius, s, heading, x, y


def test_gyro_curvature_on_arclength_grid_and_slow_samples_dropped() -> None:
    t, v, rate, s, *_ = circle_drive()
    rng = np.random.default_rng(0)
    kappa = curvature_from_gyro(rate + rng.normal(0, 0.002, t.size), v)
    assert np.isnan(kappa[v < 2.5 / 3.6]).all() and np.isfinite(kappa[v >= 1.0]).all()
    prof = profile_on_grid(s, kappa, step=1.0)
    assert prof.grid[0] == 0.0 and np.allclose(np.diff(prof.grid), 1.0)
    inner = prof.valid & (prof.grid > 35)
    np.testing.assert_allclose(prof.values[inner], 1 / 60.0, atol=3e-4)


def test_odometry_curvature_and_summed_heading() -> None:
    ds = np.array([1.0, 1.0, 0.0, 0.5, 2.0])
    dphi = np.array([0.01, 0.02, 0.0, 0.005, -0.04])
    k = curvature_from_odometry(dphi, ds)
    np.testing.assert_allclose(k, [0.01, 0.02, np.nan, 0.01, -0.02])
    np.testing.assert_allclose(heading_by_summation(dphi, 1.0), [1.01, 1.03, 1.03, 1.035, 0.995])
    np.testing.assert_allclose(arclength_from_increments(ds), [1, 2, 2, 2.5, 4.5])


def test_heading_from_positions_by_distance_handles_acceleration_and_standstill() -> None:
    # 1 Hz DGPS while accelerating: a fixed sample count would be asymmetric in distance
    t, _, _, _, heading, x, y = circle_drive(dt=1.0)
    est = heading_from_positions(x, y, half_base=8.0)
    ok = np.isfinite(est)
    assert ok.sum() > 0.8 * t.size and np.isnan(est[0]) and np.isnan(est[-1])
    # a symmetric chord is parallel to the tangent at its midpoint; the error stays small
    err = np.abs(est - heading)
    assert np.nanmax(err) < np.deg2rad(1.5)
    # standstill: repeated positions give a fixed-count chord of zero length (heading garbage),
    # the distance-chosen base still reaches moving epochs on both sides
    stop = 30
    xs = np.concatenate((x[:stop], np.repeat(x[stop], 10), x[stop + 1:]))
    ys = np.concatenate((y[:stop], np.repeat(y[stop], 10), y[stop + 1:]))
    hs = np.concatenate((heading[:stop], np.repeat(heading[stop], 10), heading[stop + 1:]))
    est_stop = heading_from_positions(xs, ys, half_base=8.0)
    assert np.nanmax(np.abs(est_stop - hs)) < np.deg2rad(1.5)
    naive = np.arctan2(ys[2:] - ys[:-2], xs[2:] - xs[:-2])
    assert np.abs(naive[stop + 2] - hs[stop + 3]) > 1.0      # atan2(0, 0) during the stop
    # heading from positions is unwrapped past 2π on the circle
    assert np.nanmax(est) > 2 * np.pi


def test_heading_profile_derivative_gives_curvature() -> None:
    *_, s, heading, x, y = circle_drive(dt=0.1)
    prof = profile_on_grid(s, heading, step=1.0)
    inner = prof.valid & (prof.grid > 40) & (prof.grid < s[-1] - 40)
    np.testing.assert_allclose(prof.derivatives[inner], 1 / 60.0, rtol=1e-6)
    assert arclength_from_positions(x, y)[-1] == pytest.approx(s[-1], rel=1e-4)


def test_dead_reckoning_with_chord_headings_follows_the_circle() -> None:
    # 20 m steps on R = 60 m: a polygon with tangent headings would drift, chord headings do not
    radius, step = 60.0, 20.0
    n = 30
    heading = np.arange(1, n + 1) * step / radius
    xy = dead_reckoning(np.full(n, step), heading, heading0=0.0)
    r = np.hypot(xy[:, 0], xy[:, 1] - radius)
    chord_radius = radius * np.cos(step / radius / 2)     # chords lie inside the arc
    assert np.all(np.abs(r - radius) <= radius - chord_radius + 1e-9)
