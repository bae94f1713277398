"""Candidate routes (diss. §6.3).

From a raw position, its accuracy and (optionally) a heading: every edge inside the capture
circle whose direction fits the heading gives start positions every 5 m (L1675). Routes grow
from there along the topology (turn restrictions applied) while their distance to the observed
positions and their direction stay within generous gates; several plausible alternatives are
kept, not refined (the profile matcher decides, §8.4.3). Online, every branch at a junction
ahead becomes an alternative, and the matcher drops the ones it excludes.

:class:`RouteHypotheses` is that online set. Arclength ``s`` on a route is measured from the
start node of its first edge, the same axis as :meth:`RouteProfile.from_edges` of its edges.
Route ids are stable: when a route branches, the first branch keeps the id (the route just got
longer) and the others get new ids whose ``parent`` is the old one, so a matcher can copy the
parent's state.
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from matcher.roadmap.network import RoadNetwork, angle_difference
from matcher.roadmap.route_profile import RouteProfile

#: Spacing of start positions on a matching edge (§6.3, L1675).
START_SPACING_M = 5.0
#: Generous direction gate (radians) for start edges and growth.
HEADING_TOLERANCE = math.radians(60.0)


@dataclass(frozen=True)
class StartPositions:
    """Start positions on edges in the capture circle (arrays of equal length)."""

    edge: NDArray[np.int64]
    offset: NDArray[np.float64]
    x: NDArray[np.float64]
    y: NDArray[np.float64]
    distance: NDArray[np.float64]
    heading: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.edge.size)

    def edges(self) -> list[int]:
        """Distinct edges, nearest first."""
        order = np.argsort(self.distance, kind="stable")
        return list(dict.fromkeys(int(e) for e in self.edge[order]))


def capture_radius(sigma_m: float, factor: float = 3.0, minimum_m: float = 15.0) -> float:
    """Radius of the capture circle: ``factor``·σ of the position, but never below minimum_m
    (map digitising error alone is ≈ 3 m, §3.4 L487)."""
    return max(factor * float(sigma_m), minimum_m)


def initial_candidates(net: RoadNetwork, x: float, y: float, sigma_m: float,
                       heading: float | None = None,
                       heading_tol: float = HEADING_TOLERANCE,
                       spacing_m: float = START_SPACING_M,
                       radius_m: float | None = None) -> StartPositions:
    """Start positions every ``spacing_m`` along each edge within the capture circle (§6.3).

    ``heading`` (radians CCW from east, None = unknown) filters positions whose edge direction
    differs by more than ``heading_tol``. An edge whose 5 m marks all miss the circle still
    contributes its nearest point, so short edges are never lost.
    """
    radius = capture_radius(sigma_m) if radius_m is None else float(radius_m)
    hits = net.index.query(x, y, radius)
    # every spacing mark of every edge in the circle, vectorised over edges
    count = (net.edge_length[hits.edge] // spacing_m).astype(np.int64) + 1
    edge = np.repeat(hits.edge, count)
    offset = (np.arange(edge.size) - np.repeat(np.cumsum(count) - count, count)) * spacing_m
    px, py, ph = net.positions(edge, offset)
    dist = np.hypot(px - x, py - y)
    inside = dist <= radius
    # an edge none of whose marks falls inside contributes its nearest point instead
    missing = np.ones(hits.edge.size, dtype=bool)
    missing[np.searchsorted(hits.edge, edge[inside])] = False
    hx, hy, _ = net.positions(hits.edge[missing], hits.offset[missing])
    cols = [np.concatenate(pair) for pair in (
        (edge[inside], hits.edge[missing]), (offset[inside], hits.offset[missing]),
        (px[inside], hx), (py[inside], hy), (dist[inside], hits.distance[missing]),
        (ph[inside], hits.heading[missing]))]
    if heading is not None:
        keep = np.abs(angle_difference(cols[5], heading)) <= heading_tol
        cols = [c[keep] for c in cols]
    order = np.lexsort((cols[1], cols[0]))
    return StartPositions(cols[0][order].astype(np.int64), *(c[order] for c in cols[1:]))


@dataclass
class CandidateRoute:
    """One alternative: consecutive edges, where the vehicle started, and where it is now."""

    id: int
    edges: list[int]
    start_offset: float          # arclength on edges[0] of the first position
    s: float                     # current position: arclength from the start of edges[0]
    parent: int | None = None
    distance: float = 0.0        # distance of the last gated fix from the route
    edge_end_s: list[float] = field(default_factory=list)  # cumulative arclength at edge ends
    sum_sq_distance: float = 0.0  # Σ distance² of all gated fixes (inherited by branches)
    fixes: int = 0
    origin_s: float = 0.0        # arclength :meth:`RouteHypotheses.trim` cut from the start

    @property
    def rms_distance(self) -> float:
        """Root mean square distance of the gated fixes from this route (∞ before any fix)."""
        return math.sqrt(self.sum_sq_distance / self.fixes) if self.fixes else math.inf

    @property
    def length(self) -> float:
        return self.edge_end_s[-1] if self.edge_end_s else 0.0

    @property
    def ahead_m(self) -> float:
        """Route length still in front of the current position."""
        return self.length - self.s

    def index_at(self, s: float) -> int:
        """Index in ``edges`` of the edge holding route arclength s (clipped to the route)."""
        return min(bisect.bisect_left(self.edge_end_s, s), len(self.edges) - 1)

    def current_index(self) -> int:
        """Index in ``edges`` of the edge the current position lies on."""
        return self.index_at(self.s)

    @property
    def current_edge(self) -> int:
        return self.edges[self.current_index()]

    def travelled_edges(self) -> list[int]:
        """Edges from the start up to and including the current one."""
        return self.edges[: self.current_index() + 1]

    def profile(self, net: RoadNetwork, step_m: float = 1.0, half_window_m: float = 30.0
                ) -> RouteProfile:
        """Heading/curvature profile of the whole route (same arclength axis as ``s``)."""
        return RouteProfile.from_edges(net, self.edges, step_m, half_window_m)


class RouteHypotheses:
    """A bounded set of alternative routes, grown online along the topology (§6.3).

    Typical online use, per new position (x, y) with accuracy σ and heading::

        hyps = RouteHypotheses.from_fix(net, x, y, sigma, heading)
        ...
        hyps.extend(ahead_m=150)          # branch at every junction up to 150 m ahead
        hyps.gate(x, y, sigma, heading)   # generous distance/direction gates
        hyps.drop(excluded_ids)           # the matcher's route decision (§8.4.3)
    """

    def __init__(self, net: RoadNetwork, max_routes: int = 64, gate_m: float = 30.0,
                 heading_tol: float = HEADING_TOLERANCE, u_turns: bool = False,
                 bend_allowance_m: float = 15.0, history_m: float = 500.0) -> None:
        self.net = net
        self.max_routes = int(max_routes)
        self.gate_m = float(gate_m)
        self.heading_tol = float(heading_tol)
        self.u_turns = bool(u_turns)
        self.bend_allowance_m = float(bend_allowance_m)
        self.history_m = float(history_m)
        self.routes: dict[int, CandidateRoute] = {}
        self._ids = itertools.count()

    # ---- seeding -----------------------------------------------------------------------
    @classmethod
    def from_fix(cls, net: RoadNetwork, x: float, y: float, sigma_m: float,
                 heading: float | None = None, **options) -> RouteHypotheses:
        """Seed one route per start edge of :func:`initial_candidates` (nearest edges first)."""
        hyps = cls(net, **options)
        hyps.seed(x, y, sigma_m, heading)
        return hyps

    def seed(self, x: float, y: float, sigma_m: float, heading: float | None = None) -> list[int]:
        """Replace all routes by new ones starting at the fix; returns the new ids."""
        self.routes.clear()
        radius = capture_radius(sigma_m)
        starts = initial_candidates(self.net, x, y, sigma_m, heading, self.heading_tol,
                                    radius_m=radius)
        hits = self.net.index.query(x, y, radius)  # nearest point of each edge: the route start
        nearest = {int(e): (float(o), float(d))
                   for e, o, d in zip(hits.edge, hits.offset, hits.distance, strict=True)}
        new = []
        for e in starts.edges()[: self.max_routes]:
            offset, dist = nearest[e]
            new.append(self._add([e], offset, offset, None, dist).id)
        return new

    # ---- growth ------------------------------------------------------------------------
    def extend(self, ahead_m: float) -> dict[int, int]:
        """Grow every route until it reaches ``ahead_m`` beyond its position, branching at every
        junction (turn restrictions; U-turns if enabled, always at dead ends).

        The route itself continues on the straightest successor (its id stays valid), every
        other successor becomes a new route. Returns {new route id: parent id}. The set never
        exceeds ``max_routes``: when it is full, routes only continue straight on.
        """
        created: dict[int, int] = {}
        pending = list(self.routes.values())
        while pending:
            route = pending.pop()
            while route.ahead_m < ahead_m:
                last = route.edges[-1]
                nxt = sorted(self.net.successors(last, u_turn=self.u_turns),
                             key=lambda e, last=last: abs(self.net.turn_angle(last, e)))
                if not nxt:
                    break
                for e in nxt[1:]:
                    if len(self.routes) >= self.max_routes:
                        break
                    child = self._add([*route.edges, e], route.start_offset, route.s, route.id,
                                      route.distance)
                    child.sum_sq_distance, child.fixes = route.sum_sq_distance, route.fixes
                    child.origin_s = route.origin_s
                    created[child.id] = route.id
                    pending.append(child)
                self._append(route, nxt[0])
        return created

    def gate(self, x: float, y: float, sigma_m: float, heading: float | None = None,
             back_m: float = 20.0, max_advance_m: float | None = None) -> list[int]:
        """Move every route to the point nearest (x, y) at most ``back_m`` behind and at most
        ``max_advance_m`` (None: no limit) ahead of its position, and drop routes farther than
        ``gate_m`` + 3σ or, with a heading, turned more than ``heading_tol`` from it. Returns
        the dropped ids.

        The heading is compared with every route direction within ±``bend_allowance_m`` of the
        new position: a GNSS course or the chord of two fixes lags in a bend and cuts corners, so
        near a junction it must fit the road before or after the turn, not the tangent at the
        projected point.
        If every route would be dropped, the fix is treated as an outlier (GNSS jump, diss. 4.5): no
        route is dropped or moved, and the empty list is returned.
        """
        limit = self.gate_m + 3.0 * float(sigma_m)
        updates: dict[int, tuple[float, float]] = {}
        failed = []
        for route in self.routes.values():
            s_max = math.inf if max_advance_m is None else route.s + max_advance_m
            s, dist, _ = self._project(route, x, y, route.s - back_m, s_max)
            ok = dist <= limit
            if ok and heading is not None:
                nearby = self._directions_near(route, s, self.bend_allowance_m)
                ok = nearby.size == 0 or bool(
                    np.min(np.abs(angle_difference(nearby, heading))) <= self.heading_tol)
            if ok:
                updates[route.id] = (s, dist)
            else:
                failed.append(route.id)
        if not updates:
            return []
        for rid, (s, dist) in updates.items():
            route = self.routes[rid]
            route.s = s
            route.distance = dist
            route.sum_sq_distance += dist * dist
            route.fixes += 1
        self.drop(failed)
        return failed + self._merge_duplicates()

    def point_at(self, route: CandidateRoute, s: float) -> tuple[float, float, float]:
        """(x, y, direction) of arclength s on a route (clipped to the route)."""
        k = route.index_at(s)
        start = route.edge_end_s[k - 1] if k > 0 else 0.0
        px, py, ph = self.net.position(route.edges[k], s - start)
        return float(px[0]), float(py[0]), float(ph[0])

    def _directions_near(self, route: CandidateRoute, s: float, radius: float
                         ) -> NDArray[np.float64]:
        """Directions of the route's polygon sides overlapping [s − radius, s + radius]."""
        out = []
        for k in range(route.index_at(s - radius), len(route.edges)):
            start = route.edge_end_s[k - 1] if k > 0 else 0.0
            if start > s + radius:
                break
            e = route.edges[k]
            offs = start + self.net.edge_point_offsets(e)
            sides = np.diff(self.net.edge_geometry(e), axis=0)
            near = (offs[1:] >= s - radius) & (offs[:-1] <= s + radius)
            out.append(np.arctan2(sides[near, 1], sides[near, 0]))
        return np.concatenate(out) if out else np.empty(0)

    def trim(self, keep_behind_m: float) -> dict[int, float]:
        """Cut edges that end more than ``keep_behind_m`` behind each route's position, so a
        long drive keeps memory and work bounded. Returns {route id: metres cut}: the route's
        arclength axis (``s``, its profiles) moves by that much; ``origin_s`` accumulates it, so
        ``origin_s + s`` stays comparable over time. Call it only if you track that shift.
        """
        cut: dict[int, float] = {}
        for route in self.routes.values():
            k = bisect.bisect_left(route.edge_end_s, route.s - keep_behind_m)
            k = min(k, len(route.edges) - 1)
            if k <= 0:
                continue
            removed = route.edge_end_s[k - 1]
            route.edges = route.edges[k:]
            route.edge_end_s = [end - removed for end in route.edge_end_s[k:]]
            route.s -= removed
            route.start_offset = 0.0
            route.origin_s += removed
            cut[route.id] = removed
        return cut

    def drop(self, ids: Iterable[int]) -> None:
        """Remove routes the matcher excluded (unknown ids are ignored)."""
        for rid in ids:
            self.routes.pop(int(rid), None)

    # ---- queries -----------------------------------------------------------------------
    def ids(self) -> list[int]:
        return list(self.routes)

    def __len__(self) -> int:
        return len(self.routes)

    def __iter__(self):
        return iter(list(self.routes.values()))

    def __getitem__(self, rid: int) -> CandidateRoute:
        return self.routes[rid]

    def profile(self, rid: int, step_m: float = 1.0, half_window_m: float = 30.0
                ) -> RouteProfile:
        return self.routes[rid].profile(self.net, step_m, half_window_m)

    # ---- internals ---------------------------------------------------------------------
    def _add(self, edges: list[int], start_offset: float, s: float, parent: int | None,
             distance: float) -> CandidateRoute:
        ends = np.cumsum(self.net.edge_length[edges]).tolist()
        route = CandidateRoute(next(self._ids), list(edges), start_offset, s, parent, distance,
                               ends)
        self.routes[route.id] = route
        return route

    def _append(self, route: CandidateRoute, e: int) -> None:
        route.edges.append(int(e))
        route.edge_end_s.append(route.length + float(self.net.edge_length[e]))

    def _project(self, route: CandidateRoute, x: float, y: float, s_min: float,
                 s_max: float = math.inf) -> tuple[float, float, float]:
        """Nearest point of the route with s_min ≤ s ≤ s_max: (s, distance, direction)."""
        k0 = route.index_at(s_min)
        best = (route.s, math.inf, 0.0)
        base = route.edge_end_s[k0 - 1] if k0 > 0 else 0.0
        for e in route.edges[k0:]:
            if base > s_max:
                break
            pts = self.net.edge_geometry(e)
            offs = self.net.edge_point_offsets(e)
            a, d = pts[:-1], np.diff(pts, axis=0)
            len2 = np.einsum("ij,ij->i", d, d)
            t = np.divide((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1], len2,
                          out=np.zeros(len2.size), where=len2 > 0)
            t = np.clip(t, 0.0, 1.0)
            dist = np.hypot(a[:, 0] + t * d[:, 0] - x, a[:, 1] + t * d[:, 1] - y)
            s_pts = base + offs[:-1] + t * np.sqrt(len2)
            dist = np.where((s_pts >= s_min) & (s_pts <= s_max), dist, np.inf)
            j = int(np.argmin(dist))
            if dist[j] < best[1]:
                best = (float(s_pts[j]), float(dist[j]), float(np.arctan2(d[j, 1], d[j, 0])))
            base += float(self.net.edge_length[e])
        return best

    def _merge_duplicates(self) -> list[int]:
        """Merge routes that agree over the last ``history_m`` and everything ahead.

        For the profile matcher two such routes are the same alternative (its window does not
        reach back to where they differ); so are two whose edges are the tail of the other's
        (seeded on consecutive edges of one path). The one that fitted the fixes best (smallest
        RMS distance) stays, on a tie the one with more history.
        """
        keyed = sorted(((self._history_key(r), r) for r in self.routes.values()),
                       key=lambda kr: -len(kr[0]))
        kept: list[tuple[tuple[int, ...], CandidateRoute]] = []
        dropped = []
        for key, route in keyed:
            for i, (other_key, other) in enumerate(kept):
                if other_key[len(other_key) - len(key):] != key:
                    continue
                if (route.rms_distance, -route.s) < (other.rms_distance, -other.s):
                    kept[i] = (key, route)
                    route, other = other, route
                dropped.append(route.id)
                self.routes.pop(route.id)
                break
            else:
                kept.append((key, route))
        return dropped

    def _history_key(self, route: CandidateRoute) -> tuple[int, ...]:
        """Edges from the one ``history_m`` behind the current position to the route end."""
        return tuple(route.edges[route.index_at(route.s - self.history_m):])


def grow_along_track(net: RoadNetwork, x: NDArray[np.float64], y: NDArray[np.float64],
                     sigma_m: float, heading: float | None = None, ahead_m: float = 100.0,
                     heading_base_m: float = 20.0, **options) -> RouteHypotheses:
    """Offline §6.3: seed at the first position, then extend and gate with each later one.

    ``heading`` is the initial heading (None: unknown). Later headings are chords from the
    latest of the last 10 positions at least ``heading_base_m`` back (diss. 8.2.1: heading from
    positions far enough apart; a 1 s chord at walking pace is GNSS noise), None when there is none.
    While no route exists (the drive starts off the road network), each new position tries to
    seed again.
    """
    hyps = RouteHypotheses.from_fix(net, float(x[0]), float(y[0]), sigma_m, heading, **options)
    for k in range(1, len(x)):
        step = math.hypot(float(x[k] - x[k - 1]), float(y[k] - y[k - 1]))
        chord_heading = _chord_heading(x, y, k, heading_base_m)
        if not hyps.routes:  # started off the network (car park) or lost: seed again here
            hyps.seed(float(x[k]), float(y[k]), sigma_m, chord_heading)
            continue
        hyps.extend(ahead_m)
        # a route may not run ahead of the vehicle much faster than the positions move
        advance = 1.5 * step + 2.0 * sigma_m
        hyps.gate(float(x[k]), float(y[k]), sigma_m, chord_heading, max_advance_m=advance)
    return hyps


def _chord_heading(x: NDArray[np.float64], y: NDArray[np.float64], k: int, base_m: float,
                   lookback: int = 10) -> float | None:
    """Direction from the latest earlier position ≥ base_m from position k (None if none)."""
    for j in range(k - 1, max(k - 1 - lookback, -1), -1):
        dx, dy = float(x[k] - x[j]), float(y[k] - y[j])
        if math.hypot(dx, dy) >= base_m:
            return math.atan2(dy, dx)
    return None
