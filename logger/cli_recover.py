"""`trasse recover`: salvage every complete chunk of a damaged or unfinished recording."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vehicle.safe_output import PendingOutput


def configure(parser: argparse.ArgumentParser) -> None:
    parser.epilog = (
        "A logger killed mid-recording (power loss, kill -9) leaves a file without summary\n"
        "and usually a cut-off last chunk; the output holds every complete chunk, indexed,\n"
        "and the report says what was lost. The output appears only when something was\n"
        "recovered; an existing one is refused unless --force is given. Exit status 1 when\n"
        "nothing could be recovered.\n\n"
        "examples:\n"
        "  trasse recover crashed.mcap -o fixed.mcap\n"
        "  trasse recover crashed.mcap -o fixed.mcap --force   # replace an earlier fixed.mcap\n"
        "  trasse info fixed.mcap\n")
    parser.add_argument("broken", type=Path, metavar="BROKEN.mcap", help="the damaged file")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="FIXED.mcap",
                        help="where to write the recovered recording (never the input, "
                             "whatever its spelling, symlink or hard link)")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing output recording (without it: refused, "
                             "exit 2)")


def run(args: argparse.Namespace) -> int:
    from logger.recover import recover  # mcap and protobuf: not for --help
    from vehicle.progress import progress

    with PendingOutput(args.output, inputs=[args.broken], replace=args.force,
                       what="recovered recording") as pending:
        size = args.broken.stat().st_size if args.broken.is_file() else None
        with progress(size, f"recover {args.broken.name}", unit="B",
                      unit_scale=True, quiet=args.quiet) as bar:
            bar.follow(lambda: pending.path.stat().st_size)  # bytes saved so far
            report = recover(args.broken, pending.path)
        report.output = args.output
        if not report.messages:  # nothing saved: no empty file, an earlier one stays
            pending.discard()
    if not args.quiet or not report.messages:
        print(report.describe(), file=sys.stderr)
    return 0 if report.messages else 1
