"""The online map matcher: one engine for the car and for files (dissertation ch. 6, §8.2).

Per epoch (an accepted GNSS fix, or every ``dr_epoch_m`` of dead reckoning while GNSS is out):

1. advance every route alternative by the measured distance (scaled odometer, or the GNSS
   increment without CAN), branching at every junction ahead (§6.3 online form);
2. match each alternative over the sliding window — the fix against the route near the
   expected arclength (coordinate residuals, the translation baseline) — and, for the best one,
   the measured heading or curvature profile of the last ``window_m`` metres against the
   route's profile (4-parameter fit, 6.1.2), which fixes the along-track position once the
   window holds two curves (to decimetres where the car follows the digitised line; a car
   that keeps its lane and rounds corners departs from it by metres at every junction
   turn); between accepted fixes (an outage, or fixes the gate refuses) the
   GNSS-anchored dead reckoning stands in for them (8.2.4): routes far from it are excluded,
   and when none is near it the candidate set starts afresh around it. Uncorrected fixes
   (SA, multipath) with odometry are matched with each route's own estimate of their
   slowly varying offset removed (§6.2 translation, recursive form), and place the car
   across the road only: along it the odometer and the profiles do;
3. decide (§8.4.3): relative accuracy p = (σ0(i) − σ0(min)) / σ0(min); exclude an alternative
   at p ≥ 50 % (profile methods) or 30 % (coordinate methods) once it has been driven for
   ``min_evidence_m``; "undecided" while rivals on other edges survive;
4. emit one :class:`MatchedPosition`.

At high GNSS rates a fix within ``light_epoch_m`` (10 m, 0.9 s of fix epochs) of the last full
epoch gets a light epoch instead: gated as every fix, then that epoch's result carried forward
by the odometer (one output per fix all the same); at 1 Hz every fix gets a full epoch.

Memory is bounded however long the drive: residual windows and the measured profile are
trimmed to ``window_m``; the alternatives are capped at ``max_alternatives``; only the edge
history (one int per driven edge) grows.

``method``: ``auto`` = curvature image when the yaw sensor has a bias, heading image otherwise,
and the coordinate match while the window holds fewer than two curves; ``heading``,
``curvature``, ``coordinates`` force one. The gyro bias is measured whenever the wheels stand
still (ZUPT, 8.2.3) and then removed from the heading, so "has a bias" means "has a bias we do not
know yet": until the first standstill the curvature image runs (its offset b absorbs the bias
and a left/right wheel scale difference alike).
Without CAN (GNSS only) the coordinate match is the method.

Autonomous start (``EngineConfig.start``, §6.3): the candidate set is placed at construction,
one start position every 5 m on every road element in the capture circle (both directions:
the car's own sensors give no absolute heading), and epochs come every ``dr_epoch_m`` of
travel with no fix at all. Until a fix is accepted (:attr:`OnlineMatcher.dead_reckoning_only`)
the hypotheses are told apart by the turn test and each one's own profile fit, which also
places it along its road (a one-dimensional Kalman update of the dead-reckoned arclength);
the first accepted fix hands over to the GNSS-aided matching above. With ``fix_mode`` "dr"
it does not: the hypotheses (from the start, or placed around the first accepted fix) stay
carried by dead reckoning and profiles, and each accepted fix is one more observation of each
(:meth:`OnlineMatcher._fix_update`: its translation offset against the route, §6.2, estimated
and removed; an along-track update; a residual for the road decision).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from matcher.algorithms.decision import DECISION
from matcher.localfit import LocalCubicFit, grid_over
from matcher.online import odometry_steps
from matcher.online.alternatives import (
    Alternative,
    EdgeGeometryCache,
    RouteLink,
    extend_alternatives,
    project_on_links,
    route_edges,
    route_polyline,
    shortest_connection,
)
from matcher.online.gating import GateConfig, GatedFix, GnssGate
from matcher.online.history import OdometryHistory
from matcher.online.inputs import (
    OdometryColumns,
    OdometryRun,
    OdometryStep,
    SpeedSample,
    YawRateSample,
    split_runs,
)
from matcher.online.modes import FIX_MODES, METHODS
from matcher.online.profilefit import (
    fit_profile,
    last_curve_end,
    overlaps,
    refit_from_starts,
    uniform_local_cubic,
)
from matcher.online.start import START_STEP_M, start_alternatives
from matcher.online.tuning import EngineTuning
from matcher.online.window import SampleWindow
from matcher.roadmap.projection import LinearisedProjection
from vehicle.records import Diagnostic, FixQuality, GnssFix, MatchedPosition

__all__ = ["FIX_MODES", "METHODS", "EngineConfig", "OnlineMatcher"]


@dataclass(frozen=True)
class EngineConfig:
    method: str = "auto"
    window_m: float = 300.0  # sliding window of measured profile and residuals
    profile_step_m: float = 1.0  # Δs of measured and map profiles (same grid, ch. 5)
    half_window_m: float = 30.0  # local cubic fit window (±30 m, 3.4)
    search_radius_m: float = 40.0  # initial candidates around the first fix
    max_alternatives: int = 30
    coordinate_exclusion_p: float = DECISION.coordinate_exclusion_p  # §8.4.3
    profile_exclusion_p: float = DECISION.profile_exclusion_p
    min_evidence_m: float = 40.0  # driven since branching before p may exclude
    sigma_floor_m: float = 1.5  # σ0 below this is noise-limited: p relative to this
    gnss_only_sigma_floor_m: float = 4.0  # the same without odometry (GNSS noise dominates)
    gnss_only_exclusion_p: float = 1.0  # biased GNSS fits a wrong road for a while: be patient
    gnss_only_min_evidence_m: float = 60.0
    gnss_only_hard_gate_m: float = 100.0  # urban-canyon GNSS wanders tens of metres
    gnss_only_lost_gate_m: float = 120.0
    displacement_weight: float = 0.5  # weight of the fix-to-fix displacement residual
    # a fix this far from the route excludes the alternative, and if every alternative is
    # that far the matcher re-initialises from the fix: at least this many metres, or
    # ``gate_sigmas`` of the fix's σ (DGPS about 20 m, uncorrected GPS 30–60 m)
    hard_gate_m: float = 20.0
    gate_sigmas: float = 6.0
    lost_gate_m: float = 25.0  # best alternative's σ0 above this: re-initialise from the fix
    dr_epoch_m: float = 10.0  # epoch spacing while GNSS is out (dead-reckoning bridging)
    min_speed_mps: float = 0.7  # curvature from gyro/speed unusable below (8.2.5: 2.5 km/h)
    # driven lane right of the digitised centreline on two-way roads (half a 3.5 m lane,
    # right-hand traffic; 0 for maps digitised per lane); one-way roads count as centred
    lane_offset_m: float = 1.75
    similarity: bool = True  # Helmert similarity while fewer than two curves (with CAN)
    u_turns: bool = False  # branch into U-turns at every edge end (not only dead ends)
    gnss_clock_offset_s: float | None = None  # host − receiver UTC clock (8.1); None: auto
    gate: GateConfig = field(default_factory=GateConfig)
    # autonomous start (§6.3): (lat, lon, capture radius m) where the drive begins; the
    # candidate start positions lie every ``start_step_m`` on the roads inside the circle and
    # the car is matched by dead reckoning and profiles alone until a fix comes (if ever)
    start: tuple[float, float, float] | None = None
    start_heading_deg: float | None = None  # compass heading at the start, when known
    start_step_m: float = START_STEP_M  # §6.3: start positions every 5 m
    # alternatives kept while no fix has been accepted (a 50 m circle in a town holds a few
    # hundred start positions), and profile fits per epoch then (every hypothesis needs its
    # own: there are no coordinate residuals to rank them)
    start_max_alternatives: int = 400
    start_profile_fits: int = 400
    # what an accepted fix does: "gnss" hands the matching over to the fixes (the
    # coordinate residuals rank the routes, the fix places the car); "dr" keeps the dead
    # reckoning and profile hypotheses and makes the fix one more observation of each (its
    # translation offset against the route estimated and removed, §6.2; an along-track
    # Kalman update and a likelihood for the road decision). Without ``start`` the
    # candidate start positions are placed around the first accepted fix
    fix_mode: str = "gnss"
    # the method's internal numbers (measured, or from the dissertation): not
    # user settings, but one place to vary them for a benchmark or a test
    tuning: EngineTuning = field(default_factory=EngineTuning)


@dataclass(frozen=True)
class _ProfileResult:
    s: float  # route arclength of the vehicle now
    sigma_s: float
    sigma0: float
    plausible: bool
    converged: bool  # an unconverged fit says nothing about the route


class OnlineMatcher:
    """Feed measurements in host-time order (:meth:`feed`); collect :class:`MatchedPosition`."""

    def __init__(self, net, config: EngineConfig | None = None) -> None:
        self.net = net
        self.config = config or EngineConfig()
        self._tuning = self.config.tuning  # read on every epoch
        if self.config.method not in METHODS:
            raise ValueError(f"unknown method {self.config.method!r}; choose from {METHODS}")
        if self.config.fix_mode not in FIX_MODES:
            raise ValueError(f"unknown fix mode {self.config.fix_mode!r}; choose from "
                             f"{FIX_MODES}")
        self._plane = LinearisedProjection(net.projection)
        self._geometry = EdgeGeometryCache(net)
        self.gate = GnssGate(self._plane.to_xy, self.config.gate)
        self.alternatives: list[Alternative] = []
        self.diagnostics: list[Diagnostic] = []
        self._finished_routes: list[list[int]] = []  # routes before a re-initialisation
        self._s_meas = 0.0  # measured arclength (scaled odometer or GNSS increments)
        self._s_epoch = 0.0  # measured arclength at the previous epoch
        self._phi_gyro = 0.0
        self._phi_wheel = 0.0
        self._yaw_rate: float | None = None
        self._yaw_t: int | None = None
        self._has_can = False
        self._bias_num = 0.0  # Σ gyro Δφ and Σ Δt at standstill: the bias estimate
        self._bias_den = 0.0
        self._still_s = 0.0  # how long the wheels have been still
        # measured arclength, host time (for removing a gyro bias learnt later), integrated
        # raw gyro and wheel heading every half profile step over the window
        self._samples = SampleWindow()
        self._next_sample_s = 0.0
        self._last_xy: tuple[float, float] | None = None
        self._displacement: tuple[float, float] | None = None  # between the last two fixes
        # the last seconds of steps: the gate's queue and the arclength history
        self._history = OdometryHistory()
        self._min_delay_ns: int | None = None
        self._lag_m = 0.0  # distance driven between the current fix's epoch and now
        self._on_two_way = True  # the best alternative's current road has both directions
        self._curve_memo: tuple[LocalCubicFit, np.ndarray] | None = None
        self._similarity_cache: tuple[Alternative, float, tuple[float, float] | None] | None \
            = None
        self._last_t: int | None = None
        #: the last full epoch with a fix: its fix's epoch (fix_epoch_ns), s, output
        self._full_epoch: tuple[int, float, MatchedPosition] | None = None
        self._fix_epoch_ns = 0  # the current fix's epoch, for _full_epoch
        self.epochs = 0
        #: epochs at which no alternative turned as the car did (dead reckoning only): the
        #: start, or the map, does not fit the drive
        self.lost_epochs = 0
        self._dr_bad_fits = 0  # consecutive epochs the best's profile did not fit (DR only)
        #: accepted fixes far from every road (not matched), and whether the given start had
        #: no road within its radius: the run's verdict (matcher.online.verdict) needs both
        self.off_road_fixes = 0
        self.relocalisations = 0  # dead reckoning only: times the best route was lost
        self.start_off_map = False
        self._phi_epoch = 0.0  # integrated heading at the previous epoch
        #: the candidates came from start positions (given, or fix_mode "dr" around the first
        #: fix) and the capture circle's radius
        self._dr_started = False
        self._start_radius = math.inf
        if self.config.start is not None:
            self._place_start(*self.config.start)

    def _place_start(self, lat: float, lon: float, radius_m: float) -> None:
        """The candidate start positions of §6.3 around (lat, lon)."""
        cfg = self.config
        x, y = self._plane.to_xy(lon, lat)
        heading = None if cfg.start_heading_deg is None else \
            math.radians(90.0 - cfg.start_heading_deg)
        self._place_start_xy(x, y, radius_m, heading)
        if not self.alternatives:
            self.start_off_map = True
            self.diagnostics.append(Diagnostic(0, "matcher", "start_off_map",
                                               f"no road within {radius_m:.0f} m of the start "
                                               f"{lat:.6f},{lon:.6f}: nothing to match from"))

    def _place_start_xy(self, x: float, y: float, radius_m: float,
                        heading: float | None) -> None:
        cfg = self.config
        self.alternatives = start_alternatives(self.net, x, y, radius_m, heading,
                                               cfg.start_step_m, cfg.start_max_alternatives)
        self._dr_started = bool(self.alternatives)
        self._start_radius = radius_m

    @property
    def dead_reckoning_only(self) -> bool:
        """True while the candidates come from start positions and are carried by the car's
        own sensors and the profiles: until a fix is accepted, or for the whole drive with
        ``fix_mode`` "dr" (the fixes then one more observation, :meth:`_fix_update`)."""
        return self._dr_started and (self.gate.accepted == 0 or self.config.fix_mode == "dr")

    @property
    def _fixes_observed(self) -> bool:
        """fix_mode "dr" and the hypotheses are carried by dead reckoning."""
        return self.config.fix_mode == "dr" and self._dr_started

    @property
    def _max_scale_error(self) -> float:
        """Arclength-scale bound of the plausibility test: without GNSS the odometer is not
        calibrated and the map's polygon is longer than the path the car rounds through
        junction corners (7 % over a 240 m window with two right-angle turns, measured), so
        a wider bound (:class:`matcher.algorithms.decision.DecisionConfig`)."""
        return self._tuning.max_arclength_scale_error_dr if self.dead_reckoning_only else \
            self._tuning.max_arclength_scale_error

    @property
    def _cap(self) -> int:
        cfg = self.config
        return cfg.start_max_alternatives if self.dead_reckoning_only else cfg.max_alternatives

    # ------------------------------------------------------------------ inputs

    def feed(self, m: object) -> list[MatchedPosition]:
        if isinstance(m, OdometryStep):
            return self._odometry(m)
        if isinstance(m, YawRateSample):
            self._yaw_rate, self._yaw_t = m.rate_rad_s, m.t_ns
            return []
        if isinstance(m, GnssFix):
            return self._fix(m)
        if isinstance(m, SpeedSample):
            return []
        return []

    @property
    def yaw_bias_rad_s(self) -> float | None:
        """Gyro bias from its mean reading at standstill (None until 2 s of standstill)."""
        return self._bias_num / self._bias_den if self._bias_den >= self._tuning.min_still_s \
            else None

    def _odometry(self, m: OdometryStep) -> list[MatchedPosition]:
        self._has_can = True
        ds = m.ds_m * self.gate.wheel_scale
        gyro_fresh = self._yaw_t is not None and m.t_ns - self._yaw_t < 200_000_000
        dphi_gyro = self._yaw_rate * m.dt_s if gyro_fresh else m.dphi_rad
        if gyro_fresh and m.ds_m == 0.0 and self._still_s >= self._tuning.still_settle_s:
            # standstill (8.2.3: ZUPT from the wheels): whatever the gyro reads is its bias.
            # (Not gyro minus wheel Δφ while moving: a 1 % left/right wheel scale difference
            # is a curvature offset of the wheels and would masquerade as a gyro bias.)
            self._bias_num += dphi_gyro
            self._bias_den += m.dt_s
        self._still_s = self._still_s + m.dt_s if m.ds_m == 0.0 else 0.0
        self._phi_gyro += dphi_gyro
        self._phi_wheel += m.dphi_rad
        # dead reckoning for the gate with the gyro bias removed once it is known (a 0.5 °/s
        # bias turns the DR heading by 30° a minute and the integrity check would then
        # reject every fix)
        bias = self.yaw_bias_rad_s
        dphi_dr = dphi_gyro - bias * m.dt_s if bias is not None and gyro_fresh else dphi_gyro
        # the wheels measure the driven lane, the map its road's centreline: a lane offset o
        # (right of the centreline positive) makes the lane o·κ longer per metre in a left
        # turn and shorter in a right one (metres per junction turn in town)
        offset = self.config.lane_offset_m if self._on_two_way else 0.0
        if offset and abs(ds) > 0.01:
            ds /= min(max(1.0 + offset * (dphi_dr / ds), 0.5), 1.5)
        self._s_meas += abs(ds)
        # the gate takes the step when the fix it precedes comes (up to that fix's *epoch*,
        # not up to its late arrival), or once it is older than any receiver latency
        self._history.append(m.t_ns, m.ds_m, dphi_dr, self._s_meas)
        self._history.age(self.gate, m.t_ns - self._tuning.gate_queue_ns)
        if self._s_meas >= self._next_sample_s:
            self._samples.append(self._s_meas, m.t_ns * 1e-9, self._phi_gyro, self._phi_wheel)
            self._next_sample_s = self._s_meas + 0.5 * self.config.profile_step_m
            self._samples.drop_before(self._s_meas - self.config.window_m)
        if self.alternatives and self._s_meas - self._s_epoch >= self.config.dr_epoch_m:
            return self._epoch(m.t_ns, None)
        return []

    def feed_batch(self, measurements: Sequence[object]) -> list[MatchedPosition]:
        """:meth:`feed` for a list of measurements in host-time order: the same outputs and
        the same state as feeding them one by one (floats bit for bit); every stretch of
        odometry and yaw rate between fixes goes through :meth:`feed_run`."""
        out: list[MatchedPosition] = []
        for item in split_runs(measurements):
            out.extend(self.feed_run(item) if type(item) is OdometryRun else self.feed(item))
        return out

    def feed_run(self, run: OdometryRun) -> list[MatchedPosition]:
        """The odometry steps and yaw-rate samples of a run (the file path:
        :meth:`MeasurementDecoder.decode_runs`) as :meth:`feed` processes them one by one:
        the same outputs and the same state, floats bit for bit.

        One loop over the columns (:meth:`_odometry_loop`; at 10 Hz GNSS a run is five
        steps, where numpy's fixed cost per call would exceed the loop's, and even runs of
        thousands of steps are no faster in numpy); runs whose host times go backwards
        step by step through :meth:`_odometry`."""
        out: list[MatchedPosition] = []
        lo, hi = run.lo, run.hi
        if run.ordered:
            while lo < hi:
                lo = self._odometry_loop(run.steps, lo, hi, out)
        else:
            self._odometry_objects(run, out)
        if run.last_yaw is not None:
            self._yaw_rate, self._yaw_t = run.last_yaw
        return out

    def _odometry_objects(self, run: OdometryRun, out: list[MatchedPosition]) -> None:
        """The run through :meth:`_odometry` (the live path) step by step."""
        c = run.steps
        for k in range(run.lo, run.hi):
            if c.yaw_t[k] is not None:
                self._yaw_rate, self._yaw_t = c.yaw_rate[k], c.yaw_t[k]
            out.extend(self._odometry(OdometryStep(c.t_ns[k], c.ds_m[k], c.dphi_rad[k],
                                                   c.dt_s[k])))

    def _odometry_loop(self, steps: OdometryColumns, lo: int, hi: int,
                       out: list[MatchedPosition]) -> int:
        """Steps lo..hi of the columns up to and including the first that makes a
        dead-reckoning epoch (which is run and appended to ``out``); returns the next step.

        :meth:`_odometry`'s float operations in its order (:func:`odometry_steps.run`). What it
        does per step to the gate queue, the arclength history and the sample window is
        done once at the end: with host times in order every step's trim bound is at most
        the last one's, so trimming once against the last gives the same queues (and the
        gate the same steps in the same order)."""
        cfg = self.config
        offset = cfg.lane_offset_m if self._on_two_way else 0.0
        end, epoch, state, dphi_drs, s_after, samples = odometry_steps.run(
            steps.t_ns, steps.ds_m, steps.dphi_rad, steps.dt_s, steps.yaw_rate, steps.yaw_t,
            lo, hi, self._yaw_rate, self._yaw_t, self.gate.wheel_scale, offset,
            0.5 * cfg.profile_step_m, cfg.dr_epoch_m, self._s_epoch, bool(self.alternatives),
            (self._s_meas, self._phi_gyro, self._phi_wheel, self._still_s, self._bias_num,
             self._bias_den, self._next_sample_s), self._tuning.still_settle_s,
            self._tuning.min_still_s)
        self._has_can = True
        (self._s_meas, self._phi_gyro, self._phi_wheel, self._still_s, self._bias_num,
         self._bias_den, self._next_sample_s) = state
        t_ns, ds_m = steps.t_ns, steps.ds_m
        t = t_ns[end - 1]
        self._history.extend(t_ns[lo:end], ds_m[lo:end], dphi_drs, s_after)
        self._history.age(self.gate, t - self._tuning.gate_queue_ns)
        if samples:
            self._samples.extend_rows(samples, samples[-1][0] - cfg.window_m)
        if epoch:
            out.extend(self._epoch(t, None))
        return end

    def fix_epoch_ns(self, fix: GnssFix) -> int:
        """Host time at which the fix's position was true (8.1 time referencing): the
        receiver's UTC stamp moved onto the host clock. With a host clock disciplined to UTC
        (NTP/PPS) the offset is ``config.gnss_clock_offset_s`` (default 0, or what
        ``trasse timeref`` measured); an unsynchronised host falls back to the smallest
        arrival delay seen, which takes out all but the minimum output latency."""
        if fix.utc_ns is None or not fix.utc_has_date:
            return fix.t_ns
        delay = fix.t_ns - fix.utc_ns
        self._min_delay_ns = delay if self._min_delay_ns is None else min(self._min_delay_ns,
                                                                          delay)
        offset = self.config.gnss_clock_offset_s
        if offset is None:
            offset = 0.0 if abs(self._min_delay_ns) < self._tuning.synced_clock_ns else \
                self._min_delay_ns * 1e-9
        epoch = fix.utc_ns + round(offset * 1e9)
        return min(max(epoch, fix.t_ns - self._tuning.gate_queue_ns), fix.t_ns)

    def _flush_gate_queue(self, until_ns: int) -> None:
        """Hand the gate the odometry up to ``until_ns`` (to within one 20 ms CAN frame)."""
        self._history.release(self.gate, until_ns)

    def _s_at(self, t_ns: int) -> float:
        """Measured arclength at host time t_ns (interpolated in the recent history)."""
        return self._history.s_at(t_ns, self._s_meas)

    def _fix(self, fix: GnssFix) -> list[MatchedPosition]:
        epoch = self.fix_epoch_ns(fix) if self._has_can else fix.t_ns
        self._flush_gate_queue(epoch)
        self._lag_m = self._s_meas - self._s_at(epoch) if self._has_can else 0.0
        # the gate's dead-reckoning tolerance depends on whether the gyro bias is known yet
        self.gate.heading_rate_sigma = self._tuning.unknown_bias_rate_sigma if \
            self.yaw_bias_rad_s is None else self._tuning.known_bias_rate_sigma
        gated = self.gate.fix(fix)
        if self.gate.diagnostics:
            self.diagnostics.extend(self.gate.drain_diagnostics())
        if gated is None:
            return []
        self._displacement = None if self._last_xy is None else (
            gated.x - self._last_xy[0], gated.y - self._last_xy[1])
        if not self._has_can and self._last_xy is not None:
            # GNSS only: the measured arclength is the sum of accepted increments
            self._s_meas += math.hypot(gated.x - self._last_xy[0], gated.y - self._last_xy[1])
        self._last_xy = (gated.x, gated.y)
        self._last_t = gated.t_ns
        self._fix_epoch_ns = epoch
        light = self._light_epoch(fix.t_ns)
        if light is not None:
            return [light]
        return self._epoch(fix.t_ns, gated)

    # ------------------------------------------------------------------ epoch

    def _init_alternatives(self, g: GatedFix) -> None:
        moving = self._displacement is not None and \
            math.hypot(*self._displacement) >= self._tuning.min_displacement_m
        if self.config.fix_mode == "dr" and self._has_can and not self._dr_started:
            # dead reckoning first: start positions around the first fix, as from a start
            radius = self.config.search_radius_m if _corrected(g) else \
                self._tuning.fix_start_uncorrected_m
            self._place_start_xy(g.x, g.y, radius, g.heading if moving else None)
            if self.alternatives:
                return
        self._place_alternatives(g.x, g.y, g.heading if moving else None)

    def _place_alternatives(self, x: float, y: float, heading: float | None,
                            ahead_m: float = 0.0) -> None:
        """A fresh candidate set on the roads around (x, y), pointing within 75° of
        ``heading`` when it is known, ``ahead_m`` further along than (x, y); the best
        alternative's route so far is kept for :meth:`route` (GNSS only: up to its last
        fitting fix, ``gnss_only_fit_gate_m``)."""
        cfg = self.config
        hits = self.net.index.query(x, y, cfg.search_radius_m)
        if hits.edge.size == 0:
            hits = self.net.index.query(x, y, 3 * cfg.search_radius_m)
        order = np.argsort(hits.distance)
        alts = []
        for k in order[: cfg.max_alternatives]:
            e = int(hits.edge[k])
            if heading is not None:
                dh = abs(math.remainder(float(hits.heading[k]) - heading, math.tau))
                if dh > math.radians(75):
                    continue
            length = float(self.net.edge_length[e])
            alt = Alternative(RouteLink(e, 0.0, length, None),
                              min(float(hits.offset[k]) + ahead_m, length))
            alts.append(alt)
        if self.alternatives:
            best = min(self.alternatives, key=lambda a: a.sigma0)
            # GNSS only: up to its last fitting fix (past it, a road the fixes had left)
            self._finished_routes.append(
                _edges_up_to(best, best.s if self._has_can else best.fitted_s))
        self.alternatives = alts

    def _extend(self, alts: list[Alternative], reach: float) -> list[Alternative]:
        """Branch every alternative whose route ends before ``reach`` metres ahead of it."""
        return extend_alternatives(self.net, alts, reach, self.config.u_turns, self._cap)

    def _epoch(self, t_ns: int, g: GatedFix | None) -> list[MatchedPosition]:
        cfg = self.config
        self._full_epoch = None
        if g is not None and not self.alternatives:
            self._init_alternatives(g)
            self._s_epoch = self._s_meas
        if not self.alternatives:
            return []
        d = self._s_meas - self._s_epoch
        self._s_epoch = self._s_meas
        self.epochs += 1
        if self._has_can:
            widen = cfg.gate_sigmas * g.sigma_m if g is not None else 0.0
            hard_gate = max(cfg.hard_gate_m, widen)
            lost_gate = max(cfg.lost_gate_m, widen + cfg.lost_gate_m - cfg.hard_gate_m)
        else:
            hard_gate, lost_gate = cfg.gnss_only_hard_gate_m, cfg.gnss_only_lost_gate_m
        if g is not None and not self._fixes_observed and \
                not self._near_any_alternative(g, hard_gate) and \
                self.net.index.query(g.x, g.y, hard_gate).edge.size == 0:
            # off the road network (car park, map border, undetected outlier): no evidence
            # about any route; hold the alternatives instead of re-initialising on it
            self._s_epoch -= d
            self.epochs -= 1
            self.off_road_fixes += 1
            if len(self.diagnostics) < 100_000:
                self.diagnostics.append(Diagnostic(t_ns, "matcher", "off_road",
                                                   f"fix {hard_gate:.0f} m or more from "
                                                   "every road: not matched"))
            return []
        alts = self._extend(self.alternatives, max(d, 0.0) + self._tuning.lookahead_m)
        disp = self._displacement if g is not None else None
        disp_len = math.hypot(*disp) if disp is not None else 0.0
        if disp_len < self._tuning.min_displacement_m:
            disp = None
        # the dead-reckoned arclength's error since the last epoch: the odometer's scale, and
        # the corners the car rounds where the map's polygon turns sharply (a 90° turn of
        # radius R is 0.43·R shorter than the corner it cuts)
        turned = abs(self._phi_gyro - self._phi_epoch)
        self._phi_epoch = self._phi_gyro
        growth = math.hypot(self._tuning.uncalibrated_scale_sigma * max(d, 0.0),
                            self._tuning.corner_sigma_m_per_rad * turned)
        observed = self._fixes_observed
        # uncorrected GNSS with odometry: the fixes' slowly varying offset (SA, multipath) is
        # estimated per route and removed before they are matched (§6.2, translation)
        translate = g is not None and not observed and self._has_can and not _corrected(g)
        for alt in alts:
            alt.evidence_m += d
            if g is None or observed:  # dead reckoning: advance, no evidence about the route
                alt.s = min(alt.s + d, alt.link.end_s)
                alt.along_sigma = math.hypot(alt.along_sigma, growth)
                continue
            # odometry predicts the arclength to decimetres; GNSS increments do not (chords,
            # noise, slow crawling), so without CAN search generously ahead but never back:
            # a car does not reverse, and letting s creep back makes it stall at a turn
            margin = 6.0 if self._has_can else max(15.0, 0.6 * d + 8.0)
            back = 2.0 if self._has_can else 0.0
            centre = alt.s + d - self._lag_m
            gx, gy = g.x, g.y
            if translate:
                margin = back = self._tuning.translation_margin_m
                gx, gy = self._translated_fix(alt, g, centre)
            elif g is not None:
                alt.fit_offset = None  # a corrected fix: the uncorrected regime's offset ends
            links = alt.tail_edges(centre - margin - 1.0)
            s_new, dist, heading = project_on_links(self._geometry, links, gx, gy,
                                                    max(centre - margin,
                                                        alt.s - back - self._lag_m),
                                                    centre + margin)
            r2 = dist * dist
            if translate:
                r2 += self._update_translation(alt, g, s_new)
                # the fixes place the car across the road, not along it (the offset's
                # along-track part is the estimate's): the odometer carries the arclength
                # until a profile or the similarity places it at a curve
                alt.along_sigma = math.hypot(min(alt.along_sigma, self._tuning.translation_prior_m),
                                             growth)
            if disp is not None:
                # the fix-to-fix displacement against the road direction: separates roads
                # that are close but run differently (increments are good even when
                # positions are not, 8.2.3)
                ex = disp[0] - disp_len * math.cos(heading)
                ey = disp[1] - disp_len * math.sin(heading)
                r2 += cfg.displacement_weight * (ex * ex + ey * ey)
            alt.s = s_new + self._lag_m  # the fix is where the car was at its epoch
            if not self._has_can and dist <= self._tuning.gnss_only_fit_gate_m:
                alt.fitted_s = alt.s
            alt.add_residual(self._s_meas, r2, cfg.window_m)
        if observed:
            if g is not None:
                alts = self._fix_update(alts, g)
        elif g is not None:  # a fix this far from a route excludes it at once
            alts = [a for a in alts if a.residuals[-1][1] <= hard_gate ** 2]
        else:
            alts = self._dead_reckoning_consistent(alts, t_ns, hard_gate)
            if not alts:
                return []
        if g is not None and not observed and (
                not alts or min(a.sigma0 for a in alts) > lost_gate):
            self.diagnostics.append(Diagnostic(t_ns, "matcher", "relocalise",
                                               "no route alternative fits the fix: "
                                               "re-initialising the candidate set"))
            # keep the history of the best pre-epoch alternative, start afresh at the fix
            self._init_alternatives(g)
            return []
        alts = self._merge(self._turn_consistent(alts))
        if not alts:
            return []
        method = self._choose_method(alts[0])
        if method in ("heading", "curvature"):
            alts = self._profile_decide(alts, method)
        else:
            alts = self._coordinate_decide(alts)
        self.alternatives = alts
        self._on_two_way = bool(self.net.edge_reverse[alts[0].link.edge] >= 0)
        out = self._output(t_ns, alts, method, standing=g is not None and g.standstill)
        self._full_epoch = (self._fix_epoch_ns, self._s_meas, out) if g is not None else None
        return [out]

    def _light_epoch(self, t_ns: int) -> MatchedPosition | None:
        """The last full epoch carried forward by the odometer, or None when this fix needs a
        full one (``light_epoch_m``): every alternative advanced by the driven distance,
        the output moved along the best route, its verdict (σ, p, decided) kept. Never
        across an edge end (the rivals and the junction test depend on the edge).

        GNSS only (``gnss_only_light_epoch``), the fix near the single alternative and its
        route ahead without a branch: the full epoch's own numbers by a short path (the
        coordinate method of §8.4.3 with no rival: projection, residual window, output),
        with every test that could lead elsewhere (hard and lost gate, branching, off the
        road) made before anything changes, so that on any of them the full epoch runs
        from the same state."""
        if not self._has_can:
            tuning, alts = self._tuning, self.alternatives
            if not self._tuning.gnss_only_light_epoch or self._dr_started or len(alts) != 1 or \
                    self._last_xy is None:
                return None
            cfg = self.config
            gx, gy = self._last_xy
            hard_gate = cfg.gnss_only_hard_gate_m
            best = alts[0]  # (_near_any_alternative's test, on the fix's plane position)
            bx, by, _h = self._geometry.position(*best.locate(best.s))
            if not math.hypot(gx - bx, gy - by) < 0.5 * hard_gate:
                return None  # perhaps off the road: the full epoch decides
            d = self._s_meas - self._s_epoch
            reach = max(d, 0.0) + tuning.lookahead_m
            link = best.link
            if link.start_s + link.length >= best.s + reach:
                alt = best  # (what _extend leaves as it is)
            else:
                grown = self._extend(alts, reach)
                if len(grown) != 1:
                    return None  # a junction ahead: rivals
                alt = grown[0]
            disp = self._displacement
            disp_len = math.hypot(*disp) if disp is not None else 0.0
            if disp_len < tuning.min_displacement_m:
                disp = None
            margin = max(15.0, 0.6 * d + 8.0)
            lag = self._lag_m
            centre = alt.s + d - lag
            s_new, dist, heading = project_on_links(
                self._geometry, alt.tail_edges(centre - margin - 1.0), gx, gy,
                max(centre - margin, alt.s - lag), centre + margin)
            r2 = dist * dist
            if disp is not None:
                ex = disp[0] - disp_len * math.cos(heading)
                ey = disp[1] - disp_len * math.sin(heading)
                r2 += cfg.displacement_weight * (ex * ex + ey * ey)
            if r2 > hard_gate ** 2:
                return None  # the fix excludes the route: the full epoch re-initialises
            # the residual window's σ0 after this residual (Alternative.add_residual's sums)
            residuals, s_meas = alt.residuals, self._s_meas
            total, n, k = alt.sum_r2 + r2, len(residuals) + 1, 0
            while k < n - 1 and residuals[k][0] < s_meas - cfg.window_m:
                total -= residuals[k][1]
                k += 1
            if math.sqrt(max(total, 0.0) / (n - k)) > cfg.gnss_only_lost_gate_m:
                return None
            # the epoch, as the full one changes the state
            self._full_epoch = None
            self._s_epoch = s_meas
            self.epochs += 1
            self._phi_epoch = self._phi_gyro
            alt.evidence_m += d
            alt.fit_offset = None
            alt.s = s_new + lag
            if dist <= tuning.gnss_only_fit_gate_m:
                alt.fitted_s = alt.s
            alt.add_residual(s_meas, r2, cfg.window_m)
            alt.profile = None
            self.alternatives = [alt]
            net = self.net
            self._on_two_way = bool(net.edge_reverse[alt.link.edge] >= 0)
            # the output of the coordinate method with no rival (_output)
            s = alt.s
            sigma_along = max(alt.sigma0, 0.1) if math.isfinite(alt.sigma0) else \
                cfg.search_radius_m
            edge, offset = alt.locate(s)
            x, y, heading = self._geometry.position(edge, offset)
            lon, lat = self._plane.to_lonlat(x, y)
            p = float(tuning.p_no_rival)
            threshold = cfg.gnss_only_exclusion_p
            decided = not self._just_past_junction(alt, s, offset, sigma_along)
            confidence = min(1.0, 0.5 + 0.5 * p / threshold) if decided else 0.5 * min(
                1.0, max(p, 0.0) / threshold)
            out = MatchedPosition(t_ns, float(lat), float(lon), int(net.edge_way_id[edge]),
                                  float(s), float(sigma_along), "coordinates", p,
                                  float(confidence), decided, int(edge), _compass_deg(heading),
                                  1)
            self._full_epoch = (self._fix_epoch_ns, s_meas, out)
            return out
        full = self._full_epoch
        if full is None or not self._has_can or \
                self._fix_epoch_ns - full[0] >= self._tuning.light_epoch_ns or \
                self._s_meas - full[1] >= self._tuning.light_epoch_m:
            return None
        last = full[2]
        d = self._s_meas - self._s_epoch
        best = self.alternatives[0]
        edge, offset = best.locate(best.s + d)
        if edge != last.edge_id or best.s + d > best.link.end_s:
            return None
        self._s_epoch = self._s_meas
        self.epochs += 1
        for alt in self.alternatives:
            alt.evidence_m += d
            alt.s = min(alt.s + d, alt.link.end_s)
        x, y, heading = self._geometry.position(edge, offset)
        lon, lat = self._plane.to_lonlat(x, y)
        # (dataclasses.replace would cost twice this: most fixes at 10 Hz come here)
        return MatchedPosition(t_ns, float(lat), float(lon), last.way_id, float(best.s),
                               last.along_sigma_m, last.method, last.p, last.confidence,
                               last.decided, last.edge_id, _compass_deg(heading),
                               last.alternatives)

    def _dead_reckoning_consistent(self, alts: list[Alternative], t_ns: int,
                                   gate_m: float) -> list[Alternative]:
        """Between accepted fixes (an outage, or fixes the gate refuses) the GNSS-anchored
        dead reckoning stands in for them (8.2.4: bridging): a route whose position is further
        from it than the dead reckoning can have drifted, or than the hard gate, is not
        where the car is. Without this the coordinate residuals, frozen at the last fix,
        cannot tell the branches passed during the bridge apart. When no route passes, the
        candidate set starts afresh around the dead-reckoned position (and the epoch has
        no output)."""
        gate = self.gate
        if not gate.heading_known:
            return alts
        x, y, phi = gate.dead_reckoned
        # the gate's dead reckoning runs the queue's length behind the wheels
        queued = self._history.first_queued_t(t_ns)
        lag = self._s_meas - self._s_at(queued)
        limit = max(gate_m, gate.dead_reckoning_tolerance_m(queued))
        keep = []
        for a in alts:
            px, py, _h = self._geometry.position(*a.locate(a.s - lag))
            if a.fit_offset is not None and not self._fixes_observed:
                # the dead reckoning is anchored on uncorrected fixes: their offset with it
                px, py = px + a.fit_offset[0], py + a.fit_offset[1]
            if math.hypot(px - x, py - y) <= limit:
                keep.append(a)
        if keep:
            return keep
        if gate.accepted < self._tuning.dr_relocalise_after_fixes:
            return alts  # a dead reckoning anchored on a handful of fixes is no evidence
        # no route is where the dead reckoning is: start afresh there, as on a fix
        self.diagnostics.append(Diagnostic(t_ns, "matcher", "relocalise",
                                           "no route alternative near the dead-reckoned "
                                           "position: re-initialising the candidate set"))
        self._place_alternatives(x, y, phi, ahead_m=lag)
        return []

    def _fix_update(self, alts: list[Alternative], g: GatedFix) -> list[Alternative]:
        """fix_mode "dr": the accepted fix as one more observation of every hypothesis.

        Per hypothesis a Kalman filter over (translation offset x, y of the fixes against the
        route — the slowly varying SA or multipath error, §6.2's translation — and the shift
        of the along-track position): the innovation is the fix minus the route's point at
        the fix's epoch, observed as offset + tangent · shift + white noise. The shift moves
        the hypothesis along its road (and narrows its along-track σ), the normalised
        innovation is its residual for the road decision (hypotheses beyond
        ``fix_gate_sigmas`` are excluded at once, the others by ``fix_exclusion_p``)."""
        corrected = _corrected(g)
        bias = g.sigma_m if corrected else max(self._tuning.fix_uncorrected_bias_m, 4.0 * g.sigma_m)
        white2 = (self._tuning.fix_white_fraction * g.sigma_m) ** 2
        lag = self._lag_m
        cap = self._start_radius if math.isfinite(self._start_radius) else \
            self.config.search_radius_m
        keep: list[tuple[Alternative, float]] = []
        for a in alts:
            state = a.fix_state
            # a change between corrected and uncorrected fixes (a DGPS dropout, its return) is
            # a new error regime: the offset learnt before says nothing about it
            if state is None or state[9] != corrected:
                ox = oy = p01 = p02 = p12 = 0.0
                p00 = p11 = bias * bias
            else:
                ox, oy, p00, p01, p02, p11, p12, _p22, t_last, _c = state
                dt = max((g.t_ns - t_last) * 1e-9, 0.0)
                decay = math.exp(-dt / self._tuning.fix_bias_time_s)
                q = bias * bias * (1.0 - decay * decay)
                ox, oy = ox * decay, oy * decay
                p00, p01, p11 = p00 * decay * decay + q, p01 * decay * decay, \
                    p11 * decay * decay + q
                p02, p12 = p02 * decay, p12 * decay
            sig = a.along_sigma if math.isfinite(a.along_sigma) else cap
            p22 = sig * sig
            # the profile fits narrow the shift's σ without the filter: keep the cross terms
            # consistent with it
            # (and keep the covariance positive through rounding)
            p00, p11 = max(p00, 1e-4), max(p11, 1e-4)
            c01 = 0.99 * math.sqrt(p00 * p11)
            c02, c12 = 0.99 * math.sqrt(p00 * p22), 0.99 * math.sqrt(p11 * p22)
            p01 = max(min(p01, c01), -c01)
            p02 = max(min(p02, c02), -c02)
            p12 = max(min(p12, c12), -c12)
            px, py, h = self._geometry.position(*a.locate(a.s - lag))
            tx, ty = math.cos(h), math.sin(h)
            yx, yy = g.x - px - ox, g.y - py - oy
            # H = [[1, 0, tx], [0, 1, ty]]; HP (2×3) and S = HPHᵀ + R
            h0 = (p00 + tx * p02, p01 + tx * p12, p02 + tx * p22)
            h1 = (p01 + ty * p02, p11 + ty * p12, p12 + ty * p22)
            s00 = h0[0] + tx * h0[2] + white2
            s01 = h0[1] + ty * h0[2]
            s11 = h1[1] + ty * h1[2] + white2
            det = s00 * s11 - s01 * s01
            if det <= 0.0:
                keep.append((a, 0.0))
                continue
            i00, i01, i11 = s11 / det, -s01 / det, s00 / det
            d2 = yx * (i00 * yx + i01 * yy) + yy * (i01 * yx + i11 * yy)
            if d2 > self._tuning.fix_gate_sigmas ** 2:
                continue
            # K = (HP)ᵀ S⁻¹ (3×2); state += K y; P -= K HP
            k = [(h0[j] * i00 + h1[j] * i01, h0[j] * i01 + h1[j] * i11) for j in range(3)]
            dx = [k[j][0] * yx + k[j][1] * yy for j in range(3)]
            ox, oy = ox + dx[0], oy + dx[1]
            # (never before the route's first edge: nothing is known behind it)
            a.s = max(min(a.s + dx[2], a.link.end_s), a.link_at(-math.inf).start_s)
            (k0x, k0y), (k1x, k1y), (k2x, k2y) = k
            p00, p01, p02, p11, p12, p22 = (p00 - (k0x * h0[0] + k0y * h1[0]),
                                            p01 - (k0x * h0[1] + k0y * h1[1]),
                                            p02 - (k0x * h0[2] + k0y * h1[2]),
                                            p11 - (k1x * h0[1] + k1y * h1[1]),
                                            p12 - (k1x * h0[2] + k1y * h1[2]),
                                            p22 - (k2x * h0[2] + k2y * h1[2]))
            a.along_sigma = math.sqrt(max(p22, 1e-4))
            a.fix_state = (ox, oy, p00, p01, p02, p11, p12, p22, g.t_ns, corrected)
            a.add_residual(self._s_meas, d2, self.config.window_m)
            keep.append((a, d2))
        if not keep:
            return alts  # no hypothesis fits the fix: it says nothing the gate did not
        out = [a for a, _d2 in keep]
        finite = [a.sigma0 for a in out if math.isfinite(a.sigma0)]
        if not finite:
            return out
        best = min(finite)
        floor = max(best, 1.0)
        return [a for a in out if a.evidence_m < self.config.min_evidence_m
                or not math.isfinite(a.sigma0)
                or (a.sigma0 - best) / floor < self._tuning.fix_exclusion_p]

    def _translated_fix(self, alt: Alternative, g: GatedFix, centre: float
                        ) -> tuple[float, float]:
        """The uncorrected fix with the route's estimated offset removed. A route without an
        estimate yet (the first uncorrected fix on it) takes the fix's whole residual against
        its predicted position as the offset: one fix says nothing about which road."""
        if alt.fit_offset is None:
            px, py, _h = self._geometry.position(*alt.locate(centre))
            alt.fit_offset = (g.x - px, g.y - py, g.t_ns)
        ox, oy, _t = alt.fit_offset
        return g.x - ox, g.y - oy

    def _update_translation(self, alt: Alternative, g: GatedFix, s: float) -> float:
        """Move the route's offset estimate towards this fix's residual (fix minus the matched
        point at route arclength s), exponentially over ``translation_time_s``: the recursive
        form of the window's translation. Returns the prior's share of the residual (an
        offset beyond what SA makes, relative to ``translation_prior_m``); a route that needs
        more than ``translation_max_m`` is implausible (§8.4.3) and gets a residual that
        excludes it."""
        ox, oy, t_last = alt.fit_offset
        px, py, _h = self._geometry.position(*alt.locate(s))
        vx, vy = g.x - px, g.y - py
        k = 1.0 - math.exp(-max(g.t_ns - t_last, 0) * 1e-9 / self._tuning.translation_time_s)
        ox, oy = ox + k * (vx - ox), oy + k * (vy - oy)
        alt.fit_offset = (ox, oy, g.t_ns)
        size2 = ox * ox + oy * oy
        if size2 > self._tuning.translation_max_m ** 2:
            return math.inf
        return size2 / self._tuning.translation_prior_m ** 2

    def _near_any_alternative(self, g: GatedFix, radius: float) -> bool:
        """Cheap pre-test for the off-road check: the fix is near the best alternative's
        current position (then it is certainly near a road)."""
        best = self.alternatives[0]
        x, y, _h = self._geometry.position(*best.locate(best.s))
        return math.hypot(g.x - x, g.y - y) < 0.5 * radius

    def _turn_consistent(self, alts: list[Alternative]) -> list[Alternative]:
        """Drop alternatives whose road turned differently from the vehicle over the last
        ``turn_base_m`` (gyro heading change vs the route's): a cheap plausibility test that
        works between fixes, e.g. against a U-turn branch at a dead end or the reverse lane."""
        samples = self._samples
        if not self._has_can or (len(alts) < 2 and not self.dead_reckoning_only) or \
                len(samples) < 2 or samples.span() < self._tuning.turn_base_m:
            return alts
        sv = samples.s
        # the last sample at least the base behind (the first one if none is)
        k = max(int(np.searchsorted(sv, self._s_meas - self._tuning.turn_base_m, side="right")) - 1,
                0)
        phi, t = samples.phi_gyro, samples.t_s
        bias = self.yaw_bias_rad_s or 0.0
        turned = float((phi[-1] - phi[k]) - bias * (t[-1] - t[k]))
        base = self._s_meas - float(sv[k])
        dr_heading = self.gate.dead_reckoned[2] if self.gate.heading_known else None
        keep = []
        if self.dead_reckoning_only:
            # every route is known behind the car from where it was placed (a branch's from
            # its parent's): test each once it has been driven for the base, not only once
            # it has been driven for the base since its last junction (in a town that is
            # hardly ever), since nothing else prunes the start positions' branches
            for a in alts:
                if a.s - a.origin_s < base or self._turns_like_near(a, base, turned, None):
                    keep.append(a)
        else:
            for a in alts:
                if a.evidence_m < base or self._turns_like_near(a, base, turned, dr_heading):
                    keep.append(a)
        return keep or alts

    def _turns_like_near(self, alt: Alternative, base: float, turned: float,
                         dr_heading: float | None) -> bool:
        """:meth:`_turns_like` at the alternative's position or a few metres off it."""
        return any(self._turns_like(alt, alt.s + slack, base, turned, dr_heading)
                   for slack in self._tuning.turn_slacks_m)

    def _turns_like(self, alt: Alternative, s: float, base: float, turned: float,
                    dr_heading: float | None) -> bool:
        """The route at arclength s turned by ``turned`` (rad) over the last ``base`` metres,
        as the vehicle did, and points the way the dead reckoning does."""
        h1 = self._geometry.position(*alt.locate(s))[2]
        h0 = self._geometry.position(*alt.locate(s - base))[2]
        # the route's turn, unwrapped by the measured one (turns above 180° are rare)
        miss = math.remainder((h1 - h0) - turned, math.tau)
        # and the absolute direction against the GNSS-anchored dead reckoning: the reverse
        # lane turns like the right one but points the other way
        wrong_way = dr_heading is not None and abs(
            math.remainder(h1 - dr_heading, math.tau)) > self._tuning.max_heading_mismatch
        limit = self._tuning.max_turn_mismatch_dr if self.dead_reckoning_only \
            else self._tuning.max_turn_mismatch
        return abs(miss) <= limit and not wrong_way

    def _merge(self, alts: list[Alternative]) -> list[Alternative]:
        """One alternative per position: routes reaching the same edge and offset by different
        paths are the same hypothesis from here on; keep the better one."""
        # dead reckoning only there are no coordinate residuals (σ0 = ∞ for all): the
        # profile's σ0 ranks them
        rank = (lambda a: (a.profile_rank, a.sigma0)) if self.dead_reckoning_only else \
            (lambda a: a.sigma0)
        best_at: dict[tuple[int, int], Alternative] = {}
        for a in alts:
            key = (a.link.edge, round(a.s - a.link.start_s))
            other = best_at.get(key)
            if other is None or rank(a) < rank(other):
                best_at[key] = a
        return sorted(best_at.values(), key=rank)

    @property
    def _sigma_floor(self) -> float:
        cfg = self.config
        return cfg.sigma_floor_m if self._has_can else cfg.gnss_only_sigma_floor_m

    def _coordinate_decide(self, alts: list[Alternative]) -> list[Alternative]:
        """Exclude by relative accuracy of the coordinate residuals, p ≥ 30 % (§8.4.3)."""
        cfg = self.config
        for a in alts:
            a.profile = None
        best = alts[0].sigma0  # sorted: finite σ0 first
        if not math.isfinite(best):
            return alts[: self._cap]  # nothing measured yet: nothing to exclude
        sigma_min = max(best, self._sigma_floor)
        if self._has_can:
            threshold, evidence = cfg.coordinate_exclusion_p, cfg.min_evidence_m
        else:
            threshold, evidence = cfg.gnss_only_exclusion_p, cfg.gnss_only_min_evidence_m
        # alternatives without residuals yet (σ0 = ∞) have no evidence against them
        keep = [a for a in alts if a.evidence_m < evidence
                or not (s0 := a.sigma0) < math.inf or (s0 - best) / sigma_min < threshold]
        return keep[: self._cap]

    def _profile_decide(self, alts: list[Alternative], method: str) -> list[Alternative]:
        """Match every plausible alternative's profile; exclude at p ≥ 50 % of the profile σ0
        or on implausible parameters (§8.4.3); order by profile σ0."""
        cfg = self.config
        # the measured profile ends a half window behind the car (two-sided smoothing), so a
        # branch's own evidence in it starts that much later than on the coordinates
        evidence = cfg.min_evidence_m + cfg.half_window_m
        # alternatives hopeless on coordinates are not worth a profile fit; of the others,
        # fit those whose route (or the route they branched from) matched best last time:
        # routes that share their fixes, behind a junction or while the fixes are refused,
        # have equal coordinate residuals, and that order would pick among them blindly
        survivors = sorted(self._coordinate_decide(alts),
                           key=lambda a: (a.profile_rank, a.sigma0))
        # routes that are one up to the car and differ only in the junctions looked ahead
        # match the window alike (it lies behind the car): one fit serves them all
        groups: dict[int, list[Alternative]] = {}
        for a in survivors:
            groups.setdefault(id(a.link_at(a.s)), []).append(a)
        ordered = list(groups.values())
        budget = cfg.start_profile_fits if self.dead_reckoning_only \
            else self._tuning.max_profile_fits
        cand = [a for group in ordered[:budget] for a in group]
        # a branch not fitted yet has no verdict against it: it waits for its turn
        waiting = [a for group in ordered[budget:] for a in group
                   if a.evidence_m < evidence]
        for a in waiting:
            a.profile = None
        fitted: list[Alternative] = []
        unfitted: list[Alternative] = []
        measured: list[tuple[np.ndarray, np.ndarray] | None] = []  # made on first need
        for group in ordered[:budget]:
            head = group[0]
            self._fit_or_carry(head, method, measured)
            for a in group:
                if a is not head:
                    a.profile, a.last_fit, a.fit_start = head.profile, head.last_fit, \
                        head.fit_start
                if a.profile is not None:
                    a.profile_rank = a.profile.sigma0
                if a.profile is not None and a.profile.plausible:
                    fitted.append(a)
                elif a.profile is None or not a.profile.converged or a.evidence_m < evidence:
                    # no verdict from the profile (too short, no convergence, or a young
                    # branch): the coordinates, which it passed, decide alone
                    unfitted.append(a)
        if not fitted:
            return cand + waiting
        if self.dead_reckoning_only:
            self._place_by_profile(fitted)
        fitted.sort(key=lambda a: a.profile.sigma0)
        floor = self._tuning.profile_sigma_floor[method]
        s_min = max(fitted[0].profile.sigma0, floor)
        keep = [a for a in fitted
                if a.evidence_m < evidence
                or (a.profile.sigma0 - fitted[0].profile.sigma0) / s_min
                < cfg.profile_exclusion_p]
        return self._recent_fit_first(keep + unfitted + waiting)

    def _place_by_profile(self, alts: list[Alternative]) -> None:
        """Dead reckoning only: each hypothesis's own profile fit places the car along its
        route (the arclength shift u of §6.1 is the position on the road); there is no
        coordinate estimate to weigh it against. However far the fit moved it: its σ0 is that
        of the position it converged to, so a hypothesis left behind would keep the σ0 of a
        place it is not at (the start positions 5 m apart converge to the same curves, and
        :meth:`_merge` then keeps one of them)."""
        for a in alts:
            prof = a.profile
            if not prof.converged or not a.link_at(prof.s).start_s <= prof.s <= a.link.end_s:
                continue
            s_m, sig_m = prof.s, max(prof.sigma_s, 0.05)
            s_p, sig_p = a.s, a.along_sigma
            if math.isfinite(sig_p) and abs(s_m - s_p) <= 3.0 * math.hypot(sig_p, sig_m):
                # the dead-reckoned position and the fit's agree: combine by their variances
                # (one-dimensional Kalman update of the along-track position)
                w_p, w_m = 1.0 / sig_p ** 2, 1.0 / sig_m ** 2
                a.s = (w_p * s_p + w_m * s_m) / (w_p + w_m)
                a.along_sigma = 1.0 / math.sqrt(w_p + w_m)
            elif not math.isfinite(sig_p) or (
                    not self._fixes_observed and sig_m < sig_p
                    and abs(s_m - s_p) <= max(self._tuning.max_profile_jump_m, 3.0 * sig_p)):
                # the fit knows better: re-placed (but a fit that slid to another curve
                # further off than the dead reckoning can have drifted is no correction)
                a.s, a.along_sigma = s_m, sig_m

    def _recent_fit_first(self, alts: list[Alternative]) -> list[Alternative]:
        """Put first an alternative whose fixes over the last ``recent_m`` fit far better
        than the profile's best. Just past a junction the branches share their window and
        the profile still sees only the shared part (it ends a half window behind the car),
        while the latest fixes already tell the branches apart."""
        if len(alts) < 2:
            return alts
        recent = [a.recent_rms(self._s_meas - self._tuning.recent_m) for a in alts]
        k = int(np.argmin(recent))
        if k and recent[k] * self._tuning.recent_ratio < recent[0] \
                and recent[0] - recent[k] > self._tuning.recent_min_m:
            alts.insert(0, alts.pop(k))
        return alts

    def _fit_or_carry(self, alt: Alternative, method: str,
                      measured: list[tuple[np.ndarray, np.ndarray] | None]) -> None:
        """Set ``alt.profile``: its last fit carried forward when the window moved by less
        than ``profile_refit_m`` since (high-rate GNSS), else a new fit against the
        measured profile (made once per epoch into ``measured``)."""
        recent = alt.last_fit
        if recent is not None and recent[0] == method and \
                self._s_meas - recent[1] < self._tuning.profile_refit_m:
            alt.profile = replace(recent[2], s=recent[2].s + self._s_meas - recent[1])
            return
        if not measured:
            measured.append(self._measured_profile(method))
        alt.profile = self._profile_fit(alt, method, measured[0]) \
            if measured[0] is not None else None
        alt.last_fit = (method, self._s_meas, alt.profile) if alt.profile is not None else None

    # ------------------------------------------------------------------ profile match

    def _similarity_carried(self, alt: Alternative) -> tuple[float, float] | None:
        """:meth:`_similarity`, recomputed only after the vehicle moved ``profile_refit_m``
        on the same alternative and carried forward by the driven distance in between."""
        cached = self._similarity_cache
        if cached is not None and cached[0] is alt and \
                self._s_meas - cached[1] < self._tuning.profile_refit_m:
            result = cached[2]
            return None if result is None else (result[0] + self._s_meas - cached[1],
                                                result[1])
        result = self._similarity(alt)
        self._similarity_cache = (alt, self._s_meas, result)
        return result

    def _similarity(self, alt: Alternative) -> tuple[float, float] | None:
        """Helmert similarity (6.2.2) of the dead-reckoned window onto the
        alternative's route, slid over all offsets (``matcher.algorithms.coordinates``); the
        current dead-reckoned point, transformed, projected onto the route gives the arclength.
        Returns (route arclength, point error) or None. Used while the window holds fewer than
        two curves, where the profile images are not unique."""
        from matcher.algorithms.coordinates import match_similarity, resample_polyline

        samples = self._samples
        if not self._has_can or len(samples) < 20 or samples.span() < self._tuning.min_similarity_m:
            return None
        sv = samples.s
        phi = samples.phi_gyro
        bias = self.yaw_bias_rad_s
        if bias is None:  # an unknown gyro bias bends the dead-reckoned track: no Helmert
            return None
        t = samples.t_s
        phi = phi - bias * (t - t[-1])
        ds = np.diff(sv)
        mid = 0.5 * (phi[1:] + phi[:-1])  # chord headings (5.3)
        xy = np.column_stack((np.concatenate(([0.0], np.cumsum(ds * np.cos(mid)))),
                              np.concatenate(([0.0], np.cumsum(ds * np.sin(mid))))))
        span = sv[-1] - sv[0]
        links = alt.tail_edges(alt.s - span - self._tuning.similarity_margin_m)
        pts, ss = route_polyline(self.net, links)
        lo, hi = alt.s - span - self._tuning.similarity_margin_m, \
            alt.s + self._tuning.similarity_margin_m
        keep = (ss >= lo) & (ss <= hi)
        if keep.sum() < 2:
            return None
        route = resample_polyline(pts[keep], self._tuning.similarity_step_m)
        measured = resample_polyline(xy, self._tuning.similarity_step_m)
        if measured.shape[0] < 8 or route.shape[0] < measured.shape[0]:
            return None
        fit = match_similarity(measured, route, self._tuning.similarity_step_m)
        if not fit.success or fit.reflected or \
                abs(fit.scale_x - 1.0) > DECISION.max_scale_deviation:
            return None
        x_now, y_now = fit.transform(xy[-1:])[0]
        s_now, _d, _h = project_on_links(self._geometry, links, float(x_now), float(y_now),
                                         alt.s - self._tuning.max_profile_jump_m,
                                         alt.s + self._tuning.max_profile_jump_m)
        return s_now, max(fit.point_error, self._tuning.similarity_sigma_floor_m)

    def _choose_method(self, best: Alternative) -> str:
        """Dissertation ch. 6: curvature image when the yaw sensor has a bias, heading image
        otherwise, coordinates while the window holds fewer than two curves or no CAN."""
        if not self._has_can or len(self._samples) < 20 or \
                self._samples.span() < 3 * self.config.half_window_m:
            return "coordinates"
        forced = self.config.method
        if forced == "coordinates":
            return forced
        if forced == "auto":
            route = self._route_profile(best)
            # dead reckoning only, one curve will do: the hypotheses are placed already (the
            # ambiguity two curves resolve is among them), the scale's prior holds m, and
            # nothing else corrects the odometer's along-track drift
            # (the same with uncorrected fixes whose offset is removed: they do not place
            # the car along the road either)
            need = 1 if self.dead_reckoning_only or best.fit_offset is not None else 2
            if route is None or self._curves(route, best.s) < need:
                return "coordinates"
        if forced != "auto":
            return forced
        # a bias measured at standstill is removed from the heading; one that is not known
        # (no standstill yet) may be there: the curvature image absorbs it (b)
        return "curvature" if self.yaw_bias_rad_s is None else "heading"

    def _measured_profile(self, method: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(x, f1): the measured heading (or curvature) over the window at the fit grid, x
        relative to the current position, interior points only (two-sided windows)."""
        cfg = self.config
        samples = self._samples
        xs = samples.s - self._s_meas
        phi = samples.phi_gyro
        bias = self.yaw_bias_rad_s
        if bias is not None:  # remove the standstill-estimated bias (8.2.3 ZUPT)
            t = samples.t_s
            phi = phi - bias * (t - t[-1])
        step = self._tuning.fine_step_m
        fine = np.arange(xs[0], xs[-1], step)
        if fine.size < 10:
            return None
        fit = uniform_local_cubic(fine[0], step, np.interp(fine, xs, phi), cfg.half_window_m)
        hw = cfg.half_window_m
        # only grid points with a two-sided window: at the current position the measured
        # profile is one-sided (the road ahead is not driven yet) while the map's is not, and
        # that mismatch biases the shift; the arclength model y = m·x − u carries the fitted
        # shift to x = 0 instead
        grid = grid_over(fine[0] + hw, -hw, cfg.profile_step_m)
        if grid.size < 30:
            return None
        f1 = fit.derivative(grid) if method == "curvature" else fit.value(grid)
        return grid, np.asarray(f1)

    def _route_profile(self, alt: Alternative) -> LocalCubicFit | None:
        """Smoothed heading of the alternative's route around the window (local cubic fit,
        3.4), cached on the alternative and rebuilt only every few tens of metres."""
        cfg = self.config
        cache = alt.route_cache
        if cache is not None and alt.s - cache[0] < self._tuning.route_cache_m:
            return cache[1]
        s_lo = alt.s - cfg.window_m - 2 * cfg.half_window_m
        s_hi = alt.s + self._tuning.route_cache_m
        links = alt.tail_edges(s_lo)
        pts, ss = route_polyline(self.net, links)
        fit = None
        if ss.size >= 2 and ss[-1] - ss[0] >= 2 * cfg.half_window_m:
            seg = np.diff(pts, axis=0)
            ok = np.hypot(seg[:, 0], seg[:, 1]) > 1e-6
            heading = np.unwrap(np.arctan2(seg[ok, 1], seg[ok, 0]))
            starts = ss[:-1][ok]
            fine = np.arange(max(s_lo, ss[0]), min(s_hi, ss[-1]), self._tuning.fine_step_m)
            if fine.size < 2:
                alt.route_cache = (alt.s, None, None)
                return None
            steps = heading[np.clip(np.searchsorted(starts, fine, side="right") - 1, 0,
                                    heading.size - 1)]
            fit = uniform_local_cubic(fine[0], self._tuning.fine_step_m, steps, cfg.half_window_m)
            if not np.isfinite(fit.coeffs[:, 0]).all():  # route shorter than one window
                fit = None
        alt.route_cache = (alt.s, fit, None)
        return fit

    def _route_curvature(self, alt: Alternative, route: LocalCubicFit) -> LocalCubicFit:
        cache = alt.route_cache
        if cache[2] is None:
            curv = uniform_local_cubic(route.grid[0], self._tuning.fine_step_m, route.coeffs[:, 1],
                                       4 * self._tuning.fine_step_m)
            alt.route_cache = (cache[0], cache[1], curv)
            return curv
        return cache[2]

    def _profile_fit(self, alt: Alternative, method: str,
                     measured: tuple[np.ndarray, np.ndarray]) -> _ProfileResult | None:
        """4-parameter fit of the measured profile against the alternative's route (6.1.2)."""
        route = self._route_profile(alt)
        if route is None:
            return None
        x, f1 = measured
        # start where this alternative's previous fit ended (the window moved by one epoch):
        # two or three iterations instead of eight
        start = alt.fit_start
        dr_only = self.dead_reckoning_only
        # (dead reckoning only, an amplitude far from 1 is no start to keep: on a straight
        # window a collapses towards 0 with b taking the heading, and from there the shift
        # is unconstrained)
        warm = start is not None and start[0] == method and (
            not dr_only or abs(start[1] - 1.0) <= self._tuning.max_value_scale_error)
        if method == "curvature":
            ref = self._route_curvature(alt, route)
            b0 = 0.0
        else:
            ref = route
            if warm:  # the start is known: only whether the window meets the route at all
                if not overlaps(ref, alt.s + x):
                    return None
                b0 = 0.0
            else:
                rv = ref.value(alt.s + x)
                if not np.isfinite(rv).any():
                    return None
                b0 = float(np.nanmean(f1 - rv))
        scale_sigma = self._tuning.calibrated_scale_sigma if self.gate.scale_calibrated else \
            self._tuning.uncalibrated_scale_sigma
        a0, m0 = 1.0, 1.0
        if warm:
            _method, a0, b0, m0 = start
        fit = fit_profile(x, f1, ref, shift=-alt.s, offset=b0, amplitude=a0, scale=m0,
                          scale_sigma=scale_sigma, tolerance=self._tuning.fit_tolerance_m)

        def plausible_fit(f) -> bool:
            # implausible only where the parameter is determined well enough to say so: on
            # a window with little heading change a and m are loose, and their scatter is no
            # evidence against the route
            sig_a, sig_m = float(f.sigma[0]), float(f.sigma[2])
            return bool(f.converged and f.n >= 30
                        and abs(f.scale - 1.0) <= self._max_scale_error + 3.0 * sig_m
                        and abs(f.amplitude - 1.0) <= self._tuning.max_value_scale_error
                        + 3.0 * sig_a)

        if dr_only and fit.n >= 30 and not plausible_fit(fit) and \
                math.isfinite(alt.along_sigma):
            # a placed hypothesis whose fit fails from where the dead reckoning put it may
            # sit metres off a curve (the odometer drifts, the car rounds corners): the
            # fit started afresh at shifts within its along-track uncertainty
            reach = min(self._tuning.refit_sigmas * alt.along_sigma, self._tuning.refit_max_m)
            step = self._tuning.refit_step_m
            k = np.arange(1, int(reach // step) + 1) * step
            starts = alt.s + np.concatenate((-k, k))
            fit = refit_from_starts(x, f1, ref, starts, method == "curvature", scale_sigma,
                                    self._tuning.fit_tolerance_m, plausible_fit) or fit
        if fit.n < 30:
            if dr_only:
                # a start that led the fit off the route is no start for the next one (on
                # a straight window a collapses towards 0 with b taking the heading, and
                # from there the shift is unconstrained). With GNSS the coordinates carry
                # the position meanwhile, and there resetting measured worse
                # (benchmarks/README.md)
                alt.fit_start = None
            return None
        alt.fit_start = (method, fit.amplitude, fit.offset, fit.scale) if fit.converged \
            else None
        plausible = plausible_fit(fit)
        # the fit grid is finer than the ±30 m smoothing, so neighbouring residuals are
        # correlated: inflate σ by √(samples per window) to keep it honest
        inflation = math.sqrt(2 * self.config.half_window_m / self.config.profile_step_m)
        s_now = -fit.shift
        if dr_only and self._tuning.dr_anchor_last_curve:
            # the window's m is the map-to-odometer scale over its curves, where the car
            # rounds the corners the polygon turns sharply (map arclength 5–10 % longer);
            # carried over the straight from the window's last curve to the car it would
            # push the position ahead by (m − 1)·that distance at every fit. From the end
            # of the last curve (y = m·x − u there) the odometer's own scale carries it
            anchor = last_curve_end(x, f1, method == "curvature")
            s_now += (fit.scale - 1.0) * anchor
        return _ProfileResult(s_now, float(fit.sigma[3]) * inflation, fit.sigma0,
                              plausible, fit.converged)

    def _curves(self, route: LocalCubicFit, s_now: float) -> int:
        """Curves in the window behind s_now: runs of |κ| > 1/300 m (8.4.2: ≥ 2 needed).
        The running count of curve starts is made once per route profile (it is asked at
        every epoch, the profile changes every ``route_cache_m``)."""
        memo = self._curve_memo
        if memo is None or memo[0] is not route:
            k = np.abs(np.nan_to_num(route.coeffs[:, 1])) > 1.0 / 300.0
            starts = np.concatenate((k[:1], k[1:] & ~k[:-1]))
            memo = self._curve_memo = (route, np.cumsum(starts))
        i = int(np.searchsorted(route.grid, s_now, side="right"))
        return int(memo[1][i - 1]) if i else 0

    # ------------------------------------------------------------------ output

    def _output(self, t_ns: int, alts: list[Alternative], method: str,
                standing: bool = False) -> MatchedPosition:
        cfg = self.config
        best = alts[0]
        s = best.s
        # no residual yet (fresh start, dead reckoning only): σ unknown → the search radius
        sigma_along = max(best.sigma0, 0.1) if math.isfinite(best.sigma0) else \
            cfg.search_radius_m
        used = "coordinates"
        dr_only = self.dead_reckoning_only
        if dr_only:  # no coordinates: the last profile placement, grown since, or the circle
            sigma_along = best.along_sigma if math.isfinite(best.along_sigma) else \
                self._start_radius
            used = "dead_reckoning"
        # uncorrected fixes with their offset removed: along the road the odometer's σ since
        # the last placement counts, and a profile or the similarity may move the car as
        # far as that σ says (not only the few metres a fix's own error allows)
        translated = not dr_only and best.fit_offset is not None
        jump = self._tuning.max_profile_jump_m
        if translated:
            sigma_along = max(sigma_along, best.along_sigma)
            jump = self._tuning.translation_max_jump_m
        if method == "coordinates" and self.config.similarity and not dr_only and \
                self._has_can:  # (the similarity fits the dead-reckoned track: CAN only)
            sim = self._similarity_carried(best)
            if sim is not None and abs(sim[0] - best.s) < min(
                    jump, 3.0 * math.hypot(sim[1], sigma_along) + 1.0):
                w_s, w_c = 1.0 / max(sim[1], 0.05) ** 2, 1.0 / max(sigma_along, 0.05) ** 2
                s = (w_s * sim[0] + w_c * best.s) / (w_s + w_c)
                sigma_along = 1.0 / math.sqrt(w_s + w_c)
                best.s = s
                if translated:
                    best.along_sigma = sigma_along
                used = "similarity"
        prof = getattr(best, "profile", None)
        if not standing and prof is not None and prof.plausible and abs(prof.s - best.s) < min(
                jump, 3.0 * math.hypot(prof.sigma_s, sigma_along) + 1.0):
            used = f"{method}_image"  # the profile decided the road (p below is its)
            if dr_only:
                pass  # already placed by its own fit (_place_by_profile)
            elif prof.sigma_s \
                    < (sigma_along if translated else self._tuning.profile_position_sigma_m):
                # the profile shift and the coordinate position are independent estimates
                # of the same arclength: combine them by their variances
                w_p = 1.0 / max(prof.sigma_s, 0.01) ** 2
                w_c = 1.0 / max(sigma_along, 0.01) ** 2
                s = (w_p * prof.s + w_c * best.s) / (w_p + w_c)
                sigma_along = 1.0 / math.sqrt(w_p + w_c)
                best.s = s
                if translated:
                    best.along_sigma = sigma_along
        edge, offset = best.locate(s)
        x, y, heading = self._geometry.position(edge, offset)
        lon, lat = self._plane.to_lonlat(x, y)
        # a rival is an alternative somewhere else *now*: branches that share this edge and
        # differ only in the junctions looked ahead are one position, not a doubt about it
        rivals = [a for a in alts[1:] if a.locate(a.s)[0] != edge]
        if used in ("coordinates", "similarity", "dead_reckoning"):
            sigma_min = max(best.sigma0, self._sigma_floor)
            threshold = cfg.coordinate_exclusion_p if self._has_can else \
                cfg.gnss_only_exclusion_p
            ps = [(a.sigma0 - best.sigma0) / sigma_min for a in rivals]
        else:
            sigma_min = max(prof.sigma0, self._tuning.profile_sigma_floor[method])
            threshold = cfg.profile_exclusion_p
            ps = [(a.profile.sigma0 - prof.sigma0) / sigma_min for a in rivals
                  if getattr(a, "profile", None) is not None]
        ps = [v for v in ps if math.isfinite(v)]  # rivals without residuals yet say nothing
        p = float(min(min(ps, default=self._tuning.p_no_rival), self._tuning.p_no_rival))
        if dr_only and used.endswith("_image"):
            # a rival whose own profile fits far worse (p at the exclusion threshold) or not
            # plausibly is no doubt about the road, only not old enough to be excluded
            floor = self._tuning.profile_sigma_floor[method]
            rivals = [a for a in rivals if a.profile is None or (
                a.profile.plausible and (a.profile.sigma0 - prof.sigma0)
                / max(prof.sigma0, floor) < threshold)]
        decided = not rivals and not self._just_past_junction(best, s, offset, sigma_along)
        if dr_only:
            decided = decided and self._dr_fits(best, method, prof, t_ns)
        confidence = min(1.0, 0.5 + 0.5 * p / threshold) if decided else 0.5 * min(
            1.0, max(p, 0.0) / threshold)
        return MatchedPosition(
            t_ns=t_ns, lat=float(lat), lon=float(lon),
            way_id=int(self.net.edge_way_id[edge]), s_m=float(s),
            along_sigma_m=float(sigma_along * self._tuning.dr_sigma_inflation if dr_only
                                else sigma_along),
            method=used, p=p,
            confidence=float(confidence), decided=decided, edge_id=int(edge),
            heading_deg=_compass_deg(heading),
            alternatives=len(alts),
        )

    def _dr_fits(self, best: Alternative, method: str, prof: _ProfileResult | None,
                 t_ns: int) -> bool:
        """Dead reckoning only: does the best hypothesis still fit the drive? Its profile
        must be plausible whenever one is matched and its position must have been placed by
        a fit to within ``dr_decided_sigma_m`` and its last fit must pass the global test
        (σ0 below ``dr_decided_sigma0_heading`` / ``_curvature``, §8.4.3: with no rival left
        the relative p cannot tell a look-alike road); ``dr_lost_fits`` implausible fits in a row
        mean no road near the start fits the drive (counted in ``lost_epochs``)."""
        if method in ("heading", "curvature"):
            if prof is not None and prof.plausible:
                self._dr_bad_fits = 0
            else:
                self._dr_bad_fits += 1
        if self._dr_bad_fits >= self._tuning.dr_lost_fits:
            self.lost_epochs += 1
            if (self._dr_bad_fits - self._tuning.dr_lost_fits) % (4 * self._tuning.dr_lost_fits) \
                    == 0:
                self._relocalise_dead_reckoning(best, t_ns)
            if self.lost_epochs == 1 or self.lost_epochs % 100 == 0:
                self.diagnostics.append(Diagnostic(
                    t_ns, "matcher", "start_mismatch",
                    f"the best road near the start has not fitted the measured profile for "
                    f"{self._dr_bad_fits} epochs ({self.lost_epochs} epochs so far): the start "
                    "position is wrong or the map is missing the road"))
            return False
        limit = self._tuning.dr_decided_sigma0_curvature if method == "curvature" else \
            self._tuning.dr_decided_sigma0_heading
        return best.along_sigma <= self._tuning.dr_decided_sigma_m and best.profile_rank <= limit

    def _relocalise_dead_reckoning(self, best: Alternative, t_ns: int) -> None:
        """Dead reckoning only, the best hypothesis lost (its profile no longer fits): new
        candidates (§6.3) around where it puts the car, the circle widened by its along-track
        σ, in every direction; the measured profile window is kept, so they are tested
        against the drive so far as soon as their routes are long enough."""
        x, y, _h = self._geometry.position(*best.locate(best.s))
        sigma = best.along_sigma if math.isfinite(best.along_sigma) else 0.0
        radius = min(self._start_radius + 3.0 * sigma, self._tuning.dr_relocalise_max_m)
        fresh = start_alternatives(self.net, x, y, radius, None, self.config.start_step_m,
                                   self.config.start_max_alternatives)
        if not fresh:
            return
        self.relocalisations += 1
        # the hypotheses held so far stay (an implausible run on the right road, through
        # corners the car rounds, must not cost it its position); the fresh ones join them
        self.alternatives = (self.alternatives + fresh)[: self.config.start_max_alternatives]
        self.diagnostics.append(Diagnostic(t_ns, "matcher", "relocalise",
                                           "dead reckoning only: the best route no longer fits "
                                           "the measured profile; candidates placed afresh "
                                           f"within {radius:.0f} m"))

    def _just_past_junction(self, alt: Alternative, s: float, offset: float,
                            sigma_along: float) -> bool:
        """Within the along-track uncertainty past a junction where the route could have
        branched, the road itself is in doubt (the car may not have reached the junction
        yet), whatever the alternatives say."""
        if offset >= max(self._tuning.junction_sigmas * sigma_along, self._tuning.junction_min_m):
            return False
        parent = alt.link_at(s).parent
        return parent is not None and len(self.net.successors(parent.edge,
                                                              u_turn=self.config.u_turns)) > 1

    # ------------------------------------------------------------------ results

    def route(self) -> list[int]:
        """Matched edge ids in driving order (best alternative; earlier pieces before any
        re-initialisation first), consecutive duplicates removed."""
        pieces = [*self._finished_routes]
        if self.alternatives:
            pieces.append(_edges_up_to(self.alternatives[0], self.alternatives[0].s))
        out: list[int] = []
        for piece in pieces:
            if out and piece and int(self.net.edge_to[out[-1]]) != int(
                    self.net.edge_from[piece[0]]):
                # a re-initialisation broke the chain: bridge by the shortest connection
                out.extend(shortest_connection(self.net, out[-1], piece[0],
                                               self._tuning.bridge_max_m))
            for e in piece:
                if not out or out[-1] != e:
                    out.append(e)
        return out


def _corrected(g: GatedFix) -> bool:
    """A differentially corrected (or RTK) fix: its error is metres, not SA's tens."""
    return g.fix.quality in (FixQuality.DGPS, FixQuality.RTK_FIXED, FixQuality.RTK_FLOAT)


def _compass_deg(heading: float) -> float:
    """Map-plane heading (rad, counter-clockwise from east) as a compass bearing (deg)."""
    return float((90.0 - math.degrees(heading)) % 360.0)


def _edges_up_to(alt: Alternative, s: float) -> list[int]:
    """The alternative's edges from where it was placed up to route arclength s (its
    current position: not the branches looked ahead)."""
    return route_edges(alt.link_at(s), alt.origin_s)

