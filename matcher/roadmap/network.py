"""The road network as the matcher sees it: directed edges with geometry and turn topology.

This plays the role of the GDF road elements of the dissertation (ch. 3, L430–528): every edge
runs from a junction to the next junction (or a dead end) and keeps the intermediate shape
points as its polyline, so the heading step function of a route (diss. §3.4) comes
from all digitised points while the topology only branches at junctions. Both directions of a
two-way road are separate directed edges (``reverse_edge`` links them); a one-way road and each
carriageway of a dual carriageway has one edge per direction of travel.

Conventions used throughout ``matcher.roadmap``:

* coordinates are metres in the map's :class:`~matcher.roadmap.projection.LocalProjection`
  plane, x east, y north;
* headings/directions are radians in the mathematical sense, counter-clockwise from the x
  (east) axis, so a left turn has positive curvature (the sign of a positive yaw rate);
  convert a compass course with :func:`heading_from_compass`;
* an "offset" is arclength in metres along an edge from its start node.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from matcher.roadmap.projection import LocalProjection


def heading_from_compass(course_deg: ArrayLike) -> NDArray[np.float64] | float:
    """Compass course (degrees clockwise from north, e.g. NMEA RMC) → math heading (radians)."""
    out = np.radians(90.0 - np.asarray(course_deg, dtype=float))
    out = (out + np.pi) % (2 * np.pi) - np.pi
    return float(out) if np.ndim(out) == 0 else out


@dataclass(frozen=True)
class TurnRestrictions:
    """Edge-level turn restrictions (from OSM ``type=restriction`` relations, GDF relations §3.1).

    ``banned`` holds (from_edge, to_edge) pairs one may not drive; ``only`` maps a from_edge to
    the only to_edges allowed after it (``only_*`` restrictions).
    """

    banned: frozenset[tuple[int, int]] = frozenset()
    only: dict[int, frozenset[int]] | None = None

    def allows(self, from_edge: int, to_edge: int) -> bool:
        if (from_edge, to_edge) in self.banned:
            return False
        only = self.only.get(from_edge) if self.only else None
        return only is None or to_edge in only


class RoadNetwork:
    """Directed road edges in a local metric plane, with topology, geometry and a spatial index.

    Built by the loaders (:func:`matcher.roadmap.load_map`); all per-edge attributes are numpy
    arrays indexed by edge id ``0 … num_edges-1``. Geometry is stored once as a CSR polyline
    store: edge ``e`` is ``geometry_xy[geometry_start[e]:geometry_start[e+1]]``.
    """

    def __init__(
        self,
        name: str,
        projection: LocalProjection,
        node_xy: NDArray[np.float64],
        node_id: NDArray[np.int64],
        edge_from: NDArray[np.int64],
        edge_to: NDArray[np.int64],
        edge_way_id: NDArray[np.int64],
        geometry_xy: NDArray[np.float64],
        geometry_start: NDArray[np.int64],
        edge_reverse: NDArray[np.int64],
        restrictions: TurnRestrictions | None = None,
        source: str = "",
    ) -> None:
        self.name = name
        self.source = source
        self.projection = projection
        self.node_xy = np.ascontiguousarray(node_xy, dtype=np.float64)
        self.node_id = np.asarray(node_id, dtype=np.int64)
        self.edge_from = np.asarray(edge_from, dtype=np.int64)
        self.edge_to = np.asarray(edge_to, dtype=np.int64)
        self.edge_way_id = np.asarray(edge_way_id, dtype=np.int64)
        self.geometry_xy = np.ascontiguousarray(geometry_xy, dtype=np.float64)
        self.geometry_start = np.asarray(geometry_start, dtype=np.int64)
        self.edge_reverse = np.asarray(edge_reverse, dtype=np.int64)
        self.restrictions = restrictions or TurnRestrictions()
        #: loader statistics (e.g. :class:`matcher.roadmap.osm.OsmStats`), None if not recorded
        self.stats: object | None = None
        #: selected tags per way id (``osm.WAY_TAG_KEYS``; empty for Kubicka): look up an edge's
        #: road with ``net.way_tags.get(int(net.edge_way_id[e]), {})``
        self.way_tags: dict[int, dict[str, str]] = {}
        n = self.edge_from.size
        if not (self.edge_to.size == self.edge_way_id.size == self.edge_reverse.size == n
                and self.geometry_start.size == n + 1):
            raise ValueError("edge arrays differ in length")
        sides = np.diff(self.geometry_xy, axis=0)
        side_len = np.hypot(sides[:, 0], sides[:, 1])
        # cumulative arclength of every geometry point within its own edge
        cum = np.concatenate([[0.0], np.cumsum(side_len)])
        self._cum_s = cum  # monotone over the whole store (includes the gaps between edges)
        self._point_s = cum - np.repeat(cum[self.geometry_start[:-1]], np.diff(self.geometry_start))
        self.edge_length = cum[self.geometry_start[1:] - 1] - cum[self.geometry_start[:-1]]
        order = np.argsort(self.edge_from, kind="stable")
        self._out_edges = order
        self._out_start = np.searchsorted(self.edge_from[order], np.arange(self.num_nodes + 1))
        self._successor_cache: dict[tuple[int, bool], list[int]] = {}

    # ---- sizes and summary -------------------------------------------------------------
    @property
    def num_nodes(self) -> int:
        return int(self.node_xy.shape[0])

    @property
    def num_edges(self) -> int:
        return int(self.edge_from.size)

    @property
    def total_length_m(self) -> float:
        """Length of the road network counting each two-way road once."""
        two_way = self.edge_reverse >= 0
        once = ~two_way | (np.arange(self.num_edges) < self.edge_reverse)
        return float(self.edge_length[once].sum())

    @cached_property
    def bbox_lonlat(self) -> tuple[float, float, float, float]:
        """(min_lon, min_lat, max_lon, max_lat) of all geometry points."""
        lon, lat = self.projection.to_lonlat(self.geometry_xy[:, 0], self.geometry_xy[:, 1])
        return float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max())

    # ---- geometry ----------------------------------------------------------------------
    def edge_geometry(self, e: int) -> NDArray[np.float64]:
        """(k, 2) polyline of edge e from its start node to its end node (a view: do not modify)."""
        return self.geometry_xy[self.geometry_start[e]:self.geometry_start[e + 1]]

    def edge_point_offsets(self, e: int) -> NDArray[np.float64]:
        """Arclength of each point of :meth:`edge_geometry` from the edge start."""
        return self._point_s[self.geometry_start[e]:self.geometry_start[e + 1]]

    def position(self, e: int, offset: ArrayLike
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(x, y, heading) at ``offset`` metres along edge e (vectorised, clipped to the edge)."""
        pts = self.edge_geometry(e)
        s = self.edge_point_offsets(e)
        off = np.clip(np.atleast_1d(np.asarray(offset, dtype=float)), 0.0, s[-1])
        side = np.clip(np.searchsorted(s, off, side="right") - 1, 0, len(s) - 2)
        d = pts[side + 1] - pts[side]
        side_len = s[side + 1] - s[side]
        t = np.divide(off - s[side], side_len, out=np.zeros_like(off), where=side_len > 0)
        xy = pts[side] + t[:, None] * d
        return xy[:, 0], xy[:, 1], np.arctan2(d[:, 1], d[:, 0])

    def positions(self, edges: ArrayLike, offsets: ArrayLike
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(x, y, heading) at ``offsets[i]`` along ``edges[i]``: :meth:`position` for many edges
        at once (one search in the monotone arclength of the whole geometry store)."""
        e = np.asarray(edges, dtype=np.int64)
        first = self.geometry_start[e]
        last_side = self.geometry_start[e + 1] - 2
        off = np.clip(np.asarray(offsets, dtype=float), 0.0, self.edge_length[e])
        side = np.searchsorted(self._cum_s, self._cum_s[first] + off, side="right") - 1
        side = np.clip(side, first, last_side)
        d = self.geometry_xy[side + 1] - self.geometry_xy[side]
        side_len = self._cum_s[side + 1] - self._cum_s[side]
        t = np.divide(off - self._point_s[side], side_len, out=np.zeros_like(off),
                      where=side_len > 0)
        xy = self.geometry_xy[side] + t[:, None] * d
        return xy[:, 0], xy[:, 1], np.arctan2(d[:, 1], d[:, 0])

    # ---- topology ----------------------------------------------------------------------
    def out_edges(self, node: int) -> NDArray[np.int64]:
        """All edges leaving a node (no restrictions applied)."""
        return self._out_edges[self._out_start[node]:self._out_start[node + 1]]

    def in_edges(self, node: int) -> NDArray[np.int64]:
        """All edges arriving at a node."""
        return self._in_edges[self._in_start[node]:self._in_start[node + 1]]

    @cached_property
    def _in_order(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        order = np.argsort(self.edge_to, kind="stable")
        return order, np.searchsorted(self.edge_to[order], np.arange(self.num_nodes + 1))

    @property
    def _in_edges(self) -> NDArray[np.int64]:
        return self._in_order[0]

    @property
    def _in_start(self) -> NDArray[np.int64]:
        return self._in_order[1]

    def reverse_edge(self, e: int) -> int:
        """Edge of the opposite direction of the same road segment, or −1 (one-way road)."""
        return int(self.edge_reverse[e])

    def successors(self, e: int, u_turn: bool = False) -> list[int]:
        """Edges one may drive onto at the end of edge e, with turn restrictions applied.

        The U-turn onto ``reverse_edge(e)`` is excluded except at a dead end (no other way on),
        or when ``u_turn`` is true and no restriction (e.g. ``no_u_turn``) forbids it.
        """
        key = (int(e), bool(u_turn))
        cached = self._successor_cache.get(key)
        if cached is not None:
            return cached
        rev = int(self.edge_reverse[e])
        outs = [int(o) for o in self.out_edges(int(self.edge_to[e]))]
        onward = [o for o in outs if o != rev]
        allowed = [o for o in onward if self.restrictions.allows(key[0], o)]
        only = self.restrictions.only.get(key[0]) if self.restrictions.only else None
        wanted = u_turn or not onward or (only is not None and rev in only)  # only_u_turn
        if rev in outs and wanted and self.restrictions.allows(key[0], rev):
            allowed.append(rev)
        self._successor_cache[key] = allowed
        return allowed

    def turn_angle(self, from_edge: int, to_edge: int) -> float:
        """Signed heading change (radians, left positive, in (−π, π]) from the last side of
        ``from_edge`` to the first side of ``to_edge`` at their common node."""
        a = self.geometry_xy[self.geometry_start[from_edge + 1] - 2:
                             self.geometry_start[from_edge + 1]]
        b = self.geometry_xy[self.geometry_start[to_edge]:self.geometry_start[to_edge] + 2]
        ha = math.atan2(a[1, 1] - a[0, 1], a[1, 0] - a[0, 0])
        hb = math.atan2(b[1, 1] - b[0, 1], b[1, 0] - b[0, 0])
        return -math.remainder(ha - hb, math.tau)

    def predecessors(self, e: int) -> list[int]:
        """Edges from which one may drive onto e (restrictions and U-turn rule as successors)."""
        return [int(p) for p in self.in_edges(int(self.edge_from[e]))
                if int(e) in self.successors(int(p))]

    def paths_from(self, e: int, targets: Iterable[int], max_m: float,
                   u_turn_cost_m: float) -> dict[int, list[int]]:
        """The shortest legal paths from the end of edge e to the start of each target edge:
        target → the edges strictly between (absent when none is found within ``max_m`` of
        driven length; a target that follows e directly gets []). A U-turn onto the reverse
        edge is allowed anywhere, at ``u_turn_cost_m`` on top of the length (∞: only at a
        dead end, as :meth:`successors` allows it), so it is taken only where the way round
        is that much longer. Dijkstra over :meth:`successors`, written out because it runs
        rarely, on a few hundred edges, over this layer's own turn rules (which a generic
        graph library would not know)."""
        e = int(e)
        wanted = {int(t) for t in targets}
        found: dict[int, list[int]] = {}
        best: dict[int, float] = {e: 0.0}
        parent: dict[int, int] = {}
        heap = [(0.0, e)]
        while heap and len(found) < len(wanted):
            dist, cur = heapq.heappop(heap)
            if dist > best.get(cur, math.inf):
                continue
            if cur in wanted and cur != e and cur not in found:
                path, k = [], cur
                while k != e:
                    k = parent[k]
                    path.append(k)
                found[cur] = path[-2::-1]  # (without e itself)
            rev = int(self.edge_reverse[cur])
            onward = self.successors(cur, u_turn=True)
            # (at a dead end the U-turn is the way on: no extra cost)
            turn = u_turn_cost_m if len(onward) > 1 else 0.0
            for nxt in onward:
                nd = dist + (turn if nxt == rev else 0.0)
                if nxt not in wanted or nxt == e:
                    nd += float(self.edge_length[nxt])  # (a target counts from its start)
                if nd <= max_m and nd < best.get(nxt, math.inf):
                    best[nxt] = nd
                    parent[nxt] = cur
                    heapq.heappush(heap, (nd, nxt))
        return found

    def route_is_connected(self, edge_ids: Sequence[int]) -> bool:
        """True when every edge starts where the previous one ended."""
        ids = np.asarray(edge_ids, dtype=np.int64)
        return bool(np.all(self.edge_to[ids[:-1]] == self.edge_from[ids[1:]]))

    # ---- spatial index -----------------------------------------------------------------
    @cached_property
    def index(self):
        """Grid index over all edge segments (:class:`matcher.roadmap.spatial.EdgeIndex`)."""
        from matcher.roadmap.spatial import EdgeIndex

        return EdgeIndex.for_network(self)

    # ---- output ------------------------------------------------------------------------
    def summary(self) -> dict[str, object]:
        """Plain numbers for ``trasse map info`` and logs."""
        min_lon, min_lat, max_lon, max_lat = self.bbox_lonlat
        one_way = int(np.count_nonzero(self.edge_reverse < 0))
        return {
            "name": self.name,
            "source": self.source,
            "nodes": self.num_nodes,
            "edges": self.num_edges,
            "one_way_edges": one_way,
            "length_km": round(self.total_length_m / 1000.0, 3),
            "turn_restrictions": len(self.restrictions.banned)
            + sum(len(v) for v in (self.restrictions.only or {}).values()),
            "bbox": {"min_lon": round(min_lon, 7), "min_lat": round(min_lat, 7),
                     "max_lon": round(max_lon, 7), "max_lat": round(max_lat, 7)},
            "projection": {"proj": "tmerc", "lon0": self.projection.lon0,
                           "lat0": self.projection.lat0},
        }

    def __repr__(self) -> str:
        return (f"RoadNetwork({self.name!r}, nodes={self.num_nodes}, edges={self.num_edges}, "
                f"length={self.total_length_m / 1000:.1f} km)")


def csr_from_polylines(polylines: Iterable[NDArray[np.float64]]
                       ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Concatenate polylines into (points, start offsets) as :class:`RoadNetwork` stores them."""
    parts = list(polylines)
    counts = np.array([len(p) for p in parts], dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(counts)])
    pts = np.concatenate(parts) if parts else np.empty((0, 2))
    return pts, start


def pair_reverse_edges(edge_from: NDArray[np.int64], edge_to: NDArray[np.int64]
                       ) -> NDArray[np.int64]:
    """For each edge a→b the first edge b→a (−1 if none): the reverse direction of a road."""
    if edge_from.size == 0:
        return np.empty(0, dtype=np.int64)
    n_nodes = int(max(edge_from.max(), edge_to.max())) + 1
    key = edge_from * n_nodes + edge_to
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    pos = np.minimum(np.searchsorted(sorted_key, edge_to * n_nodes + edge_from), key.size - 1)
    found = (sorted_key[pos] == edge_to * n_nodes + edge_from) & (edge_from != edge_to)
    return np.where(found, order[pos], -1).astype(np.int64)

