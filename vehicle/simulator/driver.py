"""The simulated driver's habits: plain numbers, apart from the simulation that uses them
(:mod:`vehicle.simulator.drive`), so that the scenario table, and with it ``trasse simulate
--help``, loads without numpy and scipy."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DriverParams:
    """How the simulated driver drives (defaults: calm city driving)."""

    lane_width_m: float = 3.5
    a_lat_max: float = 2.2  # m/s², lateral acceleration the driver accepts in curves
    a_acc: float = 1.6  # m/s² (0 → 50 km/h in ~9 s)
    a_dec: float = 2.5
    speed_factor: float = 0.95  # of the speed limit
    max_speed_kmh: float = 130.0
    stop_probability: float = 0.3  # at a junction where the route turns
    straight_stop_probability: float = 0.08  # at a junction passed straight (traffic lights)
    stop_duration_s: tuple[float, float] = (2.0, 9.0)
    wander_m: float = 0.15  # σ of the lateral wander within the lane
    wander_length_m: float = 60.0
    lane_change_every_m: float = 350.0  # mean distance between lane changes (multi-lane)
    corner_smoothing_m: float = 5.0  # σ of the corner rounding (a 90° turn cut by ≈ 2.8 m)
    lookahead_s: float = 0.8  # pure pursuit lookahead time
    min_lookahead_m: float = 4.0
    kappa_max: float = 0.19  # 1/m, rear-axle turning radius ≥ 5.3 m
    kappa_rate: float = 0.3  # 1/m per s: steering speed (road wheels ~45 °/s, hand over hand)
    u_turn_radius_m: float = 6.0
    start_standstill_s: float = 3.0  # the car waits before it starts and after it stops
    reverse_at_end_m: float = 0.0  # back up this far after the final stop (parking)
    reverse_speed_mps: float = 1.2
    #: a junction corner's rounding reaching onto a lasting curve (a small roundabout's ring)
    #: moves it inwards by at most this (σ ≤ √(2 r ·this)); a car keeps the ring's lane
    lasting_curve_shrink_m: float = 0.2
    #: a one-way lasting curve tighter than this is a ring (a roundabout, a slip road's curve):
    #: its lane, not a two-way road's right lane 20 m before or after it, is where the car is
    ring_radius_m: float = 30.0
