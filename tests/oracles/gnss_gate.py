"""The GNSS gate's per-fix work in plain Python, as ``matcher/online/gating.py`` had it before
``matcher/online/_kernels.c`` (section 6) took it over: the oracle
``tests/online/test_gnss_gate_oracle.py`` checks the C against, bit for bit. Functions of a
:class:`~matcher.online.gating.GnssGate` (its state, its ``_reject`` and ``drift``)."""

from __future__ import annotations

import math

from matcher.online.gating import GatedFix, GnssGate, _Interval, tangent_heading
from vehicle.records import GnssFix


def _fuse_headings(heading: float, sigma: float, measured: list[tuple[float, float]]
                   ) -> tuple[float, float]:
    """``heading`` (σ ``sigma``) updated by each (heading, σ) of ``measured`` in turn,
    variance-weighted on the circle (rad): the fused heading and its σ."""
    for h, sig in measured:
        gain = sigma * sigma / (sigma * sigma + sig * sig)
        heading += gain * math.remainder(h - heading, math.tau)
        sigma = sigma * sig / math.hypot(sigma, sig)
    return heading, sigma


def receiver_checks(gate: GnssGate, fix: GnssFix) -> tuple[float, float, bool] | None:
    """The receiver's own verdicts (no fix, satellites, HDOP, correction age, DGPS
    required): (x, y, corrected) in the map plane, or None with the rejection recorded."""
    cfg = gate.config
    if fix.quality == gate._invalid or (fix.mode is not None and fix.mode < 2) or \
            not (math.isfinite(fix.lat) and math.isfinite(fix.lon)):
        gate._reject(fix, "gnss_invalid", "receiver reports no fix")
        return None
    x, y = gate.to_xy(fix.lon, fix.lat)
    if fix.satellites is not None and fix.satellites < cfg.min_satellites:
        gate._reject(fix, "gnss_satellites", f"{fix.satellites} satellites < "
                     f"{cfg.min_satellites}", satellites=fix.satellites)
        return None
    if fix.hdop is not None and fix.hdop > cfg.max_hdop:
        gate._reject(fix, "gnss_hdop", f"HDOP {fix.hdop:.1f} > {cfg.max_hdop}", hdop=fix.hdop)
        return None
    corrected = fix.quality in gate._corrected
    if corrected and fix.correction_age_s is not None and \
            fix.correction_age_s > cfg.max_correction_age_s:
        gate._reject(fix, "gnss_correction_age", f"correction {fix.correction_age_s:.0f} s "
                     f"old", correction_age_s=fix.correction_age_s)
        return None
    if cfg.require_correction and not corrected:
        gate._reject(fix, "gnss_no_correction", "no DGPS correction received")
        return None
    return float(x), float(y), corrected


def jump_test(gate: GnssGate, fix: GnssFix, d_gnss: float, dt: float) -> bool:
    """Without odometry over the interval: the implied speed, and the increment against
    the receiver's Doppler speed × Δt when it gives one; False with the rejection
    recorded."""
    cfg = gate.config
    if d_gnss / dt > cfg.max_speed_mps:
        gate._reject(fix, "gnss_jump", f"jump of {d_gnss:.0f} m in {dt:.1f} s",
                     gnss_m=d_gnss, dt_s=dt)
        return False
    if fix.speed_mps is not None:
        expect = fix.speed_mps * dt
        if abs(d_gnss - expect) > max(cfg.gnss_only_increment_m, 0.5 * expect):
            gate._reject(fix, "gnss_increment", f"increment {d_gnss:.1f} m vs "
                         f"Doppler {expect:.1f} m", gnss_m=d_gnss, doppler_m=expect)
            return False
    return True


def fix_gnss_only(gate: GnssGate, fix: GnssFix) -> GatedFix | None:
    """:meth:`fix` before any odometry came (GNSS only): the same tests and numbers, in a
    short path (every odometry interval is zero, there is no increment noise, no standstill
    and no dead-reckoning check; this runs for every fix of a GNSS-only drive)."""
    if (checked := receiver_checks(gate, fix)) is None:
        return None
    cfg, hdop, (x, y, corrected) = gate.config, fix.hdop, checked
    last = gate._last_accepted
    t_ns = fix.t_ns
    prev = gate._prev_fix
    gate._prev_fix = (t_ns, x, y, corrected)
    if last is not None and t_ns > last.t_ns:
        d_gnss = math.hypot(x - last.x, y - last.y)
        if not jump_test(gate, fix, d_gnss, (t_ns - last.t_ns) * 1e-9):
            return None
    heading = fused_heading(gate, fix, x, y, prev, gate._step, False, odometry=False)
    if gate._still:
        gate._still.clear()
    uere = gate._uere_m.get(fix.quality, cfg.uere_other_m)  # _sigma
    gated = GatedFix(t_ns, x, y, fix, False, heading,
                     uere * (hdop if hdop is not None and hdop > 0 else 1.5))
    gate._consecutive = True
    gate._agreeing = 0
    gate._jump_seen = False
    gate._last_accepted = gated
    gate._dr.reset(x, y, heading)
    gate._dr_heading_known |= heading is not None
    gate.accepted += 1
    return gated


def fused_heading(gate: GnssGate, fix: GnssFix, x: float, y: float,
                  prev: tuple[int, float, float] | None,
             step: _Interval, standstill: bool, odometry: bool = True) -> float | None:
    """Fused tangent heading (8.2.3): the dead-reckoned heading, the chord from the previous
    fix plus α/2 of the wheels' or gyro's turn over that interval, and the receiver's
    course, each weighted by its variance; the last heading while standing. With odometry
    an uncorrected fix's course has SA's Doppler noise (GNSS only: the corrected one's).

    Weighting, not picking the first usable one, because at a high fix rate the chord is
    a few decimetres, as long as the position noise, and points anywhere (its error is
    about noise/length), while the gyro-propagated heading drifts only by the heading-rate
    error since the last fix."""
    last = gate._last_accepted
    if standstill:
        return None if last is None else last.heading
    measured: list[tuple[float, float]] = []  # (heading, σ) in rad
    chord_noise = gate._increment_sigma() if len(gate._increment_noise) >= 3 else \
        gate.config.default_chord_noise_m
    chord_noise = max(chord_noise, gate.config.min_chord_noise_m)
    if prev is not None and step.steps > 0:
        dx, dy = x - prev[1], y - prev[2]
        chord = math.hypot(dx, dy)
        if chord >= gate.config.min_chord_m:
            measured.append((tangent_heading(math.atan2(dy, dx), step.dphi),
                             chord_noise / chord))
    elif last is not None and prev is not None and prev[0] == last.t_ns:
        dx, dy = x - last.x, y - last.y
        chord = math.hypot(dx, dy)
        if chord >= gate.config.min_chord_m:
            measured.append((math.atan2(dy, dx), chord_noise / chord))
    speed = fix.speed_mps or 0.0
    if fix.course_deg is not None and speed > gate.config.min_course_speed_mps:
        corrected = fix.quality.is_corrected or not odometry
        per_mps = gate.config.course_sigma_mps if corrected else \
            gate.config.course_sigma_mps_uncorrected  # SA's Doppler noise
        measured.append((math.radians(90.0 - fix.course_deg),
                         gate.config.course_sigma_rad + per_mps / speed))
    if not measured:
        return None
    if gate.learn_drift and prev is not None and last is not None and \
            prev[0] == last.t_ns:
        learn_drift(gate, measured)
    if gate._dr_heading_known and last is not None:
        elapsed = (fix.t_ns - last.t_ns) * 1e-9
        heading = gate._dr.phi
        sigma = gate._heading_sigma + gate.heading_rate_sigma * elapsed
    else:
        heading, sigma = measured.pop(0)
    heading, sigma = _fuse_headings(heading, sigma, measured)
    gate._heading_sigma = sigma
    return math.remainder(heading, math.tau)


def learn_drift(gate: GnssGate, measured: list[tuple[float, float]]) -> None:
    """The fixes' own heading (chord from the last accepted fix, course; variance
    weighted) as one observation of the odometry heading's drift."""
    heading, sigma = _fuse_headings(*measured[0], measured[1:])
    cfg = gate.config
    if sigma <= cfg.drift_max_heading_sigma:
        gate.drift.update(gate._odo_phi, gate._odo_s, heading, sigma, cfg.drift_d0_walk,
                          cfg.drift_walk, cfg.drift_gate_sigmas)
