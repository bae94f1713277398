"""``trasse map``: inspect road maps (summary, edges near a point) and write route profiles."""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import IO, TYPE_CHECKING

from matcher.roadmap.errors import MapError
from vehicle.safe_output import atomic_open, check_output

if TYPE_CHECKING:  # the map code (numpy, pyproj) loads with a map, not for --help
    from matcher.roadmap.route_profile import RouteProfile

MAP_HELP = ("road map: .osm, .osm.gz, .osm.bz2, .osm.pbf, or a Kubicka folder holding "
            "N.nodes and N.arcs")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = ("`trasse map VERB --help` describes each verb.\n\n"
                     "examples:\n"
                     "  trasse map info town.osm\n"
                     "  trasse map near town.osm 15.60 48.21\n"
                     "  trasse map profile town.osm --route 12,13,14 -o profile.csv\n")
    verbs = parser.add_subparsers(dest="map_command", metavar="VERB", required=True)
    info = verbs.add_parser(
        "info", help="nodes, edges, length, bounding box and load time of a map",
        description="Load a road map (and its spatial index) and summarise it.",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=(
            "examples:\n"
            "  trasse map info ../shared/data/osm/krems.osm.gz\n"
            "  trasse map info town.osm --json | jq .edges\n"))
    info.add_argument("file", metavar="FILE", help=MAP_HELP)
    info.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    info.add_argument("--ignore-oneway", action="store_true",
                      help="give every OSM road both directions (as the dissertation did, §3.4)")
    info.set_defaults(_map_run=_run_info)

    profile = verbs.add_parser(
        "profile", help="heading and curvature profile of a route of edges as CSV",
        description=("Write arclength, smoothed heading and curvature (local cubic fits in\n"
                     "±HALF_WINDOW, Czommer 2000 §3.4) of consecutive edges as CSV. Edge ids are\n"
                     "those of `trasse map info`'s network (Kubicka: arc line numbers)."),
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=(
            "examples:\n"
            "  trasse map profile town.osm --route 12,13,14 -o profile.csv\n"
            "  trasse map profile town.osm --route 12,13 --step 0.5 --half-window 20\n"))
    profile.add_argument("file", metavar="FILE", help=MAP_HELP)
    profile.add_argument("--route", required=True, metavar="EDGE_IDS",
                         help="comma-separated consecutive edge ids, e.g. 12928,12926,75974")
    profile.add_argument("-o", "--output", metavar="CSV",
                         help="output file (default: stdout); written whole or not at all, "
                              "never over the map")
    profile.add_argument("--force", action="store_true",
                         help="let -o replace an existing MCAP recording")
    profile.add_argument("--step", type=float, default=1.0, metavar="M",
                         help="arclength step Δs in metres (default 1)")
    profile.add_argument("--half-window", type=float, default=30.0, metavar="M",
                         help="half width of the smoothing window in metres (default 30)")
    profile.add_argument("--ignore-oneway", action="store_true",
                         help="give every OSM road both directions")
    profile.set_defaults(_map_run=_run_profile)

    near = verbs.add_parser(
        "near", help="edges near a WGS84 position (to find edge ids for --route)",
        description=("List the directed edges within RADIUS of a position: edge id, OSM way id\n"
                     "(Kubicka: arc line number), distance, compass direction there, length\n"
                     "and the edges one may turn onto at its end."),
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=(
            "examples:\n"
            "  trasse map near ../shared/data/osm/krems.osm.gz 15.6002 48.4095\n"
            "  trasse map near town.osm 15.60 48.21 --radius 50\n"))
    near.add_argument("file", metavar="FILE", help=MAP_HELP)
    near.add_argument("lon", type=float, help="longitude in degrees")
    near.add_argument("lat", type=float, help="latitude in degrees")
    near.add_argument("--radius", type=float, default=30.0, metavar="M",
                      help="search radius in metres (default 30)")
    near.set_defaults(_map_run=_run_near)


def run(args: argparse.Namespace) -> int:
    return int(args._map_run(args))


def _run_info(args: argparse.Namespace) -> int:
    from matcher.roadmap import load_map
    from vehicle.progress import working

    t0 = time.perf_counter()
    with working(f"map {Path(args.file).name}: loading", quiet=args.quiet):
        net = load_map(args.file, respect_oneway=not args.ignore_oneway)
    summary = net.summary()
    summary["load_s"] = round(time.perf_counter() - t0, 3)
    if args.json:
        print(json.dumps(summary))
        return 0
    bbox = summary["bbox"]
    print(f"map        {summary['name']}  ({summary['source']})")
    print(f"nodes      {summary['nodes']}")
    print(f"edges      {summary['edges']} directed ({summary['one_way_edges']} one-way)")
    print(f"length     {summary['length_km']:.3f} km")
    print(f"turn bans  {summary['turn_restrictions']}")
    print(f"bbox       lon {bbox['min_lon']:.6f} … {bbox['max_lon']:.6f}, "
          f"lat {bbox['min_lat']:.6f} … {bbox['max_lat']:.6f}")
    print(f"load time  {summary['load_s']:.3f} s (including spatial index)")
    return 0


def _run_near(args: argparse.Namespace) -> int:
    import numpy as np

    from matcher.roadmap import load_map
    from vehicle.progress import working

    with working(f"map {Path(args.file).name}: loading", quiet=args.quiet):
        net = load_map(args.file)
    x, y = net.projection.to_xy(args.lon, args.lat)
    hits = net.index.query(x, y, args.radius)
    order = np.argsort(hits.distance, kind="stable")
    print("edge\tway\tdistance_m\tcourse_deg\tlength_m\tsuccessors")
    for k in order:
        e = int(hits.edge[k])
        course = (90.0 - np.degrees(hits.heading[k])) % 360.0
        succ = ",".join(str(s) for s in net.successors(e))
        print(f"{e}\t{int(net.edge_way_id[e])}\t{hits.distance[k]:.1f}\t{course:.0f}\t"
              f"{net.edge_length[e]:.1f}\t{succ}")
    return 0


def _run_profile(args: argparse.Namespace) -> int:
    from matcher.roadmap import load_map
    from matcher.roadmap.route_profile import RouteProfile
    from vehicle.progress import working

    try:
        edge_ids = [int(tok) for tok in args.route.replace(" ", "").split(",") if tok]
    except ValueError as exc:
        raise MapError(f"--route: expected comma-separated edge ids, got {args.route!r}") from exc
    if args.output:  # refused before the map loads
        check_output(args.output, inputs=[args.file], what="route profile",
                     replace_recordings=args.force)
    with working(f"map {Path(args.file).name}: loading", quiet=args.quiet):
        net = load_map(args.file, respect_oneway=not args.ignore_oneway, build_index=False)
    bad = [e for e in edge_ids if not 0 <= e < net.num_edges]
    if bad or not edge_ids:
        raise MapError(f"{args.file}: edge ids must be 0..{net.num_edges - 1}, got {bad or 'none'}")
    try:
        profile = RouteProfile.from_edges(net, edge_ids, args.step, args.half_window)
    except ValueError as exc:
        raise MapError(f"{args.file}: {exc}") from exc
    if not args.output:
        _write_profile(profile, sys.stdout)
        return 0
    with atomic_open(args.output, "w", newline="", inputs=[args.file], what="route profile",
                     replace_recordings=args.force) as out:
        _write_profile(profile, out)
    return 0


def _write_profile(profile: RouteProfile, out: IO[str]) -> None:
    writer = csv.writer(out)
    writer.writerow(["arclength_m", "heading_rad", "curvature_per_m", "x_m", "y_m"])
    xy = profile.xy_at(profile.s)
    for s, h, k, (x, y) in zip(profile.s, profile.heading, profile.curvature, xy, strict=True):
        writer.writerow([f"{s:.3f}", f"{h:.6f}", f"{k:.7f}", f"{x:.3f}", f"{y:.3f}"])
