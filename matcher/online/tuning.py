"""The online matcher's internal numbers (dissertation ch. 6, §8.2, §8.4).

Why these are apart from :class:`matcher.online.engine.EngineConfig`'s user settings: the
settings say what the user has (a method, a start, lane side, window, gates a user may widen
for a poor receiver); these are the method's own constants, each either taken from the
dissertation (the section is cited with it) or measured on the benchmark drives (the runs
and their numbers: benchmarks/README.md). A user has no reason to change one; a benchmark
or a test that studies one does, through ``EngineConfig(tuning=EngineTuning(...))``, and
then every part of the engine sees the same value. The defaults are the measured ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from matcher.algorithms.decision import DECISION

__all__ = ["EngineTuning"]


@dataclass(frozen=True)
class EngineTuning:
    """The engine's internal numbers; the defaults are the measured ones (see the
    module docstring)."""

    #: how far ahead of the vehicle every alternative's route is kept extended
    lookahead_m: float = 25.0 + 30.0
    #: longest detour searched to reconnect the route across a re-initialisation
    bridge_max_m: float = 400.0
    #: standstill needed before the gyro reading counts as bias (the car may still rock)
    still_settle_s: float = 0.5
    #: standstill time needed for a bias estimate
    min_still_s: float = 2.0
    #: a standstill's yaw rate this far from the bias measured so far (rad/s) is a car
    #: creeping through a turn below the pulse wheels' resolution, not its bias: no ZUPT
    #: sample (a standing gyro's noise is a tenth of this; its bias may be any size)
    still_max_yaw_rate: float = 0.035
    #: odometry kept back for the gate: longer than any receiver output latency
    gate_queue_ns: int = 1_500_000_000
    #: |host − UTC| below this: the host clock is taken as disciplined to UTC
    synced_clock_ns: int = 1_000_000_000
    #: base and tolerance of the turn-consistency test between gyro and route
    turn_base_m: float = 40.0
    max_turn_mismatch: float = math.radians(60.0)
    #: the same without GNSS: the turn test is then the only absolute check against a wrong
    #: branch (no dead reckoning anchored on fixes), and a 90° junction turn against a straight
    #: branch must fail it within the base (the gyro's error over 40 m is a few degrees)
    max_turn_mismatch_dr: float = math.radians(45.0)
    max_heading_mismatch: float = math.radians(60.0)
    #: where along the route the turn test looks, around the alternative's position: in a
    #: hairpin the polygon turns 180° within metres where the car, cutting the corner, has
    #: turned 90°, so a position a few metres off must not fail the test
    turn_slacks_m: tuple[float, ...] = (0.0, -5.0, 5.0, -10.0, 10.0)
    #: a shorter fix-to-fix displacement has no usable direction
    min_displacement_m: float = 3.0
    #: fine uniform grid of the profiles (Savitzky–Golay local cubic, 5.1)
    fine_step_m: float = 0.5
    #: the measured window's junction corners squared to the map's kind of vertex before the
    #: heading images are fitted (matcher.online.corners): a leg is a run of at least
    #: ``corner_min_leg_m`` with |κ| below ``corner_straight_kappa`` (1/m; town turns have
    #: R 5–20 m, road curves R ≥ 100 m); a corner turns ``corner_min_turn`` (rad) or more
    #: within ``corner_max_turn_m``; each leg's line from its ``corner_leg_fit_m`` beside it
    square_corners: bool = False
    corner_straight_kappa: float = 1.0 / 40.0
    corner_min_leg_m: float = 6.0
    corner_leg_fit_m: float = 10.0
    corner_min_turn: float = math.radians(25.0)
    corner_max_turn_m: float = 40.0
    #: the route profile's grid is the lane's arclength (fitting._lane_arclength): the
    #: mitre of the lane ``lane_offset_m`` right of a two-way road's centreline
    lane_arclength: bool = False
    #: a vertex turning more than this is a U-turn (the car turns in a bulb, not round the
    #: lane's mitre): no lane arclength added there
    corner_max_mitre_turn: float = math.radians(150.0)
    #: the route profile is rebuilt after the vehicle moved this far (its window reaches ahead)
    route_cache_m: float = 25.0
    #: at most this many alternatives get a profile fit per epoch (the best on coordinates)
    max_profile_fits: int = 4
    #: noise floor of the profile σ0 (rad, rad/m): p is relative to at least this
    profile_sigma_floor: dict[str, float] = field(
        default_factory=lambda: {"heading": 0.005, "curvature": 0.0005}, hash=False)
    #: the profile shift moves the position only when its σ is below this (m). A looser fit's
    #: shift is not a Gaussian estimate: the odometer and the map centreline differ by metres
    #: over a window of junction turns (corner cutting), while the coordinates' σ (their
    #: residual RMS, cross-track included) overstates their along-track error, so variance
    #: weighting lets the worse estimate pull. Not lower: where the car drives the centreline
    #: itself (tests/online/test_engine.py) the profile is sharp and a tighter bound costs
    #: accuracy. Measured values: benchmarks/README.md
    profile_position_sigma_m: float = 1.5
    #: parameter plausibility (§8.4.3: right route 2.3 % off in arclength scale, wrong 23.5 %)
    max_arclength_scale_error: float = DECISION.max_arclength_scale_deviation
    #: the same without GNSS
    max_arclength_scale_error_dr: float = DECISION.max_arclength_scale_deviation_dr
    max_value_scale_error: float = DECISION.max_value_scale_deviation
    #: a profile position further than this (or than 3σ of both) from the coordinate one is not
    #: trusted at this epoch
    max_profile_jump_m: float = 15.0
    #: similarity transform (6.2.2): equal line elements, least window, route margin either side
    similarity_step_m: float = 5.0
    min_similarity_m: float = 80.0
    similarity_margin_m: float = 40.0
    #: prior σ of the profile fit's arclength scale m: the odometer after GNSS calibration (8.2.3)
    #: and before it (tyre tolerance)
    calibrated_scale_sigma: float = 0.006
    uncalibrated_scale_sigma: float = 0.02
    #: heading-rate σ of the dead reckoning the gate checks fixes against: gyro bias unknown
    #: (automotive 0.5 °/s) and measured at standstill (its drift)
    unknown_bias_rate_sigma: float = math.radians(0.5)
    known_bias_rate_sigma: float = math.radians(0.05)
    #: along-track σ a turn adds to the dead-reckoned arclength (m per rad turned): the car
    #: rounds a junction corner of radius R (8–20 m in town) 0.43·R shorter than the map's polygon
    #: turns it, 3–9 m per right angle
    corner_sigma_m_per_rad: float = 4.0
    #: dead reckoning only: the road counts as known while the best hypothesis's along-track σ
    #: is below this (it was placed by a profile fit), and this many profile epochs in a row
    #: without a plausible fit mean it is lost
    dr_decided_sigma_m: float = 10.0
    dr_lost_fits: int = 5
    #: dead reckoning only, the global test of the profile fit (§8.4.3: the a-posteriori σ0
    #: against what the measured profile can give): the road counts as known only while the
    #: best hypothesis's last σ0 is below this, heading image (rad) and curvature image
    #: (rad/m). Parallel or look-alike roads pass the relative test (p) when every surviving
    #: hypothesis lies on them, but fit several times worse than the right road does
    #: (measured: benchmarks/README.md)
    dr_decided_sigma0_heading: float = 0.060
    dr_decided_sigma0_curvature: float = 0.010
    #: dead reckoning only, the reported along-track σ is the filter's times this: the fits'
    #: σ are those of independent residuals, so far fewer true errors lie within them than a σ
    #: promises; the filter itself keeps its own. Measured coverage: benchmarks/README.md
    dr_sigma_inflation: float = 2.0
    #: the widest circle the candidates are placed afresh in when the best one is lost
    dr_relocalise_max_m: float = 150.0
    #: fix_mode "dr": the fixes' translation offset against the route (§6.2, translation) is a
    #: Gauss–Markov state per hypothesis with this correlation time (SA: minutes, DGPS: a minute),
    #: prior σ the fix's own for corrected fixes and this for uncorrected GPS (SA on: about 100 m
    #: at 95 %), white noise half the fix's σ
    fix_bias_time_s: float = 120.0
    fix_uncorrected_bias_m: float = 50.0
    fix_white_fraction: float = 0.5
    #: fix_mode "dr": a hypothesis whose fix innovation is beyond this many σ is excluded, and one
    #: whose normalised fix residual RMS exceeds the best's by this (relative, floor 1) once it
    #: has been driven ``min_evidence_m``
    fix_gate_sigmas: float = 5.0
    fix_exclusion_p: float = 1.0
    #: fix_mode "dr" without a start: capture circle around the first accepted fix (corrected
    #: fixes: the search radius; uncorrected: this)
    fix_start_uncorrected_m: float = 100.0
    #: the profile fit has converged when the shift moves less than this (and m a tenth of it)
    fit_tolerance_m: float = 0.005
    #: an alternative's profile is refitted after the vehicle moved this far (a thirtieth of the
    #: window; 10 Hz GNSS: every tenth fix at 36 km/h), and carried forward by the driven
    #: distance in between
    profile_refit_m: float = 10.0
    #: floor of the Helmert similarity's along-track σ (m): its point error measures the shape
    #: fit, not the slide along a window with fewer than two curves (a tiny point error can come
    #: with a large along-track error; measured values: benchmarks/README.md)
    similarity_sigma_floor_m: float = 1.0
    #: GNSS only: a fix this close to an alternative's route lay on it (GNSS noise on the right
    #: road); when the candidate set is re-initialised the route kept is cut back to the last
    #: such fix and :meth:`OnlineMatcher.route` bridges from there by the shortest connection,
    #: because past it the alternative may have followed a road the fixes had left (GNSS-only
    #: gates are wide, so a wrong road survives for minutes before the lost gate fires).
    #: Route accuracy barely depends on the value; measured values: benchmarks/README.md
    gnss_only_fit_gate_m: float = 4.0
    #: uncorrected GNSS with odometry (SA, multipath): the fixes' offset against each route is
    #: estimated with this time constant (SA drifts by about σ·ω = 0.4 m/s per axis, US DoD SPS
    #: Signal Specification 1995: σ ≈ 38 m per axis, correlated over minutes), searched along
    #: the route only this far from the odometer's prediction (the along-track part of the
    #: offset is the estimate's, not the position's), penalised in the residual relative to
    #: this (a weak prior: it only orders routes that fit the drive alike) and implausible
    #: beyond this (SA: 152–156 m at 99.99 %). The search along is none: any margin lets
    #: the car follow the offset's along-track drift the exponential estimate lags behind
    #: (SA drifts 0.4–0.7 m/s, the estimate lags it by rate × 10 s, and a 0.5 m margin at
    #: 1 Hz moved the car 0.5 m/s with it: Krems 0 of set B 20–55 m off along for minutes);
    #: along the road the odometer carries the car until a profile or the similarity places
    #: it (measured: benchmarks/README.md, branch sagps)
    translation_time_s: float = 10.0
    translation_margin_m: float = 0.0
    translation_prior_m: float = 38.0
    translation_max_m: float = 160.0
    translation_max_jump_m: float = 60.0
    #: accepted fixes before the dead reckoning alone may re-initialise the candidate set
    dr_relocalise_after_fixes: int = 10
    #: the fixes over this distance decide between the profile's best and a rival when they
    #: fit the rival this many times better, and by more than these metres RMS
    recent_m: float = 20.0
    recent_ratio: float = 1.5
    recent_min_m: float = 2.0
    #: an output this close past a branching junction (σ multiples, and at least metres) is not
    #: decided: which road the car is on depends on which side of the junction it is
    junction_sigmas: float = 3.0
    junction_min_m: float = 5.0
    #: p reported when no rival is left
    p_no_rival: float = 99.0
    #: with corrected fixes (DGPS, RTK, PPS) a position is decided only while the best
    #: route's residual to the last accepted fix is within this many of that fix's σ
    #: (``GatedFix.sigma_m``; ∞: off). A fix of metres' error that lies several σ from the
    #: route says the route is not where the car is, whatever its rivals say (the 3σ bound
    #: of the gate, 8.2.3). Not for uncorrected fixes: there the residual is against the
    #: offset estimate, whose lag it measures (benchmarks/README.md, "Session 17")
    decided_fix_residual_sigmas: float = 3.0
    #: with odometry, a position whose reported along-track σ is above this is not decided
    #: (GNSS only the compiled output's own rule: Kubicka identical either way): with the fixes
    #: 40 m wrong (SA's offset not yet estimated against the route) the one route left may be
    #: a parallel street (without GNSS ``dr_decided_sigma_m`` bounds it tighter; measured:
    #: benchmarks/README.md, "Session 17")
    decided_max_sigma_m: float = 20.0
    #: high-rate GNSS (10 Hz): a fix less than this far (driven metres) and this long
    #: (between fix epochs, on the receiver's clock: arrival latency varies by a few hundred ms)
    #: after the last full epoch gets a light one, that epoch's result carried forward by the
    #: odometer (diss. §5.3, §8.2: dead reckoning is good to decimetres over ten metres);
    #: fixes this close share most of their error (DGPS: τ = 60 s in vehicle/sensors/gnss.py), so
    #: matching each adds little evidence, and skipping their full epochs saves time without
    #: losing accuracy (measured values: benchmarks/README.md)
    light_epoch_m: float = 10.0
    light_epoch_ns: int = 900_000_000
    #: GNSS only, one alternative and one route ahead: the epoch in its short form (the same
    #: numbers as the full one, without its branches for odometry, profiles and rivals);
    #: off, every fix gets the full epoch (the tests compare the two, to the bit)
    gnss_only_light_epoch: bool = True
    #: dead reckoning only: a placed hypothesis whose profile fit fails is fitted afresh from
    #: starts this far apart along the road, within this many of its along-track σ and at
    #: most this far (its odometer drift and the corners it rounded since the last fit)
    refit_step_m: float = 5.0
    refit_sigmas: float = 2.0
    refit_max_m: float = 30.0
    #: dead reckoning only: the profile fit's position is carried from the end of the
    #: window's last curve to the car by the odometer's scale, not by the fit's arclength scale
    dr_anchor_last_curve: bool = True
    #: GNSS only: a fix closer than this to the last fix matched is held (the receiver's
    #: jitter while the car stands; without odometry nothing else tells a standing car)
    gnss_only_still_m: float = 3.0
    #: GNSS only: weight of the squared difference between a route's advance and the
    #: fix-to-fix distance in its residual (FMM's transition, Yang & Gidófalvi 2018)
    gnss_only_transition_weight: float = 0.3
    #: GNSS only: when no route fits the fix any more, the alternatives excluded by the
    #: relative accuracy over this many metres before are carried through the fixes since
    #: (the same residuals and decision) and, if one fits, revived instead of starting
    #: afresh: the fixes can be biased towards a parallel road for hundreds of metres, and
    #: the road driven is the one whose route still fits where that road ends; at most this
    #: many are kept
    gnss_only_revive_m: float = 1000.0
    gnss_only_revive_max: int = 32
    #: GNSS only: a rival is revived only when its residual RMS over the last
    #: ``gnss_only_min_evidence_m`` is at most this (the right road's fixes fit it to metres)
    gnss_only_revive_fit_m: float = 8.0
    #: dead reckoning only, the wheels' heading drift per metre (a left/right wheel scale
    #: difference), learnt from the curvature image's offset b (§6.1) of decided fits into the
    #: gate's estimate (its prior, walk and gate), is taken out of the heading the turn test,
    #: the measured profile and the similarity see once known to this σ (rad/m)
    dr_drift_known_sigma: float = 0.002
    #: dead reckoning only, a route placed by its profile fit (and passing its global test)
    #: that fails the turn test inside a polygon turn is held aside for one epoch and tested
    #: again (else dropped at once)
    dr_turn_hold: bool = True
    #: with CAN and corrected fixes (DGPS, RTK), the distance driven since branching before
    #: the relative accuracy may exclude a route (``EngineConfig.min_evidence_m`` otherwise)
    corrected_min_evidence_m: float = 15.0
    #: GNSS only, a fresh candidate set: each candidate's route begins with the shortest
    #: way from the route given up, at most this long (driven metres; 0: no such bridge,
    #: :meth:`OnlineMatcher.route` bridges without U-turns), a U-turn costing this much
    #: more (measured values: benchmarks/README.md)
    gnss_only_bridge_m: float = 600.0
    gnss_only_u_turn_cost_m: float = 50.0
    #: GNSS only: the bridge may go on without a U-turn where it is at most this many times
    #: the straight line it spans
    gnss_only_bridge_detour: float = 1.5
    #: GNSS only: a route given up is cut back to the edge before its last fitting fix's
    #: when that fix lay within this of its edge's start
    gnss_only_fitted_entry_m: float = 20.0
    #: GNSS only: the first candidate set's route is not reported when it is given up
    #: before its best left the edge it was placed on (placed by the first fixes alone)
    gnss_only_drop_first_edge: bool = True
    #: online calibration from the decided fits without GNSS (matcher.online.calibration):
    #: on/off; the odometer scale's prior σ (tyre size and pressure: a few percent), the σ of
    #: one window's m (prior taken out) above which it is no evidence, the estimate's σ from
    #: which it is applied to the wheel distance, the largest scale error applied, its
    #: random walk per metre (tyre pressure and wear); the innovation gate (σ multiples, both)
    calib_enabled: bool = True
    calib_scale_prior: float = 0.03
    calib_scale_max_sigma: float = 0.05
    calib_scale_known_sigma: float = 0.025
    calib_scale_max_error: float = 0.06
    calib_scale_walk: float = 1e-9
    calib_gate_sigmas: float = 2.5
    #: the σ floor of one window's m (measured: 3 % scatter about the drive's scale), and the
    #: window speed below which it is none (town turns: the corners the car rounds)
    calib_scale_sigma_floor: float = 0.03
    calib_scale_min_speed: float = 6.0
    #: the images whose m calibrates the scale: the curvature image's (the heading image's
    #: drifted towards 1 over the benchmark's gyro drives and cost accuracy, measured)
    calib_scale_methods: tuple[str, ...] = ("curvature",)
    #: the gyro bias from the curvature image's b (b·v̄: rad/s): its prior σ (an automotive
    #: gyro's unknown bias, 0.5 °/s), its σ from which it counts as known (then the heading
    #: image runs), its random walk per second (0.1 °/s per √h), the window speed below which
    #: a window is no evidence (stop-and-go: the bias makes heading steps, not an offset)
    calib_bias_prior_rad_s: float = math.radians(1.0)
    calib_bias_known_sigma: float = math.radians(0.05)
    calib_bias_walk: float = math.radians(0.1) ** 2 / 3600.0
    calib_bias_min_speed: float = 3.0
    #: dead reckoning only, the branch test (§8.4.3, parameter plausibility at the branch
    #: turn): a route that parted from the best one at a junction behind the car is compared
    #: with it on the raw measured heading since the branch point, where the smoothed profile
    #: (it ends a half window behind the car) has not arrived yet. The heading's σ about the
    #: right road (lane changes, the corner the car rounds, the map's polygon) in rad, the
    #: distance over which its errors are correlated (m), the log-likelihood ratio that
    #: excludes, the stretch before the branch point that gives the heading offset (m), the
    #: longest stretch after it that is tested (beyond, the profile has it), the slacks along
    #: the route that absorb a rounded corner (m), and a best whose own RMS exceeds this many
    #: σ excludes nothing (then neither road fits and the test is no evidence)
    branch_heading_sigma: float = 0.10
    branch_correlation_m: float = 5.0
    branch_exclusion_llr: float = 12.0
    branch_offset_m: float = 30.0
    branch_max_m: float = 120.0
    branch_slacks_m: tuple[float, ...] = (0.0, -5.0, 5.0, -10.0, 10.0)
    branch_best_max_sigmas: float = 2.0
    #: a rival from elsewhere (no junction shared with the best route within
    #: ``branch_max_m``) is compared with it over this last stretch (m)
    branch_recent_m: float = 60.0
    #: at most this many rivals (the best first) get the branch test per epoch (a start
    #: without GNSS holds hundreds of positions, and the profile sorts them out)
    branch_max_rivals: int = 40
    #: the branch test waits until both routes are this far past the branch point: inside
    #: the junction the car is still turning, metres off where the polygon turns
    branch_min_m: float = 15.0
    #: dead reckoning only, heading image: the global test also passes a best whose σ0 is
    #: at most this (rad) when the raw heading over the last ``branch_recent_m`` fits its
    #: route to this RMS (rad): the window's σ0 then comes from corners far behind the car
    dr_decided_sigma0_heading_near: float = 0.10
    dr_near_heading_rms: float = 0.035
    #: uncorrected GNSS with odometry: the fixes' offset is estimated per route together with
    #: the route's along-track error (:mod:`matcher.online.gnss_offset`; §6.2 translation, a
    #: turn or a profile placement separates the two) instead of by ``translation_time_s``;
    #: the offset's rate σ and its correlation time (SA: σ 38 m per axis, ω = 1/100 s, so
    #: σ·ω ≈ 0.38 m/s, US DoD SPS Signal Specification 1995), the white part of a fix against
    #: the route (receiver noise, the car's place in its lane, the centreline; m per axis),
    #: the innovation (σ multiples) beyond which a parallel offset jumped in, and that jump's σ
    #: per axis (constellation changes ≤ 40 m, 8.2.3)
    offset_filter: bool = False
    offset_rate_sigma_mps: float = 0.38
    offset_rate_time_s: float = 100.0
    offset_white_m: float = 1.5
    offset_gate_sigmas: float = 5.0
    offset_step_m: float = 25.0
    #: the along-track σ (m) up to which a fix's along-track residual is shared between the
    #: offset and the position (beyond, the road's direction where the car really is may
    #: differ from the estimate's, :func:`matcher.online.gnss_offset.route_prior`)
    offset_coupled_m: float = 5.0
    #: the along-track σ (m) below which the fixes alone do not narrow the position (their
    #: errors against the route are correlated over many fixes; a profile fit narrows it)
    offset_fix_floor_m: float = 3.0
    #: dead reckoning only, heading image: a profile fit of the best that did not converge
    #: but whose σ0 passes the global test counts neither for nor against it in the
    #: lost-road rule (``dr_lost_fits``): on a straight the shift is free and the fit need
    #: not converge
    dr_unconverged_neutral: bool = True
    #: the along-track σ reported with GNSS (``MatchedPosition.along_sigma_m``; the σ the
    #: engine weighs its placements with is its own), corrected fixes: this share of the
    #: gate's UERE for the fix's quality (``GateConfig.uere_*``: the horizontal σ at HDOP 1,
    #: DGPS 1.5 m). The matched position takes each fix's along-track error (one axis of
    #: the horizontal; 1/√2 in theory), and the corrections' residual is common to the fixes
    #: for a minute (SAPOS over RDS, 8.2.4), so neither averaging the recent fixes nor HDOP
    #: narrows it, and a profile placement with them does not either (its σ is that of
    #: independent residuals). Measured on the benchmark's DGPS drives: |e| 0.6 m median
    #: in every engine-σ bin from 0.5 to 3 m and at every HDOP, 0.95 m at 68 %; beyond it
    #: the distance since the last accepted fix (drop-outs) grows it by the odometer's and
    #: the corners' σ (``uncalibrated_scale_sigma``, ``corner_sigma_m_per_rad``, as every
    #: alternative's own). Measured coverage: benchmarks/README.md
    corrected_along_uere_share: float = 2.0 / 3.0
    #: dead reckoning only, curvature image: an implausible fit that fits better than every
    #: plausible one is no verdict against its route (kept like an unfitted one) rather
    #: than excluded
    best_fit_no_implausible: bool = True
    #: dead reckoning only, a route held aside by the turn test (``dr_turn_hold``) that fails
    #: again while the vehicle still turns by more than ``dr_turning_rad`` over the last
    #: ``dr_turning_base_m`` is held again, up to this many metres since first held (0: one
    #: epoch only)
    dr_turn_hold_m: float = 60.0
    dr_turning_base_m: float = 10.0
    dr_turning_rad: float = math.radians(20.0)
    #: ``best_fit_no_implausible`` only where the value scale a alone is implausible (an
    #: implausible arclength scale m still excludes)
    best_fit_value_scale_only: bool = True
    #: dead reckoning only, curvature image: a converged fit of the best whose value scale a
    #: alone is implausible and whose σ0 passes the global test counts neither for nor
    #: against it in the lost-road rule (``dr_lost_fits``)
    dr_value_scale_neutral: bool = True
    #: uncorrected fixes with odometry: when the gate re-anchors on fixes that jumped and
    #: kept good increments since (a constellation change, 8.2.3), every route's translation
    #: offset is moved by the same step (the fixes moved, not the car)
    offset_step_shift: bool = True
    #: without a gyro (the heading is the wheels'), the heading-rate σ of the gate's dead
    #: reckoning tolerance (rad/s): after the learnt drift per metre is taken out, the wheels'
    #: heading still turns away by about 1°/s through Monaco's hairpins (a DGPS drop-out:
    #: 16° in 17 s, benchmarks/README.md), twice a gyro's unknown bias
    wheel_heading_rate_sigma: float = math.radians(1.0)
    #: uncorrected fixes with odometry, no route fits the fix: the candidate set afresh both
    #: around the fix less the best route's offset and around the fix itself with the offset
    #: unknown (that route's offset is suspect once it failed), not the first alone
    relocalise_offset_unknown: bool = True
    #: dead reckoning only, after a relocalisation: the road counts as known only once the
    #: best route has been driven this far since it was placed (a branch's from its parent's
    #: placement): a candidate placed by the relocalisation is fitted against the stretch of
    #: its own route behind the car only, metres at first, and short stretches of town look
    #: alike (the start's candidates grow with the drive's window and are not held back)
    dr_decided_min_driven_m: float = 150.0
    #: without GNSS, the calibration's observations (odometer scale from m, gyro bias from
    #: b) from a second fit of the best route on the window with its junction corners
    #: squared to the map's centreline polygon, lane mitres included
    #: (matcher.online.calibration, Fitting.calibration_fit): on the driven arclength the
    #: rounded corners and the lane bias m by percents (measured: benchmarks/README.md,
    #: branch calib). One such fit every ``calib_fit_every_m`` of travel (a half window:
    #: the epoch's time stays within budget; the wheels' drift per metre is still the
    #: engine's own fit's, every epoch)
    calib_square_corners: bool = True
    calib_fit_every_m: float = 150.0
    #: the squared corners cut back from the lane's polygon to the centreline's
    #: (corners.square_corners' ``lane``). In principle the measured arclength is the
    #: centreline's already (Prediction divides each step by 1 + o·κ), but without a gyro
    #: that κ carries the wheels' drift (0.4°/m for a 1 % left/right scale): measured
    #: better on (benchmarks/README.md, branch calib)
    calib_lane_mitres: bool = True
    #: uncorrected or corrected fixes with odometry: a fix-to-fix displacement whose fixes are
    #: more than this far apart by the odometer (m; ``GnssGate.bridged_m``: an outage, refused
    #: fixes between) is compared with the route's own chord over that stretch, not with the
    #: road's direction at the fix times its length: through a bend or a hairpin the chord of
    #: 100–200 m of road points tens of degrees away from the road's end, and the
    #: displacement residual alone excluded the road held through the gap (Monaco 1 at 365 s,
    #: Krems 1 at 347 s of set B, ``wheel-gps``; benchmarks/README.md, branch sagps). Below
    #: it, at 1 Hz and more, the two agree to centimetres
    displacement_chord_m: float = 30.0
    #: dead reckoning only: ``dr_decided_min_driven_m`` counts once per relocalisation so far
    #: (the n-th relocalisation's road is decided once driven n × that far): a car that has
    #: lost its road again and again is in a network whose look-alike streets have fitted
    #: its profile before, and each relocalisation is one more chance for one of them to
    #: fit again (measured: benchmarks/README.md, "Session 16 (lead)")
    dr_decided_driven_per_relocalisation: bool = True
