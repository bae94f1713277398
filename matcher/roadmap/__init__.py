"""Road map layer: load OSM or Kubicka maps, index edges, build route profiles and candidates.

``load_map(path)`` accepts ``.osm``, ``.osm.gz``, ``.osm.bz2``, ``.osm.pbf`` or a Kubicka folder
and returns a :class:`RoadNetwork` in a local metric plane (x east, y north, metres; headings in
radians counter-clockwise from east). See dissertation §3.4 (profiles) and §6.3 (candidates).

Main entry points: ``net.index.query(x, y, r)`` (edges near a point), ``net.successors(e)``
(topology with turn restrictions), ``RouteProfile.from_edges(net, edges)`` (heading/curvature
profile of a route). Candidate routes (§6.3) are the matcher's own: ``matcher.online.start``
(start positions in the capture circle) and ``matcher.online.alternatives`` (growth).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from matcher.roadmap.errors import MapError

if TYPE_CHECKING:
    from matcher.roadmap.network import RoadNetwork, heading_from_compass
    from matcher.roadmap.route_profile import RouteProfile

__all__ = ["MapError", "RoadNetwork", "RouteProfile", "heading_from_compass",
           "load_map"]

#: loaded on first use (numpy and pyproj: 0.25 s), so that importing ``MapError`` or a
#: command's parser does not load the network
_LAZY = {"RoadNetwork": "matcher.roadmap.network",
         "heading_from_compass": "matcher.roadmap.network",
         "RouteProfile": "matcher.roadmap.route_profile"}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(_LAZY[name]), name)
    globals()[name] = value
    return value

_OSM_SUFFIXES = (".osm", ".osm.gz", ".osm.bz2", ".osm.pbf", ".pbf", ".osm.xml")


def load_map(path: str | Path, respect_oneway: bool = True, build_index: bool = True
             ) -> RoadNetwork:
    """Load a road map by its file type; the spatial index is built here too (unless told not).

    ``respect_oneway=False`` (OSM only) drives every road both ways, as the dissertation did
    (§3.4). Raises :class:`MapError` naming the file (and line, for Kubicka text) on bad input.
    """
    path = Path(path)
    if path.is_dir() or path.name.endswith((".nodes", ".arcs")):
        from matcher.roadmap.kubicka import load_kubicka

        net = load_kubicka(path)
    elif path.name.lower().endswith(_OSM_SUFFIXES):
        from matcher.roadmap.osm import load_osm

        net = load_osm(path, respect_oneway=respect_oneway)
    elif not path.exists():
        raise MapError(f"{path}: no such map file or folder")
    else:
        raise MapError(f"{path}: unknown map format (expected .osm, .osm.gz, .osm.bz2, "
                       ".osm.pbf or a Kubicka folder with N.nodes and N.arcs)")
    if build_index:
        _ = net.index
    return net
