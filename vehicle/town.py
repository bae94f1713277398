"""A synthetic town as OSM XML: the bundled demo map with every hard case of the dissertation.

trasse cannot ship third-party map data, yet the demo and the default tests need a network that
contains what Czommer found hard (ch. 8, §8.4): hairpins, a tunnel with a junction
inside it, a dual carriageway whose carriageways are 15 m apart, a slip road leaving at 5°, a
long straight (1.8 km) without curvature, a dead end with a turning circle for U-turns, and
ordinary blocks with curved streets and junctions. It is written as OSM XML so that it goes
through the same loader as real maps (:func:`matcher.roadmap.load_map`).

Geometry is built in a local metric plane (x east, y north, metres) around ``ORIGIN`` and
projected to WGS84 with a transverse Mercator; node and way ids are fixed, so the file is the
same byte for byte on every run. :data:`FEATURES` names waypoints (lon, lat) on each hard case
for scenario routes (:mod:`vehicle.simulator.scenarios`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
from pyproj import CRS, Transformer

ORIGIN = (9.1800, 48.7800)  # lon, lat: a made-up town near Stuttgart (Czommer's test drives)
CARRIAGEWAY_GAP_M = 15.0
SLIP_ANGLE_DEG = 5.0

XY = tuple[float, float]


@dataclass
class _Way:
    way_id: int
    points: list[XY]
    tags: dict[str, str]
    node_ids: list[int] = field(default_factory=list)


def _arc(cx: float, cy: float, r: float, a0: float, a1: float, step_m: float = 4.0
         ) -> list[XY]:
    """Points on a circle from angle a0 to a1 (radians, either direction), ends included."""
    n = max(2, math.ceil(abs(a1 - a0) * r / step_m) + 1)
    return [(cx + r * math.cos(a), cy + r * math.sin(a)) for a in np.linspace(a0, a1, n)]


def _line(p: XY, q: XY, step_m: float) -> list[XY]:
    n = max(1, math.ceil(math.dist(p, q) / step_m))
    return [(p[0] + (q[0] - p[0]) * k / n, p[1] + (q[1] - p[1]) * k / n) for k in range(n + 1)]


def _join(*parts: list[XY]) -> list[XY]:
    out: list[XY] = []
    for part in parts:
        for pt in part:
            if not out or math.dist(out[-1], pt) > 1e-6:
                out.append(pt)
    return out


def _town_ways() -> tuple[list[_Way], dict[str, list[XY]]]:
    """All ways (local xy) and the feature waypoints."""
    ways: list[_Way] = []
    next_id = iter(range(1001, 2000))

    def way(points: list[XY], **tags: str) -> _Way:
        w = _Way(next(next_id), points, {k.replace("_", ":") if k.startswith("name_") else k: v
                                         for k, v in tags.items()})
        ways.append(w)
        return w

    town = {"highway": "residential", "maxspeed": "50"}
    # -- ordinary blocks: a 5 × 4 grid of 150 m, two streets curved
    xs, ys = [0.0, 150.0, 300.0, 450.0, 600.0], [0.0, 150.0, 300.0, 450.0]
    for j, y in enumerate(ys):
        if y == 300.0:  # an S-curve between two junctions (ordinary curves for the profiles)
            pts = [(0.0, 300.0), (150.0, 300.0)]
            pts += [(150.0 + t, 300.0 + 22.0 * math.sin(math.pi * t / 150.0))
                    for t in np.arange(10.0, 150.0, 10.0)]
            pts += [(300.0, 300.0)]
            pts += [(300.0 + t, 300.0 - 18.0 * math.sin(math.pi * t / 150.0))
                    for t in np.arange(10.0, 150.0, 10.0)]
            pts += [(450.0, 300.0), (600.0, 300.0)]
        else:
            pts = [(x, y) for x in xs]
        way(pts, name=f"Querstraße {j + 1}", **town)
    for i, x in enumerate(xs):
        if x == 450.0:  # a bend: the street swings 25 m east between y 150 and 300
            pts = [(450.0, 0.0), (450.0, 150.0), (462.0, 190.0), (475.0, 225.0),
                   (462.0, 260.0), (450.0, 300.0), (450.0, 450.0)]
        else:
            pts = [(x, y) for y in ys]
        way(pts, name=f"Längsstraße {i + 1}", **town)

    # -- long straight, 1.8 km east, ending in a turning circle (U-turn place)
    straight_end = (2400.0, 150.0)
    way(_line((600.0, 150.0), straight_end, 300.0), name="Lange Gerade",
        highway="secondary", maxspeed="100")

    # -- dual carriageway 15 m apart north of the town (x 40..1160), joined at both ends
    half = CARRIAGEWAY_GAP_M / 2.0
    j_west, j_east = (0.0, 600.0), (1200.0, 600.0)
    way(_line((0.0, 450.0), j_west, 50.0), name="Längsstraße 1", **town)
    slip_start = (500.0, 600.0 - half)
    east_cw = _join([j_west], _line((40.0, 600.0 - half), slip_start, 100.0),
                    _line(slip_start, (1160.0, 600.0 - half), 110.0), [j_east])
    way(east_cw, name="Allee", highway="primary", oneway="yes", maxspeed="70", lanes="2")
    west_cw = _join([j_east], _line((1160.0, 600.0 + half), (40.0, 600.0 + half), 112.0),
                    [j_west])
    way(west_cw, name="Allee", highway="primary", oneway="yes", maxspeed="70", lanes="2")
    # Ostring: from the east end of the dual carriageway back to the grid's NE corner
    ring_junction = (900.0, 450.0)
    ring = _join(_line(j_east, (1200.0, 490.0), 55.0),
                 _arc(1160.0, 490.0, 40.0, 0.0, -math.pi / 2),
                 _line((1160.0, 450.0), ring_junction, 130.0),
                 _line(ring_junction, (600.0, 450.0), 150.0))
    way(ring, name="Ostring", highway="secondary", maxspeed="50")
    # the 5° slip road off the eastbound carriageway, down to the Ostring
    ang = math.radians(-SLIP_ANGLE_DEG)
    slip_mid = (slip_start[0] + 300.0 * math.cos(ang), slip_start[1] + 300.0 * math.sin(ang))
    slip = _join(_line(slip_start, slip_mid, 30.0),
                 [(840.0, slip_mid[1] - 6.0), (870.0, 530.0), (890.0, 490.0)], [ring_junction])
    way(slip, name="Ausfahrt Ostring", highway="primary_link", oneway="yes", maxspeed="50")

    # -- tunnel south of the town, with a junction 200 m inside
    tunnel_in, tunnel_junction, tunnel_out = (300.0, -100.0), (300.0, -300.0), (300.0, -500.0)
    way([(300.0, 0.0), tunnel_in], name="Tunnelstraße", highway="secondary", maxspeed="50")
    way(_line(tunnel_in, tunnel_junction, 100.0), name="Tunnelstraße", highway="secondary",
        maxspeed="50", tunnel="yes", layer="-1")
    way(_line(tunnel_junction, tunnel_out, 100.0), name="Tunnelstraße", highway="secondary",
        maxspeed="50", tunnel="yes", layer="-1")
    branch_exit = (100.0, -300.0)
    way(_line(tunnel_junction, branch_exit, 100.0), name="Tunnelast", highway="tertiary",
        maxspeed="50", tunnel="yes", layer="-1")
    way(_join(_line(branch_exit, (-200.0, -300.0), 150.0),
              _arc(-150.0, -300.0, 50.0, math.pi, math.pi / 2),
              _line((-150.0, -250.0), (-150.0, -60.0), 95.0),
              _arc(-90.0, -60.0, 60.0, math.pi, math.pi / 2), [(-30.0, 0.0), (0.0, 0.0)]),
        name="Tunnelast", highway="tertiary", maxspeed="50")
    tunnel_south = (300.0, -600.0)
    way([tunnel_out, tunnel_south], name="Tunnelstraße", highway="secondary", maxspeed="50")

    # -- hairpins: a serpentine of three 180° turns (radius 15 m), then a turning circle
    r = 15.0
    legs = [-600.0 - 2 * r * k for k in range(4)]
    serp = [tunnel_south]
    serp += _line(tunnel_south, (150.0, legs[0]), 30.0)[1:]
    serp += _arc(150.0, legs[0] - r, r, math.pi / 2, 3 * math.pi / 2)[1:]  # left hairpin
    serp += _line((150.0, legs[1]), (300.0, legs[1]), 30.0)[1:]
    serp += _arc(300.0, legs[1] - r, r, math.pi / 2, -math.pi / 2)[1:]  # right hairpin
    serp += _line((300.0, legs[2]), (150.0, legs[2]), 30.0)[1:]
    serp += _arc(150.0, legs[2] - r, r, math.pi / 2, 3 * math.pi / 2)[1:]
    hairpin_end = (500.0, legs[3])
    serp += _line((150.0, legs[3]), hairpin_end, 35.0)[1:]
    way(serp, name="Serpentine", highway="unclassified", maxspeed="30")

    features = {
        "blocks": [(0.0, 0.0), (150.0, 300.0), (450.0, 300.0), (600.0, 0.0)],
        "long_straight": [(620.0, 150.0), (2380.0, 150.0)],
        "u_turn": [(1500.0, 150.0), straight_end, (1500.0, 150.0)],
        "dual_carriageway": [(60.0, 600.0 - half), (1140.0, 600.0 - half)],
        "dual_carriageway_west": [(1140.0, 600.0 + half), (60.0, 600.0 + half)],
        "slip_road": [(200.0, 600.0 - half), (700.0, slip_mid[1] + 8.0), ring_junction],
        "tunnel": [(300.0, -20.0), (300.0, -450.0), (300.0, -580.0)],
        "tunnel_junction": [(300.0, -20.0), (200.0, -300.0), (-150.0, -100.0)],
        "hairpins": [(300.0, -580.0), (150.0, legs[1]), (300.0, legs[2]), (450.0, legs[3])],
        "straight_end": [straight_end],
        "hairpin_end": [hairpin_end],
    }
    return ways, features


@cache
def _transformer(inverse: bool = False) -> Transformer:
    crs = CRS.from_proj4(f"+proj=tmerc +lat_0={ORIGIN[1]} +lon_0={ORIGIN[0]} +k=1 +x_0=0 "
                         "+y_0=0 +ellps=WGS84 +units=m +no_defs")
    return (Transformer.from_crs(crs, "EPSG:4326", always_xy=True) if not inverse else
            Transformer.from_crs("EPSG:4326", crs, always_xy=True))


def town_xy_to_lonlat(x: float, y: float) -> tuple[float, float]:
    lon, lat = _transformer().transform(x, y)
    return round(float(lon), 7), round(float(lat), 7)


def _node_key(p: XY) -> tuple[float, float]:
    return (round(p[0], 3), round(p[1], 3))


def town_osm_xml() -> str:
    """The town as OSM XML (version 0.6), deterministic."""
    ways, _ = _town_ways()
    node_ids: dict[tuple[float, float], int] = {}
    node_tags: dict[int, dict[str, str]] = {}
    for w in ways:
        for p in w.points:
            key = _node_key(p)
            if key not in node_ids:
                node_ids[key] = 1 + len(node_ids)
            w.node_ids.append(node_ids[key])
    for end in ("straight_end", "hairpin_end"):
        node_tags[node_ids[_node_key(_town_ways()[1][end][0])]] = {
            "highway": "turning_circle"}
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             '<osm version="0.6" generator="trasse synthetic town">']
    for key, nid in node_ids.items():
        lon, lat = town_xy_to_lonlat(*key)
        tags = node_tags.get(nid)
        attrs = f'<node id="{nid}" version="1" lat="{lat:.7f}" lon="{lon:.7f}"'
        if tags:
            lines.append(attrs + ">")
            lines += [f"  <tag k={quoteattr(k)} v={quoteattr(v)}/>" for k, v in tags.items()]
            lines.append("</node>")
        else:
            lines.append(attrs + "/>")
    for w in ways:
        lines.append(f'<way id="{w.way_id}" version="1">')
        lines += [f'  <nd ref="{n}"/>' for n in w.node_ids]
        lines += [f"  <tag k={quoteattr(k)} v={quoteattr(v)}/>" for k, v in w.tags.items()]
        lines.append("</way>")
    lines.append("</osm>")
    return "\n".join(lines) + "\n"


def write_town(path: str | Path) -> Path:
    """Write the town's OSM XML to ``path`` (parent directories must exist)."""
    path = Path(path)
    path.write_text(town_osm_xml(), encoding="utf-8")
    return path


def town_features() -> dict[str, list[tuple[float, float]]]:
    """Waypoints (lon, lat) on each hard case, for scenario routes."""
    _, features = _town_ways()
    return {name: [town_xy_to_lonlat(*p) for p in pts] for name, pts in features.items()}
