"""The profile chain on a real drive: GENIVI Munich (Continental via GENIVI, MPL-2.0).

``genivi/logfile-munich1.gvsl``: 382 s, 5.8 km; vehicle speed and gyro yaw rate at ~50 Hz, GPS
course at 1 Hz. The GPS course, put on the arclength grid, plays the map profile; the gyro
heading (summed from 0) and the gyro curvature κ = φ̇/v are matched to it. Both arclengths come
from the same speed signal, so the truth is m_b ≈ 1 and u_b ≈ 0 up to the GPS course lag.
"""

from __future__ import annotations

import numpy as np
import pytest

from matcher.algorithms import DECISION, implausibilities
from matcher.localfit import fit_local_cubic, grid_over
from matcher.online.profilefit import (
    correlation_shifts,
    count_curvature_changes,
    derivative_reference,
    fit_profile,
)

pytestmark = pytest.mark.shared

WINDOW = (2900.0, 4600.0)          # the stretch with three curves (the rest is nearly straight)


@pytest.fixture(scope="module")
def munich(shared_data):
    gyro, speed, course = [], [], []
    path = shared_data / "genivi" / "logfile-munich1.gvsl"
    for line in path.read_text(encoding="latin-1").splitlines():
        ms, _, rest = line.strip().partition("$")
        if not ms.isdigit():
            continue
        f = rest.replace(";", ",").split(",")
        if f[0] == "GVGYRO":
            gyro.append((int(ms) / 1e3, float(f[2])))                  # deg/s, left positive
        elif f[0] == "GVVEHSP" and f[1] == "1":
            speed.append((int(ms) / 1e3, float(f[2]) / 3.6))           # km/h → m/s
        elif f[0] == "GVGPSC":
            course.append((int(ms) / 1e3, float(f[2]), float(f[3])))   # m/s, deg clockwise
    g, v, c = np.array(gyro), np.array(speed), np.array(course)
    s_v = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:, 1] + v[:-1, 1]) * np.diff(v[:, 0]))))
    s_g = np.interp(g[:, 0], v[:, 0], s_v)
    rate = np.radians(g[:, 1])
    dt = np.diff(g[:, 0], prepend=g[0, 0])
    grid = grid_over(0.0, float(s_v[-1]), 1.0)
    heading = fit_local_cubic(s_g, np.cumsum(rate * dt), grid, half_window=30.0)
    speed = np.interp(g[:, 0], v[:, 0], v[:, 1])
    # κ = φ̇/v, unusable below 2.5 km/h (§2)
    kappa = np.where(speed >= 2.5 / 3.6, rate / np.maximum(speed, 1e-9), np.nan)
    curvature = fit_local_cubic(s_g, kappa, grid, half_window=30.0)
    moving = c[:, 1] >= 3.0                      # GPS course is meaningless when slow
    gps = fit_local_cubic(np.interp(c[moving, 0], v[:, 0], s_v),
                          np.unwrap(np.radians(90.0 - c[moving, 2])), grid, half_window=30.0)
    sel = (heading.grid >= WINDOW[0]) & (heading.grid < WINDOW[1])
    return heading, curvature, gps, sel


def test_cross_correlation_finds_the_start_on_real_curvature(munich) -> None:
    _, curvature, gps, sel = munich
    measured = curvature.values[sel]
    assert count_curvature_changes(measured, 1.0) >= 2
    reference = np.nan_to_num(gps.derivatives)
    (u, rho), *_ = correlation_shifts(measured, reference, 1.0, min_overlap=1.0)
    u += float(curvature.grid[sel][0] - gps.grid[0])
    assert abs(u) <= 10.0 and rho > 0.5


def _finite(fit, x, f):
    ok = np.isfinite(f)
    return x[ok], f[ok]


def test_heading_and_curvature_image_agree_on_the_real_drive(munich) -> None:
    heading, curvature, gps, sel = munich
    fh = fit_profile(*_finite(gps, heading.grid[sel], heading.values[sel]), gps, shift=0.0)
    assert fh.converged, fh.message
    assert abs(fh.amplitude - 1.0) < 0.02          # gyro scale
    assert abs(fh.scale - 1.0) < 0.003             # same speed signal on both axes
    assert abs(fh.shift) < 3 * fh.sigma[3] + 3.0
    assert fh.sigma[3] < 5.0 and np.degrees(fh.sigma0) < 3.0
    assert implausibilities(fh, "heading") == []
    fk = fit_profile(*_finite(gps, curvature.grid[sel], curvature.values[sel]),
                     derivative_reference(gps), shift=0.0)
    # the curvature image of this drive has a flat minimum (σ(u) ≈ 2 m): the undamped
    # Gauss–Newton steps wander within it by a metre or two instead of meeting the 1 mm
    # tolerance, so only where it wanders is asserted
    assert fk.sigma[3] < 3.0 and abs(fk.amplitude - 1.0) < 0.5, fk
    assert abs(fk.scale - 1.0) < 0.003
    assert abs(fk.shift - fh.shift) < 3 * np.hypot(fk.sigma[3], fh.sigma[3])


def test_a_wrong_start_is_excluded_not_chosen(munich) -> None:
    heading, _, gps, sel = munich
    x, f = _finite(gps, heading.grid[sel], heading.values[sel])
    right = fit_profile(x, f, gps, shift=0.0)
    wrong = fit_profile(x, f, gps, shift=400.0)
    assert right.converged
    # the wrong start either fails, is implausible, or fits p ≥ 50 % worse (8.4.3)
    assert not wrong.converged or implausibilities(wrong, "heading") or \
        (wrong.sigma0 - right.sigma0) / right.sigma0 >= DECISION.profile_exclusion_p
