"""Time referencing between stream clocks by yaw-rate profile matching (dissertation 8.1).

Czommer recorded each sensor on its own computer and recovered the clock relation from the data
with the profile matcher itself, applied to *yaw rate vs time* (speed is always positive and poor
when slow, so offset and scale separate badly). We do the same for any two yaw-rate streams of a
recording (CAN gyro, differential odometer, GNSS course): the 4-parameter fit of 6.1.2 with time as
the abscissa,

    rate_other(t_o) = a·rate_ref(m·(t_o − T0) − u + T0) + b,

where a absorbs the sensors' scale (and sign) difference and b a gyro bias. The clock relation
reported is ``t_other − T0 = scale·(t_ref − T0) + offset_s`` with scale = 1/m, offset = u/m and
T0 the middle of the overlap (so offset and scale are uncorrelated); σ by propagation of the
fit's covariance. Near T0 this is "other time = reference time + offset_s".
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from matcher.localfit import fit_local_cubic, grid_over
from matcher.online.inputs import MeasurementDecoder, OdometryStep, YawRateSample
from matcher.online.profilefit import correlation_shifts, fit_profile
from matcher.online.source import SignalMessage
from vehicle.layout import stream_name
from vehicle.profile import VehicleProfile
from vehicle.records import GnssFix

__all__ = ["ClockRelation", "YawRateStream", "estimate_clock", "reference_clocks",
           "yaw_rate_from_course", "yaw_rate_streams"]


@dataclass(frozen=True)
class YawRateStream:
    """Yaw rate samples of one clock: ``t_s`` seconds (any origin shared by all streams of a
    recording), ``rate`` rad/s, positive for left (counter-clockwise) turns."""

    name: str
    t_s: NDArray[np.float64]
    rate: NDArray[np.float64]
    smoothing_s: float = 0.0  # half window already applied to the rates (derived streams)

    @property
    def interval_s(self) -> float:
        return float(np.median(np.diff(self.t_s))) if self.t_s.size > 1 else float("nan")

    def delayed(self, delay_s: float) -> YawRateStream:
        """The same stream stamped ``delay_s`` later (tests add a known delay this way)."""
        return YawRateStream(self.name, self.t_s + delay_s, self.rate, self.smoothing_s)


@dataclass(frozen=True)
class ClockRelation:
    """``t_other − t0_s = scale·(t_ref − t0_s) + offset_s`` (8.1), with σ from the fit."""

    reference: str
    other: str
    offset_s: float
    offset_sigma_s: float
    scale: float
    scale_sigma: float
    t0_s: float
    amplitude: float  # rate scale other/reference (≈ ±1)
    bias: float  # rad/s, other minus scaled reference
    sigma0: float  # rad/s, residual σ of one sample
    samples: int
    converged: bool
    message: str = ""

    def to_json(self) -> dict[str, object]:
        def num(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "reference": self.reference, "other": self.other,
            "offset_s": num(self.offset_s), "offset_sigma_s": num(self.offset_sigma_s),
            "scale": num(self.scale), "scale_sigma": num(self.scale_sigma),
            "t0_s": self.t0_s, "amplitude": num(self.amplitude), "bias_rad_s": num(self.bias),
            "sigma0_rad_s": num(self.sigma0), "samples": self.samples,
            "converged": self.converged, "message": self.message,
        }


def yaw_rate_from_course(t_s: NDArray[np.float64], course_deg: NDArray[np.float64],
                         speed_mps: NDArray[np.float64] | None = None,
                         min_speed_mps: float = 3.0, half_window_s: float | None = None,
                         name: str = "gnss") -> YawRateStream:
    """Yaw rate from GNSS courses (compass degrees, clockwise) at the fix times.

    Differencing consecutive courses multiplies their noise by 1/Δt, so, as for the profiles
    (5.1), the rate is the derivative of a local cubic fitted to the unwrapped course over a
    symmetric base (default ±1 s or three fix intervals): symmetric, so it adds no delay.
    Course is meaningless when slow; fixes below ``min_speed_mps`` are dropped.
    """
    t = np.asarray(t_s, float)
    c = np.asarray(course_deg, float)
    ok = np.isfinite(t) & np.isfinite(c)
    if speed_mps is not None:
        ok &= np.asarray(speed_mps, float) >= min_speed_mps
    t, c = t[ok], np.unwrap(np.radians(c[ok]))
    if t.size < 5:
        return YawRateStream(name, t[:0], c[:0])
    interval = float(np.median(np.diff(t)))
    half = half_window_s if half_window_s is not None else max(1.0, 3.0 * interval)
    fit = fit_local_cubic(t - t[0], c, t - t[0], half_window=half, min_span=1.5 * half)
    rate = -fit.derivatives  # clockwise course → counter-clockwise positive yaw rate
    keep = np.isfinite(rate)
    # gaps (course unwrapped across a slow stretch) break the polynomial: drop windows with gaps
    gap = np.diff(t) > 3 * interval
    if gap.any():
        edges = t[1:][gap]
        near = np.abs(t[:, None] - edges[None, :]).min(axis=1) < half + interval
        keep &= ~near
    return YawRateStream(name, t[keep], rate[keep], half)


#: Shortest overlap [s] over which the clock scale is estimated by default.
MIN_SCALE_SPAN_S = 120.0


def _smoothing_half_window(stream: YawRateStream) -> float:
    # a few samples either side, never below 0.25 s: symmetric, so it adds no delay
    return max(0.25, 2.5 * stream.interval_s, stream.smoothing_s)


def estimate_clock(reference: YawRateStream, other: YawRateStream, *,
                   max_offset_s: float = 5.0, grid_step_s: float = 0.02,
                   estimate_scale: bool | None = None,
                   prior_offset_s: float = 0.0) -> ClockRelation:
    """Offset and scale of ``other``'s clock against ``reference``'s (8.1).

    ``estimate_scale`` None: estimate the scale only when the streams overlap by at least
    ``MIN_SCALE_SPAN_S`` (the dissertation found it not significantly ≠ 1 even over long runs;
    on a short stretch it only soaks up noise); otherwise scale = 1 with σ 0.
    ``prior_offset_s``: a rough known offset (e.g. host minus UTC from the stamps) removed
    before the search over ±``max_offset_s`` and added back to the result.
    """
    if prior_offset_s:
        rel = estimate_clock(reference, other.delayed(-prior_offset_s),
                             max_offset_s=max_offset_s, grid_step_s=grid_step_s,
                             estimate_scale=estimate_scale)
        return replace(rel, other=other.name, offset_s=rel.offset_s + prior_offset_s)
    def failed(msg: str) -> ClockRelation:
        nan = float("nan")
        return ClockRelation(reference.name, other.name, nan, nan, nan, nan, 0.0, nan, nan, nan,
                             0, False, msg)

    if reference.t_s.size < 8 or other.t_s.size < 8:
        return failed("too few samples")
    lo = max(reference.t_s[0], other.t_s[0] - max_offset_s)
    hi = min(reference.t_s[-1], other.t_s[-1] + max_offset_s)
    if hi - lo < 4 * max(reference.interval_s, other.interval_s, 1.0):
        return failed("streams do not overlap")
    t0 = round(0.5 * (lo + hi), 3)
    # smooth both to the same bandwidth, else the reference's derivative carries noise the
    # other stream does not see and Gauss-Newton wanders
    common_half_window = max(_smoothing_half_window(reference), _smoothing_half_window(other))
    fix_scale = (hi - lo < MIN_SCALE_SPAN_S) if estimate_scale is None else not estimate_scale
    ref_fit = fit_local_cubic(reference.t_s - t0, reference.rate,
                              grid_over(lo - t0, hi - t0, grid_step_s),
                              half_window=common_half_window)
    # start value: cross-correlate both streams on one grid
    oth_grid = grid_over(other.t_s[0] - t0, other.t_s[-1] - t0, grid_step_s)
    oth_smooth = fit_local_cubic(other.t_s - t0, other.rate, oth_grid,
                                 half_window=common_half_window)
    ref_vals = ref_fit.values
    start_shifts = correlation_shifts(oth_smooth.values, ref_vals, grid_step_s,
                                      max_shift=None, n_best=3)
    # the correlation shift is relative to each grid's first point: u = shift + grid offset
    base = oth_grid[0] - ref_fit.grid[0] if oth_grid.size and ref_fit.grid.size else 0.0
    starts = [s + base for s, _rho in start_shifts if abs(s + base) <= max_offset_s] or [0.0]
    x = other.t_s - t0
    best = None
    for u0 in starts:
        fit = fit_profile(x, other.rate, ref_fit, shift=u0, fix_scale=fix_scale)
        # one pass of 3σ outlier rejection (GNSS course glitches)
        if fit.converged and fit.residuals.size:
            y = fit.scale * x - fit.shift
            f2 = ref_fit.value(y)
            resid = other.rate - (fit.amplitude * f2 + fit.offset)
            keep = np.abs(resid) <= 3.0 * fit.sigma0
            keep &= np.isfinite(resid)
            fit = fit_profile(x[keep], other.rate[keep], ref_fit, shift=fit.shift,
                              scale=fit.scale, amplitude=fit.amplitude, offset=fit.offset,
                              fix_scale=fix_scale)
        if fit.converged and (best is None or fit.sigma0 < best.sigma0):
            best = fit
    if best is None:
        return failed("profile fit did not converge")
    m, u = best.scale, best.shift
    cov = best.covariance
    scale = 1.0 / m
    offset = u / m
    # Jacobians of (offset, scale) = (u/m, 1/m) w.r.t. (m, u)
    j_off = np.array([-u / m ** 2, 1.0 / m])
    j_sc = np.array([-1.0 / m ** 2, 0.0])
    c_mu = cov[np.ix_([2, 3], [2, 3])]
    return ClockRelation(
        reference.name, other.name,
        offset_s=float(offset), offset_sigma_s=float(np.sqrt(j_off @ c_mu @ j_off)),
        scale=float(scale), scale_sigma=float(np.sqrt(j_sc @ c_mu @ j_sc)),
        t0_s=float(t0), amplitude=best.amplitude, bias=best.offset, sigma0=best.sigma0,
        samples=best.n, converged=True,
    )


def _binned_rate(t_s: NDArray[np.float64], dphi: NDArray[np.float64], bin_s: float
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Yaw rate from heading increments summed over fixed bins (quantised wheel pulses are
    useless per 20 ms frame; the dissertation compared odometer and gyro at 10 Hz)."""
    if t_s.size < 2:
        return t_s[:0], t_s[:0]
    k = np.floor((t_s - t_s[0]) / bin_s).astype(np.int64)
    sums = np.bincount(k, weights=dphi)
    counts = np.bincount(k)
    centres = t_s[0] + (np.arange(sums.size) + 0.5) * bin_s
    ok = counts > 0
    return centres[ok], sums[ok] / bin_s


def yaw_rate_streams(records: Iterable[object], profile: VehicleProfile | None
                     ) -> list[YawRateStream]:
    """Every yaw-rate stream a recording offers, gyro first (the natural reference):
    CAN yaw rate, decoded vehicle signals with ``yaw_rate_dps`` (imported IMU or GENIVI gyro),
    differential odometer (5 Hz bins), GNSS course per port on host time and, when the
    receiver stamps UTC, on the receiver's clock (``…:utc``)."""
    decoder = MeasurementDecoder(profile)
    yaw_t: list[float] = []
    yaw_v: list[float] = []
    odo_t: list[float] = []
    odo_v: list[float] = []
    fixes: dict[str, list[tuple[float, float, float, float]]] = {}
    signals: dict[str, list[tuple[float, float]]] = {}
    for m in decoder.decode_all(_collect_signals(records, signals)):
        if isinstance(m, YawRateSample):
            yaw_t.append(m.t_ns * 1e-9)
            yaw_v.append(m.rate_rad_s)
        elif isinstance(m, OdometryStep):
            odo_t.append(m.t_ns * 1e-9)
            odo_v.append(m.dphi_rad)
        elif isinstance(m, GnssFix) and m.course_deg is not None and m.speed_mps is not None:
            utc = m.utc_ns * 1e-9 if m.utc_ns is not None else math.nan
            fixes.setdefault(stream_name(m.port), []).append(
                (m.t_ns * 1e-9, utc, m.course_deg, m.speed_mps))
    bus = profile.can.bus if profile is not None and profile.can is not None else "can"
    streams: list[YawRateStream] = []
    if len(yaw_t) >= 8:
        streams.append(YawRateStream(f"can:{bus}:yaw_rate", np.array(yaw_t), np.array(yaw_v)))
    for source, rows in signals.items():
        arr = np.array(rows)
        streams.append(YawRateStream(f"vehicle:{source}:yaw_rate", arr[:, 0], arr[:, 1]))
    if len(odo_t) >= 8:
        # the odometer releases heading in pulse-sized bursts: bin to 0.2 s and smooth ±0.5 s
        t, r = _binned_rate(np.array(odo_t), np.array(odo_v), 0.2)
        streams.append(YawRateStream(f"can:{bus}:odometer", t, r, smoothing_s=0.5))
    for port, rows in fixes.items():
        arr = np.array(rows)
        streams.append(yaw_rate_from_course(arr[:, 0], arr[:, 2], arr[:, 3],
                                            name=f"gnss:{port}:course"))
        if np.isfinite(arr[:, 1]).all():
            streams.append(yaw_rate_from_course(arr[:, 1], arr[:, 2], arr[:, 3],
                                                name=f"gnss:{port}:course:utc"))
    return [s for s in streams if s.t_s.size >= 8]


def _collect_signals(records: Iterable[object], out: dict[str, list[tuple[float, float]]]
                     ) -> Iterator[object]:
    """Pass records on; keep decoded vehicle signals carrying ``yaw_rate_dps`` (positive
    left: imported IMU or GENIVI gyro on ``/vehicle/<source>/signals``) per source."""
    for r in records:
        if isinstance(r, SignalMessage):
            sig = r.obj.get("signals", {}) if isinstance(r.obj, dict) else {}
            value = sig.get("yaw_rate_dps") if isinstance(sig, dict) else None
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                out.setdefault(r.topic.split("/")[2], []).append(
                    (r.t_ns * 1e-9, math.radians(value)))
            continue
        yield r


def reference_clocks(streams: list[YawRateStream], max_offset_s: float = 5.0
                     ) -> list[ClockRelation]:
    """Pairwise relations of every stream to the first (8.1: pairwise references fix all
    clocks). A stream on another clock base (GNSS UTC) is first aligned by its median stamp
    difference, which the fit then refines."""
    if len(streams) < 2:
        return []
    ref = streams[0]
    out = []
    for other in streams[1:]:
        prior = 0.0
        if other.name.endswith(":utc"):
            host = next((s for s in streams if s.name == other.name[:-4]), None)
            if host is not None and host.t_s.size == other.t_s.size:
                prior = float(np.median(other.t_s - host.t_s))
        out.append(estimate_clock(ref, other, max_offset_s=max_offset_s,
                                  prior_offset_s=prior))
    return out
