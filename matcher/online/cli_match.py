"""`trasse match`: match a recording to the road network (offline; the same engine as online)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from matcher.online.engine import FIX_MODES, METHODS, EngineConfig
from matcher.online.outputs import CsvSink, GeoJsonSink, McapSink, write_route
from matcher.online.pipeline import match_records
from matcher.online.source import iter_recording, profile_for, recording_span
from matcher.online.start import parse_start
from matcher.online.verdict import require_gnss_or_start
from replay.reader import ReplayReport
from vehicle.errors import TrasseError
from vehicle.recording import RecordingMetadata


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, metavar="FILE.mcap", help="a trasse recording")
    parser.add_argument("--map", required=True, type=Path, metavar="MAP",
                        help="road map: .osm, .osm.gz, .osm.pbf or a Kubicka folder")
    parser.add_argument("--profile", type=Path, default=None,
                        help="vehicle profile TOML for the CAN mapping (default: the copy "
                             "stored in the recording; none = GNSS only)")
    parser.add_argument("--method", choices=METHODS, default="auto",
                        help="auto (default): curvature image if the gyro has a bias, heading "
                             "image otherwise, coordinates while fewer than two curves are in "
                             "the window; or force one")
    parser.add_argument("--window", type=float, default=300.0, metavar="M",
                        help="sliding window length in metres (default 300)")
    parser.add_argument("--lane-offset", type=float, default=1.75, metavar="M",
                        help="how far right of a two-way road's centreline the car drives "
                             "(default 1.75 = half a 3.5 m lane, right-hand traffic; use "
                             "-1.75 for left-hand traffic, 0 for lane-level maps)")
    parser.add_argument("-o", "--output", type=Path, default=None, metavar="OUT.mcap",
                        help="write /match/position and /diagnostics to this MCAP file")
    parser.add_argument("--csv", type=Path, default=None, metavar="FILE",
                        help="write matched positions as CSV")
    parser.add_argument("--geojson", type=Path, default=None, metavar="FILE",
                        help="write matched positions as GeoJSON points")
    parser.add_argument("--route-out", type=Path, default=None, metavar="FILE",
                        help="write the matched edge ids in driving order, one per line")
    parser.add_argument("--start", default=None, metavar="LAT,LON[,RADIUS_M]",
                        help="where the drive begins (radius default 50 m): the car is then "
                             "matched by its own wheels and gyro against the map, with or "
                             "without GNSS; needed when the recording has no GNSS fixes, "
                             "e.g. --start 48.2095,15.6002,30")
    parser.add_argument("--fix-mode", choices=FIX_MODES, default="gnss",
                        help="gnss (default): accepted GNSS fixes drive the matching; dr: the "
                             "car stays matched by dead reckoning and profiles, each accepted "
                             "fix one more observation with its slowly varying offset "
                             "estimated and removed (experimental: measured worse with DGPS "
                             "and SA, see benchmarks/README.md)")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 when the output cannot be trusted: the track lies "
                             "outside the map, nothing was matched, most epochs are "
                             "undecided, or the start does not fit the drive")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def run(args: argparse.Namespace) -> int:
    from matcher.roadmap import load_map  # MapError is a TrasseError: the CLI reports it

    if not args.file.is_file():
        raise TrasseError(f"{args.file}: no such file")
    start = parse_start(args.start) if args.start is not None else None
    require_gnss_or_start(args.file, start)
    net = load_map(args.map)
    profile = profile_for(args.file, args.profile)
    config = EngineConfig(method=args.method, window_m=args.window,
                          lane_offset_m=args.lane_offset, start=start,
                          fix_mode=args.fix_mode)
    sinks = []
    if args.output:
        sinks.append(McapSink(args.output, RecordingMetadata(
            source="matcher", extra={"input": str(args.file), "map": str(args.map),
                                     "method": args.method})))
    if args.csv:
        sinks.append(CsvSink(args.csv))
    if args.geojson:
        sinks.append(GeoJsonSink(args.geojson))
    span = recording_span(args.file)
    progress = None
    if not args.quiet and span is not None:
        t0, t1 = span

        def progress(t_ns: int) -> None:
            frac = (t_ns - t0) / max(t1 - t0, 1)
            print(f"\rmatching {args.file.name}: {100 * frac:5.1f} %", end="", file=sys.stderr,
                  flush=True)

    report = ReplayReport()
    try:
        summary = match_records(iter_recording(args.file, report), net, profile, config, sinks,
                                progress)
        for diag in report.diagnostics(span[1] if span is not None else 0):
            for sink in sinks:  # the outputs keep the account of what was skipped
                sink.diagnostic(diag)
    finally:
        for sink in sinks:
            sink.close()
    if progress is not None:
        print("", file=sys.stderr)
    if args.route_out:
        write_route(args.route_out, summary.route)
    speed = summary.span_s / summary.wall_s if summary.wall_s > 0 else float("inf")
    print(f"{args.file}: {summary.epochs} epochs ({summary.decided} decided), "
          f"{summary.fixes_accepted} fixes accepted, {summary.fixes_rejected} rejected, "
          f"{len(summary.route)} edges, wheel scale {summary.wheel_scale:.4f}, "
          f"{speed:.0f}x real time", file=sys.stderr)
    for warning in summary.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    if any(f.damaged for f in report.files):
        print(f"warning: {report.summary()}", file=sys.stderr)
        return 1
    return 1 if args.strict and summary.warnings else 0
