"""Route alternatives for the online matcher (diss. §6.3, "online" paragraph).

An alternative is one possible driven route, stored as a persistent linked list of edges (a
branch at a junction shares its parent's history in O(1), so hundreds of branchings cost no
copying and an excluded alternative frees only its own tail), the vehicle's current arclength
along it, and the window of match residuals that the route decision compares (§8.4.3).

This is the one home of candidate-route growth (§6.3): :func:`extend_alternatives` branches every
alternative at each junction ahead (turn restrictions from :meth:`RoadNetwork.successors`); the
start positions in the capture circle are :func:`matcher.online.start.start_alternatives`.
"""

from __future__ import annotations

import math
import weakref
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from matcher.online._kernels import (
    alt_add_residual,
    alt_branch,
    alt_locate,
    edge_point,
    edge_points,
    edge_sides,
    gnss_match,
    located_edges,
    project_links,
    turns_like,
)

# built by pip install (pyproject.toml)
from matcher.online._kernels import extend as _extend
from matcher.online._kernels import route_position as _route_position

__all__ = ["Alternative", "EdgeGeometryCache", "RouteLink", "edge_lengths",
           "extend_alternatives", "located_edges", "match_gnss_only", "project_on_links",
           "route_edges", "shortest_connection", "successors"]


@dataclass(frozen=True, slots=True)
class RouteLink:
    """One edge of a route and the route arclength at its start."""

    edge: int
    start_s: float
    length: float
    parent: RouteLink | None

    @property
    def end_s(self) -> float:
        return self.start_s + self.length


def route_edges(link: RouteLink | None, origin_s: float = float("-inf")) -> list[int]:
    """Edge ids from the first to ``link``, in driving order; leading edges that end before
    ``origin_s`` + 1 m (the vehicle was placed at their very end) are left out."""
    out = []
    last = None
    while link is not None:
        if link.end_s > origin_s + 1.0:
            out.append(link.edge)
        last = link
        link = link.parent
    if not out and last is not None:
        out.append(last.edge)
    return out[::-1]


class Alternative:
    """One hypothesis: route (tail link), current arclength, residual window."""

    __slots__ = ("_sum_r2", "along_sigma", "evidence_m", "fit_offset", "fit_start", "fitted_s",
                 "fix_state", "last_fit", "link", "origin_s", "profile", "profile_rank",
                 "residuals", "route_cache", "s", "sigma0")

    def __init__(self, link: RouteLink, s: float) -> None:
        self.link = link
        self.s = s
        self.origin_s = s  # where on the route the vehicle was first placed
        # route arclength at the last fix that lay on the route (the engine's fit gate):
        # past it the route may be one the fixes had already left
        self.fitted_s = s
        self.residuals: deque[tuple[float, float]] = deque()  # (measured arclength, r²)
        #: RMS of the residual window (∞ without any): read a dozen times per epoch and
        #: alternative, so kept up to date where the window changes instead of computed
        self.sigma0 = math.inf
        self.sum_r2 = 0.0
        self.evidence_m = 0.0  # measured distance since this alternative branched off
        self.profile = None  # the engine's latest profile-fit result for this alternative
        self.route_cache = None  # the engine's cached route profile
        self.fit_start = None  # the engine's last profile-fit parameters (warm start)
        self.last_fit = None  # the engine's last profile fit (method, at arclength, result)
        # the last profile σ0 of this route or, for a new branch, of the route it branched
        # from: which alternatives the engine fits first (∞: never fitted)
        self.profile_rank = math.inf
        #: along-track σ of ``s`` when only dead reckoning and profiles place the car (∞: the
        #: start's capture circle is all that is known)
        self.along_sigma = math.inf
        #: dead reckoning first with fixes as observations: (x offset, y offset, covariance
        #: of offset and along-track shift as a 3×3 list) between the fixes and this route
        #: (the translation of §6.2), None before the first fix
        self.fix_state = None
        #: uncorrected fixes in the GNSS-led mode: (x offset, y offset, t_ns of the last fix)
        #: of the fixes against this route (§6.2 translation, recursive form), None while the
        #: fixes are corrected or none has come
        self.fit_offset = None

    def branch(self, edge: int, length: float) -> Alternative:
        """A child onto ``edge`` (``length`` m) after the current link: the history shared
        (one new link), the residual window copied, the profile, route cache and last fit
        reset for the new route, every other slot the parent's (a branch is made at every
        edge end ahead of every alternative: compiled, ``_kernels.alt_branch``)."""
        return alt_branch(self, edge, length)

    @property
    def sum_r2(self) -> float:
        """Σ r² over the residual window."""
        return self._sum_r2

    @sum_r2.setter
    def sum_r2(self, value: float) -> None:
        self._sum_r2 = value
        n = len(self.residuals)
        # (math.sqrt: the same correctly rounded root as numpy's, without its per-call cost)
        self.sigma0 = math.sqrt(max(value, 0.0) / n) if n else math.inf

    def add_residual(self, s_measured: float, r2: float, window_m: float) -> None:
        """(s_measured, r²) into the window, those measured more than ``window_m`` before
        it out, Σ r² and σ0 kept (compiled: ``_kernels.alt_add_residual``, the form every
        GNSS-only match uses)."""
        alt_add_residual(self, s_measured, r2, window_m)

    def recent_rms(self, s_from: float) -> float:
        """RMS of the residuals measured at or after ``s_from`` (∞ without any)."""
        total, n = 0.0, 0
        for s_measured, r2 in reversed(self.residuals):
            if s_measured < s_from:
                break
            total += r2
            n += 1
        return math.sqrt(total / n) if n else math.inf

    def tail_edges(self, s_from: float) -> list[RouteLink]:
        """Links of the route that reach beyond ``s_from``, in driving order."""
        out = []
        link: RouteLink | None = self.link
        while link is not None:
            out.append(link)
            if link.start_s <= s_from:
                break
            link = link.parent
        return out[::-1]

    def link_at(self, s: float) -> RouteLink:
        """The link of the route that holds arclength s (the first one for s before it)."""
        link = self.link
        while link.parent is not None and link.start_s > s:
            link = link.parent
        return link

    def locate(self, s: float) -> tuple[int, float]:
        """(edge, offset on the edge) of route arclength s (clipped to the known route);
        compiled (``_kernels.alt_locate``: a few calls per alternative and epoch)."""
        return alt_locate(self, s)


def extend_alternatives(net, alts: list[Alternative], reach: float, u_turns: bool = False,
                        cap: int | None = None) -> list[Alternative]:
    """Branch every alternative whose route ends before ``reach`` metres ahead of it (§6.3,
    online form: once the current element is known, every branch ahead is an alternative).

    A dead end or the map border leaves the alternative as it is; ``u_turns`` also branches
    into the reverse edge at every edge end. With ``cap``, branching stops once more than
    4·cap alternatives exist (dense networks), the rest kept unextended. A branch at a real
    junction counts its evidence from the junction, still ahead (negative distance).
    Compiled (``_kernels.extend``, the alternatives taken from the end of the list, as a
    stack; its Python form is tests/oracles/alternatives.py), branching by
    :meth:`Alternative.branch`."""
    return _extend(alts if type(alts) is list else list(alts), reach, edge_lengths(net),
                   successors(net, u_turns), net, u_turns, cap)


_LENGTHS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
#: (weak reference to the network in use, its lengths, its successors without and with
#: U-turns): looked up first
_last_net: list = [lambda: None, None, None, None]


def _use_net(net) -> list:
    """The network's entry of :data:`_last_net` (made once per network: the lengths as a
    list of Python floats, indexing the numpy array and converting costs more than the rest
    of a branch; successors by edge id, without the network's own key building per call)."""
    if _last_net[0]() is not net:
        per_net = _LENGTHS.get(net)
        if per_net is None:
            per_net = _LENGTHS[net] = (net.edge_length.tolist(), {}, {})
        _last_net[:] = [weakref.ref(net), *per_net]
    return _last_net


def edge_lengths(net) -> list[float]:
    """``net.edge_length`` as a list of Python floats (:func:`_use_net`)."""
    return _use_net(net)[1]


def successors(net, u_turns: bool) -> dict:
    """edge id → ``net.successors(edge, u_turn=u_turns)``, filled as edges are reached."""
    return _use_net(net)[3 if u_turns else 2]


def route_polyline(net, links: list[RouteLink]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(points (k, 2), route arclength of each point) of consecutive links (each link's
    first point left out after the first link: it is the one before's last). Gathered from
    the network's point arrays in one indexing for all links (the slices of
    :meth:`RoadNetwork.edge_geometry` and ``edge_point_offsets`` a link at a time cost
    most of a route profile's making, for the dozens of routes a start without GNSS grows
    an epoch): the same points, and the same sums link start + point offset."""
    k = len(links)
    edges = np.fromiter((link.edge for link in links), dtype=np.intp, count=k)
    starts = np.fromiter((link.start_s for link in links), dtype=np.float64, count=k)
    first, end = net.geometry_start[edges], net.geometry_start[edges + 1]
    first[1:] += 1
    counts = end - first
    before = np.cumsum(counts) - counts  # where each link's points begin in the output
    idx = np.arange(int(before[-1] + counts[-1])) + np.repeat(first - before, counts)
    return net.geometry_xy[idx], np.repeat(starts, counts) + net._point_s[idx]


def shortest_connection(net, from_edge: int, to_edge: int, max_m: float) -> list[int]:
    """Edges strictly between ``from_edge`` and ``to_edge`` on the shortest legal path
    without a U-turn on the road (:meth:`RoadNetwork.paths_from`, bounded by ``max_m``);
    [] when none is found in range."""
    return net.paths_from(from_edge, (to_edge,), max_m, math.inf).get(int(to_edge), [])


class EdgeGeometryCache:
    """Edge polylines as plain Python lists, for the per-fix projections.

    The online engine projects one point onto a handful of short segments per alternative and
    epoch; at that size numpy's per-call overhead dominates, so the few segments are walked in
    Python over cached lists (bounded: cleared when it holds too many edges).
    """

    def __init__(self, net, max_edges: int = 50_000) -> None:
        self.net = net
        self.max_edges = max_edges
        self._cache: dict[int, tuple[list[float], list[float], list[float]]] = {}
        self._segments: dict[int, list[tuple[float, float, float, float, float, float,
                                             float, float]]] = {}
        self._headings: dict[int, tuple[list[float], list[float]]] = {}
        # (the arrays edge_geometry and edge_point_offsets slice, for the compiled get)
        self._arrays = (net.geometry_xy, net.geometry_start, net._point_s)

    def get(self, e: int) -> tuple[list[float], list[float], list[float]]:
        """Edge e's (xs, ys, point offsets) as lists (compiled, ``_kernels.edge_points``,
        from the arrays :meth:`RoadNetwork.edge_geometry` and ``edge_point_offsets`` slice;
        the numpy form below where it declines)."""
        hit = self._cache.get(e)
        if hit is None:
            if len(self._cache) >= self.max_edges:
                self._cache.clear()
            hit = edge_points(*self._arrays, e)
            if hit is None:
                xs, ys = self.net.edge_geometry(e).T.tolist()
                hit = (xs, ys, self.net.edge_point_offsets(e).tolist())
            self._cache[e] = hit
        return hit

    def segments(self, e: int) -> list[tuple[float, float, float, float, float, float, float,
                                             float]]:
        """Edge e's sides of positive length as (offset at start, length, length², x, y, dx,
        dy, heading): what a projection needs, computed once per edge."""
        hit = self._segments.get(e)
        if hit is None:
            if len(self._segments) >= self.max_edges:
                self._segments.clear()
            hit = self._segments[e] = edge_sides(*self.get(e))  # compiled
        return hit

    def heading(self, e: int, offset: float) -> float:
        """``position(e, offset)[2]`` to the bit, from the edge's side headings computed once
        and a bisection: the turn test asks only the direction, at several offsets per
        alternative and epoch, for the hundreds of start positions of a start without GNSS."""
        hit = self._headings.get(e)
        if hit is None:
            if len(self._headings) >= self.max_edges:
                self._headings.clear()
            xs, ys, oo = self.get(e)
            hit = (oo, [math.atan2(ys[k + 1] - ys[k], xs[k + 1] - xs[k])
                        for k in range(len(oo) - 1)])
            self._headings[e] = hit
        oo, headings = hit
        # the side position() walks to: the first k with oo[k + 1] >= offset, at most the last
        return headings[bisect_left(oo, min(max(offset, 0.0), oo[-1]), 1, len(oo) - 1) - 1]

    def turns_like(self, alt: Alternative, base: float, turned: float,
                   dr_heading: float | None, slacks: tuple[float, ...], limit: float,
                   max_mismatch: float) -> bool:
        """Whether the alternative's route turned by ``turned`` (rad, within ``limit``) over
        the last ``base`` metres at its position or a slack off it, pointing within
        ``max_mismatch`` of ``dr_heading`` when that is given: the turn test's loop
        (:meth:`Hypotheses._turns_like_near`) compiled (``_kernels.turns_like``, from the
        edges' side headings :meth:`heading` caches, filled here where one is missing; its
        Python form is tests/oracles/turns.py)."""
        slacks = slacks if type(slacks) is tuple else tuple(slacks)
        while True:
            got = turns_like(self._headings, alt, base, turned, dr_heading, slacks, limit,
                             max_mismatch)
            if type(got) is not int:
                return got
            self.heading(got, 0.0)  # (caches the edge's headings)

    def route_position(self, alt: Alternative, s: float
                       ) -> tuple[int, float, float, float, float]:
        """(edge, offset, x, y, heading) at arclength s of the alternative's route:
        ``alt.locate(s)`` and :meth:`position` there, to the bit, in one compiled call
        (``_kernels.route_position``; the output and the light epoch of every fix)."""
        got = _route_position(self._cache, alt, s)
        if type(got) is int:  # the edge's points not cached yet
            self.get(got)
            got = _route_position(self._cache, alt, s)
        return got

    def position(self, e: int, offset: float) -> tuple[float, float, float]:
        """(x, y, heading) at ``offset`` along edge e (clipped); compiled
        (``_kernels.edge_point``)."""
        hit = self._cache.get(e)
        return edge_point(hit if hit is not None else self.get(e), offset)


def project_on_links(cache: EdgeGeometryCache, links: list[RouteLink], px: float, py: float,
                     s_lo: float, s_hi: float) -> tuple[float, float, float]:
    """Nearest point to (px, py) of the route between arclengths s_lo..s_hi:
    (route arclength, distance, route heading there). Compiled (``_kernels.project_links``,
    the loop of :func:`project_on_links_py` to the bit); that loop runs where the kernel
    declines (an edge's segments not cached yet, nothing in range)."""
    hit = project_links(cache._segments, links, px, py, s_lo, s_hi)
    return hit if hit is not None else project_on_links_py(cache, links, px, py, s_lo, s_hi)


def match_gnss_only(cache: EdgeGeometryCache, alts: list[Alternative], fix: tuple,
                    evidence: bool, hard2: float = math.inf, lost: float = math.inf) -> bool:
    """GNSS only: the fix against each alternative's route as one more residual of its window
    (§8.4.3, the coordinate method), in place. ``fix`` = (gx, gy, d, displacement or None, its
    length, measured arclength, window_m, transition weight, displacement weight, fit gate):
    the fix (gx, gy) ``d`` metres of fix increments after the last one. The increments do not
    predict the arclength as odometry does (chords, noise, slow crawling), so the fix is
    searched generously ahead (max(15, 0.6 d + 8) m), but never back: a car does not reverse,
    and letting s creep back makes it stall at a turn. r² is the distance², plus the route's
    advance against the fix-to-fix distance (the transition of FMM, Yang & Gidófalvi 2018:
    a route that must detour, or stands while the fixes move, is not the one driven), plus the
    displacement against the road direction (separates roads that are close but run
    differently; increments are good even when positions are not, 8.2.3). ``evidence``: the
    driven distance counts as evidence too. With ``hard2``/``lost`` (one alternative, the
    light epoch): nothing changes, and the result is False, where the residual exceeds hard2
    or the window's σ0 after it ``lost``.

    Compiled (``_kernels.gnss_match``; its Python form is tests/oracles/gnss_match.py); an
    edge whose geometry is not cached yet is cached here and the kernel resumes there."""
    start = 0
    while True:
        done = gnss_match(cache._segments, cache._cache, alts, start, fix, evidence, hard2,
                          lost)
        if type(done) is int:
            return done >= 0
        start, edge = done
        cache.segments(edge)
        cache.get(edge)


def project_on_links_py(cache: EdgeGeometryCache, links: list[RouteLink], px: float,
                        py: float, s_lo: float, s_hi: float) -> tuple[float, float, float]:
    """:func:`project_on_links` in Python: the reference of the compiled loop, and what
    runs when it declines."""
    best_d2, best_s, best_h = math.inf, 0.0, 0.0
    known = cache._segments
    for link in links:
        base = link.start_s
        if base + link.length < s_lo or base > s_hi:
            continue
        segments = known.get(link.edge)
        if segments is None:
            segments = cache.segments(link.edge)
        for o0, seg, seg2, ax, ay, dx, dy, heading in segments:
            s0 = base + o0
            if s0 + seg < s_lo or s0 > s_hi:
                continue
            t = ((px - ax) * dx + (py - ay) * dy) / seg2
            lo = (s_lo - s0) / seg
            hi = (s_hi - s0) / seg
            if t < lo:
                t = lo
            if t < 0.0:
                t = 0.0
            if t > hi:
                t = hi
            if t > 1.0:
                t = 1.0
            qx, qy = ax + t * dx - px, ay + t * dy - py
            d2 = qx * qx + qy * qy
            if d2 < best_d2:
                best_d2, best_s, best_h = d2, s0 + t * seg, heading
    if best_d2 == math.inf:  # nothing in range: the nearest end of the known route
        link = links[-1] if links[-1].start_s <= s_lo else links[0]
        s = min(max(s_lo, link.start_s), link.end_s)
        x, y, h = cache.position(link.edge, s - link.start_s)
        return s, math.hypot(x - px, y - py), h
    return best_s, math.sqrt(best_d2), best_h
