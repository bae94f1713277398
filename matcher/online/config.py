"""What a user sets for the online engine (:class:`EngineConfig`), and its tuning.

Apart from the engine so that every part of it (:mod:`matcher.online.state` and the parts)
can read the settings without importing the engine that assembles them;
:mod:`matcher.online.engine` re-exports it, where callers have always found it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from matcher.algorithms.decision import DECISION
from matcher.online.gating import GateConfig
from matcher.online.start import START_STEP_M
from matcher.online.tuning import EngineTuning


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
    # urban-canyon GNSS wanders tens of metres (Kubicka, 51 tracks, pooled: 100 m 98.59 %,
    # 80 m 98.63 %, 70 m 98.73 %, 60 m 98.64 %, 50 m 98.70 %, 40 m 98.57 %)
    gnss_only_hard_gate_m: float = 70.0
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
