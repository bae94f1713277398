"""The online engine's state and its prediction: what it knows between epochs (ch. 6, §8.2).

:class:`EngineState` holds everything the engine carries from one measurement to the next
(the route alternatives, the measured arclength, the integrated headings, the sample window,
the gate, the counters); every part of the engine works on this one object, so a field has
one home however many parts read it. Its properties are the views derived from it (dead
reckoning only or GNSS-aided, the cap on alternatives, the σ floor).

:class:`Prediction` advances the state by the car's own sensors: each odometry step scales
the wheel distance, integrates gyro and wheel heading, learns the gyro bias at standstill
(ZUPT, 8.2.3), feeds the gate's dead reckoning and the sample window, and starts a
dead-reckoning epoch every ``dr_epoch_m`` of travel.

:class:`Part` is what the parts share: the state, and the other parts by name (``predict``,
``hyp``, ``fit``, ``decide``, ``emit``; the engine as ``engine``), set once all exist.
"""

from __future__ import annotations

import math
from collections import deque
from typing import TYPE_CHECKING

import numpy as np

from matcher.localfit import LocalCubicFit
from matcher.online import odometry_steps
from matcher.online.alternatives import Alternative, EdgeGeometryCache
from matcher.online.calibration import Calibration
from matcher.online.config import EngineConfig
from matcher.online.gating import CORRECTED, GatedFix, GnssGate
from matcher.online.history import OdometryHistory
from matcher.online.inputs import OdometryColumns, OdometryRun, OdometryStep
from matcher.online.modes import FIX_MODES, METHODS
from matcher.online.window import SampleWindow
from matcher.roadmap.projection import LinearisedProjection
from vehicle.records import Diagnostic, MatchedPosition

if TYPE_CHECKING:
    from matcher.online.decision import Decision
    from matcher.online.emit import Emit
    from matcher.online.engine import OnlineMatcher
    from matcher.online.fitting import Fitting
    from matcher.online.hypotheses import Hypotheses


class EngineState:
    """What the engine carries from one measurement to the next; every part works on this one
    object (the fields are those the one-class engine set on itself)."""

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
        #: the odometer scale and gyro bias learnt from the decided fits
        self.calibration = Calibration(self)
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
        self._downgraded = False  # it is uncorrected, the one before it was corrected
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
        #: the last accepted corrected fix that lay too far from the best route (its
        #: ``fix_disagrees`` diagnostic said so once), None while the fixes agree
        self._disagreeing_fix: GatedFix | None = None
        self.start_off_map = False
        self._phi_epoch = 0.0  # integrated heading at the previous epoch
        #: the candidates came from start positions (given, or fix_mode "dr" around the first
        #: fix) and the capture circle's radius
        self._dr_started = False
        self._start_radius = math.inf
        #: GNSS only: the fixes matched over the last ``gnss_only_revive_m`` (count, measured
        #: arclength, x, y, displacement or None) and the alternatives the relative accuracy
        #: excluded meanwhile (count of the fix at their exclusion, alternative): when the
        #: best route is lost, the excluded rivals are carried through the fixes since and
        #: revived if one fits (Hypotheses._revive)
        self._recent_fixes: deque[tuple[int, float, float, float, tuple[float, float] | None]] \
            = deque()
        self._excluded: deque[tuple[int, Alternative]] = deque()
        self._fix_count = 0
        #: dead reckoning only, the routes held aside by the turn test at the last epoch, each
        #: with the measured arclength then (tested again at the next) and where it was first
        #: held (held again while the car turns, up to ``dr_turn_hold_m`` from there)
        self._turn_held: list[tuple[Alternative, float, float]] = []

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

    @property
    def yaw_bias_rad_s(self) -> float | None:
        """Gyro bias from its mean reading at standstill (None until 2 s of standstill), or
        the decided fits' once known (:mod:`matcher.online.calibration`: it enters these
        sums until standstill alone has measured the bias)."""
        return self._bias_num / self._bias_den if self._bias_den >= self._tuning.min_still_s \
            else None

    @property
    def heading_drift_per_m(self) -> float:
        """Dead reckoning only, the heading's learnt drift per metre, taken out of the
        window's heading (:meth:`corrected_heading`): the wheels' (no gyro; a left/right wheel
        scale difference turns their heading on every metre, straight roads included), in
        the gate's one estimate of it (:class:`~matcher.online.turn_drift.TurnDrift`: from the
        fixes' headings, and here from the profile fits' curvature offset b, §6.1) once
        known to ``dr_drift_known_sigma``, else 0. (With GNSS the curvature image's b absorbs
        it as before.)"""
        drift = self.gate.drift
        if self._yaw_t is not None or not self.dead_reckoning_only or not drift.samples or \
                drift.sigma_per_m > self._tuning.dr_drift_known_sigma:
            return 0.0
        return drift.per_m

    def corrected_heading(self, phi: np.ndarray, s: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The window's integrated heading ``phi`` (at measured arclength ``s``, host time
        ``t``) with its known errors removed relative to the last sample: the gyro bias
        measured at standstill (8.2.3 ZUPT) per second, the wheels' learnt drift per metre."""
        bias = self.yaw_bias_rad_s
        if bias is not None:
            phi = phi - bias * (t - t[-1])
        drift = self.heading_drift_per_m
        if drift:
            phi = phi - drift * (s - s[-1])
        return phi

    @property
    def _min_evidence_m(self) -> float:
        """Driven since branching before the relative accuracy may exclude a route: with
        corrected fixes (DGPS, 1–3 m) a wrong branch's residuals grow within metres of
        parting, so less than with uncorrected ones or none (measured values:
        benchmarks/README.md)."""
        last = self.gate.last_accepted
        if self._has_can and last is not None and not self._fixes_observed and \
                last.fix.quality in CORRECTED:
            return self._tuning.corrected_min_evidence_m
        return self.config.min_evidence_m

    @property
    def _sigma_floor(self) -> float:
        cfg = self.config
        return cfg.sigma_floor_m if self._has_can else cfg.gnss_only_sigma_floor_m


class Part:
    """One job of the engine over the shared :class:`EngineState`. The parts call one
    another by these names, set by :meth:`wire` once the engine has made them all."""

    engine: OnlineMatcher
    predict: Prediction
    fit: Fitting
    decide: Decision
    hyp: Hypotheses
    emit: Emit

    def __init__(self, state: EngineState) -> None:
        self.state = state

    def wire(self, engine: OnlineMatcher) -> None:
        """The engine and its parts (they exist only once the engine has made them all)."""
        self.engine = engine
        self.predict, self.fit, self.decide, self.hyp, self.emit = (
            engine.predict, engine.fit, engine.decide, engine.hyp, engine.emit)


class Prediction(Part):
    """The car's own sensors advance the state: odometry steps, runs of them."""

    def _odometry(self, m: OdometryStep) -> list[MatchedPosition]:
        st = self.state
        st._has_can = True
        ds = m.ds_m * st.gate.wheel_scale
        gyro_fresh = st._yaw_t is not None and m.t_ns - st._yaw_t < 200_000_000
        dphi_gyro = st._yaw_rate * m.dt_s if gyro_fresh else m.dphi_rad
        if gyro_fresh and m.ds_m == 0.0 and st._still_s >= st._tuning.still_settle_s and (
                st._bias_den <= 0.0 or abs(dphi_gyro - st._bias_num / st._bias_den * m.dt_s)
                <= st._tuning.still_max_yaw_rate * m.dt_s):
            # standstill (8.2.3: ZUPT from the wheels): whatever the gyro reads is its bias.
            # (Not gyro minus wheel Δφ while moving: a 1 % left/right wheel scale difference
            # is a curvature offset of the wheels and would masquerade as a gyro bias.)
            st._bias_num += dphi_gyro
            st._bias_den += m.dt_s
        st._still_s = st._still_s + m.dt_s if m.ds_m == 0.0 else 0.0
        st._phi_gyro += dphi_gyro
        st._phi_wheel += m.dphi_rad
        # dead reckoning for the gate with the gyro bias removed once it is known (a 0.5 °/s
        # bias turns the DR heading by 30° a minute and the integrity check would then
        # reject every fix)
        bias = st.yaw_bias_rad_s
        dphi_dr = dphi_gyro - bias * m.dt_s if bias is not None and gyro_fresh else dphi_gyro
        # the wheels measure the driven lane, the map its road's centreline: a lane offset o
        # (right of the centreline positive) makes the lane o·κ longer per metre in a left
        # turn and shorter in a right one (metres per junction turn in town)
        offset = st.config.lane_offset_m if st._on_two_way else 0.0
        if offset and abs(ds) > 0.01:
            ds /= min(max(1.0 + offset * (dphi_dr / ds), 0.5), 1.5)
        st._s_meas += abs(ds)
        # the gate takes the step when the fix it precedes comes (up to that fix's *epoch*,
        # not up to its late arrival), or once it is older than any receiver latency
        st._history.append(m.t_ns, m.ds_m, dphi_dr, st._s_meas)
        st._history.age(st.gate, m.t_ns - st._tuning.gate_queue_ns)
        if st._s_meas >= st._next_sample_s:
            st._samples.append(st._s_meas, m.t_ns * 1e-9, st._phi_gyro, st._phi_wheel)
            st._next_sample_s = st._s_meas + 0.5 * st.config.profile_step_m
            st._samples.drop_before(st._s_meas - st.config.window_m)
        if st.alternatives and st._s_meas - st._s_epoch >= st.config.dr_epoch_m:
            return self.engine._epoch(m.t_ns, None)
        return []

    def _odometry_objects(self, run: OdometryRun, out: list[MatchedPosition]) -> None:
        """The run through :meth:`_odometry` (the live path) step by step."""
        st = self.state
        c = run.steps
        for k in range(run.lo, run.hi):
            if c.yaw_t[k] is not None:
                st._yaw_rate, st._yaw_t = c.yaw_rate[k], c.yaw_t[k]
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
        st = self.state
        cfg = st.config
        offset = cfg.lane_offset_m if st._on_two_way else 0.0
        end, epoch, state, dphi_drs, s_after, samples = odometry_steps.run(
            steps.t_ns, steps.ds_m, steps.dphi_rad, steps.dt_s, steps.yaw_rate, steps.yaw_t,
            lo, hi, st._yaw_rate, st._yaw_t, st.gate.wheel_scale, offset,
            0.5 * cfg.profile_step_m, cfg.dr_epoch_m, st._s_epoch, bool(st.alternatives),
            (st._s_meas, st._phi_gyro, st._phi_wheel, st._still_s, st._bias_num,
             st._bias_den, st._next_sample_s), st._tuning.still_settle_s,
            st._tuning.min_still_s, st._tuning.still_max_yaw_rate)
        st._has_can = True
        (st._s_meas, st._phi_gyro, st._phi_wheel, st._still_s, st._bias_num,
         st._bias_den, st._next_sample_s) = state
        t_ns, ds_m = steps.t_ns, steps.ds_m
        t = t_ns[end - 1]
        st._history.extend(t_ns[lo:end], ds_m[lo:end], dphi_drs, s_after)
        st._history.age(st.gate, t - st._tuning.gate_queue_ns)
        if samples:
            st._samples.extend_rows(samples, samples[-1][0] - cfg.window_m)
        if epoch:
            out.extend(self.engine._epoch(t, None))
        return end

    def _flush_gate_queue(self, until_ns: int) -> None:
        """Hand the gate the odometry up to ``until_ns`` (to within one 20 ms CAN frame)."""
        st = self.state
        st._history.release(st.gate, until_ns)

    def _s_at(self, t_ns: int) -> float:
        """Measured arclength at host time t_ns (interpolated in the recent history)."""
        st = self.state
        return st._history.s_at(t_ns, st._s_meas)
