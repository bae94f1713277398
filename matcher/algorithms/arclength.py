"""Profile preparation: time series → heading and curvature as functions of arclength.

Sensors sample in time, the profile matchers need functions of arclength at a constant step Δs
(dissertation 5.1, 5.2, 8.2). The steps here are small and composable:

1. per-epoch observations: curvature κ = φ̇/v from gyro and speed (dropped when slow),
   κ = Δφ/Δs from the differential odometer, heading by summing heading changes, heading from
   positions with a base chosen symmetrically *by distance* (5.2, Fig. 5-1);
2. onto the arclength grid with the shared local cubic fit (``matcher.localfit``, ±30 m window,
   centred arguments): :func:`profile_on_grid`.

Conventions: x = east, y = north [m]; heading counter-clockwise from east [rad], unwrapped; so a
left turn has positive yaw rate and positive curvature (matches the bench DBC's YAW_RATE sign).
Per-epoch functions return NaN where an observation is unusable; the grid fit ignores NaN.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from matcher.localfit import LocalCubicFit, fit_local_cubic, grid_over

__all__ = [
    "arclength_from_increments",
    "arclength_from_positions",
    "curvature_from_gyro",
    "curvature_from_odometry",
    "dead_reckoning",
    "heading_by_summation",
    "heading_from_positions",
    "profile_on_grid",
]

#: Below this speed κ = φ̇/v is unusable (dissertation 8.2.5: 2.5 km/h).
DEFAULT_MIN_SPEED = 2.5 / 3.6


def arclength_from_increments(delta_s: ArrayLike, start: float = 0.0) -> NDArray[np.float64]:
    """Arclength after each distance increment (s_i = start + Σ_{k≤i} Δs_k)."""
    return start + np.cumsum(np.asarray(delta_s, dtype=float))


def arclength_from_positions(x: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
    """Arclength along a sequence of positions (sum of chord lengths, starting at 0)."""
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    step = np.hypot(np.diff(xa), np.diff(ya))
    return np.concatenate(([0.0], np.cumsum(step)))


def curvature_from_gyro(
    yaw_rate: ArrayLike, speed: ArrayLike, min_speed: float = DEFAULT_MIN_SPEED
) -> NDArray[np.float64]:
    """κ(t) = φ̇(t)/v(t) [1/m] (5.1); NaN where |v| < min_speed, where the ratio is noise."""
    rate = np.asarray(yaw_rate, dtype=float)
    v = np.asarray(speed, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.abs(v) >= min_speed, rate / v, np.nan)


def curvature_from_odometry(
    delta_heading: ArrayLike, delta_s: ArrayLike, min_distance: float = 0.05
) -> NDArray[np.float64]:
    """κ = Δφ/Δs per interval from the differential odometer (dissertation 4.2, 5.1).

    σ_κ grows as the interval distance shrinks, so intervals shorter than ``min_distance`` [m]
    (standstill, creeping) give NaN rather than a huge, meaningless curvature.
    """
    dphi = np.asarray(delta_heading, dtype=float)
    ds = np.asarray(delta_s, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.abs(ds) >= min_distance, dphi / ds, np.nan)


def heading_by_summation(delta_heading: ArrayLike, initial: float = 0.0) -> NDArray[np.float64]:
    """Heading after each interval, φ_i = initial + Σ_{k≤i} Δφ_k (5.2).

    The initial heading may stay 0: the heading image estimates it as its offset b. Gyro rates
    become increments by multiplying with the sampling interval (φ̇·Δt) before calling this.
    """
    return initial + np.cumsum(np.asarray(delta_heading, dtype=float))


def heading_from_positions(
    x: ArrayLike, y: ArrayLike, half_base: float = 10.0, s: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Tangent heading at every position from two points about ±half_base metres away (5.2).

    The secant approximates the tangent best when its end points lie symmetric about the epoch,
    and far enough apart that position noise does not dominate; in acceleration and braking a
    fixed number of samples would be asymmetric, so the points are picked by arclength: of the
    last epochs at least ``half_base`` behind and the first at least ``half_base`` ahead (and
    their outer neighbours), the pair most nearly symmetric in distance. The
    result is unwrapped; epochs without such a pair on both sides (track ends) are NaN.
    ``s`` is the arclength of each position (default: sum of chords).
    """
    xa, ya = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    sa = arclength_from_positions(xa, ya) if s is None else np.asarray(s, dtype=float)
    n = sa.size
    out = np.full(n, np.nan)
    if n < 3:
        return out
    behind = np.searchsorted(sa, sa - half_base, side="right") - 1
    ahead = np.searchsorted(sa, sa + half_base, side="left")
    ok = (behind >= 0) & (ahead < n)
    i, b, a = np.flatnonzero(ok), behind[ok], ahead[ok]
    # of the nearest qualifying epochs and their outer neighbours, take the pair most symmetric
    # in distance (with sparse fixes the nearest pair can be a whole sample spacing lopsided)
    pairs = [(b, a), (b - 1, a), (b, a + 1), (b - 1, a + 1)]
    best_b, best_a = b.copy(), a.copy()
    best_skew = np.abs((sa[i] - sa[b]) - (sa[a] - sa[i]))
    for pb, pa in pairs[1:]:
        usable = (pb >= 0) & (pa < n)
        pb_c, pa_c = np.clip(pb, 0, n - 1), np.clip(pa, 0, n - 1)
        skew = np.abs((sa[i] - sa[pb_c]) - (sa[pa_c] - sa[i]))
        better = usable & (skew < best_skew - 1e-9)
        best_b = np.where(better, pb_c, best_b)
        best_a = np.where(better, pa_c, best_a)
        best_skew = np.where(better, skew, best_skew)
    raw = np.arctan2(ya[best_a] - ya[best_b], xa[best_a] - xa[best_b])
    out[ok] = np.unwrap(raw)
    return out


def dead_reckoning(
    delta_s: ArrayLike, heading: ArrayLike, x0: float = 0.0, y0: float = 0.0,
    heading0: float | None = None,
) -> NDArray[np.float64]:
    """Positions (n+1, 2) from distance increments and the heading after each increment (5.3).

    Uses the chord heading ½(φ_{i−1}+φ_i) of every interval, which follows a circular arc instead
    of a polygon; ``heading0`` is the heading before the first increment (default: the first
    heading, i.e. a straight first interval).
    """
    ds = np.asarray(delta_s, dtype=float)
    phi = np.asarray(heading, dtype=float)
    before = np.concatenate(([phi[0] if heading0 is None else heading0], phi[:-1]))
    chord = 0.5 * (before + phi)
    xs = x0 + np.concatenate(([0.0], np.cumsum(ds * np.cos(chord))))
    ys = y0 + np.concatenate(([0.0], np.cumsum(ds * np.sin(chord))))
    return np.column_stack((xs, ys))


def profile_on_grid(
    s: ArrayLike,
    values: ArrayLike,
    step: float = 1.0,
    half_window: float = 30.0,
    weights: ArrayLike | None = None,
    grid: ArrayLike | None = None,
) -> LocalCubicFit:
    """Per-epoch values over their arclength → local cubic polynomials at every k·step (5.1).

    Use the same step as the map profiles so cross-correlation works on raw arrays (6.1.4). For
    a heading series the returned fit's ``derivatives`` are the curvature; pass curvature series
    directly when they are measured (odometer, gyro) rather than differentiating headings (8.2.2).
    """
    sa = np.asarray(s, dtype=float)
    finite = sa[np.isfinite(sa)]
    if grid is None:
        grid = grid_over(finite.min(), finite.max(), step) if finite.size else np.empty(0)
    return fit_local_cubic(sa, values, grid, half_window=half_window, weights=weights)
