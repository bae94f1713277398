"""``trasse import FORMAT SOURCE -o FILE.mcap``: convert another tool's log into a recording."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from replay.importers import IMPORTERS
from vehicle.errors import TrasseError

EXAMPLES = """\
examples:
  trasse import candump can.log -o can.mcap --bus chassis
  trasse import candump can.log -o can.mcap --profile vehicle/profiles/bench.toml
  trasse import nmea gnss.nmea -o gnss.mcap --date 2024-05-04
  trasse import gpx ../shared/data/osm/track.gpx -o track.mcap
  trasse import comma2k19 ../shared/data/comma2k19/rav4_2018-08-02_segment40 -o rav4.mcap
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    formats = "\n".join(f"  {name:<10} {help_text}"
                        for name, (_m, help_text) in IMPORTERS.items())
    parser.epilog = f"formats:\n{formats}\n\n{EXAMPLES}"
    parser.add_argument("format", choices=sorted(IMPORTERS), metavar="FORMAT",
                        help="input format (see below)")
    parser.add_argument("source", type=Path, metavar="SOURCE",
                        help="the log file (the segment folder for comma2k19)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.mcap",
                        help="recording to write; it appears only when the import "
                             "succeeded")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing output recording (without it: refused, "
                             "exit 2)")
    parser.add_argument("--bus", help="CAN bus name to use instead of the log's channel names")
    parser.add_argument("--port", help="GNSS port name for NMEA and fixes (default: the "
                                       "source's name)")
    parser.add_argument("--date", metavar="ISO",
                        help="NMEA: the UTC date (YYYY-MM-DD) when the log has no RMC/ZDA "
                             "date; GENIVI .gvsl and Kubicka tracks: when the log began "
                             "(e.g. 2011-06-07T10:00:00Z), else they start at the Unix epoch")
    parser.add_argument("--dbc", type=Path,
                        help="comma2k19: DBC whose message lengths restore the DLCs "
                             "(opendbc's _toyota_2017.dbc; a source checkout defaults to "
                             "../shared/data/dbc/_toyota_2017.dbc)")
    parser.add_argument("--profile", type=Path, metavar="TOML",
                        help="CAN logs: decode every frame through this vehicle profile's DBC "
                             "into /can/<bus>/signals, as recording with it does, and store "
                             "the profile in the recording")


def run(args: argparse.Namespace) -> int:
    from replay.importers import ImportOptions, import_log
    from vehicle.profile import load_profile  # ProfileError: one line, exit 2
    from vehicle.progress import progress
    from vehicle.safe_output import PendingOutput

    profile = load_profile(args.profile) if args.profile is not None else None
    options = ImportOptions(args.format, bus=args.bus, port=args.port, date=args.date,
                            dbc=args.dbc, profile=profile)
    inputs = [p for p in (args.source, args.dbc, args.profile) if p is not None]
    with PendingOutput(args.output, inputs=inputs, replace=args.force,
                       what="recording") as pending:
        with progress(None, f"import {args.source.name}", unit="rec", quiet=args.quiet,
                      unit_scale=True) as bar:
            result = import_log(args.format, args.source, pending.path, options, progress=bar)
        result.output = args.output
        if not any(n for kind, n in result.counts.items() if kind != "diagnostics"):
            pending.discard()  # a recording of nothing is no recording: no stub, none replaced
            print(result.summary(), file=sys.stderr)
            raise TrasseError(f"{args.source}: nothing could be imported as {args.format}; "
                              f"{args.output} was not written")
    if not args.quiet:
        print(result.summary(), file=sys.stderr)
    return 0
