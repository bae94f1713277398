"""Which road segments lie within r of a point, and in which direction (diss. §6.3 search area).

A uniform grid over all edge segments, stored as one CSR array in row-major cell order, so the
cells of one grid row that a query circle touches are one contiguous slice: a query is a couple
of slices, one gather and about 25 small numpy operations (≈ 30 µs on an idle core: the cost is
per call, not per segment), with no Python loop over segments. Written by hand because shapely's
STRtree answers "which geometries are near" but not the nearest point's arclength and direction
along a directed edge, which the candidate search needs; with ``line_locate_point`` for the
offsets it costs about as much as this whole query (benchmarks/bench_roadmap.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from matcher.roadmap.network import RoadNetwork

#: Grid cell edge in metres; a query of radius ≤ cell touches at most 3×3 cells.
DEFAULT_CELL_M = 64.0
#: Bound on the number of grid cells (large sparse maps get coarser cells instead).
MAX_CELLS = 4_000_000


class EdgeHits(NamedTuple):
    """Result of :meth:`EdgeIndex.query`, one row per edge (nearest point of that edge).

    ``heading`` is the edge direction at that point in radians, counter-clockwise from east.
    """

    edge: NDArray[np.int64]
    distance: NDArray[np.float64]
    offset: NDArray[np.float64]
    heading: NDArray[np.float64]


class EdgeIndex:
    """Uniform-grid index over directed edge segments of a :class:`RoadNetwork`."""

    def __init__(self, seg_start: NDArray[np.float64], seg_end: NDArray[np.float64],
                 seg_edge: NDArray[np.int64], seg_offset: NDArray[np.float64],
                 cell_m: float = DEFAULT_CELL_M) -> None:
        seg_start = np.asarray(seg_start, dtype=float)
        seg_end = np.asarray(seg_end, dtype=float)
        d = seg_end - seg_start
        length = np.hypot(d[:, 0], d[:, 1])
        with np.errstate(divide="ignore"):
            inv_len2 = np.where(length > 0, 1.0 / (length * length), 0.0)
        # one gather per query: ax, ay, dx, dy, 1/len², offset at segment start, length, heading
        self._seg = np.column_stack([seg_start, d, inv_len2, seg_offset, length,
                                     np.arctan2(d[:, 1], d[:, 0])])
        self._seg_edge = np.asarray(seg_edge, dtype=np.int64)
        self.num_segments = int(length.size)

        lo = np.minimum(seg_start, seg_end)
        hi = np.maximum(seg_start, seg_end)
        self.origin = lo.min(axis=0) if length.size else np.zeros(2)
        span = (hi.max(axis=0) - self.origin) if length.size else np.ones(2)
        cell = float(cell_m)
        while (span[0] / cell + 1) * (span[1] / cell + 1) > MAX_CELLS:
            cell *= 2.0
        self.cell_m = cell
        self.nx = int(span[0] // cell) + 1
        self.ny = int(span[1] // cell) + 1

        c0 = ((lo - self.origin) // cell).astype(np.int64)
        c1 = ((hi - self.origin) // cell).astype(np.int64)
        width = c1[:, 0] - c0[:, 0] + 1
        count = width * (c1[:, 1] - c0[:, 1] + 1)
        seg_rep = np.repeat(np.arange(length.size), count)
        k = np.arange(seg_rep.size) - np.repeat(np.cumsum(count) - count, count)
        w = width[seg_rep]
        cells = (c0[seg_rep, 1] + k // w) * self.nx + c0[seg_rep, 0] + k % w
        order = np.argsort(cells, kind="stable")
        self._cell_segs = seg_rep[order]
        self._cell_start = np.concatenate(
            [[0], np.cumsum(np.bincount(cells, minlength=self.nx * self.ny))])

    @classmethod
    def for_network(cls, net: RoadNetwork, cell_m: float = DEFAULT_CELL_M) -> EdgeIndex:
        """Index every segment of every directed edge (both directions of two-way roads)."""
        gs = net.geometry_start
        n_pts = net.geometry_xy.shape[0]
        is_last = np.zeros(n_pts, dtype=bool)
        is_last[gs[1:] - 1] = True
        first = np.flatnonzero(~is_last)  # every point that starts a segment
        seg_edge = np.repeat(np.arange(net.num_edges), np.diff(gs) - 1)
        return cls(net.geometry_xy[first], net.geometry_xy[first + 1], seg_edge,
                   net._point_s[first], cell_m)

    def query(self, x: float, y: float, radius: float) -> EdgeHits:
        """Edges with a point within ``radius`` of (x, y): edge id, distance, offset, heading.

        One row per edge, for its nearest point; rows are in increasing edge id order.
        """
        cell = self.cell_m
        ox, oy = self.origin
        ix0 = max(int((x - radius - ox) // cell), 0)
        ix1 = min(int((x + radius - ox) // cell), self.nx - 1)
        iy0 = max(int((y - radius - oy) // cell), 0)
        iy1 = min(int((y + radius - oy) // cell), self.ny - 1)
        if ix0 > ix1 or iy0 > iy1:
            return _EMPTY
        cs = self._cell_start
        nx = self.nx
        if iy0 == iy1:
            segs = self._cell_segs[cs[iy0 * nx + ix0]:cs[iy0 * nx + ix1 + 1]]
        else:
            segs = np.concatenate([self._cell_segs[cs[r + ix0]:cs[r + ix1 + 1]]
                                   for r in range(iy0 * nx, iy1 * nx + 1, nx)])
        if segs.size == 0:
            return _EMPTY
        # every numpy call costs ~0.5 µs here (≈ 60 segments per query): keep them few
        s = self._seg[segs]
        dx = s[:, 2]
        dy = s[:, 3]
        rx = x - s[:, 0]
        ry = y - s[:, 1]
        t = (rx * dx + ry * dy) * s[:, 4]
        np.maximum(t, 0.0, out=t)
        np.minimum(t, 1.0, out=t)
        rx -= t * dx
        ry -= t * dy
        d2 = rx * rx + ry * ry
        near = (d2 <= radius * radius).nonzero()[0]
        if near.size == 0:
            return _EMPTY
        edge = self._seg_edge[segs[near]]
        d2 = d2[near]
        order = np.lexsort((d2, edge))  # per edge, nearest segment first
        edge = edge[order]
        first = np.empty(edge.size, dtype=bool)
        first[0] = True
        np.not_equal(edge[1:], edge[:-1], out=first[1:])
        best = order[first]
        pick = near[best]
        row = s[pick]
        return EdgeHits(edge[first], np.sqrt(d2[best]), row[:, 5] + t[pick] * row[:, 6],
                        row[:, 7])


_EMPTY = EdgeHits(np.empty(0, dtype=np.int64), np.empty(0), np.empty(0), np.empty(0))
