"""Kubicka et al. (2015) map-matching benchmark networks and tracks (``../shared/data/kubicka``).

A folder ``N`` holds tab-separated text files, **longitude first**, ids = line numbers from 0:
``N.nodes`` (lon lat), ``N.arcs`` (from to; directed straight arcs), ``N.track`` (lon lat t) and
``N.route`` (ground-truth arc ids in driving order). Arcs are already directed and carry no shape
points (every shape point is a node), so each arc becomes one edge and ``edge_way_id`` is the arc
line number; the reverse edge is the arc with swapped ends, if the file has one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from matcher.roadmap.errors import MapError
from matcher.roadmap.network import RoadNetwork, pair_reverse_edges
from matcher.roadmap.projection import LocalProjection


def kubicka_files(folder: str | Path) -> dict[str, Path]:
    """The files of a Kubicka folder by kind (nodes, arcs, track, route) — nodes/arcs required."""
    folder = Path(folder)
    if folder.is_file():
        folder = folder.parent
    stem = folder.name
    files = {kind: folder / f"{stem}.{kind}" for kind in ("nodes", "arcs", "track", "route")}
    if not files["nodes"].is_file():
        found = sorted(folder.glob("*.nodes"))
        if len(found) != 1:
            raise MapError(f"{folder}: not a Kubicka folder (expected {stem}.nodes and "
                           f"{stem}.arcs)")
        stem = found[0].name[: -len(".nodes")]
        files = {kind: folder / f"{stem}.{kind}" for kind in ("nodes", "arcs", "track", "route")}
    if not files["arcs"].is_file():
        raise MapError(f"{folder}: Kubicka folder without {files['arcs'].name}")
    return files


def read_table(path: Path, columns: int, dtype=float) -> NDArray:
    """Whitespace-separated table with exactly ``columns`` numbers a line; errors name the line."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{path}: cannot read: {exc}") from exc
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != columns:
            raise MapError(f"{path}:{lineno}: expected {columns} columns, got {len(parts)}: "
                           f"{line.strip()[:60]!r}")
        try:
            rows.append([dtype(p) for p in parts])
        except ValueError as exc:
            raise MapError(f"{path}:{lineno}: not a number: {line.strip()[:60]!r}") from exc
    return np.array(rows, dtype=dtype).reshape(-1, columns)


def _network_tables(files: dict[str, Path]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """(node lon lat (n, 2), arcs from to (m, 2)) of a Kubicka folder, checked."""
    lonlat = read_table(files["nodes"], 2)
    arcs = read_table(files["arcs"], 2, dtype=int).astype(np.int64)
    if lonlat.shape[0] == 0 or arcs.shape[0] == 0:
        raise MapError(f"{files['nodes'].parent}: empty network")
    bad_ll = np.flatnonzero((np.abs(lonlat[:, 0]) > 180) | (np.abs(lonlat[:, 1]) > 90))
    if bad_ll.size:
        raise MapError(f"{files['nodes']}:{bad_ll[0] + 1}: not lon lat (longitude first): "
                       f"{lonlat[bad_ll[0]].tolist()}")
    bad = np.flatnonzero((arcs < 0).any(axis=1) | (arcs >= lonlat.shape[0]).any(axis=1))
    if bad.size:
        raise MapError(f"{files['arcs']}:{bad[0] + 1}: node id out of range 0..{lonlat.shape[0]-1}"
                       f": {arcs[bad[0]].tolist()}")
    return lonlat, arcs


def load_kubicka(folder: str | Path) -> RoadNetwork:
    """Load ``N.nodes``/``N.arcs`` of a Kubicka folder into a :class:`RoadNetwork`."""
    files = kubicka_files(folder)
    lonlat, arcs = _network_tables(files)
    projection = LocalProjection.for_bbox(*lonlat.min(axis=0), *lonlat.max(axis=0))
    x, y = projection.to_xy(lonlat[:, 0], lonlat[:, 1])
    node_xy = np.column_stack([x, y])
    edge_from, edge_to = arcs[:, 0].astype(np.int64), arcs[:, 1].astype(np.int64)
    geometry_xy = np.empty((2 * arcs.shape[0], 2))
    geometry_xy[0::2] = node_xy[edge_from]
    geometry_xy[1::2] = node_xy[edge_to]
    return RoadNetwork(
        name=files["nodes"].name[: -len(".nodes")], projection=projection, node_xy=node_xy,
        node_id=np.arange(lonlat.shape[0]), edge_from=edge_from, edge_to=edge_to,
        edge_way_id=np.arange(arcs.shape[0]), geometry_xy=geometry_xy,
        geometry_start=np.arange(0, 2 * arcs.shape[0] + 1, 2),
        edge_reverse=pair_reverse_edges(edge_from, edge_to), source=str(files["nodes"].parent),
    )


@dataclass(frozen=True)
class KubickaTrack:
    """One benchmark track: its GPS fixes (lon, lat, t seconds), its own network's nodes and
    directed arcs (ids = line numbers, as the :class:`RoadNetwork` of :func:`load_kubicka`
    numbers its edges) and the ground-truth route (arc ids in driving order; empty without a
    ``N.route``). The metric views (``x``, ``y``, ``node_x``, ``node_y``) are in a local plane
    centred on the first fix (``frame``), for matchers and metrics that work in metres."""

    name: str
    lon: NDArray[np.float64] = field(repr=False)
    lat: NDArray[np.float64] = field(repr=False)
    t: NDArray[np.float64] = field(repr=False)
    route: NDArray[np.int64] = field(repr=False)
    node_lonlat: NDArray[np.float64] = field(repr=False)  # (n, 2) lon lat
    arcs: NDArray[np.int64] = field(repr=False)  # (m, 2) from, to node ids
    frame: LocalProjection = field(repr=False)
    x: NDArray[np.float64] = field(repr=False)  # fixes and nodes in the frame, metres
    y: NDArray[np.float64] = field(repr=False)
    node_x: NDArray[np.float64] = field(repr=False)
    node_y: NDArray[np.float64] = field(repr=False)

    @property
    def points(self) -> int:
        return int(self.t.size)

    @cached_property
    def arc_length_m(self) -> NDArray[np.float64]:
        a, b = self.arcs[:, 0], self.arcs[:, 1]
        return np.hypot(self.node_x[b] - self.node_x[a], self.node_y[b] - self.node_y[a])

    @property
    def route_length_m(self) -> float:
        return float(self.arc_length_m[self.route].sum())

    @cached_property
    def arc_key(self) -> dict[tuple[int, int], int]:
        """(from, to) → first arc id with these end nodes (duplicate arcs collapse onto it)."""
        keys: dict[tuple[int, int], int] = {}
        for i, (a, b) in enumerate(self.arcs.tolist()):
            keys.setdefault((a, b), i)
        return keys

    def canonical(self, arc_ids: list[int] | NDArray[np.int64]) -> list[int]:
        """Arc ids with duplicates (same end nodes) replaced by the first such arc, so a match on
        a duplicate of a true arc counts as correct."""
        return [self.arc_key[(int(self.arcs[a, 0]), int(self.arcs[a, 1]))] for a in arc_ids]

    def arcs_from_nodes(self, nodes: list[int]) -> list[int]:
        """Arc ids along a node path (consecutive duplicates dropped; unknown hops skipped)."""
        out = []
        prev = None
        for n in nodes:
            if prev is not None and n != prev:
                arc = self.arc_key.get((prev, n))
                if arc is not None:
                    out.append(arc)
            prev = n
        return out


def load_kubicka_track(folder: str | Path) -> KubickaTrack:
    """Read ``N.track``, ``N.nodes``, ``N.arcs`` and ``N.route`` (the route may be absent:
    then it is empty); errors name the file and line."""
    files = kubicka_files(folder)
    if not files["track"].is_file():
        raise MapError(f"{files['track']}: no such track file")
    track = read_table(files["track"], 3)
    if track.shape[0] < 2:
        raise MapError(f"{files['track']}: fewer than two fixes")
    lonlat, arcs = _network_tables(files)
    route = (read_table(files["route"], 1, dtype=int)[:, 0].astype(np.int64)
             if files["route"].is_file() else np.empty(0, dtype=np.int64))
    bad = np.flatnonzero((route < 0) | (route >= arcs.shape[0]))
    if bad.size:
        raise MapError(f"{files['route']}:{bad[0] + 1}: arc id {route[bad[0]]} out of range "
                       f"0..{arcs.shape[0] - 1}")
    frame = LocalProjection(float(track[0, 0]), float(track[0, 1]))
    x, y = frame.to_xy(track[:, 0], track[:, 1])
    node_x, node_y = frame.to_xy(lonlat[:, 0], lonlat[:, 1])
    return KubickaTrack(files["nodes"].name[: -len(".nodes")], track[:, 0], track[:, 1],
                        track[:, 2], route, lonlat, arcs, frame, x, y, node_x, node_y)


def first_fix_near(net: RoadNetwork, x: NDArray[np.float64], y: NDArray[np.float64],
                   edge: int, radius_m: float = 30.0) -> int:
    """Index of the first track position within ``radius_m`` of an edge (−1 if none): where the
    hand-corrected ground truth starts (some tracks begin off the network, e.g. in a car park)."""
    hits = [k for k in range(len(x))
            if np.any(net.index.query(float(x[k]), float(y[k]), radius_m).edge == edge)]
    return hits[0] if hits else -1


def follows_truth(net: RoadNetwork, travelled: list[int], start_offset: float,
                  truth: NDArray[np.int64], lead_m: float = 100.0) -> bool:
    """True when a candidate's travelled edges are a contiguous piece of the ground-truth route
    after at most ``lead_m`` of edges before it joins the truth (it may start a little early)."""
    truth_list = [int(e) for e in truth]
    in_truth = set(truth_list)
    lead = -float(start_offset)
    for i, e in enumerate(travelled):
        if e in in_truth:
            j = truth_list.index(e)
            rest = list(travelled[i:])
            return truth_list[j:j + len(rest)] == rest
        lead += float(net.edge_length[e])
        if lead > lead_m:
            return False
    return False
