"""GNSS plausibility gating and fusion with the odometer (dissertation 8.2.3,
8.2.4, 8.4.4.2).

Why gate at all: undetected small GPS outliers make GPS-aided odometry *worse* than odometry
alone, and HDOP or the correction flag do not catch all of them. The strongest test is the
increment test: over the interval between two fixes the GNSS increment must agree with the
odometer distance to 0.5 m. Fixes that pass calibrate the wheel distance scale; while stopped
(wheels still) the fixes are averaged; during outages the dead-reckoned track bridges. Every
rejected fix becomes a :class:`~vehicle.records.Diagnostic` with the reason, so the user can
find it in ``/diagnostics``.
"""

from __future__ import annotations

import math
from bisect import bisect_left, insort
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

# built by pip install (pyproject.toml)
from matcher.online._kernels import (
    gate_gnss_only,
    gate_heading,
    gate_jump_test,
    gate_receiver_checks,
)
from matcher.online.turn_drift import TurnDrift
from matcher.roadmap.projection import LinearisedProjection
from vehicle.odometry import dead_reckoning
from vehicle.records import Diagnostic, FixQuality, GnssFix

__all__ = ["CORRECTED", "DeadReckoning", "GateConfig", "GatedFix", "GnssGate",
           "tangent_heading"]

#: the differentially corrected (or RTK, PPS) fix qualities: errors of metres, not SA's tens
CORRECTED = frozenset(q for q in FixQuality if q.is_corrected)


@dataclass(frozen=True)
class GateConfig:
    increment_tolerance_m: float = 0.5  # 8.2.3; 0.3 m removes 10 % more fixes for no gain
    adaptive_increment: bool = True  # widen to 3σ of the receiver's increment noise
    increment_memory: int = 30  # fixes over which that noise is estimated
    max_hdop: float = 6.0
    min_satellites: int = 4
    max_correction_age_s: float = 60.0
    require_correction: bool = False  # DGPS-only mode: reject uncorrected fixes
    max_speed_mps: float = 70.0  # GNSS-only jump test: implied speed between fixes
    gnss_only_increment_m: float = 8.0  # GNSS-only: increment vs Doppler speed × Δt
    dr_tolerance_m: float = 3.0  # continuous check against dead reckoning …
    dr_tolerance_per_m: float = 0.03  # … growing with the distance bridged
    standstill_distance_m: float = 0.02  # wheel distance per interval below which we stand
    # how long fixes with good increments must disagree with the dead reckoning before the
    # gate re-anchors on them: long after a rejected jump (the solution jumped and kept good
    # increments), short when the disagreement grew gradually (the dead reckoning drifted:
    # unknown gyro bias, a poor start heading). Seconds, not fixes: at 10 Hz ten fixes are
    # one second, shorter than a multipath or correction glitch lasts
    reanchor_after_s: float = 9.0
    reanchor_after_drift_s: float = 4.0
    scale_min_increment_m: float = 2.0  # calibrate the wheel scale only on real motion
    scale_memory_m: float = 5_000.0  # exponential memory of the scale estimate
    # user equivalent range error by fix quality (m), times the HDOP for a fix's σ (8.2.3)
    uere_dgps_m: float = 1.5
    uere_rtk_fixed_m: float = 0.05
    uere_rtk_float_m: float = 0.5
    uere_pps_m: float = 1.5
    uere_other_m: float = 5.0  # uncorrected GPS and any other quality
    #: heading sources (8.2.3): a chord between fixes shorter than this is no direction (m); its
    #: σ is the increment noise over its length (this noise until the noise is measured, and at
    #: least the floor, m); a course over ground below this speed is none (m/s); its σ is
    #: a floor plus the speed noise over the speed (rad, m/s)
    min_chord_m: float = 1.0
    default_chord_noise_m: float = 0.5
    min_chord_noise_m: float = 0.05
    min_course_speed_mps: float = 3.0
    course_sigma_rad: float = math.radians(1.0)
    course_sigma_mps: float = 0.2
    #: the course's speed term for an uncorrected fix (m/s): SA dithers the satellite clocks,
    #: and the Doppler velocity with them, about three times a corrected receiver's speed
    #: noise (0.3 m/s against 0.1 m/s); with the corrected term the heading the wheels'
    #: drift is learnt from claimed half its error, and the drift filter locked on a wrong
    #: value within the first hundred metres
    course_sigma_mps_uncorrected: float = 0.6
    #: the odometry heading's drift per metre (:class:`~matcher.online.turn_drift.TurnDrift`):
    #: prior σ (rad/m: a 1.5 % left/right wheel scale difference on a 1.5 m track), random
    #: walks of the initial heading (rad²/m: a gyro's or the wheels' 1 % scale error in every
    #: turn) and of the drift ((rad/m)²/m: tyre pressure and wear), the gate on a heading's
    #: innovation (σ multiples), and the fixes' heading σ above which it is no evidence (rad)
    drift_prior_per_m: float = 0.01
    drift_d0_walk: float = 1e-5
    drift_walk: float = 1e-10
    drift_gate_sigmas: float = 4.0
    drift_max_heading_sigma: float = 0.1


class GatedFix(NamedTuple):
    """A fix that passed the gate, in the map plane, with what the gate learned about it.
    (Immutable; a named tuple, not a frozen dataclass: made for every accepted fix, and a
    frozen dataclass's ``__init__`` costs four times as much.)"""

    t_ns: int
    x: float
    y: float
    fix: GnssFix
    standstill: bool
    heading: float | None  # fused tangent heading [rad, ccw from east], None if unknown
    sigma_m: float  # assumed horizontal σ


def tangent_heading(chord: float, alpha: float) -> float:
    """Tangent direction at the end of an interval from its chord direction (8.2.3).

    On a circular arc that turns by α (counter-clockwise positive, from the wheels' Δφ) the
    tangent at the end point is the chord direction plus α/2 (the printed form with a minus
    sign uses clockwise angles).
    """
    return chord + 0.5 * alpha


def _sinc_half(alpha: float) -> float:
    """Chord/arc ratio of an arc turning by α: sin(α/2)/(α/2)."""
    half = 0.5 * alpha
    return math.sin(half) / half if abs(half) > 1e-9 else 1.0


class DeadReckoning:
    """The gate's dead-reckoned pose and the distance bridged since the last accepted fix;
    :meth:`GnssGate.odometry_many` moves it on with chord headings
    (:func:`vehicle.odometry.dead_reckoning`, Czommer 2000 §5.1, §8.2). Bridges GNSS outages."""

    __slots__ = ("distance", "phi", "x", "y")

    def __init__(self, x: float = 0.0, y: float = 0.0, phi: float = 0.0) -> None:
        self.x, self.y, self.phi = x, y, phi
        self.distance = 0.0

    def reset(self, x: float, y: float, phi: float | None = None) -> None:
        self.x, self.y = x, y
        if phi is not None:
            self.phi = phi
        self.distance = 0.0


@dataclass(slots=True)
class _Interval:
    """Odometer motion since the previous fix."""

    distance: float = 0.0  # signed wheel distance (unscaled)
    dphi: float = 0.0
    steps: int = 0


@dataclass
class GnssGate:
    """Feed odometry with :meth:`odometry` and fixes with :meth:`fix`; read the verdicts.

    ``to_xy`` projects (lon, lat) to the map plane. Without odometry the gate falls back to
    the receiver's own checks, a jump test and the Doppler-speed increment test.
    """

    to_xy: object
    config: GateConfig = field(default_factory=GateConfig)
    source: str = "matcher"
    wheel_scale: float = 1.0
    diagnostics: list[Diagnostic] = field(default_factory=list)
    accepted: int = 0
    rejected: int = 0
    #: re-anchorings on fixes that jumped and kept good increments since (a parallel offset
    #: at a constellation change, 8.2.3): the offset learnt before it is stale
    offset_steps: int = 0
    #: the last such step (m, map plane): how far the fixes' parallel offset moved, the
    #: jumped fix less the dead reckoning from the fix accepted just before it
    offset_step_xy: tuple[float, float] = (0.0, 0.0)
    #: the wheel distance (scaled, m) the dead reckoning bridged from the accepted fix before
    #: the last accepted one to it: the odometer's length of the fix-to-fix displacement,
    #: which across an outage or a run of refused fixes spans a stretch of road whose chord,
    #: not its direction at the end, the displacement is to be compared with (8.2.3: the
    #: increments are good even when the positions are not)
    bridged_m: float = 0.0

    def __post_init__(self) -> None:
        self._interval = _Interval()
        self._have_odometry = False
        self._since = _Interval()  # odometry since the last accepted fix
        self._step = _Interval()  # odometry since the previous valid fix
        #: the previous fix that passed the receiver checks: time, x, y, corrected
        self._prev_fix: tuple[int, float, float, bool] | None = None
        self._consecutive = False  # no fix rejected since the last accepted one
        self._agreeing = 0  # consecutive fixes passing the increment test …
        self._agreeing_since: int | None = None  # … since this fix time (ns)
        self._dr_heading_known = False  # no DR check before the first fused heading
        self._heading_sigma = math.pi  # σ of the fused heading at the last accepted fix
        self._jump_seen = False  # a jump was rejected since the last accepted fix
        #: the first such jump: its fix less the dead-reckoned position then (m)
        self._jump_xy = (0.0, 0.0)
        #: σ of the heading rate fed with the odometry (rad/s): the owner lowers it once the
        #: gyro bias is known (default: an automotive gyro's 0.5 °/s unknown bias)
        self.heading_rate_sigma = math.radians(0.5)
        self._increment_noise: deque[float] = deque()
        # the same differences kept sorted, so their median is an index (see _increment_sigma)
        self._increment_sorted: list[float] = []
        self._increment_sigma_cache: float | None = None  # see _increment_sigma
        self._last_accepted: GatedFix | None = None
        self._dr = DeadReckoning()
        self._scale_num = 0.0
        self._scale_den = 0.0
        self._still: list[tuple[float, float]] = []
        c = self.config
        #: the odometry heading's drift per metre, taken out of every step (see TurnDrift),
        #: and the uncorrected cumulative odometry heading and wheel distance it is fitted on;
        #: learnt while the heading comes from the wheels: the owner clears ``learn_drift``
        #: when it is a gyro's (whose bias is per second, not per metre: measured at
        #: standstill instead)
        self.drift = TurnDrift(c.drift_prior_per_m)
        self.learn_drift = True
        self._odo_phi = 0.0
        self._odo_s = 0.0
        self._uere_m = {FixQuality.DGPS: c.uere_dgps_m, FixQuality.RTK_FIXED: c.uere_rtk_fixed_m,
                        FixQuality.RTK_FLOAT: c.uere_rtk_float_m, FixQuality.PPS: c.uere_pps_m}
        #: FixQuality.is_corrected and INVALID held here: an enum member looked up through its
        #: class costs more than the rest of a fix's receiver checks (measured at 10 Hz)
        self._corrected = CORRECTED
        self._invalid = FixQuality.INVALID
        self._params_of: GateConfig | None = None  # see _kernel_params
        self._params: tuple = ()
        self._uncorrected_params: tuple = ()  # the same for an uncorrected fix's heading

    # ------------------------------------------------------------------ inputs

    def odometry(self, ds: float, dphi: float) -> None:
        """One odometry step (unscaled wheel distance, heading change)."""
        self.odometry_many([ds], [dphi], 0, 1)

    def odometry_many(self, ds: list[float], dphi: list[float], lo: int, hi: int) -> None:
        """:meth:`odometry` for each (ds, dphi) of rows ``lo:hi`` in turn: the interval's sums
        and the dead reckoning with chord headings, in one compiled loop. The engine hands the
        gate every wheel step (15,000 in a five-minute drive), a few per fix, as a row range
        of its history (no copies)."""
        if hi <= lo:
            return
        interval, dr = self._interval, self._dr
        distance, turn, x, y, phi, driven, self._odo_phi, self._odo_s = dead_reckoning(
            ds, dphi, lo, hi, (interval.distance, interval.dphi, dr.x, dr.y, dr.phi,
                               dr.distance, self._odo_phi, self._odo_s), self.wheel_scale,
            self.drift.per_m if self.learn_drift else 0.0)
        self._have_odometry = True
        interval.distance, interval.dphi = distance, turn
        interval.steps += hi - lo
        dr.x, dr.y, dr.phi, dr.distance = x, y, phi, driven

    @property
    def wheel_distance(self) -> float:
        """Unscaled wheel distance (|ds| summed) of all odometry so far: the drift's abscissa."""
        return self._odo_s

    @property
    def last_accepted(self) -> GatedFix | None:
        """The last fix the gate accepted: the dead reckoning's anchor."""
        return self._last_accepted

    @property
    def heading_known(self) -> bool:
        """True once a fused heading has anchored the dead reckoning."""
        return self._dr_heading_known

    @property
    def dead_reckoned(self) -> tuple[float, float, float]:
        """Current (x, y, heading) of the GNSS-aided dead reckoning (bridges outages)."""
        return self._dr.x, self._dr.y, self._dr.phi

    @property
    def increment_tolerance_m(self) -> float:
        """The increment test's bound: 0.5 m (8.2.3) for a receiver whose increments are as good
        as the dissertation's; a noisier one (white position noise of a metre or more) would
        lose nearly every fix at 0.5 m, so the bound widens to three robust σ of the recent
        increment differences — jumps of tens of metres are still caught."""
        cfg = self.config
        if not cfg.adaptive_increment or len(self._increment_noise) < 3:
            return cfg.increment_tolerance_m
        return max(cfg.increment_tolerance_m, 3.0 * self._increment_sigma())

    def _add_increment_noise(self, difference: float) -> None:
        """One more increment difference into the last ``increment_memory`` (a FIFO, and the
        same values sorted: at 10 Hz a median by sorting 30 values per fix cost as much as the
        rest of the gate's test)."""
        noise, ordered = self._increment_noise, self._increment_sorted
        if self.config.increment_memory <= 0:
            return
        if len(noise) >= self.config.increment_memory:
            del ordered[bisect_left(ordered, noise.popleft())]
        noise.append(difference)
        insort(ordered, difference)
        self._increment_sigma_cache = None

    def _increment_sigma(self) -> float:
        """Robust σ (1.4826 × median) of the recent increment differences |Δp| − odometer:
        the increment test's bound, the chord headings' σ and the wheel-scale debiasing all
        use it, up to three times a fix, so it is computed once per new difference. The
        median as :func:`statistics.median` forms it (the middle value, or the mean of the two
        middle ones as (a + b) / 2)."""
        if self._increment_sigma_cache is None:
            ordered = self._increment_sorted
            n = len(ordered)
            i = n // 2
            median = ordered[i] if n % 2 == 1 else (ordered[i - 1] + ordered[i]) / 2
            self._increment_sigma_cache = 1.4826 * median
        return self._increment_sigma_cache

    def dead_reckoning_tolerance_m(self, t_ns: int, floor_m: float | None = None) -> float:
        """How far the dead-reckoned position may be from the truth at host time ``t_ns``:
        ``floor_m`` (default ``dr_tolerance_m``) plus the growth with the distance bridged
        since the last accepted fix and, for a heading-rate error ε, ½·ε·t·d."""
        cfg = self.config
        bridged = self._dr.distance
        last = self._last_accepted
        elapsed = (t_ns - last.t_ns) * 1e-9 if last is not None else 0.0
        # a heading-rate error ε turns the dead reckoning by ε·t, which puts it ½·ε·t·d off
        # after d metres: with an unknown gyro bias that soon exceeds any fixed bound
        floor = cfg.dr_tolerance_m if floor_m is None else max(cfg.dr_tolerance_m, floor_m)
        return (floor + cfg.dr_tolerance_per_m * bridged
                + 0.5 * self.heading_rate_sigma * elapsed * bridged)

    def _check_dr(self, fix: GnssFix, x: float, y: float) -> bool:
        """Continuous plausibility check against the dead reckoning (integrity: 8.4.4.2, ch. 9)."""
        off = math.hypot(x - self._dr.x, y - self._dr.y)
        bridged = self._dr.distance
        tol = self.dead_reckoning_tolerance_m(fix.t_ns, 2.0 * self._sigma(fix))
        if off > tol:
            self._reject(fix, "gnss_dr_inconsistent", f"{off:.1f} m from the dead-reckoned "
                         f"position (tolerance {tol:.1f} m)", offset_m=off, bridged_m=bridged)
            return False
        return True

    def _reject(self, fix: GnssFix, kind: str, message: str, **detail: object) -> None:
        if kind != "gnss_dr_inconsistent":
            self._agreeing = 0
        self._consecutive = False
        self.rejected += 1
        if len(self.diagnostics) < 100_000:
            self.diagnostics.append(Diagnostic(
                fix.t_ns, self.source, kind,
                f"GNSS fix at t_ns={fix.t_ns} ({fix.lat:.7f}, {fix.lon:.7f}) rejected: {message}",
                {"port": fix.port, **detail}))

    def drain_diagnostics(self) -> list[Diagnostic]:
        out, self.diagnostics = self.diagnostics, []
        return out

    # ------------------------------------------------------------------ the gate

    def fix(self, fix: GnssFix) -> GatedFix | None:
        """Verdict on one fix: the gated fix, or None (and a diagnostic) when rejected."""
        if not self._have_odometry:
            return self._fix_gnss_only(fix)
        cfg = self.config
        interval, self._interval = self._interval, _Interval()
        # odometry since the last *accepted* fix: an outlier must not poison the next test
        self._since.distance += interval.distance
        self._since.dphi += interval.dphi
        self._since.steps += interval.steps
        self._step.distance += interval.distance
        self._step.dphi += interval.dphi
        self._step.steps += interval.steps
        interval = self._since
        checked = self._receiver_checks(fix)
        if checked is None:
            return None
        x, y, corrected = checked

        last = self._last_accepted
        odo = self._have_odometry and interval.steps > 0
        standstill = odo and abs(interval.distance) < cfg.standstill_distance_m
        prev, step = self._prev_fix, self._step
        self._prev_fix, self._step = (fix.t_ns, x, y, corrected), _Interval()
        if last is not None and fix.t_ns > last.t_ns:
            d_gnss = math.hypot(x - last.x, y - last.y)
            dt = (fix.t_ns - last.t_ns) * 1e-9
            if odo:
                # increment test (8.2.3) between consecutive fixes, against the chord of the
                # driven arc s·sinc(α/2) (exact on a circle)
                d_step = math.hypot(x - prev[1], y - prev[2]) if prev is not None else 0.0
                d_odo = abs(step.distance) * self.wheel_scale * _sinc_half(step.dphi)
                if prev is not None and not standstill:
                    self._add_increment_noise(abs(d_step - d_odo))
                if prev is not None and not standstill and \
                        abs(d_step - d_odo) > self.increment_tolerance_m:
                    if not self._jump_seen:  # the jump, against a dead reckoning 1 s old
                        self._jump_xy = (x - self._dr.x, y - self._dr.y)
                    self._jump_seen = True
                    self._reject(fix, "gnss_increment", f"increment {d_step:.2f} m vs odometer "
                                 f"{d_odo:.2f} m", gnss_m=d_step, odometer_m=d_odo)
                    return None
                # integrity: a jumped solution keeps good increments, so also check the
                # position against the dead reckoning from the last accepted fix; but when
                # many consecutive fixes agree with each other and the odometer and only the
                # dead reckoning disagrees, it is the dead reckoning (gyro bias, heading) that
                # drifted: re-anchor on GNSS rather than bridge forever
                if prev is not None and not standstill:
                    if not self._agreeing:
                        self._agreeing_since = fix.t_ns
                    self._agreeing += 1
                # corrected fixes again after uncorrected ones the dead reckoning had to
                # take (a long DGPS drop-out, 8.4.4.2): two in a row with a good increment
                # are better than a dead reckoning anchored on an SA-era solution
                upgrade = corrected and prev is not None and prev[3] and \
                    last.fix.quality not in self._corrected
                if upgrade and not standstill and self._dr_heading_known and \
                        math.hypot(x - self._dr.x, y - self._dr.y) > \
                        self.dead_reckoning_tolerance_m(fix.t_ns, 2.0 * self._sigma(fix)):
                    self.diagnostics.append(Diagnostic(
                        fix.t_ns, self.source, "gnss_reanchor", "corrected fixes again after "
                        "uncorrected ones: re-anchored on them", {"port": fix.port}))
                if not standstill and self._dr_heading_known and not upgrade and \
                        not self._check_dr(fix, x, y):
                    # never re-anchor an uncorrected solution against a corrected past: a
                    # DGPS correction drop-out jumps 45–70 m and stays (8.4.4.2)
                    downgrade = last.fix.quality in self._corrected and not corrected
                    needed = cfg.reanchor_after_s if self._jump_seen else \
                        cfg.reanchor_after_drift_s
                    agreed_s = 0.0 if not self._agreeing else \
                        (fix.t_ns - self._agreeing_since) * 1e-9
                    if agreed_s < needed or downgrade:
                        return None
                    self.diagnostics.append(Diagnostic(
                        fix.t_ns, self.source, "gnss_reanchor", f"{self._agreeing} consistent "
                        f"fixes over {agreed_s:.1f} s disagree with dead reckoning: "
                        "re-anchored on GNSS", {"port": fix.port}))
                    self.rejected -= 1  # counted by _check_dr, but accepted after all
                    if self._jump_seen:  # the solution jumped and stayed: a new offset
                        self.offset_steps += 1
                        self.offset_step_xy = self._jump_xy
                if d_odo >= cfg.scale_min_increment_m and self._consecutive:
                    self._calibrate(self._debiased_increment(d_step),
                                    abs(step.distance) * _sinc_half(step.dphi))
            elif not self._jump_test(fix, d_gnss, dt):
                return None
        heading = self._heading(fix, x, y, prev, step, standstill)
        if standstill:
            self._still.append((x, y))
            x = sum(p[0] for p in self._still) / len(self._still)
            y = sum(p[1] for p in self._still) / len(self._still)
        else:
            self._still.clear()
        sigma = self._sigma(fix)
        gated = GatedFix(fix.t_ns, x, y, fix, standstill, heading, sigma)
        self._consecutive = True
        self._agreeing = 0
        self._jump_seen = False
        self._since = _Interval()
        self._last_accepted = gated
        self.bridged_m = self._dr.distance
        self._dr.reset(x, y, heading)
        self._dr_heading_known |= heading is not None
        self.accepted += 1
        return gated

    def _kernel_params(self) -> tuple:
        """The configuration's numbers as the compiled gate reads them (``_kernels.c``,
        section 6), made again only when the configuration is replaced."""
        c = self.config
        if self._params_of is not c:
            self._params = self._params_with(c, c.course_sigma_mps)
            # the same for an uncorrected fix's heading (its course's noise, see GateConfig)
            self._uncorrected_params = self._params_with(c, c.course_sigma_mps_uncorrected)
            self._params_of = c
        return self._params

    @staticmethod
    def _params_with(c: GateConfig, course_sigma_mps: float) -> tuple:
        """The compiled gate's parameter tuple, in ``_kernels.c``'s order, with the course's
        noise ``course_sigma_mps`` (corrected and uncorrected fixes differ only there)."""
        return (c.min_satellites, c.max_hdop, c.max_correction_age_s, c.require_correction,
                c.max_speed_mps, c.gnss_only_increment_m, c.default_chord_noise_m,
                c.min_chord_noise_m, c.min_chord_m, c.min_course_speed_mps, c.course_sigma_rad,
                course_sigma_mps, c.uere_other_m, c.drift_max_heading_sigma, c.drift_d0_walk,
                c.drift_walk, c.drift_gate_sigmas, GatedFix, LinearisedProjection.to_xy)

    def _receiver_checks(self, fix: GnssFix) -> tuple[float, float, bool] | None:
        """The receiver's own verdicts (no fix, satellites, HDOP, correction age, DGPS
        required): (x, y, corrected) in the map plane, or None with the rejection recorded.
        Compiled (``_kernels.gate_receiver_checks``)."""
        got = gate_receiver_checks(self, fix, self._kernel_params())
        if type(got) is int:
            self._receiver_rejected(fix, got)
            return None
        return got

    def _receiver_rejected(self, fix: GnssFix, code: int) -> None:
        """The diagnostic of a failed receiver check (the compiled checks' code)."""
        cfg = self.config
        if code == 1:
            self._reject(fix, "gnss_invalid", "receiver reports no fix")
        elif code == 2:
            self._reject(fix, "gnss_satellites", f"{fix.satellites} satellites < "
                         f"{cfg.min_satellites}", satellites=fix.satellites)
        elif code == 3:
            self._reject(fix, "gnss_hdop", f"HDOP {fix.hdop:.1f} > {cfg.max_hdop}",
                         hdop=fix.hdop)
        elif code == 4:
            self._reject(fix, "gnss_correction_age", f"correction {fix.correction_age_s:.0f} s "
                         f"old", correction_age_s=fix.correction_age_s)
        else:
            self._reject(fix, "gnss_no_correction", "no DGPS correction received")

    def _jump_test(self, fix: GnssFix, d_gnss: float, dt: float) -> bool:
        """Without odometry over the interval: the implied speed, and the increment against
        the receiver's Doppler speed × Δt when it gives one; False with the rejection
        recorded. Compiled (``_kernels.gate_jump_test``, the test of every fix before any
        odometry too)."""
        got = gate_jump_test(fix, d_gnss, dt, self._kernel_params())
        if got is None:
            return True
        self._jump_rejected(fix, *got)
        return False

    def _jump_rejected(self, fix: GnssFix, code: int, d_gnss: float, value: float) -> None:
        """The diagnostic of a failed jump (code 6, ``value`` the Δt) or Doppler increment
        test (code 7, ``value`` the expected increment)."""
        if code == 6:
            self._reject(fix, "gnss_jump", f"jump of {d_gnss:.0f} m in {value:.1f} s",
                         gnss_m=d_gnss, dt_s=value)
        else:
            self._reject(fix, "gnss_increment", f"increment {d_gnss:.1f} m vs "
                         f"Doppler {value:.1f} m", gnss_m=d_gnss, doppler_m=value)

    def _fix_gnss_only(self, fix: GnssFix) -> GatedFix | None:
        """:meth:`fix` before any odometry came (GNSS only): the same tests and numbers, in a
        short path (every odometry interval is zero, there is no increment noise, no standstill
        and no dead-reckoning check; this runs for every fix of a GNSS-only drive). Compiled
        (``_kernels.gate_gnss_only``: the receiver checks, the jump test, the heading)."""
        got = gate_gnss_only(self, fix, self._kernel_params())
        if type(got) is GatedFix:
            return got
        self._rejected(fix, *got)
        return None

    def _rejected(self, fix: GnssFix, code: int, d_gnss: float, value: float) -> None:
        """The diagnostic of a fix the compiled GNSS-only step refused: its code (1–5 the
        receiver checks, 6–7 the jump tests) and numbers."""
        if code < 6:
            self._receiver_rejected(fix, code)
        else:
            self._jump_rejected(fix, code, d_gnss, value)

    def _heading(self, fix: GnssFix, x: float, y: float, prev: tuple[int, float, float] | None,
                 step: _Interval, standstill: bool) -> float | None:
        """Fused tangent heading (8.2.3): the dead-reckoned heading, the chord from the previous
        fix plus α/2 of the wheels' or gyro's turn over that interval, and the receiver's
        course, each weighted by its variance; the last heading while standing. With
        ``learn_drift``, the fixes' own heading (chord from the last accepted fix, course;
        variance weighted) is one observation of the odometry heading's drift. Compiled
        (``_kernels.gate_heading``).

        Weighting, not picking the first usable one, because at a high fix rate the chord is
        a few decimetres, as long as the position noise, and points anywhere (its error is
        about noise/length), while the gyro-propagated heading drifts only by the heading-rate
        error since the last fix."""
        params = self._kernel_params()
        if fix.quality not in self._corrected:
            params = self._uncorrected_params
        return gate_heading(self, fix, x, y, prev, step.steps, step.dphi, standstill, params)

    @property
    def scale_calibrated(self) -> bool:
        """True once enough accepted increments have fixed the wheel scale."""
        return self._scale_den > 50.0

    def _calibrate(self, d_gnss: float, d_wheel: float) -> None:
        """Wheel distance scale from accepted GNSS increments (8.2.3), exponential memory."""
        keep = math.exp(-d_wheel / self.config.scale_memory_m)
        self._scale_num = keep * self._scale_num + d_gnss
        self._scale_den = keep * self._scale_den + d_wheel
        if self.scale_calibrated:  # enough road for a meaningful ratio
            self.wheel_scale = self._scale_num / self._scale_den

    def _debiased_increment(self, norm: float) -> float:
        """The GNSS increment's length without its noise bias. Cross-track noise only ever
        lengthens |Δp| (by σ²/2d: 0.4 % at DGPS noise and 1 Hz in town), and that bias would
        go straight into the wheel scale; E|Δp|² = d² + σ², with σ the increments' robust
        scatter against the odometer (the increment test's own statistic)."""
        if len(self._increment_noise) < 10:
            return norm
        sigma = self._increment_sigma()
        return math.sqrt(max(norm * norm - sigma * sigma, 0.0))

    def uere(self, fix: GnssFix) -> float:
        """The fix's UERE (m, the horizontal σ at HDOP 1) for its quality."""
        return self._uere_m.get(fix.quality, self.config.uere_other_m)

    def _sigma(self, fix: GnssFix) -> float:
        return self.uere(fix) * (fix.hdop if fix.hdop is not None and fix.hdop > 0 else 1.5)

