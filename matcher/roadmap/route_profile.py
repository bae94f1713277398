"""Heading and curvature profile of a route from the map (diss. §3.4, ch. 6).

A route's polygon (all node and shape points of its edges) gives the arclength as the sum of the
polygon sides and the heading as a step function of arclength: the bearing of each side. The
step function is smoothed by the shared local cubic fit (:mod:`matcher.localfit`) in a ±30 m
window around every grid point jΔs (30 m from the 60 m minimum urban radius, L528); the stored
coefficients give heading = a0 + a1·u + a2·u² + a3·u³ and curvature = its derivative at any
arclength from one coefficient lookup (the matcher's linearisation needs value and derivative,
and interpolating grid values is not good enough, §6.1 L1518).

Before the fit, each vertex's heading change is spread linearly over the adjacent half sides
(at most ±10 m, ``CORNER_HALF_M``) and the result sampled at ≤ Δs. The bare step function sampled
at points aliases sides shorter than Δs and, on a chord polygon of a circle, leaves a staircase
whose fitted slope is off by up to 0.5 % (2° sides, R = 100 m); with the rounding the heading of
a circle polygon is exactly linear in arclength (a chord's bearing is the tangent at its
midpoint) and its curvature exact up to the chord factor θ/(2·sin(θ/2)) − 1 (5e-5 at 2°), while
a kink between long straights is still localised within ±10 m before the ±30 m smoothing.
Headings are unwrapped along the route (continuous, no ±2π jumps) and measured in radians
counter-clockwise from east, so curvature is positive in left bends. Polygon arclength is the
chord length, a slight underestimate of the true arc (≤ 1 % at the 15° GDF side rule, L500);
the matcher's arclength scale absorbs it.

:func:`driven_path` is the same polygon as the car drives it (§6.1: the map profile must be
the driven one): its corners rounded, or shortened by what the car's own gyro and odometer
measured it to save there (:func:`corner_saving_from_turn`), with the heading as a function
of the distance driven; the online engine compares the measured profile with that.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from matcher.localfit import LocalCubicFit, fit_local_cubic, grid_over

if TYPE_CHECKING:
    from matcher.roadmap.network import RoadNetwork

#: Largest distance over which a polygon vertex's heading change is spread before smoothing.
CORNER_HALF_M = 10.0


@dataclass(frozen=True, eq=False)
class RouteProfile:
    """Arclength, heading step function, and smoothed heading/curvature of one route polygon.

    Vertex arrays: ``vertices_xy`` (n, 2) and ``arclength`` (n,), cumulative from 0.
    Side arrays: ``heading_steps`` (n−1,) unwrapped side bearings, valid on
    [arclength[k], arclength[k+1]). Grid arrays: ``s`` (grid points jΔs covering [0, length]),
    ``coefficients`` (m, 4) of the local cubic at each grid point in powers of (s − s_j),
    ``heading`` and ``curvature`` (a0 and a1 there). ``edge_ids`` and ``edge_start_s`` tie the
    arclength back to the map edges (empty for a bare polyline).
    """

    vertices_xy: NDArray[np.float64]
    arclength: NDArray[np.float64]
    heading_steps: NDArray[np.float64]
    fit: LocalCubicFit
    step_m: float
    half_window_m: float
    edge_ids: tuple[int, ...] = ()
    edge_start_s: NDArray[np.float64] | None = None
    corner_half_m: float = CORNER_HALF_M

    # ---- construction ------------------------------------------------------------------
    @classmethod
    def from_edges(cls, net: RoadNetwork, edge_ids: Sequence[int], step_m: float = 1.0,
                   half_window_m: float = 30.0) -> RouteProfile:
        """Profile of consecutive edges of ``net`` (each must start where the previous ended)."""
        ids = [int(e) for e in edge_ids]
        if not ids:
            raise ValueError("a route needs at least one edge")
        for a, b in itertools.pairwise(ids):
            if net.edge_to[a] != net.edge_from[b]:
                raise ValueError(f"edges {a} and {b} are not connected (edge {a} ends at node "
                                 f"{int(net.edge_to[a])}, edge {b} starts at "
                                 f"{int(net.edge_from[b])})")
        parts = [net.edge_geometry(ids[0])] + [net.edge_geometry(e)[1:] for e in ids[1:]]
        starts = np.concatenate([[0.0], np.cumsum(net.edge_length[ids])[:-1]])
        return cls.from_polyline(np.concatenate(parts), step_m, half_window_m, tuple(ids), starts)

    @classmethod
    def from_polyline(cls, xy: ArrayLike, step_m: float = 1.0, half_window_m: float = 30.0,
                      edge_ids: tuple[int, ...] = (),
                      edge_start_s: NDArray[np.float64] | None = None,
                      corner_half_m: float = CORNER_HALF_M) -> RouteProfile:
        """Profile of any polyline (k, 2) in metres; repeated points are ignored."""
        if not step_m > 0:
            raise ValueError(f"step_m must be positive, got {step_m!r}")
        pts = np.asarray(xy, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"polyline must be (k, 2), got shape {pts.shape}")
        sides = np.diff(pts, axis=0)
        side_len = np.hypot(sides[:, 0], sides[:, 1])
        keep = side_len > 1e-9
        if not keep.any():
            raise ValueError("route polyline has zero length")
        pts = np.concatenate([pts[:1], pts[1:][keep]])
        sides, side_len = sides[keep], side_len[keep]
        arclength = np.concatenate([[0.0], np.cumsum(side_len)])
        steps = np.unwrap(np.arctan2(sides[:, 1], sides[:, 0]))
        fit = _smooth_steps(arclength, steps, float(step_m), float(half_window_m),
                            float(corner_half_m))
        return cls(pts, arclength, steps, fit, float(step_m), float(half_window_m),
                   tuple(edge_ids), edge_start_s, float(corner_half_m))

    def resample(self, step_m: float) -> RouteProfile:
        """The same route with grid step ``step_m`` (e.g. 1 m for profiles, 5 m for coordinate
        methods, §6.2): ``.s``, ``.heading``, ``.curvature`` are then the resampled arrays."""
        return RouteProfile.from_polyline(self.vertices_xy, step_m, self.half_window_m,
                                          self.edge_ids, self.edge_start_s, self.corner_half_m)

    # ---- grid values -------------------------------------------------------------------
    @property
    def length(self) -> float:
        return float(self.arclength[-1])

    @property
    def s(self) -> NDArray[np.float64]:
        return self.fit.grid

    @property
    def coefficients(self) -> NDArray[np.float64]:
        return self.fit.coeffs

    @property
    def heading(self) -> NDArray[np.float64]:
        return self.fit.coeffs[:, 0]

    @property
    def curvature(self) -> NDArray[np.float64]:
        return self.fit.coeffs[:, 1]

    # ---- evaluation at any arclength (one coefficient lookup) ----------------------------
    def heading_derivative_at(self, s: ArrayLike):
        """(heading, dheading/ds = curvature) at arclength s from the nearest grid point's cubic.

        Vectorised; NaN beyond half a step outside the grid (no extrapolation).
        """
        c, u, scalar = self._lookup(s)
        value = ((c[:, 3] * u + c[:, 2]) * u + c[:, 1]) * u + c[:, 0]
        slope = (3.0 * c[:, 3] * u + 2.0 * c[:, 2]) * u + c[:, 1]
        if scalar:
            return float(value[0]), float(slope[0])
        return value, slope

    def heading_at(self, s: ArrayLike):
        """Smoothed, unwrapped heading (radians, CCW from east) at arclength s."""
        return self.heading_derivative_at(s)[0]

    def curvature_at(self, s: ArrayLike):
        """Curvature κ = dφ/ds (1/m, positive = left) at arclength s."""
        return self.heading_derivative_at(s)[1]

    def curvature_derivative_at(self, s: ArrayLike):
        """dκ/ds at s (the curvature image's own derivative, for curvature matching §6.1.2)."""
        c, u, scalar = self._lookup(s)
        out = 6.0 * c[:, 3] * u + 2.0 * c[:, 2]
        return float(out[0]) if scalar else out

    def heading_step_at(self, s: ArrayLike):
        """The unsmoothed side bearing at arclength s (the step function itself)."""
        s_arr = np.asarray(s, dtype=float)
        k = np.clip(np.searchsorted(self.arclength, s_arr, side="right") - 1,
                    0, self.heading_steps.size - 1)
        out = self.heading_steps[k]
        return float(out) if np.ndim(out) == 0 else out

    def xy_at(self, s: ArrayLike):
        """Position (x, y) on the route polygon at arclength s (clipped to the route)."""
        s_arr = np.asarray(s, dtype=float)
        x = np.interp(s_arr, self.arclength, self.vertices_xy[:, 0])
        y = np.interp(s_arr, self.arclength, self.vertices_xy[:, 1])
        if np.ndim(s_arr) == 0:
            return float(x), float(y)
        return np.column_stack([x, y])

    def locate(self, s: float) -> tuple[int, float]:
        """(edge id, offset along that edge) of route arclength s (needs a profile from edges)."""
        if self.edge_start_s is None or not self.edge_ids:
            raise ValueError("profile was not built from map edges")
        k = int(np.clip(np.searchsorted(self.edge_start_s, s, side="right") - 1,
                        0, len(self.edge_ids) - 1))
        return self.edge_ids[k], float(s - self.edge_start_s[k])

    def _lookup(self, s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
        """Coefficient rows of the nearest grid point (uniform grid: an index, no search)."""
        s_arr = np.asarray(s, dtype=float)
        scalar = s_arr.ndim == 0
        s_arr = np.atleast_1d(s_arr)
        g = self.fit.grid
        j = np.rint((s_arr - g[0]) / self.step_m)
        outside = ~((j >= 0) & (j <= g.size - 1))
        j = np.clip(np.nan_to_num(j), 0, g.size - 1).astype(np.intp)
        rows = self.fit.coeffs[j]
        if outside.any():
            rows = rows.copy()
            rows[outside] = np.nan
        return rows, s_arr - g[j], scalar


def _smooth_steps(arclength: NDArray[np.float64], steps: NDArray[np.float64], step_m: float,
                  half_window_m: float, corner_half_m: float) -> LocalCubicFit:
    """Local cubic fit of the heading step function with its corners rounded (see module doc)."""
    length = float(arclength[-1])
    grid = grid_over(0.0, np.ceil(length / step_m - 1e-9) * step_m, step_m) + 0.0  # no −0
    knots_s, knots_phi = _rounded_steps(arclength, steps, corner_half_m)
    # observations no further apart than Δs and at least 8 per route, so short routes still fit
    n_obs = max(int(np.ceil(length / step_m)), 8)
    obs_s = (np.arange(n_obs) + 0.5) * (length / n_obs)
    obs_phi = np.interp(obs_s, knots_s, knots_phi)
    return fit_local_cubic(obs_s, obs_phi, grid, half_window=half_window_m,
                           min_span=min(0.5 * half_window_m, 0.5 * length))


def _rounded_steps(arclength: NDArray[np.float64], steps: NDArray[np.float64],
                   corner_half_m: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Knots of the step function with each vertex's heading change spread linearly over
    ±min(half the adjacent side, corner_half_m): through the side midpoints on short sides, so a
    chord polygon of a circle gives an exactly linear heading (a chord's bearing is the tangent
    at its midpoint), while a kink between long straights stays a kink (±corner_half_m)."""
    half = 0.5 * np.diff(arclength)
    vertex_s = arclength[1:-1]
    ramp_start = vertex_s - np.minimum(half[:-1], corner_half_m)
    ramp_end = vertex_s + np.minimum(half[1:], corner_half_m)
    knots_s = np.concatenate([[0.0], np.column_stack([ramp_start, ramp_end]).ravel(),
                              [arclength[-1]]])
    knots_phi = np.concatenate([[steps[0]], np.column_stack([steps[:-1], steps[1:]]).ravel(),
                                [steps[-1]]])
    return knots_s, knots_phi


# ---- the driven path: junction corners rounded as the car drives them -------------------
#: turns sharper than this are hairpins: their legs' intersection lies too far out to round
#: onto (the car follows the polygon's own curve there)
MAX_ROUNDED_DEFLECTION = np.radians(150.0)


@dataclass(frozen=True)
class DrivenPath:
    """Heading of the path a car drives along a route polygon, as a function of the distance
    it drives (diss. §6.1: the map profile must be the driven one, or the odometer and the map
    disagree by the corner cut at every junction turn).

    The car rounds every polygon vertex on a circular arc of radius R tangent to both sides
    (vertices whose arcs would overlap are rounded as one corner, onto the intersection of
    its outer sides): on the arc its heading is linear in the distance driven, and a corner of
    deflection Δψ on a single vertex saves 2·R·tan(|Δψ|/2) − R·|Δψ| metres of the polygon.
    The lane offset is not in the polygon: the engine maps the wheels' lane arclength onto
    the centreline's (Δs = offset·Δheading) before it compares.

    Knot arrays (monotone): ``s`` centreline arclength (the route's own coordinate), ``d`` the
    distance driven to there, ``phi`` the heading; between knots all three are linear.
    Corner arrays: ``corner_in``/``corner_out`` (centreline s of the tangent points),
    ``corner_deflection`` (rad, left +), ``corner_radius`` (m), ``corner_saving`` (m).
    """

    s: NDArray[np.float64]
    d: NDArray[np.float64]
    phi: NDArray[np.float64]
    corner_in: NDArray[np.float64]
    corner_out: NDArray[np.float64]
    corner_deflection: NDArray[np.float64]
    corner_radius: NDArray[np.float64]
    corner_saving: NDArray[np.float64]
    #: centreline s of the first and last polygon vertex of each corner, and its outer sides'
    #: bearings (for measuring the turn, :func:`corner_saving_from_turn`)
    corner_first: NDArray[np.float64]
    corner_last: NDArray[np.float64]
    corner_bearing_in: NDArray[np.float64]
    corner_bearing_out: NDArray[np.float64]
    #: how much shorter the polygon is than the way through its outer sides' intersection
    corner_excess: NDArray[np.float64]

    def driven_at(self, s: ArrayLike) -> NDArray[np.float64]:
        """Distance driven from the route's start to centreline arclength s."""
        return np.interp(s, self.s, self.d)

    def heading_at_driven(self, d: ArrayLike) -> NDArray[np.float64]:
        """Heading (rad, unwrapped, CCW from east) after driving d from the route's start."""
        return np.interp(d, self.d, self.phi)


def driven_path(pts: ArrayLike, ss: ArrayLike, radius_m, *, savings=None,
                max_deflection: float = MAX_ROUNDED_DEFLECTION) -> DrivenPath:
    """The :class:`DrivenPath` of a route polygon ``pts`` (k, 2) with arclength ``ss`` (k,).

    ``radius_m``: the car's turn radius, a number or a function ``(s_vertex, deflection) → R``,
    on the centreline's side of the lane (what the centreline-mapped odometer measures).
    Where an arc would not fit between its neighbours the corners are merged (same turning
    sense, together at most ``max_deflection``) or their radii shrunk to fit.
    ``savings``: a function ``(s_first, s_last) → metres or None`` giving what the car
    measurably saved on the polygon at the corner with those first and last vertices
    (:func:`corner_saving_from_turn`; negative where it swung wide): that corner is then
    driven that much shorter between its tangent points, whatever the radius says.
    """
    p = np.asarray(pts, float)
    s_all = np.asarray(ss, float)
    seg = np.diff(p, axis=0)
    ok = np.hypot(seg[:, 0], seg[:, 1]) > 1e-6
    keep = np.concatenate([[True], ok])
    p, s_all = p[keep], s_all[keep]
    seg = np.diff(p, axis=0)
    bearing = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    radius = radius_m if callable(radius_m) else (lambda _s, _d, r=float(radius_m): r)
    # corners as runs of vertices [i, j] (vertex indices 1..k-2): side i-1 in, side j out
    corners: list[list[int]] = []
    for v in range(1, p.shape[0] - 1):
        if abs(bearing[v] - bearing[v - 1]) < 1e-9:
            continue
        corners.append([v, v])
        while len(corners) >= 2:
            a, b = corners[-2], corners[-1]
            ta, tb = (_tangents(p, s_all, bearing, c, radius) for c in (a, b))
            if ta[1] <= tb[0] + 1e-9:
                break
            da = bearing[a[1]] - bearing[a[0] - 1]
            db = bearing[b[1]] - bearing[b[0] - 1]
            if da * db > 0 and abs(da + db) <= max_deflection:
                corners[-2:] = [[a[0], b[1]]]  # one corner, rounded onto its outer sides
            else:
                break
    s_knots, d_knots, phi_knots = [s_all[0]], [s_all[0]], [bearing[0]]
    rows = []
    last_out = s_all[0]
    for idx, c in enumerate(corners):
        t_in, t_out, r = _tangents(p, s_all, bearing, c, radius)
        nxt = _tangents(p, s_all, bearing, corners[idx + 1], radius)[0] \
            if idx + 1 < len(corners) else s_all[-1]
        # an arc that does not fit between its neighbours (or the route's ends) shrinks
        t_in = max(t_in, last_out)
        t_out = min(t_out, 0.5 * (t_out + nxt) if nxt < t_out else t_out, s_all[-1])
        dpsi = bearing[c[1]] - bearing[c[0] - 1]
        arc = max(t_out - t_in, 0.0)
        driven = _driven_length(p, s_all, bearing, c, t_in, t_out, abs(dpsi))
        saving = max(arc - driven, 0.0)
        measured = savings(s_all[c[0]], s_all[c[1]]) if savings is not None else None
        if measured is not None:
            saving = min(float(measured), 0.75 * arc)
        d_in = d_knots[-1] + (t_in - s_knots[-1])
        s_knots += [t_in, t_out]
        d_knots += [d_in, d_in + arc - saving]
        phi_knots += [bearing[c[0] - 1], bearing[c[1]]]
        e1, e2 = _leg_offsets(p, bearing, c[0], c[1])
        rows.append((t_in, t_out, dpsi, r, saving, s_all[c[0]], s_all[c[1]],
                     bearing[c[0] - 1], bearing[c[1]], e1 + e2 - (s_all[c[1]] - s_all[c[0]])))
        last_out = t_out
    s_knots.append(s_all[-1])
    d_knots.append(d_knots[-1] + (s_all[-1] - s_knots[-2]))
    phi_knots.append(bearing[-1])
    cols = np.array(rows, float).reshape(-1, 10).T
    return DrivenPath(np.array(s_knots), np.array(d_knots), np.array(phi_knots), *cols)


def _tangents(p, s_all, bearing, corner, radius) -> tuple[float, float, float]:
    """(centreline s of the arc's two tangent points, R) of a corner (vertices i..j)."""
    i, j = corner
    dpsi = bearing[j] - bearing[i - 1]
    ad = abs(dpsi)
    e1, e2 = _leg_offsets(p, bearing, i, j)
    r = float(radius(0.5 * (s_all[i] + s_all[j]), dpsi))
    t = r * math.tan(0.5 * min(ad, MAX_ROUNDED_DEFLECTION))
    return s_all[i] + e1 - t, s_all[j] - e2 + t, r


def _leg_offsets(p, bearing, i: int, j: int) -> tuple[float, float]:
    """(e1, e2): the intersection of the side into vertex i and the side out of vertex j lies
    e1 past vertex i along the first and e2 before vertex j along the second (0, 0 for one
    vertex; the polygon between is shorter than the way through the intersection)."""
    if i == j:
        return 0.0, 0.0
    u0 = np.array([math.cos(bearing[i - 1]), math.sin(bearing[i - 1])])
    u1 = np.array([math.cos(bearing[j]), math.sin(bearing[j])])
    m = np.column_stack([u0, u1])
    if abs(np.linalg.det(m)) < 1e-6:
        return 0.0, 0.0
    e1, e2 = np.linalg.solve(m, p[j] - p[i])
    return max(float(e1), 0.0), max(float(e2), 0.0)


def _driven_length(p, s_all, bearing, corner, t_in, t_out, ad: float) -> float:
    """Length of the circular arc tangent to the corner's outer sides at centreline s t_in
    and t_out (the shorter tangent, when they differ after shrinking): R·|Δψ| with
    R = t / tan(|Δψ|/2) and t the tangent length from the legs' intersection."""
    i, j = corner
    e1, e2 = _leg_offsets(p, bearing, i, j)
    t = min(s_all[i] + e1 - t_in, t_out - (s_all[j] - e2))
    if ad < 1e-9 or t <= 0:
        return t_out - t_in
    ad = min(ad, MAX_ROUNDED_DEFLECTION)
    r = t / math.tan(0.5 * ad)
    # the arc plus what is left of the longer tangent
    slack = (s_all[i] + e1 - t_in - t) + (t_out - (s_all[j] - e2) - t)
    return r * ad + slack


def corner_saving_from_turn(meas_s: ArrayLike, meas_phi: ArrayLike, bearing_in: float,
                            bearing_out: float, excess_m: float = 0.0,
                            detrend_m: float = 0.0) -> float | None:
    """What the measured turn saved on the map polygon (m; negative where the car swung
    wide and drove further), or None when the turn does not fit (diss. §6.1: the odometer
    and gyro measure the driven corner, so its cut need not be guessed).

    ``meas_s``, ``meas_phi``: odometer arclength (mapped onto the centreline's side of the
    lane) and heading of the car from a point on the corner's incoming side to one on its
    outgoing side, which have bearings ``bearing_in`` and ``bearing_out``. The measured
    heading is moved and scaled onto the map's (its start onto ``bearing_in``, its turn onto
    the map's deflection Δψ: the gyro's offset and scale are the profile fit's a and b, not
    the corner's), integrated to the displacement D from start to end, and D split along
    the two sides, D = a·u_in + b·u_out: the car drove L where the way through the sides'
    intersection is a + b, and the polygon ``excess_m`` less than that (0 for a corner on one
    vertex). For a circular arc of radius R on one vertex the saving is
    R·(2·tan(|Δψ|/2) − |Δψ|). With ``detrend_m`` the heading's slope common to the first and
    last ``detrend_m`` metres (the straight sides) is removed first.
    """
    s = np.asarray(meas_s, float)
    phi = np.asarray(meas_phi, float)
    dpsi = float(bearing_out - bearing_in)
    ad = abs(dpsi)
    if s.size < 10 or ad < np.radians(20.0) or ad > MAX_ROUNDED_DEFLECTION:
        return None
    if detrend_m > 0:
        # a heading drift linear in arclength (a differential odometer's left/right scale
        # error is a curvature offset) is the slope both straight sides share
        legs = [s <= s[0] + detrend_m, s >= s[-1] - detrend_m]
        if all(k.sum() >= 5 for k in legs):
            x = np.concatenate([s[k] - s[k].mean() for k in legs])
            y = np.concatenate([phi[k] - phi[k].mean() for k in legs])
            # (sums, not a BLAS dot: its result depends on the threads and the alignment, and
            # the matcher's output must not depend on the process it runs in)
            phi = phi - (float(np.sum(x * y)) / float(np.sum(x * x))) * (s - s[0])
    ends = 3.0
    phi_a = float(np.mean(phi[s <= s[0] + ends]))
    phi_b = float(np.mean(phi[s >= s[-1] - ends]))
    turned = phi_b - phi_a
    if abs(turned - dpsi) > 0.35 * ad:
        return None
    head = bearing_in + (phi - phi_a) * (dpsi / turned)
    ds = np.diff(s)
    mid = 0.5 * (head[1:] + head[:-1])
    disp = np.array([np.sum(ds * np.cos(mid)), np.sum(ds * np.sin(mid))])
    m = np.array([[math.cos(bearing_in), math.cos(bearing_out)],
                  [math.sin(bearing_in), math.sin(bearing_out)]])
    a, b = np.linalg.solve(m, disp)
    return float(a + b - (s[-1] - s[0]) - excess_m)


def measured_corner_savings(path: DrivenPath, s_now: float, meas_s: ArrayLike,
                            meas_phi: ArrayLike, meas_now: float, leg_m: float,
                            min_deflection: float, max_saving_m: float,
                            detrend_m: float = 0.0
                            ) -> tuple[dict[tuple[float, float], float], list[float]]:
    """What the car saved at the corners of ``path`` it has driven through
    (:func:`corner_saving_from_turn`), keyed by the corner's (first, last) vertex arclength,
    and the route arclengths at which the corners not yet measured will be.

    The car is at route arclength ``s_now`` and odometer arclength ``meas_now``; ``meas_s``,
    ``meas_phi`` are its odometer arclength and heading behind. A corner turning at least
    ``min_deflection`` is measured from ``leg_m`` before its arc to ``leg_m`` after it, where
    no other corner of 3° or more lies; a saving beyond ±``max_saving_m`` is no measurement
    (``detrend_m``: see :func:`corner_saving_from_turn`). The corners not measured (yet) get
    the driver's habit, as far as the window shows it: the mean saving per radian of the
    measured corners turning the same way (a car keeping its lane cuts the corners on its
    lane's side and swings wide on the other), times their own deflection; with none
    measured they keep the radius model.
    """
    out: dict[tuple[float, float], float] = {}
    pending: list[float] = []
    sv = np.asarray(meas_s, float)
    phi = np.asarray(meas_phi, float)
    big = np.abs(path.corner_deflection) >= min_deflection
    if sv.size < 20 or not big.any():
        return out, pending
    d_now = float(path.driven_at(s_now))
    turning = np.abs(path.corner_deflection) >= math.radians(3.0)
    for k in np.flatnonzero(big):
        a = min(path.corner_first[k], path.corner_in[k]) - leg_m
        b = max(path.corner_last[k], path.corner_out[k]) + leg_m
        others = turning.copy()
        others[k] = False
        if (others & (path.corner_last >= a) & (path.corner_first <= b)).any():
            continue  # the sides are not straight there
        m_a = meas_now - (d_now - float(path.driven_at(a)))
        m_b = meas_now - (d_now - float(path.driven_at(b)))
        if m_b > meas_now:
            pending.append(float(b))
            continue
        if m_a < sv[0]:
            continue
        sel = (sv >= m_a) & (sv <= m_b)
        saving = corner_saving_from_turn(sv[sel], phi[sel], float(path.corner_bearing_in[k]),
                                         float(path.corner_bearing_out[k]),
                                         float(path.corner_excess[k]), detrend_m)
        if saving is not None and abs(saving) <= max_saving_m:
            out[(float(path.corner_first[k]), float(path.corner_last[k]))] = saving
    keys = [(float(path.corner_first[k]), float(path.corner_last[k])) for k in range(big.size)]
    habit = {}
    for sense in (-1.0, 1.0):
        per_rad = [out[keys[k]] / abs(path.corner_deflection[k]) for k in np.flatnonzero(big)
                   if keys[k] in out and np.sign(path.corner_deflection[k]) == sense]
        if per_rad:
            habit[sense] = float(np.mean(per_rad))
    for k in np.flatnonzero(big):
        sense = float(np.sign(path.corner_deflection[k]))
        if keys[k] not in out and sense in habit:
            out[keys[k]] = habit[sense] * abs(float(path.corner_deflection[k]))
    return out, pending
