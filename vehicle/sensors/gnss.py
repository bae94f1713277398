"""GNSS receiver models: 2000-era GPS with SA, DGPS over RDS/RTCM, modern GNSS.

Calibrated against published behaviour (the numbers each preset meets are asserted by
``tests/vehicle/test_sensor_models.py`` over long seeded runs):

* **GPS with Selective Availability on** (``gps2000``): the US DoD *GPS Standard Positioning
  Service Signal Specification* (2nd ed., June 1995) specifies SPS accuracy with SA as
  ≤ 100 m horizontal 95 % of the time (≤ 300 m 99.99 %); its successor, the *SPS Performance
  Standard* (October 2001, after SA was set to zero in May 2000), specifies ≤ 13 m instead.
  SA is a slow dither of the satellite clocks: a smooth error correlated over minutes, commonly
  modelled as a second-order Gauss–Markov process. Here: that process per axis (σ 38 m,
  ω = 1/100 s, so the autocorrelation falls to 1/e after about 3.6 minutes), plus parallel
  offsets at constellation changes (dissertation 8.2.3: "Sprünge", with good increments before
  and after) and receiver noise. Because the dither is smooth, the increments between 1 s fixes
  stay good: the dissertation found the GPS increment within 0.5 m of the odometer's in 40 % of
  the urban 1 s epochs (8.2.3, Abb. 8-3/8-4), which the white noise and the offsets here
  reproduce.
* **DGPS** (``dgps``; SAPOS EPS corrections over RDS radio, RTCM): 1–3 m while corrections
  arrive (dissertation 2 and 8.2.4, after Rosenthal 1999 and Derenbach 1998); when they drop out
  (radio shadow, tunnels) the receiver falls back to GPS and the position jumps by 45–70 m.
  HDOP and the "correction received" flag do not catch all of this: multipath outliers of
  8–25 m keep quality 2 and a normal HDOP. With the wheels as control, 62 % of the urban DGPS
  fixes were usable (8.2.4); the share of the model's fixes passing the matcher's 0.5 m
  increment test (``matcher.online.gating.GnssGate``) matches that.
* **Modern multi-constellation GNSS** (``modern``): ~1–2 m, rare multipath jumps, no fix in
  tunnels.

HDOP follows the satellite count, and the per-epoch noise follows HDOP, so the quality fields are
consistent with the error state. Each epoch's sentences leave the receiver's port a latency after
the fix time: a constant of the receiver (80–300 ms by default) plus a small jitter (30 ms wide,
σ 9 ms: the real u-blox of the comma2k19 RAV4 drive in ``../shared/data`` shows σ 9 ms around
its mean lag). Fix times are on the receiver's UTC grid, while host time may differ from UTC by
an offset and drift (``host_minus_utc_s``, ``host_drift_ppm``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vehicle.records import FixQuality


@dataclass(frozen=True)
class GnssModel:
    name: str
    rate_hz: float = 1.0
    bias_sigma_m: float = 0.0  # σ per axis of the slowly varying error (first-order GM)
    bias_time_s: float = 120.0  # its correlation time
    sa_sigma_m: float = 0.0  # σ per axis of Selective Availability (second-order GM)
    sa_omega_s: float = 100.0  # 1/ω of that process: 1/e correlation after about 2.15/ω
    noise_m: float = 0.0  # σ per axis of the white error at HDOP 1.5
    jump_rate_per_min: float = 0.0  # constellation changes (new parallel offset)
    jump_max_m: float = 0.0
    outage_rate_per_min: float = 0.0  # random no-fix periods (urban canyons)
    outage_s: tuple[float, float] = (3.0, 15.0)
    outlier_rate_per_min: float = 0.0  # multipath: jumps the quality flags do not show
    outlier_m: tuple[float, float] = (8.0, 25.0)
    outlier_s: tuple[float, float] = (2.0, 6.0)
    sats: tuple[int, int] = (5, 9)
    dgps: bool = False
    correction_interval_s: float = 5.0  # RTCM over RDS: a correction every few seconds
    dropout_rate_per_min: float = 0.0
    dropout_s: tuple[float, float] = (10.0, 40.0)
    dropout_jump_m: tuple[float, float] = (45.0, 70.0)
    station_id: int = 120
    reacquire_s: tuple[float, float] = (2.0, 6.0)  # no fix after leaving a tunnel
    latency_s: tuple[float, float] = (0.08, 0.30)  # range of the receiver's output latency
    latency_jitter_s: float = 0.03  # width of its epoch-to-epoch jitter (within latency_s)
    speed_noise_mps: float = 0.1
    altitude_m: float = 250.0

    @classmethod
    def preset(cls, name: str) -> GnssModel:
        try:
            return _PRESETS[name]
        except KeyError:
            raise ValueError(f"unknown GNSS model {name!r} (one of {', '.join(_PRESETS)})"
                             ) from None


#: white receiver noise per axis at HDOP 1.5 (m): the knob that sets the increment gate rates
#: (GPS ≈ 40 %, 8.2.3; DGPS ≈ 62 %, 8.2.4), measured through the matcher's own gate
#: (``GnssGate``, bound 0.5 m) over long runs and over the evaluation's drives with cheap
#: wheels; the positions' 95 % figures hardly depend on it. Tuning log: benchmarks/README.md
GPS2000_NOISE_M = 0.60
DGPS_NOISE_M = 0.33

_PRESETS = {
    "perfect": GnssModel("perfect", sats=(12, 12), latency_s=(0.1, 0.1), reacquire_s=(0, 0),
                         speed_noise_mps=0.0),
    # SA on: 100 m horizontal 95 % (SPS Signal Specification 1995); offsets at constellation
    # changes of ≤ 40 m, 0.3 per minute (8.2.3). Tuning log: benchmarks/README.md
    "gps2000": GnssModel("gps2000", bias_sigma_m=3.0, bias_time_s=600.0, sa_sigma_m=38.0,
                         sa_omega_s=100.0, noise_m=GPS2000_NOISE_M, jump_rate_per_min=0.3,
                         jump_max_m=40.0, outage_rate_per_min=0.3, sats=(4, 9),
                         speed_noise_mps=0.3),
    # SAPOS EPS over RDS: 1–3 m corrected (dissertation 2, 8.2.4); drop-outs 45–70 m.
    # Tuning log: benchmarks/README.md
    "dgps": GnssModel("dgps", bias_sigma_m=0.6, bias_time_s=60.0, noise_m=DGPS_NOISE_M,
                      jump_rate_per_min=0.3, jump_max_m=2.0, outage_rate_per_min=0.1,
                      sats=(5, 10), dgps=True, dropout_rate_per_min=0.4, speed_noise_mps=0.1,
                      outlier_rate_per_min=0.2),
    "modern": GnssModel("modern", bias_sigma_m=1.0, bias_time_s=60.0, noise_m=0.4,
                        jump_rate_per_min=0.1, jump_max_m=8.0, sats=(14, 24),
                        speed_noise_mps=0.05),
}
GNSS_MODELS = tuple(_PRESETS)


@dataclass(frozen=True, slots=True)
class GnssEpoch:
    """One receiver epoch: what the receiver believes, and when it says so."""

    utc_ns: int  # fix time on the receiver's UTC grid
    host_ns: int  # host time when the epoch's first byte arrives
    valid: bool
    quality: FixQuality
    x: float  # measured position in the map plane (nan when not valid)
    y: float
    altitude_m: float
    satellites: int
    hdop: float
    pdop: float
    vdop: float
    correction_age_s: float | None
    station_id: int | None
    speed_mps: float
    course_deg: float | None  # compass, None when the receiver has none
    error_m: float  # |measured − true| (ground truth of the error, for tests and reports)


def hdop_for(satellites: int) -> float:
    """A plausible HDOP for a satellite count (about 1 with 10+, 3.5 with 4)."""
    if satellites < 4:
        return 99.9
    return 0.55 + 6.0 / (satellites - 2.0) ** 1.2


def simulate_gnss(t_s: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64],
                  speed: NDArray[np.float64], heading: NDArray[np.float64],
                  in_tunnel: NDArray[np.bool_], model: GnssModel, rng: np.random.Generator, *,
                  start_host_ns: int, host_minus_utc_s: float = 0.0, host_drift_ppm: float = 0.0
                  ) -> list[GnssEpoch]:
    """Receiver epochs for a trajectory sampled at ``t_s`` (seconds of host time from
    ``start_host_ns``); headings radians CCW from east."""
    period_ns = round(1e9 / model.rate_hz)
    # host time = utc + offset + drift·(elapsed); the receiver fixes on whole UTC periods
    utc_start = start_host_ns - round(host_minus_utc_s * 1e9)
    first = -(-utc_start // period_ns) * period_ns
    end_utc = utc_start + round(t_s[-1] * 1e9)
    utc_grid = np.arange(first, end_utc + 1, period_ns, dtype=np.int64)
    host_of_utc = (utc_grid - utc_start) * (1.0 + host_drift_ppm * 1e-6)
    te = host_of_utc / 1e9  # epoch times on the trajectory's axis
    dt = 1.0 / model.rate_hz
    ex, ey = np.interp(te, t_s, x), np.interp(te, t_s, y)
    ev = np.interp(te, t_s, speed)
    eh = np.interp(te, t_s, np.unwrap(heading))
    tunnel = np.interp(te, t_s, in_tunnel.astype(float)) > 0.5

    phi = math.exp(-dt / model.bias_time_s)
    bias = rng.normal(0.0, model.bias_sigma_m, 2)
    sa_step, sa_chol = _second_order_gauss_markov(model.sa_sigma_m, model.sa_omega_s, dt)
    sa = _stationary_draw(model.sa_sigma_m, model.sa_omega_s, rng)  # rows (position, rate)
    lat_lo, lat_hi = model.latency_s
    jitter = min(model.latency_jitter_s, lat_hi - lat_lo)
    latency0 = float(rng.uniform(lat_lo, lat_hi - jitter))  # this receiver's own latency
    offset = np.zeros(2)
    sats = int(rng.integers(model.sats[0], model.sats[1] + 1))
    no_fix_until = -1.0
    dropout_until = -1.0
    dropout_offset = np.zeros(2)
    was_tunnel = False
    outlier_until = -1.0
    outlier = np.zeros(2)
    last_course: float | None = None
    age_phase = rng.uniform(0.0, model.correction_interval_s)
    epochs: list[GnssEpoch] = []
    for k, utc in enumerate(utc_grid):
        t = te[k]
        # slow error (SA, ionosphere, DGPS residual): Gauss-Markov per axis
        bias = phi * bias + rng.normal(0.0, model.bias_sigma_m * math.sqrt(1 - phi * phi), 2)
        if model.sa_sigma_m > 0:  # Selective Availability: smooth, correlated over minutes
            sa = sa_step @ sa + sa_chol @ rng.normal(0.0, 1.0, (2, 2))
        if rng.random() < model.jump_rate_per_min * dt / 60.0:  # constellation change
            sats = int(np.clip(sats + rng.choice([-2, -1, 1, 2]), *model.sats))
            if rng.random() < 0.3:
                offset = np.zeros(2)
            else:
                ang = rng.uniform(0, 2 * math.pi)
                offset = model.jump_max_m * rng.uniform(0.2, 1.0) * np.array(
                    [math.cos(ang), math.sin(ang)])
        if t >= outlier_until and rng.random() < model.outlier_rate_per_min * dt / 60.0:
            outlier_until = t + rng.uniform(*model.outlier_s)
            outlier = _random_vector(rng, model.outlier_m)
        if rng.random() < model.outage_rate_per_min * dt / 60.0:
            no_fix_until = max(no_fix_until, t + rng.uniform(*model.outage_s))
        if tunnel[k]:
            was_tunnel = True
        elif was_tunnel:  # just out of the tunnel: reacquire, corrections still missing
            was_tunnel = False
            no_fix_until = max(no_fix_until, t + rng.uniform(*model.reacquire_s))
            if model.dgps:
                dropout_until = max(dropout_until, t + rng.uniform(*model.dropout_s) / 2)
                dropout_offset = _random_vector(rng, model.dropout_jump_m)
        corrected = False
        if model.dgps:
            if tunnel[k]:
                dropout_until = max(dropout_until, t + 1.0)
            elif t >= dropout_until and rng.random() < model.dropout_rate_per_min * dt / 60:
                dropout_until = t + rng.uniform(*model.dropout_s)
                dropout_offset = _random_vector(rng, model.dropout_jump_m)
            corrected = t >= dropout_until
        valid = not tunnel[k] and t >= no_fix_until
        shown_sats = 0 if tunnel[k] else max(3, sats - (0 if valid else 2))
        hdop = hdop_for(shown_sats) if valid else 99.9
        hdop = round(hdop * float(rng.uniform(0.95, 1.05)), 1) if valid else 99.9
        err = bias + sa[0] + offset + rng.normal(0.0, model.noise_m * hdop / 1.5, 2)
        if t < outlier_until:
            err = err + outlier
        if model.dgps and not corrected:
            err = err + dropout_offset
        quality = (FixQuality.DGPS if corrected else FixQuality.GPS) if valid else \
            FixQuality.INVALID
        speed_true = abs(float(ev[k]))  # course over ground flips when reversing
        track = eh[k] + (math.pi if ev[k] < 0 else 0.0)
        speed_meas = max(0.0, speed_true + rng.normal(0.0, model.speed_noise_mps)) \
            if valid else 0.0
        course = None
        if valid and speed_true > 0.3:
            sigma_deg = min(30.0, 0.3 + 2.0 * model.speed_noise_mps / max(speed_true, 0.3) * 57.3)
            course = (90.0 - math.degrees(track) + rng.normal(0.0, sigma_deg)) % 360.0
            last_course = course
        elif valid:
            course = last_course
        age = None
        if corrected and valid:
            age = round((t + age_phase) % model.correction_interval_s + 0.5, 1)
        latency = latency0 + float(rng.uniform(0.0, jitter))
        host_ns = start_host_ns + round((t + latency) * 1e9)
        epochs.append(GnssEpoch(
            utc_ns=int(utc), host_ns=host_ns, valid=valid, quality=quality,
            x=float(ex[k] + err[0]) if valid else math.nan,
            y=float(ey[k] + err[1]) if valid else math.nan,
            altitude_m=model.altitude_m + 1.5 * float(bias[0] + sa[0, 0]),
            satellites=shown_sats, hdop=hdop, pdop=round(hdop * 1.6, 1) if valid else 99.9,
            vdop=round(hdop * 1.3, 1) if valid else 99.9,
            correction_age_s=age, station_id=model.station_id if age is not None else None,
            speed_mps=speed_meas, course_deg=course,
            error_m=float(np.hypot(*err)) if valid else math.nan))
    return epochs


def _second_order_gauss_markov(sigma_m: float, inv_omega_s: float, dt: float
                                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Exact discrete step of the critically damped second-order Gauss–Markov process
    p̈ = −2ω ṗ − ω² p + w (stationary σ_p = ``sigma_m``, σ_ṗ = ω σ_p): transition matrix and
    the Cholesky factor of its noise covariance over ``dt`` (Van Loan's method with
    :func:`scipy.linalg.expm`). Zero matrices when σ is 0."""
    if sigma_m <= 0:
        return np.eye(2), np.zeros((2, 2))
    from scipy.linalg import expm

    w = 1.0 / inv_omega_s
    a = np.array([[0.0, 1.0], [-w * w, -2.0 * w]])
    q = np.array([[0.0, 0.0], [0.0, 4.0 * w ** 3 * sigma_m ** 2]])  # white-noise intensity
    m = expm(np.block([[-a, q], [np.zeros((2, 2)), a.T]]) * dt)
    step = m[2:, 2:].T
    cov = step @ m[:2, 2:]
    return step, np.linalg.cholesky(0.5 * (cov + cov.T) + 1e-15 * np.eye(2))


def _stationary_draw(sigma_m: float, inv_omega_s: float, rng: np.random.Generator
                     ) -> NDArray[np.float64]:
    """A start of the second-order process from its stationary distribution: rows (position,
    rate), columns the two axes (position and rate are uncorrelated when stationary)."""
    if sigma_m <= 0:
        return np.zeros((2, 2))
    return rng.normal(0.0, 1.0, (2, 2)) * np.array([[sigma_m], [sigma_m / inv_omega_s]])


def _random_vector(rng: np.random.Generator, magnitude: tuple[float, float]
                   ) -> NDArray[np.float64]:
    ang = rng.uniform(0, 2 * math.pi)
    return rng.uniform(*magnitude) * np.array([math.cos(ang), math.sin(ang)])
