"""Table 8-1 with true errors: one drive, one sensor configuration, one method, matched against
the true route as a whole (dissertation ch. 6, 8.4.1–8.4.2).

Czommer's Table 8-1 matches a whole 2.2 km drive against its known route and reports only the
estimated accuracy: σ0 (coordinate methods) or σ of the arclength shift u (profile methods).
Here the same fit is done with the library of :mod:`matcher.algorithms`, and the *true* error is
measured against the simulator's ground truth: the estimated map arclength of every measured
sample minus the true one (along-track), and the distance of the estimated position from the
true one across the true direction (cross-track).

Sensor configurations (columns of Table 8-1), built from the decoded streams of a drive:

- ``odometer``: arclength and heading change from the differential odometer (wheels only);
- ``gyro-wheel``: arclength from the wheels, heading from the integrated yaw rate;
- ``dgps``: arclength, heading and positions from DGPS fixes only (quality ≥ 2);
- ``wheel-dgps`` / ``wheel-gps``: arclength from the wheels, heading and positions from the
  (D)GPS fixes that pass the 0.5 m increment gate against the odometer (diss. 8.2.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from matcher.algorithms import (
    ProfileFitResult,
    correlate_profiles,
    count_curvature_changes,
    dead_reckoning,
    fit_profile,
    heading_from_positions,
    implausibilities,
    match_coordinates,
    profile_on_grid,
    resample_polyline,
)
from matcher.evaluation.drives import DriveData

__all__ = ["CONFIGS", "METHODS", "BatchResult", "Measured", "calibrate_odometer", "match_drive",
           "measured_for"]

CONFIGS = ("odometer", "gyro-wheel", "dgps", "wheel-dgps", "wheel-gps")
METHODS = ("translation", "similarity", "affine", "heading", "curvature")
PROFILE_METHODS = ("heading", "curvature")
#: diss. 8.2.3: reject a fix whose increment differs from the odometer's by more than this.
GATE_M = 0.5
COORDINATE_STEP_M = 5.0  # §6.2: equal line elements of 5 m
XCORR_WINDOW_M = 500.0
STANDSTILL_MPS = 0.3

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Measured:
    """One configuration's measurements as functions of measured arclength ``s``: time ``t``,
    heading (rad, arbitrary origin for relative sensors) and positions (measured frame)."""

    config: str
    t: Array
    s: Array
    heading: Array
    xy: Array  # (n, 2)


def _wheel_series(d: DriveData) -> tuple[Array, Array, Array]:
    t = d.odo_t_s
    s = np.cumsum(d.odo_ds)
    return t, s, np.cumsum(d.odo_dphi)


def _gated_fixes(d: DriveData, corrected: bool) -> tuple[NDArray[np.bool_], float]:
    """Fix selection and the wheel scale: quality (≥ 2 DGPS, ≥ 1 GPS), then the 0.5 m gate (8.2.3).

    The increment between consecutive fixes must agree with the odometer distance over the same
    interval within 0.5 m. The wheel scale is first calibrated from the fix increments (median
    ratio over moving intervals, as the dissertation calibrates it from the accepted GPS
    increments, 8.2.3), else a tyre-scale error of a few per cent would reject every fix.
    Returns (accepted mask, wheel scale).
    """
    q_ok = d.fix_quality >= (2 if corrected else 1)
    if d.odo_t_s.size < 2 or d.fix_t_s.size < 2:
        return q_ok, 1.0
    t, s, _ = _wheel_series(d)
    s_fix = np.interp(d.fix_t_s, t, s)
    inc = np.hypot(np.diff(d.fix_x), np.diff(d.fix_y))
    wheel = np.diff(s_fix)
    pair_ok = q_ok[1:] & q_ok[:-1]
    moving = pair_ok & (wheel > 2.0)
    scale = float(np.median(inc[moving] / wheel[moving])) if moving.sum() >= 5 else 1.0
    agree = np.abs(inc - scale * wheel) <= GATE_M
    ok = q_ok.copy()
    ok[1:] &= agree & pair_ok
    return ok, scale


def measured_for(d: DriveData, config: str, curvature_offset: float = 0.0,
                 calibrate_gyro: bool = True) -> Measured | None:
    """The measured series of ``config`` (None when the drive lacks the sensors for it).

    ``curvature_offset`` [1/m] is subtracted from the differential odometer's curvature: the
    left/right wheel scale difference (1 % in the dissertation's car, L2189) is such an offset,
    ε/a, and is calibrated by a first curvature-image fit (:func:`calibrate_odometer`).
    ``calibrate_gyro``: subtract the gyro's mean standstill reading (ZUPT bias calibration);
    off for chapter 7's uncalibrated sweeps. At standstill the heading is held either way.
    """
    if config in ("odometer", "gyro-wheel"):
        if d.odo_t_s.size < 10:
            return None
        t, s, _ = _wheel_series(d)
        if config == "odometer":
            phi = np.cumsum(d.odo_dphi - curvature_offset * d.odo_ds)
        else:
            if d.yaw_t_s.size < 10:
                return None
            dt = np.diff(d.yaw_t_s, prepend=d.yaw_t_s[0])
            # ZUPT from the wheels (8.2.3): at standstill the gyro integrates only its bias
            speed = np.interp(d.yaw_t_s, t, np.gradient(s, t)) if t.size > 2 else 1.0
            still = np.abs(speed) <= STANDSTILL_MPS
            # the bias is the easiest gyro error to calibrate: its mean reading at standstill
            bias = float(np.mean(d.yaw_rate[still])) if calibrate_gyro and still.sum() >= 25 \
                else 0.0
            rate = np.where(still, 0.0, d.yaw_rate - bias)
            phi_g = np.cumsum(rate * dt)
            phi = np.interp(t, d.yaw_t_s, phi_g)
        xy = dead_reckoning(d.odo_ds, phi)[1:]
        return Measured(config, t, s, phi, xy)
    if config in ("dgps", "wheel-dgps", "wheel-gps"):
        corrected = config != "wheel-gps"
        scale = 1.0
        if config == "dgps":
            sel = d.fix_quality >= 2
        else:
            if d.odo_t_s.size < 10:
                return None
            sel, scale = _gated_fixes(d, corrected)
        if sel.sum() < 10:
            return None
        t = d.fix_t_s[sel]
        xy = np.column_stack([d.fix_x[sel], d.fix_y[sel]])
        if config == "dgps":
            s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
        else:
            wt, ws, _ = _wheel_series(d)
            s = scale * np.interp(t, wt, ws)
        moving = np.concatenate([[True], np.diff(s) > 0.05])  # standstill: one fix (ZUPT)
        t, s, xy = t[moving], s[moving], xy[moving]
        heading = heading_from_positions(xy[:, 0], xy[:, 1], half_base=10.0, s=s)
        return Measured(config, t, s, heading, xy)
    raise ValueError(f"unknown configuration {config!r}; choose from {CONFIGS}")


@dataclass(frozen=True)
class BatchResult:
    """Outcome of one (drive, config, method) fit with its true errors (metres)."""

    drive: str
    config: str
    method: str
    success: bool
    sigma_est_m: float  # σ(u) for profiles, σ0 for coordinate methods (Table 8-1's figure)
    shift_error_m: float  # true along-track error at the end of the drive
    along_rms_m: float
    cross_rms_m: float
    length_m: float
    curves: int
    message: str = ""
    plausible: bool = True  # §8.4.3 parameter checks (matcher.algorithms.implausibilities)
    # arrays for the figures (measured samples on the map after the fit)
    s_map: Array | None = None
    s_true: Array | None = None
    fitted: dict | None = None

    def as_dict(self) -> dict[str, object]:
        return {"drive": self.drive, "config": self.config, "method": self.method,
                "success": self.success, "sigma_est_m": self.sigma_est_m,
                "shift_error_m": self.shift_error_m, "along_rms_m": self.along_rms_m,
                "cross_rms_m": self.cross_rms_m, "length_m": self.length_m,
                "curves": self.curves, "message": self.message, "plausible": self.plausible}


def _rms(v: Array) -> float:
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")


def _cross_errors(d: DriveData, t: Array, ex: Array, ey: Array) -> Array:
    tx, ty = d.true_xy_at(t)
    h = d.true_heading_at(t)
    return -(ex - tx) * np.sin(h) + (ey - ty) * np.cos(h)


def _fail(d: DriveData, config: str, method: str, msg: str, length: float = math.nan,
          curves: int = 0) -> BatchResult:
    nan = float("nan")
    return BatchResult(d.name, config, method, False, nan, nan, nan, nan, length, curves, msg)


def calibrate_odometer(d: DriveData) -> float:
    """Curvature offset of the differential odometer [1/m] from a curvature-image fit of the
    whole drive (the offset b absorbs the left/right scale difference, §6.1); 0 if it fails.

    Czommer calibrated the wheel sensors the same way, by matching (L2189), before Table 8-1.
    """
    meas = measured_for(d, "odometer")
    if meas is None:
        return 0.0
    r = _match_profile(d, meas, "curvature")
    return float(r.fitted["offset"]) if r.success and r.fitted else 0.0


def match_drive(d: DriveData, config: str, method: str, meas: Measured | None = None,
                s_range: tuple[float, float] | None = None) -> BatchResult:
    """Match ``config``'s measurements (optionally only measured arclength within ``s_range``)
    against the true route with ``method``; see module doc."""
    meas = meas if meas is not None else measured_for(d, config)
    if meas is None:
        return _fail(d, config, method, "drive lacks the sensors of this configuration")
    if s_range is not None:
        keep = (meas.s >= s_range[0]) & (meas.s <= s_range[1])
        meas = Measured(meas.config, meas.t[keep], meas.s[keep], meas.heading[keep],
                        meas.xy[keep])
    if meas.s.size < 10 or meas.s[-1] - meas.s[0] < 40:
        return _fail(d, config, method, "measured stretch too short")
    if method in PROFILE_METHODS:
        return _match_profile(d, meas, method)
    return _match_coordinates(d, meas, method)


def _match_profile(d: DriveData, meas: Measured, method: str,
                   start_shift: float | None = None) -> BatchResult:
    """Profile fit of ``meas`` to ``d.route``; start values from the cross-correlation, or
    ``start_shift`` when the position is already known (online, before a junction, 6.3)."""
    route = d.route
    heading_fit = profile_on_grid(meas.s, meas.heading, step=route.step_m)
    grid = heading_fit.grid
    kappa = heading_fit.derivatives
    length = float(meas.s[-1] - meas.s[0])
    curves = count_curvature_changes(np.nan_to_num(kappa), route.step_m)
    # start value from the first ≤ 500 m: over a long drive an arclength scale error of a few
    # per cent smears the correlation maximum (the fit then estimates the scale, 6.1)
    # mean-free: the curvature offset b (gyro bias, wheel scale difference) is estimated later
    peaks, messages = [], []
    # windows of ≤ 500 m every 250 m and the whole drive: a scale error of a few per cent
    # smears a long window's maximum, a short window may hold no curve
    n_win = int(XCORR_WINDOW_M / route.step_m)
    windows = [slice(k, min(kappa.size, k + n_win))
               for k in range(0, max(kappa.size - n_win // 2, 1), n_win // 2)]
    windows.append(slice(0, kappa.size))
    for window in () if start_shift is not None else windows:
        corr = correlate_profiles(kappa[window], route.curvature, route.step_m,
                                  float(grid[window.start]), float(route.s[0]), mean_free=True)
        peaks += corr.peaks[:2]
        messages.append(corr.message)
    peaks.sort(key=lambda p: -p.score)
    starts: list[float] = []
    for p in peaks:  # distinct candidates, best first
        if all(abs(p.arclength_shift - u) > 5.0 for u in starts):
            starts.append(p.arclength_shift)
    starts = starts[:6] if start_shift is None else [start_shift]
    if not starts:
        return _fail(d, meas.config, method, f"no start value: {messages[-1]}", length, curves)
    if method == "heading":
        values, mv, md = heading_fit.values, route.heading_at, route.curvature_at
    else:
        values, mv, md = kappa, route.curvature_at, route.curvature_derivative_at
    best = None
    refits = 0
    for start in starts:  # every strong maximum, keep the most accurate fit (6.1.4)
        fit = fit_profile(grid, values, mv, md, initial_shift=start, image=method)
        if not fit.success and "no descent" in fit.message:
            fit = _refit_from(fit, grid, values, route, method)
            refits += 1
        if fit.success and (best is None or fit.sigma_shift < best.sigma_shift):
            best = fit
    if best is None:
        return _fail(d, meas.config, method, "fit did not converge", length, curves)
    s_map = np.asarray(best.map_arclength(meas.s), float)
    s_true = d.true_s_at(meas.t)
    along = s_map - s_true
    ex = route.xy_at(s_map)
    cross = _cross_errors(d, meas.t, ex[:, 0], ex[:, 1])
    a, b = best.value_scale, best.value_offset
    fitted = {"s_map": route.s, "map": route.heading if method == "heading" else route.curvature,
              "s_map_of_measured": np.asarray(best.map_arclength(grid), float),
              "measured_fitted": (values - b) / a if a else values,
              "image": method, "offset": b, "scale": a}
    reasons = implausibilities(best) if isinstance(best, ProfileFitResult) else []
    return BatchResult(d.name, meas.config, method, True, best.sigma_shift,
                       float(along[np.isfinite(along)][-1]) if np.isfinite(along).any()
                       else float("nan"), _rms(along), _rms(cross), length, curves,
                       "; ".join([best.message, *reasons]), not reasons, s_map, s_true, fitted)


@dataclass(frozen=True)
class _GaussNewtonFit:
    """The online matcher's fit result in the shape :func:`_match_profile` reads."""

    estimate: NDArray[np.float64]
    sigma_shift: float
    success: bool
    message: str

    @property
    def value_scale(self) -> float:
        return float(self.estimate[0])

    @property
    def value_offset(self) -> float:
        return float(self.estimate[1])

    def map_arclength(self, x):
        return self.estimate[2] * np.asarray(x, float) - self.estimate[3]


def _refit_from(failed, grid, values, route, method: str):
    """Fall back to the online matcher's plain Gauss–Newton (:mod:`matcher.online.profilefit`).

    Adapter: :func:`matcher.algorithms.fit_profile` reports "no descent along the
    Gauss–Newton step" also when it already sits at the minimum: on error-free simulated drives
    the plain Gauss–Newton converges from the same start to parameters within millimetres of
    where the library stopped. The fallback result says so in its message.
    """
    from matcher.localfit import fit_local_cubic
    from matcher.online.profilefit import fit_profile as gauss_newton

    if method == "heading":
        reference = route.fit
    else:  # curvature image: a local cubic of the map curvature (value and derivative)
        reference = fit_local_cubic(route.s, route.curvature, route.s, half_window=5.0)
    start = failed.estimate
    fit = gauss_newton(grid, values, reference, shift=float(start[3]) if np.isfinite(start[3])
                       else 0.0)
    if not fit.converged:
        return failed
    return _GaussNewtonFit(fit.estimate, float(fit.sigma[3]), True,
                           "library fit stopped (no descent); matcher.online Gauss–Newton "
                           f"converged in {fit.iterations} iterations")


def _match_coordinates(d: DriveData, meas: Measured, method: str) -> BatchResult:
    route = d.route
    step = COORDINATE_STEP_M
    m_pts = resample_polyline(meas.xy, step)
    r_pts = resample_polyline(route.vertices_xy, step)
    length = float(meas.s[-1] - meas.s[0])
    if m_pts.shape[0] < 4 or r_pts.shape[0] < m_pts.shape[0]:
        return _fail(d, meas.config, method, "track longer than the route", length)
    res = match_coordinates(m_pts, r_pts, method, step)  # type: ignore[arg-type]
    if not res.success:
        return _fail(d, meas.config, method, res.message, length)
    # measured point j (measured-track arclength j·step) ↔ route arclength (offset + j)·step
    own_s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(meas.xy, axis=0).T))])
    j = np.arange(m_pts.shape[0])
    t_j = np.interp(j * step, own_s, meas.t)
    s_map = (res.offset + j) * step
    s_true = d.true_s_at(t_j)
    along = s_map - s_true
    est = res.transform(m_pts)
    cross = _cross_errors(d, t_j, est[:, 0], est[:, 1])
    reasons = implausibilities(res)
    return BatchResult(d.name, meas.config, method, True, res.sigma0,
                       float(along[np.isfinite(along)][-1]) if np.isfinite(along).any()
                       else float("nan"), _rms(along), _rms(cross), length, -1,
                       "; ".join([res.message, *reasons]), not reasons, s_map, s_true, None)
