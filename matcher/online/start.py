"""The autonomous start: candidate start positions around a given point (Czommer 2000, §6.3).

§6.3 (the candidate routes): every road element inside the capture circle ("Fangkreis") around
the initial position whose direction fits the initial heading is a start element; each is
segmented every 5 m and every segment point is a possible start position. Without GNSS the
car's own sensors give no absolute heading, so without a known heading every direction of
every element in the circle is a start; the measured turns and the profile fit (§6.1) then
tell them apart as the car drives.
"""

from __future__ import annotations

import math

import numpy as np

from matcher.online.alternatives import Alternative, RouteLink
from vehicle.errors import UsageError

__all__ = ["AUTO_START", "DEFAULT_START_RADIUS_M", "START_STEP_M", "edge_start_alternatives",
           "is_auto_start", "parse_start", "resume_start", "start_alternatives"]

#: capture circle when none is given: a position remembered from the last drive or typed in
#: from a map is good to a few tens of metres
DEFAULT_START_RADIUS_M = 50.0
#: spacing of the start positions along each start element (§6.3: 5 m)
START_STEP_M = 5.0
#: a start element's direction fits a known initial heading within this (the same tolerance
#: as the candidate set placed around a fix)
START_HEADING_TOLERANCE = math.radians(75.0)


#: the start value that asks for the start to be found on the whole map
#: (:mod:`matcher.online.map_start`)
AUTO_START = "auto"


def is_auto_start(text: str) -> bool:
    """Whether a start value asks for the start to be found on the map."""
    return text.strip().lower() == AUTO_START


def parse_start(text: str) -> tuple[float, float, float] | str:
    """``LAT,LON[,RADIUS_M]`` → (lat, lon, radius), or ``auto`` → :data:`AUTO_START` (find
    the start on the map); a :class:`UsageError` names what is wrong."""
    if is_auto_start(text):
        return AUTO_START
    parts = [p.strip() for p in text.split(",")]
    if len(parts) not in (2, 3):
        raise UsageError(f"--start {text!r}: expected LAT,LON, LAT,LON,RADIUS_M or auto")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise UsageError(f"--start {text!r}: LAT, LON and RADIUS_M must be numbers") from None
    lat, lon = values[0], values[1]
    radius = values[2] if len(values) == 3 else DEFAULT_START_RADIUS_M
    if not all(math.isfinite(v) for v in values):
        raise UsageError(f"--start {text!r}: not a finite number")
    if not -90.0 <= lat <= 90.0 or not -180.0 <= lon <= 180.0:
        raise UsageError(f"--start {text!r}: latitude must lie in [-90, 90] and longitude in "
                         "[-180, 180] (LAT first)")
    if not 1.0 <= radius <= 5000.0:
        raise UsageError(f"--start {text!r}: RADIUS_M must lie between 1 and 5000 m")
    return lat, lon, radius


def start_alternatives(net, x: float, y: float, radius_m: float,
                       heading: float | None = None, step_m: float = START_STEP_M,
                       limit: int = 400) -> list[Alternative]:
    """One :class:`Alternative` per start position: every ``step_m`` along every directed edge
    inside the circle of ``radius_m`` around (x, y) (the edge's nearest point always, so a
    circle smaller than the spacing still holds one), pointing within
    ``START_HEADING_TOLERANCE`` of ``heading`` when it is known. The ``limit`` nearest are kept.
    """
    hits = net.index.query(x, y, radius_m)
    edges: list[int] = []
    offsets: list[float] = []
    for e, off in zip(hits.edge.tolist(), hits.offset.tolist(), strict=True):
        length = float(net.edge_length[e])
        grid = np.arange(off % step_m, length + 1e-9, step_m)
        grid = np.union1d(grid, [off])
        edges.extend([e] * grid.size)
        offsets.extend(grid.tolist())
    if not edges:
        return []
    e_arr = np.asarray(edges, np.int64)
    o_arr = np.asarray(offsets)
    px, py, ph = net.positions(e_arr, o_arr)
    dist = np.hypot(px - x, py - y)
    keep = dist <= radius_m + 1e-6
    if heading is not None:
        keep &= np.abs(np.remainder(ph - heading + math.pi, math.tau) - math.pi) \
            <= START_HEADING_TOLERANCE
    order = np.flatnonzero(keep)[np.argsort(dist[keep], kind="stable")][:limit]
    out = []
    for k in order.tolist():
        e = int(e_arr[k])
        out.append(Alternative(RouteLink(e, 0.0, float(net.edge_length[e]), None),
                               float(o_arr[k])))
    return out


#: a car parked where the matcher last placed it can have rolled or been moved a little: the
#: capture circle around a remembered position is at least this wide
RESUME_MIN_RADIUS_M = 20.0


def resume_start(lat: float, lon: float, heading_deg: float | None,
                 along_sigma_m: float | None) -> dict[str, object]:
    """The :class:`~matcher.online.engine.EngineConfig` fields that start the next drive
    where the last one's matched position was (a daemon persisting its last
    :class:`~vehicle.records.MatchedPosition` at stop): the circle 3σ wide and at least
    ``RESUME_MIN_RADIUS_M``, the start elements filtered by the remembered heading."""
    sigma = along_sigma_m if along_sigma_m is not None and math.isfinite(along_sigma_m) \
        else DEFAULT_START_RADIUS_M
    radius = min(max(3.0 * sigma, RESUME_MIN_RADIUS_M), DEFAULT_START_RADIUS_M * 4)
    return {"start": (float(lat), float(lon), radius),
            "start_heading_deg": None if heading_deg is None else float(heading_deg)}


#: a remembered position lies this close to its remembered edge on the map it was matched on
#: (the lane offset of the output and the matcher's cross-track spread are a metre or two)
RESUME_EDGE_TOLERANCE_M = 5.0


def _fits(a: float, b: float, tolerance: float = START_HEADING_TOLERANCE) -> bool:
    return abs(math.remainder(a - b, math.tau)) <= tolerance


def edge_start_alternatives(net, x: float, y: float, edge: int, heading: float | None = None,
                            way_id: int | None = None, along_sigma_m: float | None = None,
                            tolerance_m: float = RESUME_EDGE_TOLERANCE_M
                            ) -> tuple[list[Alternative], str]:
    """The start on a remembered edge: (start positions, "") or ([], why not).

    A car parked where the matcher last placed it is still on that edge, so the start is the
    foot of (x, y) on ``edge`` rather than every road of the capture circle (§6.3 with the
    start element known). The edge's reverse direction is a start too only when ``heading``
    (radians, counter-clockwise from east) fits it or is unknown; when the heading fits
    neither direction and the foot is within ``tolerance_m`` of an end, the edges leaving that
    node in the heading's direction are the starts. The edge must exist in ``net``, belong to
    ``way_id`` when one is given (the map may have been rebuilt with other ids) and pass within
    ``tolerance_m`` of (x, y); otherwise the reason is returned and the caller falls back to
    the circle.

    With ``along_sigma_m`` (the along-track σ the position was stored with) the starts carry
    what the last drive knew: the position to that σ (growing with the distance driven, as
    any dead-reckoned one) and a road that passed the global test of §8.4.3 (the position
    was stored only when decided), so the road counts as known until a junction makes it
    doubtful again; without it they are placed as the circle's, to be confirmed by a fit.
    """
    if not 0 <= edge < net.num_edges:
        return [], f"edge {edge} is not in the map (it has {net.num_edges} edges)"
    if way_id is not None and int(net.edge_way_id[edge]) != way_id:
        return [], (f"edge {edge} is on way {int(net.edge_way_id[edge])} in this map, not on "
                    f"way {way_id}")
    hits = net.index.query(x, y, tolerance_m)
    row = np.flatnonzero(hits.edge == edge)
    if not row.size:
        return [], f"the position lies more than {tolerance_m:.0f} m from edge {edge}"
    offset = float(hits.offset[row[0]])
    edge_heading = float(hits.heading[row[0]])
    length = float(net.edge_length[edge])
    reverse = int(net.edge_reverse[edge])
    starts: list[tuple[int, float]] = []
    if heading is None or _fits(heading, edge_heading):
        starts.append((edge, offset))
    if reverse >= 0 and (heading is None or _fits(heading, edge_heading + math.pi)):
        starts.append((reverse, max(float(net.edge_length[reverse]) - offset, 0.0)))
    if not starts and heading is not None:
        nodes = [int(net.edge_to[edge])] if length - offset <= tolerance_m else []
        nodes += [int(net.edge_from[edge])] if offset <= tolerance_m else []
        for node in nodes:
            for e in net.out_edges(node).tolist():
                if _fits(heading, float(net.position(int(e), 0.0)[2][0])):
                    starts.append((int(e), 0.0))
    if not starts:
        compass = (90.0 - math.degrees(heading or 0.0)) % 360.0
        return [], f"the heading {compass:.0f}° fits neither direction of edge {edge}"
    out = [Alternative(RouteLink(e, 0.0, float(net.edge_length[e]), None), s) for e, s in starts]
    if along_sigma_m is not None and math.isfinite(along_sigma_m):
        for a in out:
            a.along_sigma = float(along_sigma_m)
            a.profile_rank = 0.0  # the stored fit passed the global test: no doubt carried
    return out, ""
