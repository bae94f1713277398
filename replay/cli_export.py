"""``trasse export FORMAT FILE.mcap… -o OUT``: write a recording as candump, ASC, BLF, GPX or
GeoJSON."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from replay.exporters import EXPORTERS
from vehicle.errors import TrasseError

EXAMPLES = """\
examples:
  trasse export candump drive.mcap -o drive.log
  trasse export blf rec/*.mcap -o drive.blf --topics '/can/chassis/*'
  trasse export gpx matched.mcap -o matched.gpx
  trasse export geojson drive.mcap -o drive.geojson
"""


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    formats = "\n".join(f"  {name:<8} {help_text}"
                        for name, (_m, help_text) in EXPORTERS.items())
    parser.epilog = f"formats:\n{formats}\n\n{EXAMPLES}"
    parser.add_argument("format", choices=sorted(EXPORTERS), metavar="FORMAT",
                        help="output format (see below)")
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE.mcap",
                        help="recording(s); a rotated set is exported as one, in time order")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT",
                        help="file to write; it replaces an earlier OUT only when the "
                             "export succeeded (never one of the input recordings)")
    parser.add_argument("--force", action="store_true",
                        help="let OUT replace an existing MCAP recording")
    parser.add_argument("--topics", nargs="+", metavar="PATTERN",
                        help="topics to export (globs); default: all CAN for candump/ASC/BLF, "
                             "all fixes and /match/position for GPX/GeoJSON")


def run(args: argparse.Namespace) -> int:
    from replay.exporters import export_recording
    from vehicle.progress import progress

    for path in args.files:
        if not path.is_file():
            raise TrasseError(f"{path}: no such file")
    with progress(None, f"export {args.format}", unit="msg", quiet=args.quiet,
                  unit_scale=True) as bar:
        result = export_recording(args.format, args.files, args.output, args.topics,
                                  replace_recordings=args.force, progress=bar)
    if not args.quiet or result.report.damaged:
        print(result.summary(), file=sys.stderr)
    return 1 if result.report.damaged else 0
