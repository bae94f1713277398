"""OpenStreetMap → RoadNetwork with osmium: XML, .osm.gz, .osm.bz2 and PBF.

One streaming pass (osmium keeps node locations and filters untagged objects in C++; Python
sees only tagged ways and relations): drivable ``highway=*`` ways, their one-way rules, and
``type=restriction`` relations; a second pass over the nodes only for negative node ids. Ways
are split at junctions (nodes used by two or more drivable ways, or twice by one way) and at
their ends, so topology exists only at junctions while every
intermediate node stays in the edge polyline (the GDF edge with shape points, diss. §3.4).

One-way rules (OSM wiki Key:oneway): ``oneway=yes|true|1`` forward only, ``-1|reverse`` backward
only, ``no|false|0`` both; without a tag ``highway=motorway|motorway_link`` and
``junction=roundabout|circular`` are one-way. ``reversible``/``alternating`` ways are kept in
both directions (physically drivable at times). A dual carriageway is two one-way ways in OSM and
so becomes two separate directed edge chains by itself.

Restrictions: ``restriction`` (or the car-specific ``restriction:motorcar``) with ``no_*`` or
``only_*`` values, from way – via node – to way; ``except`` listing motorcar/motor_vehicle skips
a relation; via-way restrictions are counted in ``stats`` but not applied (rare, and a ban on a
path of edges does not fit the edge-pair successor model).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import osmium

from matcher.roadmap.errors import MapError
from matcher.roadmap.network import RoadNetwork, TurnRestrictions, csr_from_polylines
from matcher.roadmap.projection import LocalProjection

#: highway values a car may use (GraphHopper/OSRM car profiles agree on these)
DRIVABLE_HIGHWAYS = frozenset({
    "motorway", "motorway_link", "trunk", "trunk_link", "primary", "primary_link",
    "secondary", "secondary_link", "tertiary", "tertiary_link", "unclassified", "residential",
    "living_street", "service", "road",
})
#: way tags kept in ``net.way_tags`` (what simulators and outputs ask about a road)
WAY_TAG_KEYS = ("highway", "name", "ref", "maxspeed", "lanes", "oneway", "junction", "tunnel",
                "bridge", "layer", "surface")
_IMPLIED_ONEWAY_HIGHWAYS = frozenset({"motorway", "motorway_link"})
_IMPLIED_ONEWAY_JUNCTIONS = frozenset({"roundabout", "circular"})
_NO_ACCESS = frozenset({"no", "private"})
_CAR_MODES = ("motorcar", "motor_vehicle", "vehicle")

FORWARD, BACKWARD, BOTH = 1, -1, 0


@dataclass
class OsmStats:
    """What the loader kept and skipped, for ``trasse map info`` and tests."""

    ways: int = 0
    restrictions_applied: int = 0
    restrictions_skipped: dict[str, int] = field(default_factory=dict)
    missing_nodes: int = 0
    load_s: float = 0.0

    def skip(self, reason: str) -> None:
        self.restrictions_skipped[reason] = self.restrictions_skipped.get(reason, 0) + 1


def is_drivable(tags) -> bool:
    """True for a way a car may drive on (highway class, no area, access not denied to cars)."""
    if tags.get("highway") not in DRIVABLE_HIGHWAYS or tags.get("area") == "yes":
        return False
    for mode in _CAR_MODES:
        value = tags.get(mode)
        if value is not None:
            return value not in _NO_ACCESS
    return tags.get("access") not in _NO_ACCESS


def oneway_direction(tags) -> int:
    """FORWARD, BACKWARD or BOTH from the oneway tag and the implied one-way road classes."""
    value = tags.get("oneway")
    if value in ("yes", "true", "1"):
        return FORWARD
    if value in ("-1", "reverse"):
        return BACKWARD
    if value in ("no", "false", "0", "reversible", "alternating"):
        return BOTH
    if (tags.get("highway") in _IMPLIED_ONEWAY_HIGHWAYS
            or tags.get("junction") in _IMPLIED_ONEWAY_JUNCTIONS):
        return FORWARD
    return BOTH


@dataclass
class _Restriction:
    from_way: int
    via_node: int
    to_way: int
    only: bool


def load_osm(path: str | Path, respect_oneway: bool = True) -> RoadNetwork:
    """Read an OSM file into a :class:`RoadNetwork` (``net.stats`` holds an :class:`OsmStats`).

    ``respect_oneway=False`` gives every road both directions, as Czommer did deliberately
    (wrong-way drivers, changed one-way streets, emergency use; diss. §3.4, L483).
    """
    path = Path(path)
    t0 = time.perf_counter()
    stats = OsmStats()
    way_ids: list[int] = []
    way_dirs: list[int] = []
    refs: list[list[int]] = []
    coords: list[list[tuple[float, float]]] = []
    restrictions: list[_Restriction] = []
    if not path.is_file():
        raise MapError(f"{path}: no such map file")
    try:
        way_tags: dict[int, dict[str, str]] = {}
        ways = _read_ways_and_restrictions(path, respect_oneway, restrictions, stats, way_tags)
        missing = {ref for _, _, nodes, locs in ways for ref, loc in zip(nodes, locs, strict=True)
                   if loc is None}
        if any(ref < 0 for ref in missing):
            found = _read_node_locations(path, missing)
            ways = [(wid, d, nodes, [loc or found.get(ref) for ref, loc in
                                     zip(nodes, locs, strict=True)])
                    for wid, d, nodes, locs in ways]
    except RuntimeError as exc:  # osmium reports parse errors (with XML line) as RuntimeError
        raise MapError(f"{path}: cannot read OSM data: {exc}") from exc
    for way_id, direction, nodes, locs in ways:
        _split_at_missing(way_id, direction, nodes, locs, stats, way_ids, way_dirs, refs, coords)
    if not refs:
        raise MapError(f"{path}: no drivable roads (highway=*) with node locations found")
    stats.ways = len(set(way_ids))
    net = _build_network(path, way_ids, way_dirs, refs, coords, restrictions, stats)
    stats.load_s = time.perf_counter() - t0
    net.stats = stats
    net.way_tags = way_tags
    return net


def _read_ways_and_restrictions(path: Path, respect_oneway: bool,
                                restrictions: list[_Restriction], stats: OsmStats,
                                way_tags: dict[int, dict[str, str]]) -> list:
    """Drivable ways as (id, direction, node refs, (lon, lat) or None per node) and turn
    restrictions, in one pass with osmium's node location cache; fills ``way_tags``."""
    ways = []
    processor = (osmium.FileProcessor(str(path)).with_locations()
                 .with_filter(osmium.filter.EntityFilter(osmium.osm.WAY | osmium.osm.RELATION))
                 .with_filter(osmium.filter.EmptyTagFilter()))
    for obj in processor:
        if obj.is_way():
            if is_drivable(obj.tags):
                direction = oneway_direction(obj.tags) if respect_oneway else BOTH
                refs, locs = [], []
                for n in obj.nodes:
                    refs.append(n.ref)
                    loc = n.location
                    locs.append((loc.lon, loc.lat) if loc.valid() else None)
                ways.append((obj.id, direction, refs, locs))
                way_tags[obj.id] = {k: v for k, v in ((k, obj.tags.get(k)) for k in WAY_TAG_KEYS)
                                    if v is not None}
        elif obj.tags.get("type") == "restriction":
            r = _parse_restriction(obj, stats)
            if r is not None:
                restrictions.append(r)
    return ways


def _read_node_locations(path: Path, wanted: set[int]) -> dict[int, tuple[float, float]]:
    """Locations of nodes osmium's cache left out: its default storage ignores negative ids,
    which editors and generators write. A plain pass over the nodes (such files are small)."""
    out = {}
    for node in osmium.FileProcessor(str(path), osmium.osm.NODE):
        if node.id in wanted and node.location.valid():
            out[node.id] = (node.location.lon, node.location.lat)
    return out


def _split_at_missing(way_id, direction, nodes, locs, stats, way_ids, way_dirs, refs,
                      coords) -> None:
    """Append the way's runs of located nodes (a node missing from the file, e.g. cut off by
    the extract, splits the way), with consecutive duplicate nodes removed."""
    run_refs: list[int] = []
    run_xy: list[tuple[float, float]] = []

    def flush() -> None:
        if len(run_refs) >= 2:
            way_ids.append(way_id)
            way_dirs.append(direction)
            refs.append(list(run_refs))
            coords.append(list(run_xy))
        run_refs.clear()
        run_xy.clear()

    for ref, loc in zip(nodes, locs, strict=True):
        if loc is None:
            stats.missing_nodes += 1
            flush()
            continue
        if run_refs and run_refs[-1] == ref:
            continue
        run_refs.append(ref)
        run_xy.append(loc)
    flush()


def _parse_restriction(rel, stats: OsmStats) -> _Restriction | None:
    tags = rel.tags
    value = tags.get("restriction:motorcar") or tags.get("restriction")
    if value is None:
        stats.skip("not for cars")
        return None
    if any(mode in (tags.get("except") or "").split(";") for mode in ("motorcar", *_CAR_MODES)):
        stats.skip("cars excepted")
        return None
    if not value.startswith(("no_", "only_")):
        stats.skip(f"unknown value {value}")
        return None
    from_ways, via_nodes, via_ways, to_ways = [], [], [], []
    for m in rel.members:
        if m.role == "from" and m.type == "w":
            from_ways.append(m.ref)
        elif m.role == "to" and m.type == "w":
            to_ways.append(m.ref)
        elif m.role == "via" and m.type == "n":
            via_nodes.append(m.ref)
        elif m.role == "via" and m.type == "w":
            via_ways.append(m.ref)
    if via_ways:
        stats.skip("via way")
        return None
    if len(from_ways) != 1 or len(to_ways) != 1 or len(via_nodes) != 1:
        stats.skip("malformed members")
        return None
    return _Restriction(from_ways[0], via_nodes[0], to_ways[0], value.startswith("only_"))


def _build_network(path, way_ids, way_dirs, refs, coords, restrictions, stats) -> RoadNetwork:
    """Split ways at junctions (vectorised over the flat node list) and make directed edges."""
    lengths = np.array([len(r) for r in refs], dtype=np.int64)
    flat_ref = np.fromiter((n for r in refs for n in r), dtype=np.int64, count=int(lengths.sum()))
    flat_lonlat = np.array([p for c in coords for p in c], dtype=np.float64)
    way_of = np.repeat(np.arange(len(refs)), lengths)
    way_start = np.concatenate([[0], np.cumsum(lengths)])

    _, inverse, use_count = np.unique(flat_ref, return_inverse=True, return_counts=True)
    is_junction = use_count[inverse] >= 2
    is_junction[way_start[:-1]] = True
    is_junction[way_start[1:] - 1] = True
    cut = np.flatnonzero(is_junction)
    same_way = way_of[cut[:-1]] == way_of[cut[1:]]
    seg_lo = cut[:-1][same_way]  # each junction-to-junction piece: flat positions lo..hi
    seg_hi = cut[1:][same_way]
    seg_way = way_of[seg_lo]

    lon, lat = flat_lonlat[:, 0], flat_lonlat[:, 1]
    projection = LocalProjection.for_bbox(lon.min(), lat.min(), lon.max(), lat.max())
    x, y = projection.to_xy(lon, lat)
    flat_xy = np.column_stack([x, y])

    # compact node index over junction nodes only
    junction_refs = np.unique(flat_ref[cut])
    node_xy = np.empty((junction_refs.size, 2))
    node_of_pos = np.searchsorted(junction_refs, flat_ref[cut])
    node_xy[node_of_pos] = flat_xy[cut]
    piece_from = np.searchsorted(junction_refs, flat_ref[seg_lo])
    piece_to = np.searchsorted(junction_refs, flat_ref[seg_hi])

    dirs = np.asarray(way_dirs, dtype=np.int64)[seg_way]
    osm_way = np.asarray(way_ids, dtype=np.int64)[seg_way]
    forward = np.flatnonzero(dirs != BACKWARD)
    backward = np.flatnonzero(dirs != FORWARD)
    n_fwd = forward.size
    # edges: first the forward direction of pieces, then the backward direction
    edge_piece = np.concatenate([forward, backward])
    edge_is_fwd = np.concatenate([np.ones(n_fwd, bool), np.zeros(backward.size, bool)])
    edge_from = np.where(edge_is_fwd, piece_from[edge_piece], piece_to[edge_piece])
    edge_to = np.where(edge_is_fwd, piece_to[edge_piece], piece_from[edge_piece])
    fwd_edge_of_piece = np.full(seg_lo.size, -1)
    fwd_edge_of_piece[forward] = np.arange(n_fwd)
    bwd_edge_of_piece = np.full(seg_lo.size, -1)
    bwd_edge_of_piece[backward] = n_fwd + np.arange(backward.size)
    edge_reverse = np.where(edge_is_fwd, bwd_edge_of_piece[edge_piece],
                            fwd_edge_of_piece[edge_piece])

    polylines = [flat_xy[seg_lo[p]:seg_hi[p] + 1] if fwd
                 else flat_xy[seg_lo[p]:seg_hi[p] + 1][::-1]
                 for p, fwd in zip(edge_piece.tolist(), edge_is_fwd.tolist(), strict=True)]
    geometry_xy, geometry_start = csr_from_polylines(polylines)

    edge_way = osm_way[edge_piece]
    turn = _edge_restrictions(restrictions, junction_refs, edge_from, edge_to, edge_way, stats)
    return RoadNetwork(
        name=_map_name(path), projection=projection, node_xy=node_xy, node_id=junction_refs,
        edge_from=edge_from, edge_to=edge_to, edge_way_id=edge_way,
        geometry_xy=geometry_xy, geometry_start=geometry_start, edge_reverse=edge_reverse,
        restrictions=turn, source=str(path),
    )


def _edge_restrictions(restrictions, junction_refs, edge_from, edge_to, edge_way, stats
                       ) -> TurnRestrictions:
    """Turn way-level restrictions into (from_edge, to_edge) bans and only-sets at the via node."""
    banned: set[tuple[int, int]] = set()
    only: dict[int, set[int]] = {}
    wanted = {r.from_way for r in restrictions} | {r.to_way for r in restrictions}
    edges_of_way: dict[int, list[int]] = {}
    for e in np.flatnonzero(np.isin(edge_way, list(wanted))).tolist():
        edges_of_way.setdefault(int(edge_way[e]), []).append(e)
    for r in restrictions:
        k = np.searchsorted(junction_refs, r.via_node)
        if k >= junction_refs.size or junction_refs[k] != r.via_node:
            stats.skip("via node not a junction of drivable ways")
            continue
        into = [e for e in edges_of_way.get(r.from_way, []) if edge_to[e] == k]
        out = [e for e in edges_of_way.get(r.to_way, []) if edge_from[e] == k]
        if not into or not out:
            stats.skip("from/to way not drivable at via node")
            continue
        for e in into:
            if r.only:
                only.setdefault(e, set()).update(out)
            else:
                banned.update((e, o) for o in out)
        stats.restrictions_applied += 1
    return TurnRestrictions(frozenset(banned), {e: frozenset(v) for e, v in only.items()})


def _map_name(path: Path) -> str:
    name = path.name
    for suffix in (".osm.pbf", ".osm.gz", ".osm.bz2", ".osm", ".pbf"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return path.stem
