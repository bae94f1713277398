"""`trasse match`: match a recording to the road network (offline; the same engine as online)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from matcher.online.settings import add_engine_arguments, engine_config_from_args, wants_map_start
from vehicle.errors import TrasseError

# ``--help`` builds only the parser: the engine, the sinks and the reader load in run()
if TYPE_CHECKING:
    from matcher.online.engine import EngineConfig
    from matcher.online.outputs import CsvSink, GeoJsonSink, McapSink, RouteFile
    from matcher.online.pipeline import MatchSummary
    from replay.reader import ReplayReport

    Sink = McapSink | CsvSink | GeoJsonSink | RouteFile


EXAMPLES = """\
The summary line (epochs, fixes, route, wheel scale) goes to stderr; outputs appear only when
the run succeeded, an earlier file stays otherwise. --start auto reads the recording twice:
first its dead reckoning until the start is unique on the map (300 to 1500 m of driving; a
straight road fits everywhere and is exit 1), then the whole drive from the start found
(printed on stderr).

examples:
  trasse match drive.mcap --map town.osm -o matched.mcap
  trasse match drive.mcap --map ../shared/data/osm/krems.osm.gz --csv m.csv --geojson m.geojson
  trasse match drive.mcap --map town.osm --route-out route.txt --strict -q
  trasse match wheels-only.mcap --map town.osm --start 48.2095,15.6002,30 -o m.mcap
  trasse match wheels-only.mcap --map town.osm --start auto -o m.mcap
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EXAMPLES
    parser.add_argument("file", type=Path, metavar="FILE.mcap", help="a trasse recording")
    parser.add_argument("--map", required=True, type=Path, metavar="MAP",
                        help="road map: .osm, .osm.gz, .osm.pbf or a Kubicka folder")
    parser.add_argument("--profile", type=Path, default=None,
                        help="vehicle profile TOML for the CAN mapping (default: the copy "
                             "stored in the recording; none = GNSS only)")
    add_engine_arguments(parser)
    parser.add_argument("-o", "--output", type=Path, default=None, metavar="OUT.mcap",
                        help="write /match/position and /diagnostics to this MCAP file")
    parser.add_argument("--csv", type=Path, default=None, metavar="FILE",
                        help="write matched positions as CSV")
    parser.add_argument("--geojson", type=Path, default=None, metavar="FILE",
                        help="write matched positions as GeoJSON points")
    parser.add_argument("--route-out", type=Path, default=None, metavar="FILE",
                        help="write the matched edge ids in driving order, one per line")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 when the output cannot be trusted: the track lies "
                             "outside the map, nothing was matched, most epochs are "
                             "undecided, or the start does not fit the drive")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing -o recording, or an MCAP recording where "
                             "--csv/--geojson/--route-out point (outputs are never an input)")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress and no summary on stderr (warnings and errors still)")


def run(args: argparse.Namespace) -> int:
    from matcher.online.source import profile_for
    from matcher.online.verdict import require_gnss_or_start
    from matcher.roadmap import load_map  # MapError is a TrasseError: the CLI reports it

    if not args.file.is_file():
        raise TrasseError(f"{args.file}: no such file")
    inputs = [p for p in (args.file, args.map, args.profile) if p is not None]
    _check_outputs(args, inputs)  # refused before the map loads, not after the run
    # a bad --start is exit 2 before any work
    config = engine_config_from_args(args, auto_start=True)
    auto = wants_map_start(args)
    if not auto:
        require_gnss_or_start(args.file, config.start)
    net = load_map(args.map)
    profile = profile_for(args.file, args.profile)
    if auto:
        config = _start_on_map(args, net, profile, config)
    sinks = _open_sinks(args, inputs)
    try:
        summary, report = _match(args, net, profile, config, sinks)
        if sinks:  # (the sinks' module is loaded only when there are some)
            from matcher.online.outputs import RouteFile

            for sink in sinks:
                if isinstance(sink, RouteFile):
                    sink.set_route(summary.route)
                sink.finish()
    except BaseException as exc:  # a failed or interrupted run: earlier outputs stay as they were
        raise _abort(sinks, exc) from None
    for sink in sinks:  # only now does any output appear or replace an earlier one
        sink.commit()
    speed = summary.span_s / summary.wall_s if summary.wall_s > 0 else float("inf")
    if not args.quiet:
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


def _start_on_map(args: argparse.Namespace, net, profile, config: EngineConfig
                  ) -> EngineConfig:
    """``--start auto``: a pass over the recording's first metres of dead reckoning finds
    the start on the whole map (:mod:`matcher.online.map_start`); the one-line "no GNSS and
    no start" error, with the reason, when the search cannot decide."""
    import dataclasses

    from matcher.online.inputs import MeasurementDecoder
    from matcher.online.map_start import find_map_start
    from matcher.online.source import iter_recording
    from matcher.online.verdict import NO_START_MESSAGE, NoStartError
    from replay.reader import ReplayReport

    decoder = MeasurementDecoder(profile, speeds=False)
    if not decoder.has_can:
        raise NoStartError(f"{args.file}: {NO_START_MESSAGE} (--start auto needs the wheels: "
                           "the recording has no vehicle profile to decode its CAN frames)")
    if not args.quiet:
        print(f"{args.file}: finding the start on the map ({args.map.name})", file=sys.stderr)
    stream = iter_recording(args.file, ReplayReport())  # damage is reported by the match
    found, why = find_map_start(
        (decoder.decode_runs(b) for b in stream.batches()), net,
        progress=None if args.quiet else lambda line: print(f"{args.file}: {line}",
                                                            file=sys.stderr))
    if found is None:
        raise NoStartError(f"{args.file}: {NO_START_MESSAGE} (--start auto: {why})")
    if not args.quiet:
        print(f"{args.file}: {found.describe()}", file=sys.stderr)
    return dataclasses.replace(config, start=(found.lat, found.lon, found.radius_m),
                               start_heading_deg=found.heading_deg)


def _check_outputs(args: argparse.Namespace, inputs: list[Path]) -> None:
    """No output is the recording, the map or the profile, and no two outputs are one file."""
    from vehicle.safe_output import check_distinct, check_output

    named = [(flag, path) for flag, path in (("-o", args.output), ("--csv", args.csv),
                                             ("--geojson", args.geojson),
                                             ("--route-out", args.route_out)) if path]
    check_distinct(named)
    for flag, path in named:
        check_output(path, inputs=inputs, replace=flag != "-o" or args.force,
                     replace_recordings=args.force, what=f"{flag} output")


def _open_sinks(args: argparse.Namespace, inputs: list[Path]) -> list[Sink]:
    """Every requested output, each under its temporary name until :meth:`commit`."""
    if not (args.output or args.csv or args.geojson or args.route_out):
        return []  # the sinks' module (MCAP writer, Foxglove schemas) is not needed
    from matcher.online.outputs import CsvSink, GeoJsonSink, McapSink, RouteFile
    from vehicle.recording import RecordingMetadata

    sinks: list[Sink] = []
    try:
        if args.output:
            sinks.append(McapSink(args.output, RecordingMetadata(
                source="matcher", extra={"input": str(args.file), "map": str(args.map),
                                         "method": args.method}),
                inputs=inputs, replace=args.force))
        for path, sink in ((args.csv, CsvSink), (args.geojson, GeoJsonSink),
                           (args.route_out, RouteFile)):
            if path:
                sinks.append(sink(path, inputs=inputs, replace_recordings=args.force))
    except BaseException as exc:
        raise _abort(sinks, exc) from None
    return sinks


def _abort(sinks: list[Sink], exc: BaseException) -> BaseException:
    """Drop every unfinished output; ``exc`` as the user should see it: a failed write named
    after the output(s) it may have been (a full disk does not say which file it stopped)."""
    claims = [(sink, mine) for sink in sinks if (mine := sink.abort(exc)) is not exc]
    if len(claims) == 1:
        return claims[0][1]
    if claims and isinstance(exc, OSError):
        return TrasseError(f"cannot write {', '.join(str(s.path) for s, _ in claims)}: "
                           f"{exc.strerror or exc}; no earlier output was changed")
    return exc


def _match(args: argparse.Namespace, net, profile, config: EngineConfig,
           sinks: list) -> tuple[MatchSummary, ReplayReport]:
    """Run the engine over the recording into the sinks, with progress on stderr."""
    from matcher.online.pipeline import match_records
    from matcher.online.source import iter_recording, recording_span
    from matcher.online.verdict import NoStartError
    from replay.reader import ReplayReport
    from vehicle.progress import progress

    span = recording_span(args.file)
    t0, t1 = span if span is not None else (0, 0)
    # seconds of the drive matched so far, out of its length
    bar = progress(round((t1 - t0) / 1e9, 1) if span is not None else None,
                   f"match {args.file.name}", unit="s", quiet=args.quiet)

    def advance(t_ns: int) -> None:
        bar.advance_to(round((t_ns - t0) / 1e9, 1))

    report = ReplayReport()
    try:
        try:
            summary = match_records(iter_recording(args.file, report), net, profile, config,
                                    sinks, advance if bar.enabled else None)
        except NoStartError as exc:
            damage = f" ({report.summary()})" if any(f.damaged for f in report.files) else ""
            raise TrasseError(f"{args.file}: {exc}{damage}") from None
        for diag in report.diagnostics(span[1] if span is not None else 0):
            for sink in sinks:  # the outputs keep the account of what was skipped
                sink.diagnostic(diag)
    finally:
        bar.close()
    return summary, report
