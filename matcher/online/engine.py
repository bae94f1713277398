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
know yet": until the first standstill, or until the decided curvature fits' offsets b have
measured it (b·v, :mod:`matcher.online.calibration`), the curvature image runs (its offset b
absorbs the bias and a left/right wheel scale difference alike).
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

The engine is composed of parts with one job each, over one shared state
(:class:`OnlineMatcher` makes them and runs the epoch): :class:`~matcher.online.state.EngineState`
and :class:`~matcher.online.state.Prediction` (state and prediction),
:class:`~matcher.online.hypotheses.Hypotheses`, :class:`~matcher.online.fitting.Fitting`,
:class:`~matcher.online.decision.Decision`, :class:`~matcher.online.emit.Emit` (output).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from operator import attrgetter
from typing import TYPE_CHECKING

from matcher.online import gnss_offset

# built by pip install (pyproject.toml)
from matcher.online._kernels import epoch_gnss_only, fix_gnss_only
from matcher.online.alternatives import project_on_links, shortest_connection
from matcher.online.config import EngineConfig
from matcher.online.decision import Decision
from matcher.online.emit import Emit
from matcher.online.fitting import Fitting
from matcher.online.fitting import _ProfileResult as _ProfileResult
from matcher.online.gating import CORRECTED, GatedFix
from matcher.online.hypotheses import Hypotheses, _corrected, _edges_up_to
from matcher.online.inputs import OdometryRun, OdometryStep, SpeedSample, YawRateSample, split_runs
from matcher.online.modes import FIX_MODES, METHODS
from matcher.online.state import EngineState, Prediction
from vehicle.records import Diagnostic, GnssFix, MatchedPosition

if TYPE_CHECKING:
    from collections.abc import Callable

__all__ = ["FIX_MODES", "METHODS", "EngineConfig", "OnlineMatcher"]


#: the engine's own attributes (its state and parts); any other name set on it is the state's
_OWN = frozenset({"state", "predict", "fit", "decide", "hyp", "emit", "_gnss", "_parts"})
#: where each method of the one-class engine lives now (:meth:`OnlineMatcher.__getattr__`)
_MOVED = {
    "_choose_method": "decide", "_coordinate_decide": "decide", "_curves": "fit",
    "_dead_reckoning_consistent": "hyp", "_dr_fits": "decide", "_extend": "hyp",
    "_fit_or_carry": "fit", "_fix_update": "hyp", "_flush_gate_queue": "predict",
    "_init_alternatives": "hyp", "_just_past_junction": "decide", "_light_epoch": "emit",
    "_measured_profile": "fit", "_merge": "hyp", "_near_any_alternative": "hyp",
    "_odometry": "predict", "_odometry_loop": "predict", "_odometry_objects": "predict",
    "_output": "emit", "_place_alternatives": "hyp", "_place_by_profile": "hyp",
    "_place_start": "hyp", "_place_start_xy": "hyp", "_profile_decide": "decide",
    "_profile_fit": "fit", "_recent_fit_first": "decide", "_relocalise_dead_reckoning": "hyp",
    "_route_curvature": "fit", "_route_profile": "fit", "_s_at": "predict", "_similarity": "fit",
    "_similarity_carried": "fit", "_translated_fix": "fit", "_turn_consistent": "hyp",
    "_turns_like": "hyp", "_turns_like_near": "hyp", "_update_translation": "fit",
}


def _reads_state(*names: str) -> Callable[[type], type]:
    """Class decorator: each name, read on the engine, is the state's field (or property)
    of that name (the public fields callers read: the pipeline, the daemon, the evaluation)."""

    def add(cls: type) -> type:
        for name in names:
            setattr(cls, name, property(attrgetter(f"state.{name}"), doc=f"``state.{name}``"))
        return cls

    return add


@_reads_state("alternatives", "config", "diagnostics", "epochs", "gate", "lost_epochs", "net",
              "off_road_fixes", "relocalisations", "start_off_map", "dead_reckoning_only",
              "yaw_bias_rad_s")
class OnlineMatcher:
    """Feed measurements in host-time order (:meth:`feed`); collect :class:`MatchedPosition`."""

    def __init__(self, net, config: EngineConfig | None = None) -> None:
        st = EngineState(net, config)
        self.state = st
        self._gnss: tuple | None = None  # see _gnss_params
        self.predict = Prediction(st)
        self.fit = Fitting(st)
        self.decide = Decision(st)
        self.hyp = Hypotheses(st)
        self.emit = Emit(st)
        for part in (self.predict, self.fit, self.decide, self.hyp, self.emit):
            part.wire(self)
        self._parts = (self, self.hyp, self.decide, self.emit)  # (the compiled epoch's)
        if st.config.start is not None:
            self.hyp._place_start(*st.config.start)

    def __getattr__(self, name: str) -> object:
        """A name of the one-class engine that has moved (tests reach into it): a part's
        method, or a field or property of the state. Called only for names the engine itself
        does not have; the parts never come here."""
        own = vars(self)
        if "state" in own:
            part = _MOVED.get(name)
            if part is not None:
                return getattr(own[part], name)
            if not name.startswith("__") and hasattr(own["state"], name):
                return getattr(own["state"], name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __setattr__(self, name: str, value: object) -> None:
        """The engine's own attributes are its state and parts; any other name is set on the
        state (as it was on the one-class engine)."""
        if name in _OWN:
            object.__setattr__(self, name, value)
        else:
            setattr(self.state, name, value)

    def feed(self, m: object) -> list[MatchedPosition]:
        st = self.state
        if type(m) is GnssFix:  # (most measurements of a GNSS-only drive)
            return self._fix(m) if st._has_can else self._fix_gnss_only(m)
        if isinstance(m, OdometryStep):
            return self.predict._odometry(m)
        if isinstance(m, YawRateSample):
            st._yaw_rate, st._yaw_t = m.rate_rad_s, m.t_ns
            return []
        if isinstance(m, GnssFix):
            return self._fix(m)
        if isinstance(m, SpeedSample):
            return []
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
        st = self.state
        out: list[MatchedPosition] = []
        lo, hi = run.lo, run.hi
        if run.ordered:
            while lo < hi:
                lo = self.predict._odometry_loop(run.steps, lo, hi, out)
        else:
            self.predict._odometry_objects(run, out)
        if run.last_yaw is not None:
            st._yaw_rate, st._yaw_t = run.last_yaw
        return out

    def fix_epoch_ns(self, fix: GnssFix) -> int:
        """Host time at which the fix's position was true (8.1 time referencing): the
        receiver's UTC stamp moved onto the host clock. With a host clock disciplined to UTC
        (NTP/PPS) the offset is ``config.gnss_clock_offset_s`` (default 0, or what
        ``trasse timeref`` measured); an unsynchronised host falls back to the smallest
        arrival delay seen, which takes out all but the minimum output latency."""
        st = self.state
        if fix.utc_ns is None or not fix.utc_has_date:
            return fix.t_ns
        delay = fix.t_ns - fix.utc_ns
        st._min_delay_ns = delay if st._min_delay_ns is None else min(st._min_delay_ns,
                                                                      delay)
        offset = st.config.gnss_clock_offset_s
        if offset is None:
            offset = 0.0 if abs(st._min_delay_ns) < st._tuning.synced_clock_ns else \
                st._min_delay_ns * 1e-9
        epoch = fix.utc_ns + round(offset * 1e9)
        return min(max(epoch, fix.t_ns - st._tuning.gate_queue_ns), fix.t_ns)

    def _fix_gnss_only(self, fix: GnssFix) -> list[MatchedPosition]:
        """:meth:`_fix` while no odometry has come (GNSS only; every fix of a GNSS-only
        drive): the same steps, without the gate queue (empty: only odometry fills it), the
        lag (none) and the tests on a change of correction (odometry only). Compiled
        (``_kernels.fix_gnss_only``): the gate; a fix this close to the last one matched is
        the receiver's jitter, not travel (no odometry tells a standing car; matched, it
        would ratchet the routes forward, which never go back, and fill the residual window
        with one place): the last full epoch stands, at this fix's time; the measured
        arclength is the sum of accepted increments; the window of recent fixes a revived
        alternative is carried through (:meth:`Hypotheses._revive`, trimmed to
        ``gnss_only_revive_m``, and the exclusions older than it forgotten); the light
        epoch. What it leaves: the full epoch, and the wording of a rejection."""
        st = self.state
        known = self._gnss
        if known is None or known[0] is not st.config or known[1] is not st.net or \
                known[2] is not st.gate.config:
            known = self._gnss_params()
        got = fix_gnss_only(st, fix, known[3])
        kind = type(got)
        if kind is not list and kind is not GatedFix:
            st.gate._rejected(fix, *got)
        if st.gate.diagnostics:
            st.diagnostics.extend(st.gate.drain_diagnostics())
        if kind is list:
            return got
        if kind is not GatedFix:
            return []
        return self._epoch(fix.t_ns, got) if st._fixes_observed else \
            self._epoch_gnss_only(fix.t_ns, got)

    def _epoch_gnss_only(self, t_ns: int, g: GatedFix) -> list[MatchedPosition]:
        """:meth:`_epoch` for an accepted fix without odometry (the fixes not mere
        observations of dead-reckoned hypotheses): every alternative's route extended, the
        fix matched against each (``alternatives.match_gnss_only``), the hard gate, the
        lost gate, one per position, the decision, the output; compiled
        (``_kernels.epoch_gnss_only``: the off-road pre-test, one per position, the
        coordinate decision and its output too, the parts' own methods where a start
        position was placed). Left here: a fix off the road network, and a lost gate: a
        rival excluded over the last few hundred metres may be the road driven, the fixes
        biased towards the lost one until here (revived), else a fresh candidate set."""
        st = self.state
        got = epoch_gnss_only(st, self._parts, t_ns, g, self._gnss[3], None)
        if type(got) is list:
            return got
        if got[0] == "off_road":
            return self._off_road(t_ns, got[1], got[2])
        alts = self.hyp._revive(got[2], got[3])
        if not alts:
            st.diagnostics.append(Diagnostic(t_ns, "matcher", "relocalise",
                                             "no route alternative fits the fix: "
                                             "re-initialising the candidate set"))
            self.hyp._init_alternatives(g)
            return []
        st.diagnostics.append(Diagnostic(t_ns, "matcher", "revived",
                                         "no route alternative fits the fix: a rival "
                                         "excluded before fits it, and replaces them"))
        return epoch_gnss_only(st, self._parts, t_ns, g, self._gnss[3], alts)

    def _off_road(self, t_ns: int, d: float, hard_gate: float) -> list[MatchedPosition]:
        """An accepted fix off the road network (car park, map border, undetected outlier):
        no evidence about any route; the alternatives held instead of re-initialised on it,
        the epoch undone."""
        st = self.state
        st._s_epoch -= d
        st.epochs -= 1
        st.off_road_fixes += 1
        if len(st.diagnostics) < 100_000:
            st.diagnostics.append(Diagnostic(t_ns, "matcher", "off_road",
                                             f"fix {hard_gate:.0f} m or more from "
                                             "every road: not matched"))
        return []

    def _gnss_params(self) -> tuple:
        """(config, network, gate config, what the compiled GNSS-only fix reads besides the
        state: the gate's and the light epoch's parameters and the tunings of the steps
        between, and the full epoch's decision's), made again only when the configuration or
        the network is replaced."""
        st = self.state
        self._gnss = (st.config, st.net, st.gate.config, (
            st.gate._kernel_params(), self.emit._light_params(),
            st._tuning.unknown_bias_rate_sigma, st._tuning.known_bias_rate_sigma,
            st._tuning.gnss_only_still_m, st._tuning.min_displacement_m,
            st._tuning.gnss_only_revive_m, CORRECTED, st._tuning.gnss_only_light_epoch,
            st.config.gnss_only_min_evidence_m, st._tuning.gnss_only_revive_max))
        return self._gnss

    def _fix(self, fix: GnssFix) -> list[MatchedPosition]:
        st = self.state
        if not st._has_can:
            return self._fix_gnss_only(fix)
        epoch = self.fix_epoch_ns(fix)
        self.predict._flush_gate_queue(epoch)
        st._lag_m = st._s_meas - self.predict._s_at(epoch)
        # the gate's dead-reckoning tolerance depends on whether the gyro bias is known yet,
        # or, without a gyro, on the wheels' heading once their drift is taken out
        st.gate.heading_rate_sigma = st._tuning.wheel_heading_rate_sigma if \
            st._yaw_t is None else st._tuning.unknown_bias_rate_sigma if \
            st.yaw_bias_rad_s is None else st._tuning.known_bias_rate_sigma
        # the heading's drift per metre is the wheels' (a left/right scale difference); a
        # gyro's bias is per second and measured at standstill
        st.gate.learn_drift = st._yaw_t is None
        previous = st.gate.last_accepted
        steps = st.gate.offset_steps
        gated = st.gate.fix(fix)
        if st.gate.offset_steps != steps:
            if st._tuning.offset_filter:
                gnss_offset.widen(st.alternatives, st._tuning.offset_step_m)
            elif st._tuning.offset_step_shift:
                # a constellation change moved every fix by the same vector (8.2.3): each
                # route's translation moves with it, the car stays where the odometer has it
                dx, dy = st.gate.offset_step_xy
                for alt in st.alternatives:
                    if alt.fit_offset is not None:
                        ox, oy, t = alt.fit_offset
                        alt.fit_offset = (ox + dx, oy + dy, t)
        if st.gate.diagnostics:
            st.diagnostics.extend(st.gate.drain_diagnostics())
        if gated is None:
            return []
        st._downgraded = previous is not None and _corrected(previous) and \
            not _corrected(gated)
        # the fix-to-fix displacement; with odometry, one across a change of correction (a
        # DGPS drop-out jumps 45–70 m and stays, 8.4.4.2) says nothing about the road's
        # direction. (One across a gap of refused fixes is kept: measured, SA drives lose
        # correct road without it, benchmarks/README.md)
        # (nor one across a re-anchoring on fixes that jumped: their offset moved between)
        st._displacement = None if st._last_xy is None or (
            previous is not None and _corrected(gated) != _corrected(previous)) or (
            st.gate.offset_steps != steps and st._tuning.offset_step_shift) else (
            gated.x - st._last_xy[0], gated.y - st._last_xy[1])
        st._last_xy = (gated.x, gated.y)
        st._last_t = gated.t_ns
        st._fix_epoch_ns = epoch
        light = self.emit._light_epoch(fix.t_ns)
        if light is not None:
            return [light]
        return self._epoch(fix.t_ns, gated)

    def _epoch(self, t_ns: int, g: GatedFix | None) -> list[MatchedPosition]:
        st = self.state
        cfg = st.config
        st._full_epoch = None
        if g is not None and not st.alternatives:
            self.hyp._init_alternatives(g)
            st._s_epoch = st._s_meas
        if not st.alternatives:
            return []
        d = st._s_meas - st._s_epoch
        st._s_epoch = st._s_meas
        st.epochs += 1
        if st._has_can:
            widen = cfg.gate_sigmas * g.sigma_m if g is not None else 0.0
            hard_gate = max(cfg.hard_gate_m, widen)
            lost_gate = max(cfg.lost_gate_m, widen + cfg.lost_gate_m - cfg.hard_gate_m)
        else:
            hard_gate, lost_gate = cfg.gnss_only_hard_gate_m, cfg.gnss_only_lost_gate_m
        # uncorrected GNSS with odometry: the fixes' slowly varying offset (SA, multipath) is
        # estimated per route and removed before they are matched (§6.2, translation)
        translate = g is not None and not st._fixes_observed and st._has_can and \
            not _corrected(g)
        # where the fix says the car is: an uncorrected one less the best route's offset
        # (SA puts it tens of metres from every road, ch. 4)
        offset = self.hyp._anchor_offset() if translate else None
        gx0, gy0 = (g.x - offset[0], g.y - offset[1]) if offset is not None else \
            (g.x, g.y) if g is not None else (0.0, 0.0)
        # (the first uncorrected one after corrected ones: its offset is not known yet, up
        # to SA's 150 m, so being far from every road says nothing)
        if g is not None and not st._fixes_observed and \
                not (translate and offset is None and st._downgraded) \
                and not self.hyp._near_any_alternative(gx0, gy0, hard_gate) and \
                st.net.index.query(gx0, gy0, hard_gate).edge.size == 0:
            return self._off_road(t_ns, d, hard_gate)
        alts = self.hyp._extend(st.alternatives, max(d, 0.0) + st._tuning.lookahead_m)
        disp = st._displacement if g is not None else None
        disp_len = math.hypot(*disp) if disp is not None else 0.0
        if disp_len < st._tuning.min_displacement_m:
            disp = None
        # the dead-reckoned arclength's error since the last epoch: the odometer's scale, and
        # the corners the car rounds where the map's polygon turns sharply (a 90° turn of
        # radius R is 0.43·R shorter than the corner it cuts)
        turned = abs(st._phi_gyro - st._phi_epoch)
        st._phi_epoch = st._phi_gyro
        growth = math.hypot(st._tuning.uncalibrated_scale_sigma * max(d, 0.0),
                            st._tuning.corner_sigma_m_per_rad * turned)
        observed = st._fixes_observed
        for alt in alts:  # (an accepted fix without odometry: _epoch_gnss_only)
            alt.evidence_m += d
            if g is None or observed:  # dead reckoning: advance, no evidence about the route
                alt.s = min(alt.s + d, alt.link.end_s)
                alt.along_sigma = math.hypot(alt.along_sigma, growth)
                continue
            # odometry predicts the arclength to decimetres (GNSS only: _match_gnss_only)
            margin, back = 6.0, 2.0
            centre = alt.s + d - st._lag_m
            gx, gy = g.x, g.y
            if translate:
                margin = back = st._tuning.translation_margin_m
                if st._tuning.offset_filter:
                    gnss_offset.route_prior(st, alt, g, centre, growth)
                gx, gy = self.fit._translated_fix(alt, g, centre)
            elif g is not None:
                alt.fit_offset = None  # a corrected fix: the uncorrected regime's offset ends
            links = alt.tail_edges(centre - margin - 1.0)
            s_new, dist, heading = project_on_links(st._geometry, links, gx, gy,
                                                    max(centre - margin,
                                                        alt.s - back - st._lag_m),
                                                    centre + margin)
            r2 = dist * dist
            if translate and st._tuning.offset_filter:
                # along the road the fix is an observation of the offset and of the route's
                # along-track error together once a placement coupled them (then a turn
                # keeps them apart): the arclength is the filter's
                s_filter = gnss_offset.route_update(st, alt, g, centre)
                if s_filter is not None:
                    s_new = s_filter
                r2 += self.fit._update_translation(alt, g, s_new)
            elif translate:
                r2 += self.fit._update_translation(alt, g, s_new)
                # the fixes place the car across the road, not along it (the offset's
                # along-track part is the estimate's): the odometer carries the arclength
                # until a profile or the similarity places it at a curve
                alt.along_sigma = math.hypot(min(alt.along_sigma, st._tuning.translation_prior_m),
                                             growth)
            if disp is not None:
                # the fix-to-fix displacement against the road direction: separates roads
                # that are close but run differently (increments are good even when
                # positions are not, 8.2.3)
                # (across a gap of fixes: against the route's chord over the bridged road)
                s_from = s_new - st.gate.bridged_m
                if st.gate.bridged_m > st._tuning.displacement_chord_m and \
                        s_from >= alt.link_at(-math.inf).start_s:
                    bx, by, _hb = st._geometry.position(*alt.locate(s_from))
                    px, py, _hp = st._geometry.position(*alt.locate(s_new))
                    ex, ey = disp[0] - (px - bx), disp[1] - (py - by)
                else:
                    ex = disp[0] - disp_len * math.cos(heading)
                    ey = disp[1] - disp_len * math.sin(heading)
                r2 += cfg.displacement_weight * (ex * ex + ey * ey)
            alt.s = s_new + st._lag_m  # the fix is where the car was at its epoch
            alt.add_residual(st._s_meas, r2, cfg.window_m)
        if observed:
            if g is not None:
                alts = self.hyp._fix_update(alts, g)
        elif g is not None:  # a fix this far from a route excludes it at once
            alts = [a for a in alts if a.residuals[-1][1] <= hard_gate ** 2]
        else:
            alts = self.hyp._dead_reckoning_consistent(alts, t_ns, hard_gate)
            if not alts:
                return []
        if g is not None and not observed and (
                not alts or min(a.sigma0 for a in alts) > lost_gate):
            st.diagnostics.append(Diagnostic(t_ns, "matcher", "relocalise",
                                             "no route alternative fits the fix: "
                                             "re-initialising the candidate set"))
            # keep the history of the best pre-epoch alternative, start afresh at the fix
            # (an uncorrected one less the offset learnt so far)
            if offset is not None and st._tuning.relocalise_offset_unknown:
                self._relocalise_both(g, gx0, gy0, offset)
            elif offset is not None:
                self.hyp._place_alternatives(gx0, gy0, g.heading, offset=offset)
            else:
                self.hyp._init_alternatives(g)
            return []
        alts = self.hyp._merge(self.hyp._turn_consistent(alts))
        if not alts:
            return []
        method = self.decide._choose_method(alts[0])
        if method in ("heading", "curvature"):
            alts = self.decide._profile_decide(alts, method)
        else:
            alts = self.decide._coordinate_decide(alts)
        st.alternatives = alts
        # (the road the car is on now: the route's tail link lies ``lookahead_m`` ahead,
        # on a small roundabout already past its exit)
        st._on_two_way = bool(st.net.edge_reverse[alts[0].link_at(alts[0].s).edge] >= 0)
        out = self.emit._output(t_ns, alts, method, standing=g is not None and g.standstill)
        st._full_epoch = (st._fix_epoch_ns, st._s_meas, out) if g is not None else None
        return [out]

    def _relocalise_both(self, g: GatedFix, gx: float, gy: float,
                         offset: tuple[float, float, int]) -> None:
        """An uncorrected fix no route fits: either the car is elsewhere and the offset
        learnt holds (the roads around the fix less it), or the offset, the estimate of the
        very route that has just failed, is wrong (the roads around the fix itself, each
        learning its own offset from the next fix on). Both sets are candidates; the fixes
        and profiles that follow decide between them (§6.2: the translation is estimated
        with the route, not before it)."""
        st = self.state
        saved, kept = st.alternatives, len(st._finished_routes)
        self.hyp._place_alternatives(g.x, g.y, g.heading, offset=None)
        fresh = st.alternatives
        del st._finished_routes[kept:]  # the route given up is kept once, below
        st.alternatives = saved
        self.hyp._place_alternatives(gx, gy, g.heading, offset=offset)
        st.alternatives = st.alternatives + fresh

    def route(self) -> list[int]:
        """Matched edge ids in driving order (best alternative; earlier pieces before any
        re-initialisation first), consecutive duplicates removed."""
        st = self.state
        pieces = [*st._finished_routes]
        if st.alternatives:
            pieces.append(_edges_up_to(st.alternatives[0], st.alternatives[0].s))
        out: list[int] = []
        for piece in pieces:
            if out and piece and not st._has_can:
                # GNSS only, the fresh candidate set began on an edge the route before it had
                # driven already (placed behind where the lost one had got to): the route
                # drives it once, not a second time after a loop back round to it
                back, k = 0.0, len(out) - 1
                while k >= 0 and back <= st._tuning.bridge_max_m:
                    if out[k] == piece[0]:
                        del out[k:]
                        break
                    back += float(st.net.edge_length[out[k]])
                    k -= 1
            if out and piece and int(st.net.edge_to[out[-1]]) != int(
                    st.net.edge_from[piece[0]]):
                # a re-initialisation broke the chain: bridge by the shortest connection
                out.extend(shortest_connection(st.net, out[-1], piece[0],
                                               st._tuning.bridge_max_m))
            for e in piece:
                if not out or out[-1] != e:
                    out.append(e)
        return out
