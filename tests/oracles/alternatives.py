"""Route-alternative growth and location in plain Python, as ``matcher/online/alternatives.py``
had them before ``matcher/online/_kernels.c`` (section 7) took them over: the oracle
``tests/online/test_alternatives_oracle.py`` checks the C against, bit for bit."""

from __future__ import annotations

import math

from matcher.online.alternatives import (
    Alternative,
    EdgeGeometryCache,
    RouteLink,
    edge_lengths,
    successors,
)


def extend_alternatives(net, alts: list[Alternative], reach: float, u_turns: bool = False,
                        cap: int | None = None) -> list[Alternative]:
    """Branch every alternative whose route ends before ``reach`` metres ahead of it (§6.3,
    online form: once the current element is known, every branch ahead is an alternative).

    A dead end or the map border leaves the alternative as it is; ``u_turns`` also branches
    into the reverse edge at every edge end. With ``cap``, branching stops once more than
    4·cap alternatives exist (dense networks), the rest kept unextended.
    """
    out = []
    todo = list(alts)
    lengths, succ_of = edge_lengths(net), successors(net, u_turns)
    while todo:
        alt = todo.pop()
        link = alt.link
        if link.start_s + link.length >= alt.s + reach:
            out.append(alt)
            continue
        succ = succ_of.get(link.edge)
        if succ is None:
            succ = succ_of[link.edge] = net.successors(link.edge, u_turn=u_turns)
        if not succ:  # dead end or map border: the alternative stays as it is
            out.append(alt)
            continue
        for e in succ:
            child = branch(alt, int(e), lengths[e])
            if len(succ) > 1:
                # a real junction: evidence about this branch starts when the vehicle
                # passes the junction, which is still ahead (negative distance)
                child.evidence_m = min(alt.evidence_m, alt.s - alt.link.end_s)
            todo.append(child)
        if cap is not None and len(todo) + len(out) > 4 * cap:
            out.extend(todo)  # bound the branching in dense networks
            break
    return out


def route_position(cache: EdgeGeometryCache, alt: Alternative, s: float
                   ) -> tuple[int, float, float, float, float]:
    """(edge, offset, x, y, heading) at arclength s of the alternative's route."""
    edge, offset = locate(alt, s)
    return (edge, offset, *position(cache, edge, offset))


def locate(alt: Alternative, s: float) -> tuple[int, float]:
    """Alternative.locate: (edge, offset on the edge) of route arclength s (clipped)."""
    link = alt.link
    while link.parent is not None and link.start_s > s:
        link = link.parent
    return link.edge, min(max(s - link.start_s, 0.0), link.length)


def position(cache: EdgeGeometryCache, e: int, offset: float) -> tuple[float, float, float]:
    """EdgeGeometryCache.position: (x, y, heading) at ``offset`` along edge e (clipped)."""
    xs, ys, oo = cache.get(e)
    offset = min(max(offset, 0.0), oo[-1])
    k = 0
    while k < len(oo) - 2 and oo[k + 1] < offset:
        k += 1
    length = oo[k + 1] - oo[k]
    t = (offset - oo[k]) / length if length > 0 else 0.0
    dx, dy = xs[k + 1] - xs[k], ys[k + 1] - ys[k]
    return xs[k] + t * dx, ys[k] + t * dy, math.atan2(dy, dx)


def edge_sides(xs: list[float], ys: list[float], oo: list[float]) -> list[tuple]:
    """EdgeGeometryCache.segments of an edge's (xs, ys, offsets)."""
    hit = []
    for k in range(len(oo) - 1):
        seg = oo[k + 1] - oo[k]
        if seg > 0:
            dx, dy = xs[k + 1] - xs[k], ys[k + 1] - ys[k]
            hit.append((oo[k], seg, seg * seg, xs[k], ys[k], dx, dy, math.atan2(dy, dx)))
    return hit


def branch(parent: Alternative, edge: int, length: float) -> Alternative:
    """Alternative.branch."""
    # every slot set once, without __init__'s defaults that would be overwritten (a
    # branch is made at every edge end ahead of every alternative)
    link = parent.link
    child = object.__new__(Alternative)
    child.link = RouteLink(edge, link.start_s + link.length, length, link)
    child.s = parent.s
    child.residuals = parent.residuals.copy()
    child._sum_r2 = parent._sum_r2
    child.sigma0 = parent.sigma0
    child.evidence_m = parent.evidence_m
    child.origin_s = parent.origin_s
    child.fitted_s = parent.fitted_s
    child.profile = None
    child.route_cache = None
    child.fit_start = parent.fit_start
    child.last_fit = None  # a new route: its own fit
    child.profile_rank = parent.profile_rank
    child.along_sigma = parent.along_sigma
    child.fix_state = parent.fix_state  # immutable tuple: shared until the next fix
    child.fit_offset = parent.fit_offset
    return child


def route_polyline(net, links: list[RouteLink]):
    """(points (k, 2), route arclength of each point) of consecutive links, a link's slices
    of the network's arrays at a time: ``alternatives.route_polyline`` before it gathered
    them in one indexing."""
    import numpy as np

    pts = []
    ss = []
    for i, link in enumerate(links):
        g = net.edge_geometry(link.edge)
        o = net.edge_point_offsets(link.edge)
        if i:
            g, o = g[1:], o[1:]
        pts.append(g)
        ss.append(link.start_s + o)
    return np.concatenate(pts), np.concatenate(ss)
