"""The measured track's junction corners drawn as the map draws them: two legs meeting at a point.

The map describes a junction turn by a polygon vertex: the road's heading steps there, and
the route's arclength runs along both legs to their intersection. The car never drives that
path. It rounds the corner (a town turn of radius R is 2R·tan(θ/2) − R·θ shorter than the
legs, 0.43·R at 90°), or swings wide and settles back, so through every turn the odometer's
arclength and the map's part by metres, and the heading images' fit (§6.1), which has one
arclength scale for the whole window, is biased at each curve by the metres the driven path
differs from the polygon there.

The measured track holds what is needed to draw the car's turn as the map would: its legs
before and after the turn are straight lines in the dead-reckoned plane (5.3), and their
intersection is where the polygon's vertex lies, the same distance along each leg as the
map's (up to the lane offset, which the map side knows). So each turn of the window whose
legs are straight is replaced by its legs' polygon: heading h1 along the entry leg up to the
intersection, h2 from there, with the arclength the polygon has instead of the driven one.
The map profile and the measured profile then describe the same polygon, and the fit places
the car at every curve without the corner's bias. Turns the test cannot square (no straight
leg either side, a long bend) are left as driven.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from matcher.algorithms.coordinates import dead_reckoned_track

__all__ = ["lane_mitres", "square_corners"]


def square_corners(xs: NDArray[np.float64], phi: NDArray[np.float64], step: float,
                   straight_kappa: float, min_leg_m: float, leg_fit_m: float,
                   min_turn_rad: float, max_turn_m: float,
                   lane: Callable[[float], tuple[float, float]] | None = None
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Knots (x', φ) of the window's heading with its squarable corners squared, x' the
    polygon's arclength (0 at the last sample, as ``xs``), and the number squared.

    ``xs`` (increasing, measured arclength) and ``phi`` (heading) are the window's samples;
    ``step`` the uniform resampling step. A leg is a run of at least ``min_leg_m`` whose
    curvature (over ±2 m) stays below ``straight_kappa``; a corner is the bend between two
    legs turning at least ``min_turn_rad`` within ``max_turn_m``; each leg's line is the
    mean point and heading of its last (first) ``leg_fit_m`` next to the corner.

    The legs' polygon is the lane's (the car keeps its lane), whose vertex lies
    d·tan(θ/2) further along each leg than the centreline's (:func:`lane_mitres`). With
    ``lane`` (the offsets (d1, d2) of the entry and exit legs right of the centreline, m,
    given the corner's measured arclength x ≤ 0) each leg is cut back to the centreline's
    vertex: the polygon is then the map's centreline, right turns no shorter and left
    turns no longer than the map draws them."""
    # the uniform samples end at the car (x' = 0 there, as x)
    u = xs[-1] - step * np.arange(int((xs[-1] - xs[0]) / step), -1, -1)
    if u.size < 16:
        return xs, phi, 0
    h = np.interp(u, xs, phi)
    k = max(1, round(2.0 / step))
    kappa = np.zeros_like(h)
    kappa[k:-k] = (h[2 * k:] - h[:-2 * k]) / (2 * k * step)
    kappa[:k], kappa[-k:] = math.inf, math.inf  # the ends: unknown, never a leg
    straight = np.abs(kappa) < straight_kappa
    # runs of straight samples: [start, end) index pairs
    edges = np.flatnonzero(np.diff(np.concatenate(([0], straight.view(np.int8), [0]))))
    runs = [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)
            if (b - a) * step >= min_leg_m]
    if len(runs) < 2:
        return xs, phi, 0
    x_dr, y_dr = dead_reckoned_track(u, h)
    n_fit = max(2, round(leg_fit_m / step))
    knots_u: list[NDArray[np.float64]] = []
    knots_h: list[NDArray[np.float64]] = []
    shift = 0.0  # polygon arclength minus driven arclength so far
    done = 0  # samples already emitted
    squared = 0
    for (a0, a1), (b0, b1) in itertools.pairwise(runs):
        if (b0 - a1) * step > max_turn_m:
            continue
        ia = slice(max(a0, a1 - n_fit), a1)
        ib = slice(b0, min(b1, b0 + n_fit))
        h1, h2 = float(h[ia].mean()), float(h[ib].mean())
        turn = h2 - h1
        if abs(turn) < min_turn_rad or abs(turn) > math.radians(150.0):
            continue  # a gentle bend, or a U-turn: no vertex of the map's kind
        ua, ub = float(u[ia].mean()), float(u[ib].mean())
        if ua < u[done]:
            continue  # the entry leg's line overlaps the previous corner's exit
        d = np.array([x_dr[ib].mean() - x_dr[ia].mean(), y_dr[ib].mean() - y_dr[ia].mean()])
        t1 = np.array([math.cos(h1), math.sin(h1)])
        t2 = np.array([math.cos(h2), math.sin(h2)])
        alpha, beta = np.linalg.solve(np.column_stack((t1, t2)), d)
        driven = ub - ua
        if not (alpha > 0.0 and beta > 0.0 and alpha + beta < driven + max_turn_m):
            continue  # the legs do not meet ahead of one and behind the other
        if lane is not None:
            d1, d2 = lane(ua + alpha - u[-1])
            mitre = math.tan(0.5 * turn)
            alpha, beta = alpha - d1 * mitre, beta - d2 * mitre
            if alpha <= 0.0 or beta <= 0.0:
                continue  # a leg shorter than the mitre: no centreline vertex to draw
        i_a = int(np.searchsorted(u, ua))
        i_b = int(np.searchsorted(u, ub, side="right"))
        knots_u.append(u[done:i_a] + shift)
        knots_h.append(h[done:i_a])
        corner = ua + shift + alpha
        knots_u.append(np.array([ua + shift, corner - 1e-6, corner + 1e-6,
                                 ua + shift + alpha + beta]))
        knots_h.append(np.array([h1, h1, h2, h2]))
        shift += alpha + beta - driven
        done = i_b
        squared += 1
    if not squared:
        return xs, phi, 0
    knots_u.append(u[done:] + shift)
    knots_h.append(h[done:])
    ku, kh = np.concatenate(knots_u), np.concatenate(knots_h)
    # strictly increasing knots (a corner's end may meet the next sample)
    keep = np.concatenate((np.diff(ku) > 0, [True]))
    ku, kh = ku[keep], kh[keep]
    return ku - shift, kh, squared  # x' = x after the last corner


def lane_mitres(heading: NDArray[np.float64], offset: NDArray[np.float64],
                max_turn: float) -> NDArray[np.float64]:
    """How much longer the lane's polygon is than the centreline's at each vertex: sides
    with unwrapped ``heading`` (rad, left +) and the lane ``offset`` right of each (m);
    at a vertex turning θ between offsets d1 and d2 the offset lines meet (d1 + d2)·tan(θ/2)
    further along (their mitre), so a left turn in right-hand traffic is longer, a right
    turn shorter. A vertex turning more than ``max_turn`` counts 0 (a U-turn: the car turns
    in a bulb, not round the mitre)."""
    turn = np.diff(heading)
    return np.where(np.abs(turn) < max_turn, (offset[:-1] + offset[1:]) * np.tan(0.5 * turn),
                    0.0)
