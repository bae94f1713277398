"""Differential odometry against closed-form circles and straights (Czommer 2000 §4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vehicle.can_mapping import FORWARD, REVERSE, CanSample, ProfileDecoder, encode_frames
from vehicle.odometry import (
    DifferentialOdometer,
    PulseUnwrapper,
    dead_reckon,
    front_axle_increments,
    odometry_from_travel,
    rear_axle_increments,
    unwrap_counts,
)
from vehicle.profile import load_profile

A, B = 0.775, 2.65  # bench profile: half track, wheelbase


def front_wheel_arcs(radius: float, dphi: float) -> tuple[float, float]:
    """Closed form: front wheels of a car whose rear-axle centre runs a circle of ``radius``
    (positive = left curve) turning by ``dphi``."""
    r = abs(radius)
    inner, outer = math.hypot(r - A, B) * abs(dphi), math.hypot(r + A, B) * abs(dphi)
    return (inner, outer) if radius > 0 else (outer, inner)


@pytest.mark.parametrize("radius", [6.0, 10.0, 20.0, 60.0, -8.0, -30.0, 500.0])
def test_front_formulas_are_exact_on_circles(radius):
    dphi_true = 0.3 * math.copysign(1, radius)
    left, right = front_wheel_arcs(radius, dphi_true)
    inc = front_axle_increments([left], [right], A, B, 0.02)
    assert inc.kappa[0] == pytest.approx(1 / radius, rel=1e-9)
    assert inc.dphi[0] == pytest.approx(dphi_true, rel=1e-9)
    assert inc.ds[0] == pytest.approx(abs(radius * dphi_true), rel=1e-9)


def test_rear_formulas_are_exact_on_circles_with_rear_wheels():
    radius, dphi_true = 15.0, 0.2  # left curve: left rear wheel inside
    inc = rear_axle_increments([(radius - A) * dphi_true], [(radius + A) * dphi_true], A, 0.02)
    assert inc.dphi[0] == pytest.approx(dphi_true, rel=1e-12)
    assert inc.kappa[0] == pytest.approx(1 / radius, rel=1e-12)
    assert inc.ds[0] == pytest.approx(radius * dphi_true, rel=1e-12)


def test_front_versus_rear_difference_is_of_the_dissertations_order():
    """L690: up to 3° or 12 % in Δφ between the formulas in city curves."""
    # a 90° junction turn at R_h = 10 m
    left, right = front_wheel_arcs(10.0, math.pi / 2)
    rear = rear_axle_increments([left], [right], A, 0.02).dphi[0]
    front = front_axle_increments([left], [right], A, B, 0.02).dphi[0]
    assert front == pytest.approx(math.pi / 2, rel=1e-9)
    assert 2.0 < math.degrees(front - rear) < 4.0
    # a tight turn at R_h = 5 m: about 12 % less heading change from the rear formulas
    left, right = front_wheel_arcs(5.0, 0.5)
    rel = 1 - rear_axle_increments([left], [right], A, 0.02).dphi[0] / 0.5
    assert 0.10 < rel < 0.14


def test_straight_line_limit_is_continuous_and_finite():
    base = 0.3
    eps = np.array([0.0, 1e-15, 1e-12, 1e-9, -1e-9, 1e-6])
    inc = front_axle_increments(base + eps, np.full_like(eps, base), A, B, 0.02)
    lin = rear_axle_increments(base + eps, np.full_like(eps, base), A, 0.02)
    assert np.all(np.isfinite(inc.kappa)) and np.all(np.isfinite(inc.sigma_kappa))
    assert inc.kappa[0] == 0.0 and inc.ds[0] == pytest.approx(base, rel=1e-15)
    np.testing.assert_allclose(inc.kappa, lin.kappa, rtol=1e-5, atol=1e-20)
    np.testing.assert_allclose(inc.ds, base + eps / 2, rtol=1e-10)
    # standstill: zero increments give zero motion and infinite curvature σ
    still = front_axle_increments([0.0], [0.0], A, B, 0.02)
    assert still.ds[0] == 0.0 and still.dphi[0] == 0.0 and still.sigma_kappa[0] == math.inf


def test_reverse_runs_the_arc_backwards():
    left, right = front_wheel_arcs(12.0, 0.1)
    fwd = front_axle_increments([left], [right], A, B, 0.02)
    back = front_axle_increments([-left], [-right], A, B, 0.02)
    assert back.ds[0] == pytest.approx(-fwd.ds[0]) and back.dphi[0] == pytest.approx(-fwd.dphi[0])
    assert back.kappa[0] == pytest.approx(fwd.kappa[0])


def test_sigmas():
    sigma = 0.04  # the dissertation's 4 cm resolution (L680)
    rear = rear_axle_increments([0.3], [0.32], A, sigma)
    assert rear.sigma_ds[0] == pytest.approx(math.sqrt(2) / 2 * sigma)
    assert rear.sigma_dphi[0] == pytest.approx(math.sqrt(2) / (2 * A) * sigma)
    assert rear.sigma_kappa[0] == pytest.approx(
        2 * math.hypot(0.3, 0.32) / (A * 0.62**2) * sigma)
    # the exact formulas linearise to the rear ones on a straight
    front = front_axle_increments([0.3], [0.3], A, B, sigma)
    assert front.sigma_ds[0] == pytest.approx(rear.sigma_ds[0], rel=1e-4)
    assert front.sigma_dphi[0] == pytest.approx(rear.sigma_dphi[0], rel=1e-3)
    # σ of Δφ and Δs do not depend on speed, σ of κ does (Fig. 4-7)
    slow = front_axle_increments([0.05], [0.05], A, B, sigma)
    assert slow.sigma_dphi[0] == pytest.approx(front.sigma_dphi[0], rel=1e-3)
    assert slow.sigma_kappa[0] == pytest.approx(6 * front.sigma_kappa[0], rel=1e-2)


def test_counter_unwrapping_with_wrap_and_reverse():
    raw = [1000, 1010, 1020, 6, 20, 20, 30]  # counts edges in both directions
    direction = [FORWARD] * 5 + [FORWARD, REVERSE]
    total = unwrap_counts(raw, 1024, direction)
    assert total.tolist() == [0, 10, 20, 30, 44, 44, 34]
    unwrapper = PulseUnwrapper(1024)
    steps = [unwrapper.update({"front_left": r}, {"front_left": d})["front_left"]
             for r, d in zip(raw, direction, strict=True)]
    assert steps == [0, 10, 10, 10, 14, 0, -10]
    assert unwrapper.totals["front_left"] == 34 and unwrapper.ambiguous == 0


def test_dead_reckoning_closes_a_circle_exactly_with_chord_headings():
    radius, n = 25.0, 500
    dphi = np.full(n, 2 * math.pi / n)
    x, y, phi = dead_reckon(radius * dphi, dphi, 0.0, 0.0, 0.0)
    # the circle through the origin with heading east, centre (0, R)
    np.testing.assert_allclose(np.hypot(x, y - radius), radius, atol=1e-9)
    assert x[-1] == pytest.approx(0.0, abs=1e-9) and y[-1] == pytest.approx(0.0, abs=1e-9)
    assert phi[-1] == pytest.approx(2 * math.pi)
    x2, y2, _ = dead_reckon(radius * dphi, dphi, exact_chord=False)  # dissertation's form
    assert 0 < math.hypot(x2[-1], y2[-1]) < 1e-3


def test_odometer_from_can_frames_on_a_circle():
    """Truth → pulses → CAN (bench DBC) → decode → unwrap → front formulas → DR."""
    profile = load_profile()
    ppm = profile.geometry.pulses_per_metre
    radius, speed, n = 30.0, 8.0, 1200  # 24 s, more than one lap
    dphi_step = speed * 0.02 / radius
    left, right = front_wheel_arcs(radius, dphi_step)
    samples = [CanSample(k * 20_000_000,
                         pulse_counts={"front_left": int(k * left * ppm),
                                       "front_right": int(k * right * ppm)},
                         directions={"front_left": FORWARD, "front_right": FORWARD})
               for k in range(n)]
    decoder = ProfileDecoder(profile)
    odo = DifferentialOdometer(profile)
    steps, standing = [], []
    for frame in encode_frames(profile, samples):
        step = odo.update(decoder.decode(frame))
        if step is not None:
            steps.append(step)
            standing.append(odo.standstill)
    ds = np.array([s.ds_m for s in steps])
    dphi = np.array([s.dphi_rad for s in steps])
    x, y, phi = dead_reckon(ds, dphi)
    # quantisation (1/A = 2 cm) bounds the heading error to 1 pulse / 2a (0.013 rad) instead of
    # letting it drift: the track stays on the circle
    assert np.max(np.abs(np.hypot(x, y - radius) - radius)) < 0.15
    assert abs(phi[-1] - dphi_step * (n - 1)) < 0.0135
    assert sum(ds) == pytest.approx(speed * 0.02 * (n - 1), rel=2e-3)
    assert not any(standing) and odo.direction == FORWARD


def test_offline_odometry_is_exact_on_arcs_and_straights():
    radius, n = 12.0, 400
    dphi = 0.01
    left_step, right_step = front_wheel_arcs(radius, dphi)
    left = np.concatenate([np.arange(100) * 0.3, 29.7 + np.arange(1, n + 1) * left_step])
    right = np.concatenate([np.arange(100) * 0.3, 29.7 + np.arange(1, n + 1) * right_step])
    ds, dphi_est, kappa = odometry_from_travel(left, right, A, B, window_m=1.0)
    # away from the straight-to-arc transition the result is exact
    np.testing.assert_allclose(dphi_est[110:], dphi, rtol=1e-9)
    np.testing.assert_allclose(ds[110:], radius * dphi, rtol=1e-9)
    np.testing.assert_allclose(dphi_est[:95], 0.0, atol=1e-15)
    np.testing.assert_allclose(kappa[110:], 1 / radius, rtol=1e-9)
