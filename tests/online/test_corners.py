"""The measured track's corners squared to the map's vertex, and the lane's mitre at a vertex
(matcher.online.corners): exact on shapes whose answer geometry gives."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import LineString

from matcher.online.corners import lane_mitres, square_corners
from matcher.online.tuning import EngineTuning

T = EngineTuning()


def _square(xs: np.ndarray, phi: np.ndarray):
    return square_corners(xs, phi, T.fine_step_m, T.corner_straight_kappa,
                          T.corner_min_leg_m, T.corner_leg_fit_m, T.corner_min_turn,
                          T.corner_max_turn_m)


def _arc_corner(radius: float, turn: float, before: float = 60.0, after: float = 50.0):
    """Heading over arclength of straight, circular arc, straight (relative to the end)."""
    arc = radius * abs(turn)
    x = np.arange(0.0, before + arc + after, 0.25)
    phi = np.where(x < before, 0.0,
                   np.where(x < before + arc, math.copysign(1.0, turn) * (x - before) / radius,
                            turn))
    return x - x[-1], phi


@pytest.mark.parametrize(("radius", "turn"), [(8.0, math.pi / 2), (12.0, -math.pi / 2),
                                              (6.0, math.radians(60.0))])
def test_a_rounded_corner_becomes_the_legs_polygon(radius: float, turn: float) -> None:
    xs, phi = _arc_corner(radius, turn)
    kx, kh, n = _square(xs, phi)
    assert n == 1
    # the legs' polygon is 2R·tan(θ/2) − R·θ longer than the arc (measured from the car back)
    longer = 2 * radius * math.tan(abs(turn) / 2) - radius * abs(turn)
    assert kx[-1] == pytest.approx(xs[-1])
    # (the uniform resampling starts within a step of the window's first sample)
    first = xs[-1] - T.fine_step_m * math.floor((xs[-1] - xs[0]) / T.fine_step_m)
    assert (first - kx[0]) == pytest.approx(longer, abs=0.1)
    # one step of the whole turn, where the legs meet: R·tan(θ/2) before the exit leg starts
    jumps = np.flatnonzero(np.abs(np.diff(kh)) > 0.5 * abs(turn))
    assert jumps.size == 1
    corner = 0.5 * (kx[jumps[0]] + kx[jumps[0] + 1])
    assert corner == pytest.approx(-(50.0 + radius * math.tan(abs(turn) / 2)), abs=0.15)
    assert kh[jumps[0] + 1] - kh[jumps[0]] == pytest.approx(turn, abs=1e-6)


def test_no_corner_is_left_as_driven() -> None:
    x = np.arange(0.0, 300.0, 0.25)
    for phi in (np.zeros_like(x), x / 400.0):  # a straight, a road curve of R 400 m
        xs = x - x[-1]
        kx, kh, n = _square(xs, phi)
        assert n == 0 and kx is xs and kh is phi


@pytest.mark.parametrize("turn_deg", [90.0, -90.0, 45.0, -120.0])
def test_the_lane_mitre_is_the_offset_polygons_length(turn_deg: float) -> None:
    turn = math.radians(turn_deg)
    line = LineString([(-100.0, 0.0), (0.0, 0.0),
                       (100.0 * math.cos(turn), 100.0 * math.sin(turn))])
    # the lane 1.75 m right of the centreline (shapely: negative offsets are to the right)
    lane = line.offset_curve(-1.75, join_style="mitre", mitre_limit=100.0)
    # compare the lengths between the points abreast of the centreline's ends
    expected = lane.length - line.length
    got = lane_mitres(np.array([0.0, turn]), np.array([1.75, 1.75]), math.radians(150.0))
    assert got[0] == pytest.approx(expected, abs=1e-6)
    assert math.copysign(1.0, got[0]) == math.copysign(1.0, turn_deg)  # left turns longer


def test_a_u_turn_has_no_mitre_and_one_way_roads_none() -> None:
    got = lane_mitres(np.array([0.0, math.radians(170.0), math.radians(260.0)]),
                      np.array([1.75, 1.75, 0.0]), math.radians(150.0))
    assert got[0] == 0.0
    assert got[1] == pytest.approx(1.75 * math.tan(math.radians(45.0)))
