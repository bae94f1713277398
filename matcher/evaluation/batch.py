"""Table 8-1 with true errors, from the one matching core (dissertation 8.4.2; §6, §7).

Czommer's Table 8-1 matches a whole 2.2 km drive and reports only the estimated accuracy. Here
two kinds of run, both built on the one core, are scored against the simulator's ground truth:

- :func:`run_engine`: the online engine over the whole drive, exactly as ``trasse match`` runs
  a file (:func:`matcher.online.pipeline.match_records`; ``--method`` forced per row, ``--start``
  given where the configuration has no GNSS). This is the matrix of ``trasse eval``: the
  engine's estimated σ beside the true along-path and cross errors, correct road and decided
  epochs.
- :func:`match_drive`: the drive's measurements fitted to *given* routes with one method (the
  experiments that need a route chosen by the evaluation: the wrong branch after a junction,
  the parallel road, the hard cases, chapter 7's sweeps, accuracy vs length). They use the
  engine's own pieces: the 4-parameter fit and start values of :mod:`matcher.online.profilefit`,
  the coordinate methods of :mod:`matcher.algorithms.coordinates`, the plausibility numbers of
  :mod:`matcher.algorithms.decision`.

Sensor configurations (columns of Table 8-1), built from the decoded streams of a drive:

- ``odometer``: arclength and heading change from the differential odometer (wheels only);
- ``gyro-wheel``: arclength from the wheels, heading from the integrated yaw rate;
- ``dgps``: arclength, heading and positions from DGPS fixes only (quality ≥ 2);
- ``wheel-dgps`` / ``wheel-gps``: arclength from the wheels, heading and positions from the
  (D)GPS fixes that pass the GNSS gate of ``trasse match`` (:class:`matcher.online.gating.
  GnssGate`) with the dissertation's 0.5 m increment bound (8.2.3), :func:`gate_fixes`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from matcher.algorithms.coordinates import match_coordinates, resample_polyline
from matcher.algorithms.decision import implausibilities
from matcher.evaluation.drives import DriveData
from matcher.localfit import fit_local_cubic, grid_over
from matcher.online.gating import GateConfig
from matcher.online.modes import METHODS as ENGINE_METHOD_NAMES
from matcher.online.profilefit import (
    correlation_shifts,
    count_curvature_changes,
    derivative_reference,
    fit_profile,
)
from matcher.roadmap.projection import LinearisedProjection
from vehicle.odometry import dead_reckon

__all__ = ["CONFIGS", "ENGINE_METHODS", "METHODS", "SEED_GATE", "BatchResult", "EngineResult",
           "GateOutcome", "Measured", "MemorySink", "calibrate_odometer", "engine_config",
           "gate_fixes", "match_drive", "measured_for", "run_engine", "start_for"]

CONFIGS = ("odometer", "gyro-wheel", "dgps", "wheel-dgps", "wheel-gps")
METHODS = ("translation", "similarity", "affine", "heading", "curvature")
PROFILE_METHODS = ("heading", "curvature")
COORDINATE_STEP_M = 5.0  # §6.2: equal line elements of 5 m
XCORR_WINDOW_M = 500.0
#: the profile fit has converged when u moves less than this (the engine's tolerance)
FIT_TOLERANCE_M = 0.005
#: |m − 1| beyond this the iteration has run away (no drive is stretched by half): no fit
RUNAWAY_SCALE = 0.5
#: prior σ of the arclength scale for window fits (tyre tolerance, as the engine's before
#: GNSS calibration)
WINDOW_SCALE_SIGMA = 0.02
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


#: gate diagnostics that come before the increment test (the receiver's own quality fields)
_RECEIVER_CHECKS = frozenset({"gnss_invalid", "gnss_satellites", "gnss_hdop",
                              "gnss_correction_age", "gnss_no_correction"})


@dataclass(frozen=True)
class GateOutcome:
    """What the GNSS gate made of a drive's fixes (:func:`gate_fixes`), per valid fix (the
    ``DriveData.fix_*`` arrays): ``rejected_by`` the kind of the gate's diagnostic, "" when
    the fix was accepted."""

    rejected_by: tuple[str, ...]
    wheel_scale: float  # the gate's wheel scale at the end, from the accepted increments

    @property
    def accepted(self) -> NDArray[np.bool_]:
        return np.array([not r for r in self.rejected_by], bool)

    @property
    def pass_rate(self) -> float:
        """Share of the fixes the gate accepted (every test: receiver, increment, dead
        reckoning)."""
        return float(self.accepted.mean()) if self.rejected_by else float("nan")

    @property
    def increment_pass_rate(self) -> float:
        """Share of the fixes that passed the receiver checks and the increment test: the
        dissertation's measure (8.2.3: 40 % of the urban GPS epochs, 8.2.4: 62 % of the
        DGPS fixes), whatever the dead-reckoning check then says."""
        if not self.rejected_by:
            return float("nan")
        failed = _RECEIVER_CHECKS | {"gnss_increment"}
        return float(np.mean([r not in failed for r in self.rejected_by]))

    def counts(self) -> dict[str, int]:
        """Rejected fixes by the gate's reason."""
        out: dict[str, int] = {}
        for r in self.rejected_by:
            if r:
                out[r] = out.get(r, 0) + 1
        return out


#: the dissertation's gate (8.2.3): the 0.5 m increment bound as printed, not widened to the
#: receiver's measured noise as ``trasse match``'s default gate does
SEED_GATE = GateConfig(adaptive_increment=False)


def gate_fixes(d: DriveData, corrected: bool, config: GateConfig = SEED_GATE) -> GateOutcome:
    """The drive's fixes through the one GNSS gate (:class:`matcher.online.gating.GnssGate`),
    fed as the engine feeds it: the wheel steps up to each fix's epoch (the engine's own
    time referencing, :meth:`~matcher.online.engine.OnlineMatcher.fix_epoch_ns`, 8.1), then
    the fix. ``corrected``: only DGPS fixes pass (``require_correction``). The heading change
    is the wheels' (the configurations gated here have no gyro)."""
    from matcher.online.engine import OnlineMatcher
    from matcher.online.gating import GnssGate
    from matcher.online.tuning import EngineTuning

    gate = GnssGate(LinearisedProjection(d.net.projection).to_xy,
                    replace(config, require_correction=corrected), source="evaluation")
    gate.heading_rate_sigma = EngineTuning().wheel_heading_rate_sigma  # as the engine's
    clock = OnlineMatcher(d.net)  # only its fix epochs: one rule for the GNSS clock
    odo_t_ns = np.round(d.odo_t_s * 1e9).astype(np.int64) + d.t0_ns
    ds, dphi = d.odo_ds.tolist(), d.odo_dphi.tolist()
    fed = 0
    rejected_by: list[str] = []
    for fix in _fix_records(d):
        if odo_t_ns.size:
            end = int(np.searchsorted(odo_t_ns, clock.fix_epoch_ns(fix), side="right"))
            if end > fed:
                gate.odometry_many(ds, dphi, fed, end)
                fed = end
        accepted = gate.fix(fix) is not None
        kinds = [g.kind for g in gate.drain_diagnostics() if g.kind != "gnss_reanchor"]
        if math.isfinite(fix.lat) and math.isfinite(fix.lon):  # as the fix_* arrays
            rejected_by.append("" if accepted else (kinds[0] if kinds else "rejected"))
    return GateOutcome(tuple(rejected_by), gate.wheel_scale)


def _fix_records(d: DriveData) -> list:
    """The drive's decoded fixes; for a drive built from arrays alone (the tests' kinematic
    drives) fixes made from its ``fix_*`` arrays, with no receiver fields to check."""
    if d.gnss_fixes or not d.fix_t_s.size:
        return d.gnss_fixes
    from vehicle.records import FixQuality, GnssFix

    lon, lat = d.net.projection.to_lonlat(d.fix_x, d.fix_y)
    return [GnssFix(d.t0_ns + round(t * 1e9), "gnss", float(la), float(lo), FixQuality(int(q)))
            for t, la, lo, q in zip(d.fix_t_s.tolist(), np.atleast_1d(lat).tolist(),
                                    np.atleast_1d(lon).tolist(), d.fix_quality.tolist(),
                                    strict=True)]


def heading_from_positions(x: Array, y: Array, s: Array, half_base: float = 10.0) -> Array:
    """Tangent heading at every position from two points about ±``half_base`` metres away
    (§3: points roughly symmetric about the epoch, far enough apart, picked by distance, not by
    count, so acceleration phases stay symmetric): of the last epochs at least ``half_base``
    behind and the first at least ``half_base`` ahead (and their outer neighbours), the pair
    most nearly symmetric in distance. Unwrapped; NaN where a side has no such point."""
    n = s.size
    out = np.full(n, np.nan)
    if n < 3:
        return out
    behind = np.searchsorted(s, s - half_base, side="right") - 1
    ahead = np.searchsorted(s, s + half_base, side="left")
    ok = (behind >= 0) & (ahead < n)
    i, b, a = np.flatnonzero(ok), behind[ok], ahead[ok]
    best_b, best_a = b.copy(), a.copy()
    best_skew = np.abs((s[i] - s[b]) - (s[a] - s[i]))
    for pb, pa in ((b - 1, a), (b, a + 1), (b - 1, a + 1)):
        usable = (pb >= 0) & (pa < n)
        pb_c, pa_c = np.clip(pb, 0, n - 1), np.clip(pa, 0, n - 1)
        skew = np.abs((s[i] - s[pb_c]) - (s[pa_c] - s[i]))
        better = usable & (skew < best_skew - 1e-9)
        best_b = np.where(better, pb_c, best_b)
        best_a = np.where(better, pa_c, best_a)
        best_skew = np.where(better, skew, best_skew)
    out[ok] = np.unwrap(np.arctan2(y[best_a] - y[best_b], x[best_a] - x[best_b]))
    return out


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
        # chord headings (§3); phi is the heading after each increment
        x, y, _ = dead_reckon(d.odo_ds, np.diff(phi, prepend=phi[0]), phi0=float(phi[0]),
                              exact_chord=False)
        return Measured(config, t, s, phi, np.column_stack((x, y))[1:])
    if config in ("dgps", "wheel-dgps", "wheel-gps"):
        corrected = config != "wheel-gps"
        scale = 1.0
        if config == "dgps":
            sel = d.fix_quality >= 2
        else:
            if d.odo_t_s.size < 10:
                return None
            gated = gate_fixes(d, corrected)
            sel, scale = gated.accepted, gated.wheel_scale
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
        heading = heading_from_positions(xy[:, 0], xy[:, 1], s, half_base=10.0)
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
    plausible: bool = True  # §8.4.3 parameter checks (matcher.algorithms.decision)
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
    """Profile fit of ``meas`` to ``d.route`` with the engine's 4-parameter fit
    (:func:`matcher.online.profilefit.fit_profile`, §6.1); start values from the
    cross-correlation of the curvature profiles, or ``start_shift`` when the position is
    already known (online, before a junction, 6.3)."""
    route = d.route
    step = route.step_m
    grid = grid_over(float(np.nanmin(meas.s)), float(np.nanmax(meas.s)), step)
    heading_fit = fit_local_cubic(meas.s, meas.heading, grid, half_window=route.half_window_m)
    kappa = heading_fit.derivatives
    length = float(meas.s[-1] - meas.s[0])
    curves = count_curvature_changes(kappa, step)
    # start values: windows of ≤ 500 m every 250 m and the whole drive (a scale error of a few
    # per cent smears a long window's maximum, a short window may hold no curve); mean-free:
    # the curvature offset b (gyro bias, wheel scale difference) is estimated by the fit
    peaks: list[tuple[float, float]] = []
    n_win = int(XCORR_WINDOW_M / step)
    windows = [slice(k, min(kappa.size, k + n_win))
               for k in range(0, max(kappa.size - n_win // 2, 1), n_win // 2)]
    windows.append(slice(0, kappa.size))
    for window in () if start_shift is not None else windows:
        origin = float(grid[window.start]) - float(route.s[0])
        peaks += [(u + origin, rho) for u, rho in
                  correlation_shifts(kappa[window], route.curvature, step, n_best=2,
                                     min_overlap=1.0)]
    peaks.sort(key=lambda p: -p[1])
    starts: list[float] = []
    for u, _rho in peaks:  # distinct candidates, best first
        if all(abs(u - v) > 5.0 for v in starts):
            starts.append(u)
    starts = starts[:6] if start_shift is None else [start_shift]
    if not starts:
        return _fail(d, meas.config, method, "no start value: no correlation maximum", length,
                     curves)
    if method == "heading":
        values, reference = heading_fit.values, route.fit
    else:
        values, reference = kappa, derivative_reference(route.fit)
    ok = np.isfinite(values)
    if ok.sum() < 10:
        return _fail(d, meas.config, method, "no measured profile", length, curves)
    # the abscissa centred on the stretch (numerics: m and u separate), y = m·(x − x_c) − u_c
    x_c = float(np.mean(grid[ok]))
    x, f1 = grid[ok] - x_c, values[ok]
    # a short window after a junction (the position known, ``start_shift``) separates scale
    # and shift badly: the odometer's scale is known to the tyre tolerance, a prior as the
    # engine's; a whole drive estimates it freely (the wheel-scale sweep needs that)
    scale_sigma = WINDOW_SCALE_SIGMA if start_shift is not None else None
    best = None
    for start in starts:  # every strong maximum, keep the most accurate fit (6.1.4)
        b0 = 0.0
        start_c = start - x_c
        if method == "heading":  # b enters linearly; start it at the mean difference
            rv = reference.value(x - start_c)
            b0 = float(np.nanmean(f1 - rv)) if np.isfinite(rv).any() else 0.0
        fit = fit_profile(x, f1, reference, shift=start_c, offset=b0, max_iterations=50,
                          tolerance=FIT_TOLERANCE_M, scale_sigma=scale_sigma)
        # the residual σ0 ranks the starts (6.1.4); a fit that still moves by millimetres
        # after 50 steps (the nearest-cubic lookup makes the minimum slightly rough) counts,
        # its message says so
        if np.isfinite(fit.sigma[3]) and np.isfinite(fit.sigma0) and \
                abs(fit.scale - 1.0) <= RUNAWAY_SCALE and (
                best is None or fit.sigma0 < best.sigma0):
            best = fit
    if best is None:
        return _fail(d, meas.config, method, "fit failed at every start value", length,
                     curves)
    a, b, m, u_c = best.estimate
    u = u_c + m * x_c  # back to the uncentred abscissa
    s_map = m * meas.s - u
    s_true = d.true_s_at(meas.t)
    along = s_map - s_true
    ex = route.xy_at(s_map)
    cross = _cross_errors(d, meas.t, ex[:, 0], ex[:, 1])
    fitted = {"s_map": route.s, "map": route.heading if method == "heading" else route.curvature,
              "s_map_of_measured": m * grid - u,
              "measured_fitted": (values - b) / a if a else values,
              "image": method, "offset": b, "scale": a}
    reasons = implausibilities(best, method, calibrated=False)
    return BatchResult(d.name, meas.config, method, True, float(best.sigma[3]),
                       float(along[np.isfinite(along)][-1]) if np.isfinite(along).any()
                       else float("nan"), _rms(along), _rms(cross), length, curves,
                       "; ".join([f"converged in {best.iterations} iterations" if best.converged
                                  else f"not converged to {FIT_TOLERANCE_M} m in "
                                       f"{best.iterations} iterations", *reasons]),
                       not reasons, s_map, s_true, fitted)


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
    reasons = implausibilities(res, method)
    return BatchResult(d.name, meas.config, method, True, res.sigma0,
                       float(along[np.isfinite(along)][-1]) if np.isfinite(along).any()
                       else float("nan"), _rms(along), _rms(cross), length, -1,
                       "; ".join([res.message, *reasons]), not reasons, s_map, s_true, None)


# ------------------------------------------------------------------------------ the one core

#: the engine's methods (:data:`matcher.online.engine.METHODS`): ``auto`` is what
#: ``trasse match`` runs by default; the others force one image (coordinates: the fix's
#: translation residual against the route and, on dead reckoning, the Helmert similarity, §6.2)
ENGINE_METHODS = ("auto", "coordinates", "heading", "curvature")
assert set(ENGINE_METHODS) == set(ENGINE_METHOD_NAMES), "one row per engine method"
#: Table 8-1 row each engine method is compared with (the engine's coordinate match is the
#: translation residual plus the similarity transform: the similarity row)
TABLE_ROW = {"coordinates": "similarity", "heading": "heading", "curvature": "curvature"}
#: configurations without GNSS: the engine starts from a given position (§8.4.1) this far from
#: the true start, in a capture circle of the default radius
NO_GNSS = ("odometer", "gyro-wheel")
START_OFF_M = 15.0
#: the first quarter of every drive is not scored (the engine is still finding its road)
SCORE_AFTER = 0.25
MATRIX_DESCRIPTION = (
    "Every cell is the online engine of `trasse match` run over the whole simulated drive "
    "(`--method` as in the row; `--start` {off:.0f} m from the true start where the "
    "configuration has no GNSS), so the matrix comes from the same core as the route decision "
    "below. Every configuration drives the same route with the simulator's cheap-sensor errors "
    "(1 % left/right wheel scale, gyro bias 0.5 °/s, drift, noise; DGPS/GPS-2000 receiver "
    "models). Medians over drives. Without CAN (dgps) every method runs the coordinate match.")


@dataclass(frozen=True)
class EngineResult:
    """One (drive, config, method) run of the online engine over the whole drive, as
    ``trasse match`` runs a file, with its true errors against the simulator's ground truth.

    ``sigma_est_m``: the engine's median estimated along-track σ; ``along_rms_m`` /
    ``cross_rms_m``: true along-path errors (:func:`~matcher.evaluation.metrics.path_errors`)
    on decided epochs after the first quarter; ``shift_error_m``: |true along error| of the
    last such epoch (what Table 8-1's σ(u) of the whole drive predicts).

    How honest ``along_sigma_m`` is (:func:`~matcher.evaluation.metrics.sigma_calibration`):
    ``within_1_sigma`` / ``within_2_sigma`` over the same decided epochs (on whatever road:
    a decided epoch on the wrong road is the σ's worst failure, not one to leave out), and
    ``*_all`` over every epoch after the first quarter, decided or not (a drive without GNSS
    may decide little, and its σ must be honest all the same); ``sigma_n`` / ``sigma_n_all``
    count those epochs, so drives pool by epochs.
    """

    drive: str
    config: str
    method: str
    success: bool
    epochs: int
    sigma_est_m: float
    shift_error_m: float
    along_rms_m: float
    cross_rms_m: float
    within_1_sigma: float
    within_2_sigma: float
    correct_road_rate: float
    decided_rate: float
    length_m: float
    route: tuple[int, ...] = ()
    methods_used: tuple[str, ...] = ()
    message: str = ""
    t_ns: NDArray[np.int64] | None = None
    lat: Array | None = None
    lon: Array | None = None
    s_true: Array | None = None
    along_m: Array | None = None
    cross_m: Array | None = None
    sigma_m: Array | None = None
    decided: NDArray[np.bool_] | None = None
    right_way: NDArray[np.bool_] | None = None
    ways: tuple[int | None, ...] = ()
    fitted: dict | None = None  # no whole-drive profile figure: the engine fits windows
    sigma_n: int = 0
    within_1_sigma_all: float = float("nan")
    within_2_sigma_all: float = float("nan")
    sigma_n_all: int = 0

    @property
    def s_map(self) -> Array | None:
        """Where the engine put the car, as true driven arclength plus its along error."""
        return None if self.s_true is None else self.s_true + self.along_m

    def as_dict(self) -> dict[str, object]:
        return {"drive": self.drive, "config": self.config, "method": self.method,
                "success": self.success, "epochs": self.epochs,
                "sigma_est_m": self.sigma_est_m, "shift_error_m": self.shift_error_m,
                "along_rms_m": self.along_rms_m, "cross_rms_m": self.cross_rms_m,
                "within_1_sigma": self.within_1_sigma, "within_2_sigma": self.within_2_sigma,
                "sigma_n": self.sigma_n, "within_1_sigma_all": self.within_1_sigma_all,
                "within_2_sigma_all": self.within_2_sigma_all, "sigma_n_all": self.sigma_n_all,
                "correct_road_rate": self.correct_road_rate, "decided_rate": self.decided_rate,
                "length_m": self.length_m, "methods_used": list(self.methods_used),
                "message": self.message}


class MemorySink:
    """A :class:`~matcher.online.outputs.MatchSink` that keeps the epochs in memory."""

    def __init__(self) -> None:
        self.positions: list = []

    def write(self, match) -> None:
        self.positions.append(match)

    def diagnostic(self, diag) -> None:
        pass

    def close(self) -> None:
        pass


def start_for(d: DriveData, off_m: float = START_OFF_M) -> tuple[float, float, float]:
    """(lat, lon, radius) of a start ``off_m`` from the true one (to the north-east), capture
    circle of the default radius (``trasse match --start``)."""
    from matcher.online.start import DEFAULT_START_RADIUS_M

    x = float(d.truth_x[0]) + off_m * math.sqrt(0.5)
    y = float(d.truth_y[0]) + off_m * math.sqrt(0.5)
    lon, lat = d.net.projection.to_lonlat(x, y)
    return float(np.asarray(lat)), float(np.asarray(lon)), DEFAULT_START_RADIUS_M


def engine_config(d: DriveData, config: str, method: str, **overrides):
    """The :class:`~matcher.online.engine.EngineConfig` a user would give ``trasse match``
    for this drive: ``--method``, and ``--start`` where the configuration has no GNSS."""
    from matcher.online.engine import EngineConfig

    start = start_for(d) if config in NO_GNSS else None
    return EngineConfig(method=method, start=start, **overrides)


def run_engine(d: DriveData, config: str, method: str = "auto", **overrides) -> EngineResult:
    """The online engine over the whole drive through :func:`matcher.online.pipeline.
    match_records` (what ``trasse match`` runs), scored against the ground truth."""
    from matcher.evaluation.metrics import correct_road_rate, path_errors, sigma_calibration
    from matcher.online.pipeline import match_records

    nan = float("nan")
    if not d.records:
        return EngineResult(d.name, config, method, False, 0, nan, nan, nan, nan, nan, nan, nan,
                            nan, d.length_m, message="drive has no records to match")
    sink = MemorySink()
    summary = match_records(d.records, d.net, d.profile, engine_config(d, config, method,
                                                                        **overrides), [sink])
    out = sink.positions
    if not out:
        return EngineResult(d.name, config, method, False, 0, nan, nan, nan, nan, nan, nan, nan,
                            nan, d.length_m, tuple(summary.route), (),
                            "; ".join(summary.warnings) or "no epoch matched")
    t_ns = np.array([m.t_ns for m in out], np.int64)
    lat = np.array([m.lat for m in out])
    lon = np.array([m.lon for m in out])
    truth_t_ns = np.round(d.truth_t_s * 1e9).astype(np.int64) + d.t0_ns
    path = path_errors(truth_t_ns, d.truth_lat, d.truth_lon, t_ns, lat, lon)
    ways = [m.way_id for m in out]
    idx = np.clip(np.searchsorted(truth_t_ns, t_ns, side="right") - 1, 0, truth_t_ns.size - 1)
    right = np.array([w is not None and w == d.truth_way[i] for w, i in zip(ways, idx,
                                                                            strict=True)])
    decided = np.array([m.decided for m in out])
    sigma = np.array([m.along_sigma_m for m in out])
    late = t_ns >= truth_t_ns[0] + SCORE_AFTER * (truth_t_ns[-1] - truth_t_ns[0])
    scored = late & decided
    along = path.along_m[scored]
    finite = along[np.isfinite(along)]
    cal = sigma_calibration(path.along_m[scored], sigma[scored])
    cal_all = sigma_calibration(path.along_m[late], sigma[late])
    sig = sigma[scored & np.isfinite(sigma)]
    return EngineResult(
        d.name, config, method, True, len(out),
        float(np.median(sig)) if sig.size else nan,
        float(abs(finite[-1])) if finite.size else nan,
        _rms(along), _rms(path.cross_m[scored]),
        cal["within_1_sigma"] if cal["n"] else nan, cal["within_2_sigma"] if cal["n"] else nan,
        correct_road_rate(truth_t_ns, d.truth_way, t_ns, ways, near_change_s=1.0),
        float(decided.mean()), d.length_m, tuple(summary.route),
        tuple(sorted({m.method for m in out})), "; ".join(summary.warnings), t_ns, lat, lon,
        path.s_true_m, path.along_m, path.cross_m, sigma, decided, right, tuple(ways),
        sigma_n=cal["n"], within_1_sigma_all=cal_all["within_1_sigma"],
        within_2_sigma_all=cal_all["within_2_sigma"], sigma_n_all=cal_all["n"])
