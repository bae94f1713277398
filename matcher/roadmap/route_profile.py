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
"""

from __future__ import annotations

import itertools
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
